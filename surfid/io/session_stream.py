"""The streaming session writer: session chunks made while the log is parsed.

``surfid ingest`` of an Exc_handler log spends about as long writing the
session (forward kinematics for ``/tf``, the contact wrench, CDR records,
zstd) as parsing the text. The checks of a run need the whole run (time
repair, splitting into runs, invalid values), and the session's metadata
records, which hold their results, come before the first chunk. So the
chunks cannot be written to the file while parsing, but they can be made:

1. While the reader parses (:class:`SessionStream` is installed with
   :func:`streaming`; the Exc_handler reader calls :meth:`SessionStream.feed`
   after each parsed chunk with the rows converted so far), a thread builds
   the session's chunks from those rows, as far as they are complete, and
   worker threads compress them (zstd releases the GIL). The finished
   chunks (their bytes and CRC-32) are kept in memory.
2. After the reader's checks, :meth:`SessionStream.write` (called by
   :func:`surfid.io.session_file.write_session` with ``stream=``) checks
   that the run is exactly what was streamed: one run, the same samples bit
   for bit (times, joints, wrench, optional columns), every joint value
   finite, the same time origin. Then it writes the prologue (header,
   channels, metadata), the chunks made ahead, the chunks of the last rows
   and the summary. Anything else (a repaired time stamp, several runs, a NaN
   joint value, another format) and it returns False: the session is then
   written from the checked log as always.

The chunks are made by the same :class:`~surfid.io.mcap_write.ChunkBuilder`
calls, on the same rows and values, in the same order as
:func:`~surfid.io.mcap_write.write_mcap` makes them, and the values that are
computed (``/tf`` poses, the contact wrench) in the same fixed blocks, so
the file is byte-identical to the one :func:`write_session` writes; the
data-end CRC is combined (:func:`~surfid.io.mcap_write.crc32_combine`).
Every reader check, repair, note and error message is the reader's own:
nothing of the reading changes.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import zlib
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from surfid.io.base import ROWS_OBSERVER
from surfid.io.mcap_cdr import WORKERS
from surfid.io.mcap_write import ChunkBlob, ChunkBuilder, _Sink, crc32_combine, stamp_words
from surfid.io.records import ProbeLog
from surfid.io.session_schema import WrenchSeries, _time_origin

EXTRA_BLOCK = 4096
"""Rows per block of a computed extra topic (the contact wrench), from row 0."""

OBSERVER = ROWS_OBSERVER
"""The stream the readers feed, if any (set by :func:`streaming`)."""

_FIELDS = ("q", "wrench", "q_ref", "qd", "tau")


def blockwise(fn: Callable[..., NDArray[np.float64]], block: int,
              *arrays: NDArray[np.float64]) -> NDArray[np.float64]:
    """``fn`` applied to consecutive blocks of ``block`` rows of ``arrays``, joined.

    The streaming writer evaluates computed values block by block as rows
    arrive; evaluating them the same way on the whole log gives the same
    bits whatever numpy does inside ``fn``.
    """
    n = arrays[0].shape[0]
    if n == 0:
        return fn(*arrays)
    return np.concatenate([fn(*(a[lo : lo + block] for a in arrays))
                           for lo in range(0, n, block)])


class _Latest:
    """Sliced like an array: rows of the newest buffer the reader gave."""

    def __init__(self) -> None:
        self.a: NDArray[np.float64] = np.zeros((0, 6))

    def __getitem__(self, key: slice) -> NDArray[np.float64]:
        return self.a[key]


class _Blocks:
    """``(a, b) -> values of rows a..b``, from ``fn`` on fixed blocks (cached)."""

    def __init__(self, fn: Callable[..., NDArray[np.float64]], block: int, *sources) -> None:
        self.fn, self.block, self.sources = fn, block, sources
        self.j = -1
        self.values = np.zeros((0, 6))

    def __call__(self, a: int, b: int) -> NDArray[np.float64]:
        parts = []
        while a < b:
            j = a // self.block
            lo = j * self.block
            if j != self.j:
                self.values = self.fn(*(s[lo : lo + self.block] for s in self.sources))
                self.j = j
            hi = min(b, lo + self.block)
            parts.append(self.values[a - lo : hi - lo])
            a = hi
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


class SessionStream:
    """Session chunks built and compressed while a log is being read.

    Parameters
    ----------
    robot : RobotModel
    extra : (topic, frame_id, fn), optional
        One more ``WrenchStamped`` topic on every sample, computed as
        ``fn(q, wrench)`` on blocks of :data:`EXTRA_BLOCK` rows (the contact
        wrench of ``surfid ingest``); :meth:`extra_topics` gives it for a log.
    compression : str
        As :func:`~surfid.io.session_file.write_session`.

    Attributes
    ----------
    reason : str
        Why the chunks made ahead cannot be used ("" while they can).
    streamed_rows : int
        Rows whose chunks were made while reading.
    """

    def __init__(self, robot, *, extra: tuple[str, str, Callable] | None = None,
                 compression: str = "zstd") -> None:
        self.robot = robot
        self.extra = extra
        self.compression = compression
        self.reason = ""
        self.streamed_rows = 0
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._fields: tuple[str, ...] = ()
        self._meta: dict[str, str] = {}
        self._src = {name: _Latest() for name in ("t", *_FIELDS)}
        self._n = 0  # rows seen
        self._blobs: list[ChunkBlob] = []
        self._crc = 0
        self._nbytes = 0
        self._cb: ChunkBuilder | None = None
        self._next = 0  # the next chunk to build

    # -- reader side -------------------------------------------------------------------

    def start(self, meta: dict[str, str], fields: tuple[str, ...]) -> None:
        """The header is read: its metadata and the columns present (``q``, ``qd`` ...)."""
        if self._thread is not None:
            self._fail("a second log was read into the same stream")
            return
        self._meta = dict(meta)
        self._fields = tuple(f for f in _FIELDS if f in fields)
        self._thread = threading.Thread(target=self._run, name="surfid-session-stream",
                                        daemon=True)
        self._thread.start()

    def feed(self, arrays: dict[str, NDArray[np.float64]], n: int) -> None:
        """Rows [0, n) of ``arrays`` (``t`` and the fields, in SI) are final."""
        if self._thread is not None and not self.reason:
            self._queue.put((arrays, n))

    def close(self) -> None:
        """The reading is over (or failed): let the builder finish what it has."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def _fail(self, reason: str) -> None:
        if not self.reason:
            self.reason = reason

    # -- the builder thread ------------------------------------------------------------

    def _setup(self, t0: float) -> None:
        from surfid.io import session_write as sw  # its constants, as write_session uses them
        from surfid.io.session_write import _FlangePoses, topic_set

        self._fk_batch = sw.FK_BATCH

        self._origin, _ = _time_origin(self._meta, t0)
        self._union = np.zeros(0, "<i8")
        self._stamp8 = np.zeros(0, "<u8")
        self._rows = np.zeros(0, np.int64)  # arange: every topic on every row
        src = self._src
        extras = []
        if self.extra is not None:
            name, frame_id, fn = self.extra
            extras.append((name, frame_id, None,
                           _Blocks(fn, EXTRA_BLOCK, src["q"], src["wrench"])))
        opt = {f: (src[f] if f in self._fields else None) for f in ("q_ref", "qd", "tau")}
        self._topics = topic_set(
            self.robot, rows_main=np.arange(1), q=src["q"], wrench=src["wrench"],
            tf_rows=None, tf_poses=_FlangePoses(self.robot, src["q"]), extras=extras, **opt,
        )
        self._cb = ChunkBuilder(self._topics, self.compression, library=sw.LIBRARY,
                                schemas=sw.SCHEMAS, chunk_bytes=sw.CHUNK_BYTES,
                                zstd_level=sw.ZSTD_LEVEL)
        self._values = [dict(tp.values) for tp in self._topics]

    def _grow(self, arrays: dict[str, NDArray[np.float64]], n: int) -> None:
        a = self._n
        t = arrays["t"][a:n]
        if a == 0 and n:
            self._setup(float(t[0]))
        if not np.isfinite(t).all():
            raise _Stop("a time stamp is not finite (the reader drops or repairs it)")
        q = arrays["q"][a:n]
        if not np.isfinite(q).all():
            raise _Stop("a joint value is not finite (no /tf message for that sample)")
        # ROS time before converting to int64 nanoseconds (a stamp of 1e308 s
        # would overflow the conversion; the reader reports it)
        limit = (2**31 * 10**9 - self._origin) / 1e9
        if t.size and (t.min() < -self._origin / 1e9 or t.max() >= limit):
            raise _Stop("time stamps outside ROS time")
        ns = self._origin + np.round(t * 1e9).astype(np.int64)
        if ns.size and (ns.min() < 0 or ns.max() >= 2**31 * 10**9):
            raise _Stop("time stamps outside ROS time")
        prev = self._union[a - 1 : a]
        if np.any(np.diff(np.concatenate([prev, ns])) <= 0):
            raise _Stop("time stamps not strictly increasing")
        if n > self._union.shape[0]:
            cap = max(n, 2 * self._union.shape[0])
            for name in ("_union", "_stamp8"):
                old = getattr(self, name)
                new = np.empty(cap, old.dtype)
                new[:a] = old[:a]
                setattr(self, name, new)
            self._rows = np.arange(cap, dtype=np.int64)
        self._union[a:n] = ns
        self._stamp8[a:n] = stamp_words(ns)
        for name, src in self._src.items():
            if name == "t" or name in self._fields:
                src.a = arrays[name]
        self._n = n

    def _run(self) -> None:
        pending: deque = deque()
        try:
            with ThreadPoolExecutor(max_workers=WORKERS) as pool:
                while True:
                    item = self._queue.get()
                    if item is None:
                        break
                    if self.reason:
                        continue
                    arrays, n = item
                    self._grow(arrays, n)
                    self._build_ready(pool, pending, self._stage, final=False)
                while pending:
                    self._stage(pending)
        except _Stop as stop:
            self._fail(str(stop))
        except Exception as err:  # a bug here must not break reading: fall back
            self._fail(f"the stream failed ({type(err).__name__}: {err})")
        finally:
            pending.clear()  # the pool has finished them; drop the frames

    def _build_ready(self, pool, pending: deque, finish: Callable[[deque], None], *,
                     final: bool) -> None:
        """Build (and compress) every chunk whose rows and value blocks are complete.

        ``finish(pending)`` takes the oldest chunk in flight: at most
        ``2 * WORKERS + 2`` are, as in :func:`~surfid.io.mcap_write.write_mcap`
        (their frames are reused).
        """
        cb = self._cb
        if cb is None:
            return
        step = cb.step
        blocks = (self._fk_batch, EXTRA_BLOCK)
        while True:
            i = self._next
            a = i * step
            if a >= self._n:
                return
            b = min(a + step, self._n)
            if not final and (b < a + step or any(-(-b // k) * k > self._n for k in blocks)):
                return  # its last rows, or the blocks they need, are not all read yet
            spans = [((0, 1) if a == 0 else (1, 1)) if k == 0 else (a, b)
                     for k in range(len(self._topics))]
            if a == 0:
                for tp in self._topics:  # the scatter path of chunk 0 reads the rows
                    tp.rows = self._rows[:1] if tp is self._topics[0] else self._rows
            built = cb.build(i, a, b, spans, self._union, self._stamp8, self._values)
            self._next = i + 1
            pending.append((built, pool.submit(cb.pack, built[0]), b))
            while len(pending) > 2 * WORKERS + 1:
                finish(pending)

    def _stage(self, pending: deque) -> None:
        """Keep the oldest chunk in flight, with the running CRC-32 of the kept bytes."""
        built, fut, b = pending.popleft()
        packed, chunk_crc = fut.result()
        if isinstance(packed, np.ndarray):
            packed = packed.tobytes()  # uncompressed: the frame is reused later
        blob = self._cb.blob(*built, packed, chunk_crc)
        for part in blob.parts:
            self._crc = zlib.crc32(part, self._crc)
        self._nbytes += blob.nbytes
        self._blobs.append(blob)
        self.streamed_rows = b

    # -- writer side -------------------------------------------------------------------

    def extra_topics(self, log: ProbeLog) -> dict[str, WrenchSeries | tuple]:
        """The extra topic of ``log``, computed as the stream computes it."""
        if self.extra is None:
            return {}
        name, frame_id, fn = self.extra
        return {name: (log.t, blockwise(fn, EXTRA_BLOCK, log.q, log.wrench), frame_id)}

    def _matches(self, log: ProbeLog) -> str:
        """"" if ``log`` is exactly what was streamed, else why not."""
        if self.reason:
            return self.reason
        if self._cb is None or not self._blobs:
            return "no chunk was made while reading"
        n = log.n
        if n != self._n:
            return f"{n} samples in the run, {self._n} read"
        present = tuple(f for f in _FIELDS if getattr(log, f) is not None)
        if present != self._fields:
            return "other columns than read"
        origin, _ = _time_origin(log.meta, float(log.t.min()))
        if origin != self._origin:
            return "another time origin"
        if not np.array_equal(self._union[:n], origin + np.round(log.t * 1e9).astype(np.int64)):
            return "other time stamps than read"
        for f in self._fields:
            mine = np.ascontiguousarray(self._src[f].a[:n]).view(np.uint64)
            theirs = np.ascontiguousarray(getattr(log, f)).view(np.uint64)
            if not np.array_equal(mine, theirs):
                return f"other {f} values than read"
        return ""

    def write(self, log: ProbeLog, path: str | os.PathLike[str], meta_records) -> bool:
        """Write ``log`` from the chunks made ahead; False (nothing written) if it cannot."""
        from surfid._files import atomic_writer

        self.close()
        why = self._matches(log)
        if why:
            self._fail(why)
            return False
        for f in ("t", *self._fields):  # the tail: the checked log's own arrays
            self._src[f].a = np.asarray(log.t if f == "t" else getattr(log, f))
        cb = self._cb
        with atomic_writer(Path(path), buffering=1 << 20) as f:
            out = _Sink(f)
            out.write(cb.prologue(meta_records))
            start_crc = out.crc
            for blob in self._blobs:
                cb.emit(out, blob, checksum=False)
            out.crc = crc32_combine(start_crc, self._crc, self._nbytes)
            pending: deque = deque()

            def emit(pending: deque) -> None:
                built, fut, _ = pending.popleft()
                cb.emit(out, cb.blob(*built, *fut.result()))

            with ThreadPoolExecutor(max_workers=WORKERS) as pool:
                self._build_ready(pool, pending, emit, final=True)
                while pending:
                    emit(pending)
            cb.epilogue(out, f, int(self._union[0]), int(self._union[log.n - 1]))
        return True


class _Stop(Exception):
    """The rows read cannot be streamed (the run will be written as always)."""


@contextlib.contextmanager
def streaming(stream: SessionStream | None) -> Iterator[SessionStream | None]:
    """Let the readers called inside feed ``stream`` (``None``: no streaming)."""
    token = OBSERVER.set(stream)
    try:
        yield stream
    except BaseException:
        if stream is not None:
            stream._fail("the reading failed")  # the builder skips what is queued
        raise
    finally:
        OBSERVER.reset(token)
        if stream is not None:
            stream.close()


def observer() -> SessionStream | None:
    """The stream a reader should feed, or ``None``."""
    return OBSERVER.get()


__all__ = ["EXTRA_BLOCK", "SessionStream", "blockwise", "observer", "streaming"]

