"""The streaming session writer: chunks made while parsing, byte-identical files."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from surfid.cli.ingest import contact_extra, contact_topic
from surfid.io import read_log, write_log
from surfid.io.base import ReadOptions
from surfid.io.mcap_write import crc32_combine
from surfid.io.records import ProbeLog
from surfid.io.session_file import read_session, write_session
from surfid.io.session_stream import SessionStream, blockwise, streaming


@pytest.fixture
def small_chunks(monkeypatch):
    """Many parse chunks, session chunks, /tf batches and contact blocks."""
    import surfid.io.session_stream as ss
    import surfid.io.session_write as sw
    import surfid.io.text as text

    monkeypatch.setattr(text, "CHUNK_BYTES", 8 * 1024)
    monkeypatch.setattr(sw, "CHUNK_BYTES", 16 * 1024)
    monkeypatch.setattr(sw, "FK_BATCH", 37)
    monkeypatch.setattr(ss, "EXTRA_BLOCK", 50)


def _log(rng, n=2500, *, q_ref=True) -> ProbeLog:
    t = np.arange(n) * 0.005
    q = np.radians([0, 0, 0, 90, 90, 0]) + np.cumsum(rng.normal(size=(n, 6)), 0) * 1e-3
    kw = {"q_ref": q + 1e-3, "qd": rng.normal(size=(n, 6)) * 0.1,
          "tau": rng.normal(size=(n, 6))} if q_ref else {}
    return ProbeLog(t=t, q=q, wrench=rng.normal(size=(n, 6)),
                    meta={"started": "2000-10-03T10:15:00", "h": "0.005"}, **kw)


def _both(path, robot, tmp_path, options=None, compression="zstd"):
    """Session bytes written from the stream and without it, and the stream."""
    options = options or ReadOptions()
    stream = SessionStream(robot, extra=contact_extra(robot), compression=compression)
    with streaming(stream):
        runs = read_log(path, robot, options=options)
    out = []
    for k, log in enumerate(runs):
        a, b = tmp_path / f"s{k}.mcap", tmp_path / f"p{k}.mcap"
        write_session(log, a, robot, options=options, stream=stream, compression=compression)
        write_session(log, b, robot, options=options, extra_topics=contact_topic(log, robot),
                      compression=compression)
        out.append((a.read_bytes(), b.read_bytes()))
    return out, stream


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_streamed_session_is_byte_identical(tmp_path, robot, rng, small_chunks, compression):
    src = tmp_path / "run.txt"
    write_log(_log(rng), src, robot, format="exc")
    [(streamed, plain)], stream = _both(src, robot, tmp_path, compression=compression)
    assert stream.reason == "" and stream.streamed_rows > 1000  # most chunks made ahead
    assert streamed == plain
    back, _ = read_session(tmp_path / "s0.mcap")
    assert back.n == 2500


def test_a_log_without_optional_columns_streams(tmp_path, robot, rng, small_chunks):
    src = tmp_path / "run.txt"
    write_log(_log(rng, q_ref=False), src, robot, format="exc")
    [(streamed, plain)], stream = _both(src, robot, tmp_path)
    assert stream.reason == "" and streamed == plain


def _edit_lines(path, edit):
    lines = path.read_text().splitlines(keepends=True)
    first = next(i for i, s in enumerate(lines) if not s.startswith("%"))
    edit(lines, first)
    path.write_text("".join(lines))


@pytest.mark.parametrize(
    ("case", "options", "reason"),
    [
        ("nan_joint", None, "joint value is not finite"),
        ("repeated_time", ReadOptions(time_repair="repair"), "not strictly increasing"),
        ("two_runs", ReadOptions(time_repair="split"), "not strictly increasing"),
    ],
)
def test_what_the_checks_change_is_written_as_always(tmp_path, robot, rng, small_chunks,
                                                     case, options, reason):
    src = tmp_path / "run.txt"
    write_log(_log(rng), src, robot, format="exc")

    def edit(lines, first):
        k = first + 1800
        fields = lines[k].split()
        if case == "nan_joint":
            fields[8] = "NaN"  # q2 (after t and the six reference columns)
        elif case == "repeated_time":
            fields[0] = lines[k - 1].split()[0]
        else:  # the clock restarts: a second run
            for j in range(k, len(lines)):
                f = lines[j].split()
                f[0] = repr(float(f[0]) - 8.0)
                lines[j] = " ".join(f) + "\n"
            return
        lines[k] = " ".join(fields) + "\n"

    _edit_lines(src, edit)
    results, stream = _both(src, robot, tmp_path, options=options)
    assert reason in stream.reason
    assert len(results) == (2 if case == "two_runs" else 1)
    for streamed, plain in results:
        assert streamed == plain


def test_a_failed_read_stops_the_stream(tmp_path, robot, rng, small_chunks):
    from surfid.errors import LogFormatError

    src = tmp_path / "run.txt"
    write_log(_log(rng), src, robot, format="exc")
    _edit_lines(src, lambda lines, first: lines.__setitem__(first + 1500, "1 2 x\n"))
    stream = SessionStream(robot, extra=contact_extra(robot))
    with pytest.raises(LogFormatError, match=r"run\.txt:\d+"), streaming(stream):
        read_log(src, robot)
    assert stream._thread is None  # closed, no thread left behind
    assert stream.reason == "the reading failed"


def test_other_formats_are_written_as_always(tmp_path, robot, rng):
    src = tmp_path / "run.mat"
    write_log(_log(rng, n=300), src, robot, format="mat")
    [(streamed, plain)], stream = _both(src, robot, tmp_path)
    assert stream.reason == "no chunk was made while reading" and streamed == plain


def test_blockwise_matches_the_whole_array_computation(robot, rng):
    log = _log(rng, n=1000)
    _, _, fn = contact_extra(robot)
    whole = fn(log.q, log.wrench)
    for block in (1, 7, 256, 4096):
        assert blockwise(fn, block, log.q, log.wrench).tobytes() == whole.tobytes()


@settings(max_examples=50, deadline=None)
@given(st.binary(max_size=300), st.binary(max_size=3000))
def test_crc32_combine(a, b):
    assert crc32_combine(zlib.crc32(a), zlib.crc32(b), len(b)) == zlib.crc32(a + b)


@pytest.mark.parametrize("stamp", ["1e308", "-1e308", "3e9"])
def test_a_stamp_outside_ros_time_stops_the_stream_without_a_warning(
        tmp_path, robot, rng, small_chunks, stamp):
    # found by benchmarks/fuzz_cli.py: the stream converted 1e308 s to int64
    # nanoseconds before the reader refused it (numpy overflow warnings reached
    # the user); the suite turns warnings into errors, so a warning fails here
    from surfid.errors import LogFormatError

    src = tmp_path / "run.txt"
    write_log(_log(rng), src, robot, format="exc")

    def edit(lines, first):
        for i in range(first + 1500, len(lines)):
            lines[i] = stamp + lines[i][lines[i].index(" "):]

    _edit_lines(src, edit)
    import warnings

    stream = SessionStream(robot, extra=contact_extra(robot))
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")  # as a user sees them (the stream's thread too)
        with streaming(stream), pytest.raises(LogFormatError, match="outside"):
            read_log(src, robot, options=ReadOptions(split_runs=True))
    assert stream.reason  # stopped, not streamed
    assert [str(w.message) for w in seen] == []
