"""MCAP files cut short (issue 13): recovered like ``mcap recover``, or refused by --strict.

A recorder killed mid-write leaves an MCAP without summary and footer, or with
a chunk cut in the middle. What is there is read up to the last complete
message, with a warning naming the byte offset where the file stops being
readable; ``--strict`` refuses instead. Cuts at 10/50/90/99 % of real files
(a session written by ``surfid ingest`` from a sample log, a ROS 2 bag
written by the test fixtures of ``test_ros2.py``) and in the middle of
records.
"""

from __future__ import annotations

import re
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from surfid.cli import main
from surfid.errors import LogFormatError, SurfidError
from surfid.io import read_log
from surfid.io.base import ReadOptions
from surfid.io.session_file import read_session
from tests.io.test_ros2 import joints_and_wrench, write_bag

FRACTIONS = (0.10, 0.50, 0.90, 0.99)
OFFSET = re.compile(r"readable up to byte (\d+) of (\d+)")


def record_starts(data: bytes) -> list[int]:
    """Start of every top-level record, walked independently of surfid (opcode, u64 length)."""
    starts, pos = [], 8
    while pos + 9 <= len(data) and data[pos] != 2:  # up to the footer
        starts.append(pos)
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        pos += 9 + length
    starts.append(pos)  # the footer
    return starts


def expected_offset(starts: list[int], cut: int) -> int:
    """Where a file cut at ``cut`` stops being readable: the record holding the cut."""
    return max(s for s in starts if s <= cut)


