"""Exc_handler MAT-files (v5): variables, shapes, defects, round trips."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import scipy.io
from numpy.testing import assert_allclose, assert_array_equal

from surfid.errors import LogFormatError
from surfid.io import exc, mat
from surfid.io.base import ReadOptions
from surfid.io.records import ProbeLog


def read(path, robot, **opts):
    return mat.read(path, robot, ReadOptions(**opts))


def kinds(log, kind):
    return [n for n in log.notes if n.kind == kind]


def test_valid_file_matches_the_text_log(logs_dir, robot):
    path = logs_dir / "mat" / "valid.mat"
    [log] = read(path, robot)
    # make_logs.py saves the same samples as exc/valid.txt
    [text] = exc.read(logs_dir / "exc" / "valid.txt", robot)
    for name in ("t", "q", "q_ref", "qd", "tau", "wrench"):
        assert_allclose(getattr(log, name), getattr(text, name), rtol=0, atol=1e-12)
    assert log.format == "mat" and log.robot == "irb2000" and log.meta["h"] == "0.005"
    assert log.source_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert log.notes == ()


def test_minimal_file_has_no_optional_columns(logs_dir, robot):
    [log] = read(logs_dir / "mat" / "minimal.mat", robot)
    assert log.n == 20 and log.q_ref is None and log.qd is None and log.tau is None
    assert log.robot == robot.name


def test_missing_variable_is_named(logs_dir, robot):
    with pytest.raises(
        LogFormatError, match=r"missing_q\.mat: required variable 'q' is missing"
    ) as err:
        read(logs_dir / "mat" / "missing_q.mat", robot)
    assert err.value.column == "q"


def test_wrong_shape_is_named(logs_dir, robot):
    with pytest.raises(
        LogFormatError, match=r"'q': expected shape \(20, 6\), got \(20, 5\)"
    ):
        read(logs_dir / "mat" / "bad_shape.mat", robot)


def test_nan_rows_kept_and_flagged(logs_dir, robot):
    [log] = read(logs_dir / "mat" / "nan.mat", robot)
    assert_array_equal(np.flatnonzero(~log.valid), [3])
    [note] = kinds(log, "invalid")
    assert note.count == 1 and "samples 3" in note.message


def test_duplicated_time_raises_or_repairs(logs_dir, robot):
    path = logs_dir / "mat" / "duplicate_time.mat"
    with pytest.raises(
        LogFormatError, match=r"sample 9: time stamp 0\.04 s duplicates"
    ):
        read(path, robot)
    [log] = read(path, robot, time_repair="repair")
    assert log.n == 19 and kinds(log, "repair")[0].count == 1


def test_concatenated_runs(logs_dir, robot):
    path = logs_dir / "mat" / "two_runs.mat"
    with pytest.raises(LogFormatError, match=r"sample 10: time restarts .*split_runs"):
        read(path, robot)
    logs = read(path, robot, split_runs=True)
    assert [x.n for x in logs] == [10, 10] and [x.run for x in logs] == [0, 1]


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("truncated.mat", "not a readable MAT-file version 5"),
        ("not_mat.mat", "not a readable MAT-file version 5"),
    ],
)
def test_broken_files(logs_dir, robot, name, what):
    with pytest.raises(LogFormatError, match=what):
        read(logs_dir / "mat" / name, robot)


def test_version_7_3_is_explained(tmp_path, robot):
    p = tmp_path / "v73.mat"
    head = (
        b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116, b" ")
        + bytes(8)
        + b"\x00\x02IM"
    )
    p.write_bytes(head + bytes(512))
    assert mat.sniff(p.read_bytes())
    with pytest.raises(LogFormatError, match=r"7\.3 \(HDF5\) is not supported"):
        read(p, robot)


def test_empty_and_extra_variables(tmp_path, robot):
    p = tmp_path / "x.mat"
    scipy.io.savemat(
        p,
        {
            "t": np.zeros((0, 1)),
            "q": np.zeros((0, 6)),
            "f": np.zeros((0, 3)),
            "m": np.zeros((0, 3)),
        },
    )
    with pytest.raises(LogFormatError, match="'t' is empty"):
        read(p, robot)
    scipy.io.savemat(
        p,
        {
            "t": [[0.0]],
            "q": np.zeros((1, 6)),
            "f": np.zeros((1, 3)),
            "m": np.zeros((1, 3)),
            "note": "hello",
            "gain": 2.5,
            "table": np.ones((3, 3)),
            "robot": "irb6400",
        },
    )
    [log] = read(p, robot)
    assert log.meta["note"] == "hello" and log.meta["gain"] == "2.5"
    assert "table" in kinds(log, "info")[0].message
    assert log.robot == "irb6400" and kinds(log, "warning")


def test_non_numeric_variable(tmp_path, robot):
    p = tmp_path / "x.mat"
    scipy.io.savemat(
        p,
        {
            "t": "abc",
            "q": np.zeros((1, 6)),
            "f": np.zeros((1, 3)),
            "m": np.zeros((1, 3)),
        },
    )
    with pytest.raises(LogFormatError, match="'t': expected a real numeric array"):
        read(p, robot)


def test_write_read_round_trip(logs_dir, tmp_path, robot):
    [log] = exc.read(logs_dir / "exc" / "valid.txt", robot)
    out = tmp_path / "out.mat"
    mat.write(log, out, robot)
    [back] = read(out, robot)
    for name in ("t", "q", "wrench", "q_ref", "qd", "tau"):
        assert_allclose(getattr(back, name), getattr(log, name), rtol=1e-13, atol=1e-13)
    assert_array_equal(back.t, log.t)
    for key in ("started", "trajectory", "operator", "h"):
        assert back.meta[key] == log.meta[key]
    assert back.robot == "irb2000" and back.notes == ()
    # the file is what MATLAB would load: raw axes, motor radians
    raw = scipy.io.loadmat(out)
    assert_allclose(raw["f"][:, 1], -log.wrench[:, 1])
    assert_allclose(raw["m"], log.wrench[:, 3:] / robot.sensor.raw_signs[3:])


def test_write_is_deterministic(tmp_path, robot):
    log = ProbeLog(
        t=[0.0, 0.005],
        q=np.zeros((2, 6)),
        wrench=np.ones((2, 6)),
        meta={"started": "now"},
    )
    a, b = tmp_path / "a.mat", tmp_path / "b.mat"
    mat.write(log, a, robot)
    mat.write(log, b, robot)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes().startswith(mat.HEADER_TEXT)
    [back] = read(a, robot)
    assert back.meta["started"] == "now"


def test_sniff():
    assert not mat.sniff(b"")
    assert not mat.sniff(b"% Exc_handler log\n")
    assert mat.sniff(b"MATLAB 5.0 MAT-file, Platform: posix".ljust(128))


def _mat_elements(data: bytes) -> list[int]:
    """Byte offsets of the top-level elements of an uncompressed MAT-file (test helper)."""
    import struct

    offs, off = [], 128
    while off + 8 <= len(data):
        offs.append(off)
        size = struct.unpack_from("<I", data, off + 4)[0]
        off += 8 + size + (-size) % 8
    return offs


@pytest.mark.parametrize("damage", ["bad type code", "complex flag without imaginary part"])
def test_damaged_elements_are_refused_not_a_segfault(tmp_path, robot, damage):
    """scipy's compiled MAT reader dereferences a null pointer on an unknown
    element type or a complex flag with no imaginary part, killing the
    process (found by the fuzz suite, issue 13); surfid checks the element
    tree first. Run in a subprocess so that a crash fails this test only."""
    import subprocess
    import sys

    import scipy.io

    src = tmp_path / "ok.mat"
    scipy.io.savemat(src, {"t": np.arange(4.0), "q": np.zeros((4, 6))})
    data = bytearray(src.read_bytes())
    first = _mat_elements(bytes(data))[0]
    # miMATRIX tag (8) | flags tag (8) + 8 | dims tag (8) + 8 | name (small, 8) | data tag
    if damage == "bad type code":
        data[first + 48] = 153  # the data element's type: miDOUBLE (9) -> 153
    else:
        data[first + 8 + 8 + 1] |= 0x08  # the complex bit of the array flags
    bad = tmp_path / "damaged.mat"
    bad.write_bytes(bytes(data))
    code = ("import sys\nfrom surfid.io.mat import _load\n"
            "from surfid.errors import LogFormatError\n"
            "try:\n    _load(sys.argv[1])\nexcept LogFormatError as e:\n    print(e)\n")
    res = subprocess.run([sys.executable, "-c", code, str(bad)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, f"the reader died (status {res.returncode}): {res.stderr}"
    assert "not a readable MAT-file version 5 (damaged:" in res.stdout
    assert str(bad) in res.stdout
