"""The registry: format detection, read_log/write_log dispatch, fuzzing the readers."""

from __future__ import annotations

import importlib.machinery
import sys
import tempfile
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import surfid.io as sio
from surfid.errors import LogFormatError, SurfidError, UnknownFormatError
from surfid.io.base import ReadOptions
from surfid.io.records import ProbeLog

LOGS = Path(__file__).resolve().parents[1] / "data" / "logs"
VALID = {
    "exc": LOGS / "exc" / "valid.txt",
    "mat": LOGS / "mat" / "valid.mat",
    "plog": LOGS / "plog" / "valid.plog",
}
MINE = ("exc", "mat", "plog")

FUZZ = settings(
    max_examples=60,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

# strategies
random_bytes = st.binary(min_size=0, max_size=2048)
mutation = st.tuples(
    st.sampled_from(
        ["flip", "delete", "insert", "truncate", "duplicate_line", "swap_lines"]
    ),
    st.integers(min_value=0, max_value=1 << 30),
    st.binary(min_size=1, max_size=16),
)
mutations = st.lists(mutation, min_size=1, max_size=4)


def mutate(data: bytes, ops) -> bytes:
    """Apply (kind, position, payload) mutations to a file's bytes."""
    b = bytearray(data)
    for kind, pos, payload in ops:
        if not b:
            b.extend(payload)
            continue
        i = pos % len(b)
        if kind == "flip":
            b[i] ^= payload[0] or 1
        elif kind == "delete":
            del b[i : i + len(payload) * 8]
        elif kind == "insert":
            b[i:i] = payload
        elif kind == "truncate":
            del b[i:]
        else:
            lines = bytes(b).split(b"\n")
            j = pos % len(lines)
            k = (pos // 7) % len(lines)
            if kind == "duplicate_line":
                lines.insert(j, lines[j])
            else:
                lines[j], lines[k] = lines[k], lines[j]
            b = bytearray(b"\n".join(lines))
    return bytes(b)


@pytest.fixture(scope="module")
def scratch():
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


@pytest.mark.parametrize(("fmt", "path"), list(VALID.items()))
def test_detects_each_valid_file(fmt, path):
    assert sio.detect_format(path) == fmt


def test_content_wins_over_the_extension(tmp_path):
    p = tmp_path / "really_a_plog.txt"
    p.write_bytes(VALID["plog"].read_bytes())
    assert sio.detect_format(p) == "plog"
    assert sio.detect_format(LOGS / "mat" / "not_mat.mat") == "exc"


@pytest.mark.parametrize(
    ("name", "found"),
    [("empty.txt", "an empty file"), ("garbage.txt", "binary data")],
)
def test_unrecognised_files_name_the_file_and_the_formats(name, found):
    path = LOGS / "exc" / name
    with pytest.raises(UnknownFormatError, match=found) as err:
        sio.detect_format(path)
    message = str(err.value)
    assert message.startswith(str(path))
    for fmt in MINE:
        assert f"{fmt} (" in message


def test_missing_file(tmp_path):
    with pytest.raises(UnknownFormatError, match="cannot read the file"):
        sio.detect_format(tmp_path / "nope.txt")


def test_text_nobody_reads(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("Dear lab,\nthe robot is broken.\n")
    with pytest.raises(UnknownFormatError, match="text starting 'Dear lab,'"):
        sio.read_log(p, "irb2000")


def test_registry_order_and_availability(monkeypatch):
    names = list(sio.READERS)
    assert names.index("session") < names.index("mcap")
    assert set(MINE) <= set(sio.available_formats())
    monkeypatch.setitem(sio.READERS, "ghost", "surfid.io.no_such_module")
    assert "ghost" not in sio.available_formats()
    with pytest.raises(UnknownFormatError, match="unknown log format 'ghost'"):
        sio.read_log(VALID["exc"], "irb2000", format="ghost")


def _fake_reader(monkeypatch, name: str, extensions: tuple[str, ...]) -> None:
    module = types.ModuleType(name)
    module.__spec__ = importlib.machinery.ModuleSpec(name, None)
    module.NAME = name
    module.EXTENSIONS = extensions
    module.sniff = lambda head, path: head.startswith(b"FAKE")
    monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setitem(sio.READERS, name, name)


def test_extension_breaks_ties(monkeypatch, tmp_path):
    _fake_reader(monkeypatch, "fake_a", (".fa",))
    _fake_reader(monkeypatch, "fake_b", (".fb",))
    for suffix, want in ((".fa", "fake_a"), (".fb", "fake_b"), (".zz", "fake_a")):
        p = tmp_path / f"x{suffix}"
        p.write_bytes(b"FAKE data")
        assert sio.detect_format(p) == want


def test_read_log_dispatch(robot):
    [log] = sio.read_log(VALID["plog"], robot)
    assert log.format == "plog"
    [log] = sio.read_log(
        str(VALID["exc"]), "irb2000", options=ReadOptions(skip_bad_lines=True)
    )
    assert log.format == "exc" and log.n == 20
    with pytest.raises(LogFormatError, match="expected an Exc_handler text log"):
        sio.read_log(VALID["plog"], robot, format="exc")


def test_write_log_dispatch(tmp_path, robot):
    log = ProbeLog(t=[0.0, 0.005], q=np.zeros((2, 6)), wrench=np.zeros((2, 6)))
    for suffix, fmt in ((".txt", "exc"), (".mat", "mat"), (".plog", "plog")):
        p = tmp_path / f"out{suffix}"
        sio.write_log(log, p, robot)
        assert sio.detect_format(p) == fmt
    sio.write_log(log, tmp_path / "forced.log", robot, format="plog")
    assert sio.detect_format(tmp_path / "forced.log") == "plog"
    with pytest.raises(UnknownFormatError, match="cannot tell the format"):
        sio.write_log(log, tmp_path / "out.xyz", robot)
    with pytest.raises(UnknownFormatError, match="unknown log format 'csv'"):
        sio.write_log(log, tmp_path / "out.csv", robot, format="csv")
    sio.write_log(
        log,
        tmp_path / "fast.plog",
        robot,
        force_t=[0.0, 0.001],
        force_raw=np.zeros((2, 6)),
    )


@FUZZ
@given(data=random_bytes, fmt=st.sampled_from(MINE))
def test_fuzz_random_bytes(scratch, robot, data, fmt):
    p = scratch / f"random.{fmt}"
    p.write_bytes(data)
    _only_surfid_errors(p, robot, fmt)


@FUZZ
@given(fmt=st.sampled_from(MINE), ops=mutations, split=st.booleans())
def test_fuzz_mutated_valid_files(scratch, robot, fmt, ops, split):
    p = scratch / f"mutated{VALID[fmt].suffix}"
    p.write_bytes(mutate(VALID[fmt].read_bytes(), ops))
    _only_surfid_errors(
        p,
        robot,
        fmt,
        ReadOptions(
            skip_bad_lines=split,
            split_runs=split,
            time_repair="split" if split else "error",
        ),
    )


def _only_surfid_errors(
    path: Path, robot, fmt: str, options: ReadOptions | None = None
) -> None:
    try:
        logs = sio.read_log(path, robot, format=fmt, options=options)
    except SurfidError:
        pass
    else:
        for log in logs:
            assert isinstance(log, ProbeLog) and log.n >= 1
            assert np.all(np.diff(log.t) > 0)
    try:
        sio.detect_format(path)
    except UnknownFormatError:
        pass