@pytest.fixture(scope="module")
def session(robot, repo_dir, tmp_path_factory):
    """A session file ingested from the sphere sample log (every column), and its read."""
    from click.testing import CliRunner

    path = tmp_path_factory.mktemp("trunc") / "sphere.mcap"
    res = CliRunner().invoke(main, ["ingest", str(repo_dir / "sample_logs" / "sphere.txt"),
                                    "-o", str(path)])
    assert res.exit_code == 0, res.output
    full, _ = read_session(path)
    return path, full


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A ROS 2 bag (mcap_ros2's writer, as in test_ros2.py), 4000 joint + wrench messages."""
    path = tmp_path_factory.mktemp("trunc") / "bag.mcap"
    (tj, q), (tw, w) = joints_and_wrench(n=4000)
    w = w + np.random.default_rng(3).normal(0.0, 0.5, w.shape)  # noise: zstd cannot shrink it
    write_bag(path, joints=(tj, q), wrenches=(tw, w))
    return path


def cut_file(src: Path, dst: Path, size: int) -> Path:
    dst.write_bytes(src.read_bytes()[:size])
    return dst


def same_prefix(log, full) -> None:
    n = log.n
    assert 0 < n <= full.n
    assert_array_equal(log.t, full.t[:n])
    for name in ("q", "wrench", "q_ref", "qd", "tau"):
        a, b = getattr(log, name), getattr(full, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert_array_equal(a, b[:n], err_msg=name)
    assert_array_equal(log.valid, full.valid[:n])


# ---------------------------------------------------------------------------
# session files


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_session_cut_recovers_the_prefix_with_a_warning(session, tmp_path, fraction):
    path, full = session
    data = path.read_bytes()
    size = int(fraction * len(data))
    cut = cut_file(path, tmp_path / "cut.mcap", size)
    log, meta = read_session(cut)
    same_prefix(log, full)
    note = log.notes[-1]
    print(f"{fraction:.0%}: {log.n} of {full.n} samples; {note.message}")
    assert note.kind == "warning" and meta.recovery == note.message
    m = OFFSET.search(note.message)
    assert m and int(m.group(2)) == size
    assert int(m.group(1)) == expected_offset(record_starts(data), size)
    assert f"recovered {log.n} of {full.n} samples" in note.message
    assert f"({full.n - log.n} samples lost)" in note.message
    if fraction < 0.99:  # 99 %: in the summary, every sample is there
        assert log.n < full.n
    if fraction == 0.5:  # the per-message decoder (the fallback) recovers the same
        from surfid.io.session_file import _read_session

        slow, slow_meta = _read_session(cut, fast=False)
        same_prefix(slow, log)
        assert slow.n == log.n and not slow_meta.fast_path and meta.fast_path
    with pytest.raises(LogFormatError, match=rf"cut\.mcap: file cut short .*readable up to "
                                             rf"byte {m.group(1)} of {size}"):
        read_session(cut, strict=True)


def test_session_cut_in_the_middle_of_records(session, tmp_path):
    path, full = session
    data = path.read_bytes()
    starts = record_starts(data)
    chunks = [s for s in starts[:-1] if data[s] == 6]
    cuts = {
        "chunk header": chunks[1] + 20,  # inside the second chunk's own fields
        "after a chunk": chunks[2],  # exactly between records
        "message index": chunks[2] - 5,  # inside the first chunk's message indexes
        "one byte short": len(data) - 1,  # the closing magic
    }
    seen = []
    for what, size in cuts.items():
        cut = cut_file(path, tmp_path / "cut.mcap", size)
        log, _ = read_session(cut)
        same_prefix(log, full)
        m = OFFSET.search(log.notes[-1].message)
        assert int(m.group(1)) == expected_offset(starts, size), what
        seen.append(log.n)
    # inside chunk 2: chunk 1's samples; after chunk 2 or in its indexes: two chunks'
    assert seen[0] < seen[1] == seen[2] < full.n
    assert seen[3] == full.n


def test_session_cut_before_the_first_sample_is_a_clear_error(session, tmp_path):
    path, _ = session
    data = path.read_bytes()
    for size in (5, 40, record_starts(data)[3] + 3):
        cut = cut_file(path, tmp_path / "cut.mcap", size)
        with pytest.raises(LogFormatError, match=r"cut\.mcap: .*(nothing to recover|"
                                                 r"expected an MCAP)"):
            read_session(cut)


def test_every_cut_reads_or_raises_a_surfid_error(session, tmp_path):
    path, full = session
    data = path.read_bytes()
    rng = np.random.default_rng(5)
    sizes = sorted({*np.linspace(0, len(data), 41).astype(int).tolist(),
                    *rng.integers(0, len(data), 20).tolist()})
    recovered = []
    for size in sizes:
        cut = cut_file(path, tmp_path / "cut.mcap", size)
        try:
            [log] = read_log(cut, "irb2000")
        except SurfidError as err:
            assert str(cut) in str(err)
            continue
        same_prefix(log, full)
        recovered.append(log.n)
    assert recovered == sorted(recovered)  # more of the file, more samples
    print(f"{len(recovered)} of {len(sizes)} cuts recovered")
    assert len(recovered) >= 0.8 * len(sizes)  # all but cuts before the first sample


def test_cli_info_ingest_fit_and_strict(session, tmp_path, runner, mcapcheck):
    path, _full = session
    data = path.read_bytes()
    cut = cut_file(path, tmp_path / "cut.mcap", int(0.5 * len(data)))
    res = runner.invoke(main, ["info", str(cut)])
    assert res.exit_code == 0, res.output
    assert "warning: " in res.output and "readable up to byte" in res.output
    # ingest: the recovered samples, a valid file, the warning kept in its notes
    out = tmp_path / "again.mcap"
    res = runner.invoke(main, ["ingest", str(cut), "-o", str(out)])
    assert res.exit_code == 0, res.output
    back, _ = read_session(out)
    assert any("readable up to byte" in n.message for n in back.notes)
    proc = subprocess.run([str(mcapcheck), str(out)], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # --strict refuses, naming the offset, on every command that reads logs
    for args in (["info"], ["ingest", "-o", str(tmp_path / "s.mcap")],
                 ["fit", "-o", str(tmp_path / "fit")], ["calibrate", "payload"]):
        cmd = [*args[:1], *(["payload"] if args[0] == "calibrate" else []), str(cut),
               *args[1 + (args[0] == "calibrate"):], "--strict"]
        res = runner.invoke(main, cmd)
        assert res.exit_code != 0, cmd
        assert isinstance(res.exception, SystemExit), cmd
        assert re.search(r"cut\.mcap: file cut short .*readable up to byte \d+", res.output)
    assert not (tmp_path / "s.mcap").exists() and not (tmp_path / "fit").exists()


def test_the_fit_report_carries_the_warning(session, tmp_path, robot):
    from surfid.pipeline import FitOptions, identify

    path, _ = session
    cut = cut_file(path, tmp_path / "cut.mcap", int(0.9 * len(path.read_bytes())))
    rep = identify(cut, robot=robot, kinds=["sphere"],
                   options=FitOptions(write_html=False, write_mcap=False))
    assert any("readable up to byte" in w["message"] for w in rep.warnings)


def test_written_sessions_keep_their_metadata_before_the_chunks(session, mcapcheck):
    path, _ = session
    data = path.read_bytes()
    starts = record_starts(data)
    ops = [data[s] for s in starts[:-1]]
    first_chunk = ops.index(6)
    assert ops.count(12) == 6 and max(i for i, op in enumerate(ops) if op == 12) < first_chunk
    proc = subprocess.run([str(mcapcheck), str(path)], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr


# ---------------------------------------------------------------------------
# ROS 2 bags


@pytest.mark.parametrize("fraction", FRACTIONS)
def test_ros2_bag_cut_recovers_the_prefix(bag, robot, tmp_path, fraction):
    [full] = read_log(bag, robot)
    data = bag.read_bytes()
    size = int(fraction * len(data))
    cut = cut_file(bag, tmp_path / "bag_cut.mcap", size)
    [log] = read_log(cut, robot)
    note = [n for n in log.notes if "cut short" in n.message][-1]
    print(f"{fraction:.0%}: {log.n} of {full.n} joint samples; {note.message}")
    m = OFFSET.search(note.message)
    assert m and int(m.group(2)) == size
    assert int(m.group(1)) == expected_offset(record_starts(data), size)
    n = log.n
    assert 0 < n <= full.n
    assert_array_equal(log.t, full.t[:n])
    assert_array_equal(log.q, full.q[:n])
    ok = log.valid  # the last joint samples may have lost their wrench
    assert ok[: n - 2].all()
    assert_array_equal(log.wrench[ok], full.wrench[:n][ok])
    with pytest.raises(LogFormatError, match=r"bag_cut\.mcap: file cut short .*readable up "
                                             r"to byte \d+"):
        read_log(cut, robot, options=ReadOptions(strict=True))


def test_ros2_every_cut_reads_or_raises_a_surfid_error(bag, robot, tmp_path):
    data = bag.read_bytes()
    sizes = np.linspace(0, len(data), 16).astype(int)
    recovered = 0
    for size in sizes:
        cut = cut_file(bag, tmp_path / "bag_cut.mcap", int(size))
        try:
            logs = read_log(cut, robot, format="mcap")
        except SurfidError as err:
            assert str(cut) in str(err)
        else:
            assert logs and logs[0].n > 0
            recovered += 1
    assert recovered >= len(sizes) - 3  # the first cuts hold no complete message


@pytest.mark.parametrize("layout", ["lz4", "none", "unchunked"])
def test_ros2_bag_other_layouts_cut_in_half(bag, robot, tmp_path, layout):
    """lz4 and uncompressed chunks (small, so several), and message records outside chunks."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    path = tmp_path / f"{layout}.mcap"
    with open(bag, "rb") as src, open(path, "wb") as out:
        reader = make_reader(src)
        w = Writer(out, chunk_size=64 * 1024, use_chunking=layout != "unchunked",
                   compression=CompressionType.LZ4 if layout == "lz4" else
                   CompressionType.NONE)
        w.start(profile="ros2", library="test")
        ids: dict = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic not in ids:
                sid = w.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.topic] = w.register_channel(channel.topic,
                                                        channel.message_encoding, sid)
            w.add_message(ids[channel.topic], message.log_time, message.data,
                          message.publish_time)
        w.finish()
    [full] = read_log(path, robot)
    data = path.read_bytes()
    cut = cut_file(path, tmp_path / "cut.mcap", len(data) // 2 + 7)
    [log] = read_log(cut, robot)
    note = [n for n in log.notes if "cut short" in n.message][-1]
    print(f"{layout}: {log.n} of {full.n}; {note.message}")
    m = OFFSET.search(note.message)
    assert int(m.group(1)) == expected_offset(record_starts(data), len(data) // 2 + 7)
    assert 0.4 * full.n < log.n < 0.6 * full.n
    assert_array_equal(log.q, full.q[: log.n])
    ok = log.valid
    assert_array_equal(log.wrench[ok], full.wrench[: log.n][ok])
