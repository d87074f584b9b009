"""Exc_handler text logs: the spec's example, every defect of the table, round trips."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from surfid.errors import LogFormatError
from surfid.io import exc, text
from surfid.io.base import ReadOptions
from surfid.io.records import ProbeLog
from surfid.robot import joints_from_motors

# lab-logs.md, section 1: the example row (its "..." filled with zeros): the
# thesis start pose q = (0, 0, 0, 90 deg, 90 deg, 0) with the default gear ratios.
SPEC_ROW = (
    "0.000 0.0 0.0 0.0 141.3717 125.6637 -125.6637 "
    "0.0 0.0 0.0 141.3717 125.6637 -125.6637 "
    + "0 " * 12
    + "-0.012 0.31 -0.07 0.001 0.002 -0.000"
)
SPEC_HEADER = (
    "% Exc_handler log\n% robot: irb2000\n% h: 0.005\n% started: 2000-10-03T10:15:00\n"
    "% trajectory: circle150\n% columns: " + " ".join(exc.DEFAULT_COLUMNS) + "\n"
)


def kinds(log, kind):
    return [n for n in log.notes if n.kind == kind]


def read(path, robot, **opts):
    return exc.read(path, robot, ReadOptions(**opts))


def test_spec_example_row_is_the_start_pose(tmp_path, robot):
    p = tmp_path / "spec.txt"
    p.write_text(SPEC_HEADER + SPEC_ROW + "\n")
    [log] = read(p, robot)
    # lab-logs.md: m4 = 90*pi/2, m5 = 80*pi/2, m6 = -m5 -> q = (0, 0, 0, 90, 90, 0) deg
    assert_allclose(log.q[0], np.radians([0, 0, 0, 90, 90, 0]), atol=1e-4)
    assert_allclose(log.q_ref[0], np.radians([0, 0, 0, 90, 90, 0]), atol=1e-4)
    # raw -> S: fy and my negated, moments N*dm -> N*m (lab-setup.md)
    assert_allclose(
        log.wrench[0], [-0.012, -0.31, -0.07, 0.0001, -0.0002, 0.0], atol=1e-15
    )
    assert log.meta["trajectory"] == "circle150"


def test_valid_file(logs_dir, robot, ref):
    path = logs_dir / "exc" / "valid.txt"
    [log] = read(path, robot)
    raw = ref.exc(path)
    assert log.n == 20 and log.run == 0
    assert log.format == "exc" and log.robot == "irb2000"
    assert log.source == str(path)
    assert log.source_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert_array_equal(log.t, raw[:, 0])
    assert_allclose(log.q_ref, joints_from_motors(robot, raw[:, 1:7]), atol=1e-12)
    assert_allclose(log.q, joints_from_motors(robot, raw[:, 7:13]), atol=1e-12)
    assert_array_equal(log.tau, raw[:, 13:19])  # motor N*m, as logged
    assert_allclose(log.qd, joints_from_motors(robot, raw[:, 19:25]), atol=1e-12)
    assert_allclose(log.wrench, raw[:, 25:31] * robot.sensor.raw_signs, atol=1e-15)
    assert log.valid.all()
    assert dict(log.meta) == {
        "robot": "irb2000",
        "h": "0.005",
        "started": "2000-10-03T10:15:00",
        "trajectory": "circle150",
        "operator": "lund",  # unknown keys are kept
        "columns": log.meta["columns"],
    }
    assert log.notes == ()


def test_conversion_is_joints_from_motors(robot, rng):
    m = rng.normal(size=(50, 6)) * 100
    assert_allclose(
        exc.apply_map(np.array(robot.drive.joint_from_motor), m),
        joints_from_motors(robot, m),
        atol=1e-12,
    )


def test_default_columns_without_columns_line(logs_dir, robot):
    [a] = read(logs_dir / "exc" / "default_columns.txt", robot)
    [b] = read(logs_dir / "exc" / "valid.txt", robot)
    for name in ("t", "q", "wrench", "q_ref", "qd", "tau"):
        assert_array_equal(getattr(a, name), getattr(b, name))
    assert "columns" not in a.meta


def test_crlf_trailing_blanks_and_blank_lines_accepted(logs_dir, robot):
    [a] = read(logs_dir / "exc" / "crlf_blank.txt", robot)
    [b] = read(logs_dir / "exc" / "valid.txt", robot)
    assert_array_equal(a.t, b.t)
    assert_array_equal(a.q, b.q)
    assert_array_equal(a.wrench, b.wrench)
    assert a.meta["started"] == "2000-10-03T10:15:00"  # no '\r' left in values
    assert a.notes == ()


def test_columns_by_name_reordered_with_extra(logs_dir, robot, ref):
    path = logs_dir / "exc" / "reordered_extra.txt"
    [log] = read(path, robot)
    raw = ref.exc(path)  # q1..q6 t temp fx..mz
    assert_array_equal(log.t, raw[:, 6])
    assert_allclose(log.q, joints_from_motors(robot, raw[:, :6]), atol=1e-12)
    assert_allclose(log.wrench, raw[:, 8:] * robot.sensor.raw_signs, atol=1e-15)
    assert log.q_ref is None and log.qd is None and log.tau is None
    [info] = kinds(log, "info")
    assert "temp" in info.message


def test_missing_required_column_is_named(logs_dir, robot):
    with pytest.raises(
        LogFormatError, match=r"missing_column\.txt:1: .*'fz' is missing"
    ) as err:
        read(logs_dir / "exc" / "missing_column.txt", robot)
    assert err.value.column == "fz"


def test_partial_optional_group_is_an_error(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text(
        "% columns: t q1 q2 q3 q4 q5 q6 qd1 fx fy fz mx my mz\n" + "0 " * 14 + "\n"
    )
    with pytest.raises(LogFormatError, match="'qd2' is missing"):
        read(p, robot)


def test_duplicated_column_is_an_error(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text(
        "% columns: t t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz\n" + "0 " * 14 + "\n"
    )
    with pytest.raises(LogFormatError, match="'t' named twice"):
        read(p, robot)


def test_truncated_last_line_dropped_with_note(logs_dir, robot):
    path = logs_dir / "exc" / "truncated_last.txt"
    [log] = read(path, robot)
    assert log.n == 19
    [note] = kinds(log, "repair")
    assert note.line == 27
    assert f"{path}:27" in note.message and "cut short" in note.message


def test_bad_line_in_the_middle_raises(logs_dir, robot):
    path = logs_dir / "exc" / "bad_fields.txt"
    with pytest.raises(
        LogFormatError, match=r"expected 31 fields, got 29: '0\.045 "
    ) as err:
        read(path, robot)
    assert err.value.line == 17 and err.value.path == str(path)
    assert str(err.value).startswith(f"{path}:17: ")
    assert "skip_bad_lines" in str(err.value)


def test_bad_line_skipped_and_counted(logs_dir, robot):
    [log] = read(logs_dir / "exc" / "bad_fields.txt", robot, skip_bad_lines=True)
    assert log.n == 19 and 0.045 not in log.t
    [note] = kinds(log, "skip")
    assert note.count == 1 and note.line == 17 and "17" in note.message


def test_non_numeric_field_raises_or_skips(logs_dir, robot):
    path = logs_dir / "exc" / "bad_number.txt"
    with pytest.raises(LogFormatError, match=r"field 6 is '1\.2\.3'") as err:
        read(path, robot)
    assert err.value.line == 17
    [log] = read(path, robot, skip_bad_lines=True)
    assert log.n == 19 and kinds(log, "skip")[0].count == 1


def test_nan_and_inf_rows_kept_and_flagged(logs_dir, robot):
    [log] = read(logs_dir / "exc" / "nan_inf.txt", robot)
    assert log.n == 20
    assert_array_equal(np.flatnonzero(~log.valid), [4, 7, 8])
    assert (
        np.isnan(log.wrench[4, 0])
        and np.isinf(log.q[7, 1])
        and np.isinf(log.wrench[8, 1])
    )
    [note] = kinds(log, "invalid")
    assert note.count == 3 and note.line == 12 and "12, 15, 16" in note.message


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("non_monotonic.txt", "is before the previous one"),
        ("duplicate_time.txt", "duplicates"),
    ],
)
def test_time_defects_raise(logs_dir, robot, name, what):
    path = logs_dir / "exc" / name
    with pytest.raises(LogFormatError, match=what) as err:
        read(path, robot)
    assert err.value.line == 17 and "time_repair" in str(err.value)


@pytest.mark.parametrize("name", ["non_monotonic.txt", "duplicate_time.txt"])
def test_time_repair_drops_offending_samples(logs_dir, robot, name):
    [log] = read(logs_dir / "exc" / name, robot, time_repair="repair")
    assert log.n == 19 and np.all(np.diff(log.t) > 0)
    [note] = kinds(log, "repair")
    assert note.line == 17 and note.count == 1


def test_time_repair_split(logs_dir, robot):
    logs = read(logs_dir / "exc" / "non_monotonic.txt", robot, time_repair="split")
    assert [x.n for x in logs] == [9, 11] and [x.run for x in logs] == [0, 1]
    assert any(n.kind == "split" and n.line == 17 for n in logs[1].notes)


def test_gaps_accepted_and_reported(logs_dir, robot):
    [log] = read(logs_dir / "exc" / "gaps.txt", robot)
    assert log.n == 16
    [note] = kinds(log, "gap")
    assert note.count == 2 and note.line == 15
    assert "largest 0.02 s" in note.message and "15, 19" in note.message


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("empty.txt", "empty file: expected an Exc_handler text log"),
        ("header_only.txt", "header only, no data lines"),
        ("garbage.txt", "expected an Exc_handler text log, found binary data"),
    ],
)
def test_unusable_files_raise_naming_the_file(logs_dir, robot, name, what):
    path = logs_dir / "exc" / name
    with pytest.raises(LogFormatError, match=what) as err:
        read(path, robot)
    assert str(err.value).startswith(str(path))


def test_other_format_read_as_exc_is_rejected(logs_dir, robot):
    with pytest.raises(
        LogFormatError, match=r"valid\.plog:1: expected an Exc_handler text log"
    ):
        read(logs_dir / "plog" / "valid.plog", robot)


def test_missing_file_is_a_log_format_error(tmp_path, robot):
    with pytest.raises(LogFormatError, match="cannot read the file"):
        read(tmp_path / "nope.txt", robot)


def test_concatenated_runs_raise_naming_the_line(logs_dir, robot):
    path = logs_dir / "exc" / "two_runs.txt"
    with pytest.raises(
        LogFormatError, match=r"two_runs\.txt:25: time restarts .*split_runs"
    ):
        read(path, robot)


def test_concatenated_runs_split(logs_dir, robot):
    logs = read(logs_dir / "exc" / "two_runs.txt", robot, split_runs=True)
    assert [x.run for x in logs] == [0, 1] and [x.n for x in logs] == [10, 10]
    assert_array_equal(logs[0].t, logs[1].t)
    for log in logs:
        [whole] = [n for n in log.notes if n.kind == "split" and n.count == 2]
        assert whole.line == 25


def test_nan_time_stamp_dropped_with_note(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text(
        SPEC_HEADER
        + SPEC_ROW
        + "\n"
        + SPEC_ROW.replace("0.000", "NaN", 1)
        + "\n"
        + SPEC_ROW.replace("0.000", "0.010", 1)
        + "\n"
    )
    [log] = read(p, robot)
    assert log.n == 2
    [note] = kinds(log, "repair")
    assert note.line == 8 and "time stamp is NaN" in note.message


def test_no_final_newline_is_noted(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text(SPEC_HEADER + SPEC_ROW)
    [log] = read(p, robot)
    assert log.n == 1
    [note] = kinds(log, "warning")
    assert note.line == 7 and "newline" in note.message


def test_robot_mismatch_and_bad_h_are_noted(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text(
        SPEC_HEADER.replace("irb2000", "irb6400").replace("0.005", "five ms")
        + SPEC_ROW
        + "\n"
    )
    [log] = read(p, robot)
    assert log.robot == "irb6400"
    messages = " ".join(n.message for n in kinds(log, "warning"))
    assert "irb6400" in messages and "h: expected a number" in messages


def test_only_line_broken_reports_it(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text("% h: 0.005\n1 2 3\n")
    with pytest.raises(LogFormatError, match=r"x\.txt:2: expected 31 fields, got 3"):
        read(p, robot)


def test_comments_and_blank_lines_in_the_data_keep_line_numbers(tmp_path, robot):
    lines = [
        *SPEC_HEADER.splitlines(),
        SPEC_ROW,
        "",
        "% a comment in the middle",
        SPEC_ROW.replace("0.000", "0.005", 1).replace("-0.012", "NaN"),
        SPEC_ROW.replace("0.000", "0.010", 1) + "  % trailing comment",
    ]
    p = tmp_path / "x.txt"
    p.write_text("\n".join(lines) + "\n")
    [log] = read(p, robot)
    assert log.n == 3
    assert kinds(log, "invalid")[0].line == 10


@pytest.fixture
def tiny_chunks(monkeypatch):
    """Chunks of 700 bytes: every few lines a new chunk (and a worker thread)."""
    monkeypatch.setattr(text, "CHUNK_BYTES", 700)


def test_chunked_reading_matches(logs_dir, robot, tiny_chunks):
    [log] = read(logs_dir / "exc" / "valid.txt", robot)
    assert log.n == 20
    assert (
        log.source_sha256
        == hashlib.sha256((logs_dir / "exc" / "valid.txt").read_bytes()).hexdigest()
    )


@pytest.mark.parametrize(
    ("name", "line"), [("bad_fields.txt", 17), ("bad_number.txt", 17)]
)
def test_chunked_reading_finds_the_exact_line(logs_dir, robot, tiny_chunks, name, line):
    with pytest.raises(LogFormatError) as err:
        read(logs_dir / "exc" / name, robot)
    assert err.value.line == line
    [log] = read(logs_dir / "exc" / name, robot, skip_bad_lines=True)
    assert kinds(log, "skip")[0].line == line


def test_chunked_reading_defects(logs_dir, robot, tiny_chunks):
    [log] = read(logs_dir / "exc" / "truncated_last.txt", robot)
    assert kinds(log, "repair")[0].line == 27
    [log] = read(logs_dir / "exc" / "nan_inf.txt", robot)
    assert kinds(log, "invalid")[0].line == 12
    with pytest.raises(LogFormatError) as err:
        read(logs_dir / "exc" / "two_runs.txt", robot)
    assert err.value.line == 25
    [log] = read(logs_dir / "exc" / "crlf_blank.txt", robot)
    assert log.n == 20


def test_output_grows_past_the_size_estimate(tmp_path, robot, tiny_chunks):
    # the first chunk has long lines, so the row estimate is far too small
    long = [
        f"{k * 0.005:.3f} " + "0 " * 12 + "1 2 3 4 5 6" + " " * 300 for k in range(3)
    ]
    short = [f"{k * 0.005:.3f} " + "0 " * 12 + "1 2 3 4 5 6" for k in range(3, 200)]
    p = tmp_path / "x.txt"
    p.write_text(
        "% columns: t q1 q2 q3 q4 q5 q6 tau1 tau2 tau3 tau4 tau5 tau6 "
        "fx fy fz mx my mz\n" + "\n".join(long + short) + "\n"
    )
    [log] = read(p, robot)
    assert log.n == 200
    assert_allclose(log.t, np.arange(200) * 0.005, atol=1e-12)
    assert_allclose(log.wrench[-1], [1, -2, 3, 0.4, -0.5, 0.6], atol=1e-12)


def test_header_longer_than_a_chunk(tmp_path, robot, tiny_chunks):
    p = tmp_path / "x.txt"
    header = "".join(f"% key{i}: value {i}\n" for i in range(100))
    p.write_text(header + SPEC_HEADER + SPEC_ROW + "\n")
    [log] = read(p, robot)
    assert log.meta["key99"] == "value 99"
    with pytest.raises(LogFormatError, match=r"x\.txt:108: "):
        p.write_text(header + SPEC_HEADER + SPEC_ROW + "\n" + "1 2\n" + SPEC_ROW + "\n")
        read(p, robot)


def test_byte_order_mark_is_accepted(tmp_path, robot):
    p = tmp_path / "bom.txt"
    p.write_bytes(b"\xef\xbb\xbf" + (SPEC_HEADER + SPEC_ROW + "\n").encode())
    assert exc.sniff(p.read_bytes())
    [log] = read(p, robot)
    assert log.meta["robot"] == "irb2000" and log.n == 1


def test_duplicated_header_key_is_noted(tmp_path, robot):
    p = tmp_path / "x.txt"
    p.write_text("% h: 0.004\n" + SPEC_HEADER + SPEC_ROW + "\n")
    [log] = read(p, robot)
    assert log.meta["h"] == "0.005"
    assert "given again" in kinds(log, "warning")[0].message


def test_write_read_round_trip(logs_dir, tmp_path, robot):
    [log] = read(logs_dir / "exc" / "valid.txt", robot)
    out = tmp_path / "out.txt"
    exc.write(log, out, robot)
    [back] = read(out, robot)
    for name in ("t", "q", "wrench", "q_ref", "qd", "tau"):
        assert_allclose(getattr(back, name), getattr(log, name), rtol=1e-13, atol=1e-13)
    assert_array_equal(back.t, log.t)
    for key in ("robot", "h", "started", "trajectory", "operator"):
        assert back.meta[key] == log.meta[key]
    assert back.robot == "irb2000" and back.notes == ()


def test_write_is_lab_units_and_deterministic(tmp_path, robot):
    q = np.radians([[0, 0, 0, 90, 90, 0], [1, 2, 3, 4, 5, 6]])
    w = np.array([[1.0, 2.0, -4.0, 0.5, 0.25, 0.125], [np.nan, 0, 0, 0, 0, 0]])
    log = ProbeLog(t=[0.0, 0.005], q=q, wrench=w, meta={"trajectory": "x"})
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    exc.write(log, a, robot)
    exc.write(log, b, robot)
    assert a.read_bytes() == b.read_bytes()
    lines = a.read_text().splitlines()
    assert lines[0] == "% Exc_handler log"
    assert "% trajectory: x" in lines
    assert lines[-3] == "% columns: t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz"
    first = [float(x) for x in lines[-2].split()]
    assert_allclose(
        first[1:7], [0, 0, 0, 141.3716694, 125.6637061, -125.6637061], atol=1e-6
    )
    assert first[7:] == [1.0, -2.0, -4.0, 5.0, -2.5, 1.25]  # raw axes, N*dm
    assert lines[-1].split()[1 + 6] == "NaN"
    [back] = read(a, robot)
    assert_array_equal(back.valid, [True, False])
    assert_allclose(back.q, q, atol=1e-14)


def test_write_is_atomic(tmp_path, robot, monkeypatch):
    log = ProbeLog(t=[0.0], q=np.zeros((1, 6)), wrench=np.zeros((1, 6)))
    out = tmp_path / "out.txt"
    out.write_text("old")

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")
        yield ""  # pragma: no cover

    from surfid.io import exc_write

    monkeypatch.setattr(exc_write, "format_rows", boom)
    with pytest.raises(RuntimeError):
        exc.write(log, out, robot)
    assert out.read_text() == "old"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_sniff():
    assert exc.sniff(SPEC_HEADER.encode())
    assert exc.sniff(b"0.0 1 2 3\n0.005 1 2 3\n")
    assert exc.sniff(b"\r\n  \n0.0 NaN -Inf 1e-3\n")
    assert not exc.sniff(b"#PALSJO 1\n")
    assert not exc.sniff(b"hello world\n")
    assert not exc.sniff(b"MATLAB 5.0 MAT-file")
    assert not exc.sniff(b"0 1\x00 2\n")
    assert not exc.sniff(b"\xff\xfe0 1 2\n")


# ---------------------------------------------------------------------------
# the parse paths: pyarrow for plain lines, pandas for the rest, the line scan


def _tricky_rows(rng, n=300):
    """Rows of 31 fields that stress number parsing: 17 significant digits,
    exponents, signed zeros, NaN/Inf in several spellings, leading '+' or '.'."""
    rows = []
    spellings = ["-0.0", "+1.5", ".5", "7.", "1E+05", "-2.5e-3", "0001.25"]
    specials = ["NaN", "nan", "Inf", "-inf", "INF", "Infinity"]
    for k in range(n):
        fields = [f"{k * 0.005:.3f}"]
        for j in range(30):
            x = float(rng.normal() * 10.0 ** rng.integers(-8, 8))
            fields.append(repr(x) if j % 3 else f"{x:.17e}")
        fields[5] = spellings[k % len(spellings)]
        if k % 50 == 7:
            fields[9] = specials[(k // 50) % len(specials)]
        rows.append(" ".join(fields))
    return rows


def _parse_paths(monkeypatch):
    """Count which path parsed each chunk (arrow, pandas, or neither: the scan)."""
    used = {"arrow": 0, "pandas": 0}
    arrow, pandas = exc._fast_arrow, exc._fast

    def counted_arrow(*args):
        out = arrow(*args)
        used["arrow"] += out is not None
        return out

    def counted_pandas(*args):
        out = pandas(*args)
        used["pandas"] += out is not None
        return out

    monkeypatch.setattr(exc, "_fast_arrow", counted_arrow)
    monkeypatch.setattr(exc, "_fast", counted_pandas)
    return used


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def test_plain_lines_take_the_arrow_path_and_read_as_float_does(
    tmp_path, robot, rng, monkeypatch
):
    monkeypatch.setattr(text, "CHUNK_BYTES", 8192)  # several chunks, both workers
    p = tmp_path / "plain.txt"
    p.write_text(SPEC_HEADER + "\n".join(_tricky_rows(rng)) + "\n")
    crlf = tmp_path / "crlf.txt"
    crlf.write_bytes(p.read_bytes().replace(b"\n", b"\r\n"))
    used = _parse_paths(monkeypatch)
    [fast] = read(p, robot)
    assert used["arrow"] > 3 and used["pandas"] == 0
    [fast_crlf] = read(crlf, robot)
    assert used["pandas"] == 0
    for name in ("t", "q", "q_ref", "qd", "tau", "wrench"):
        assert _same_bits(getattr(fast, name), getattr(fast_crlf, name)), name
    # the same file through the line scan, which parses every field with float()
    monkeypatch.setattr(exc, "_fast_arrow", lambda *a: None)
    monkeypatch.setattr(exc, "_fast", lambda *a: None)
    [scan] = read(p, robot)
    for name in ("t", "q", "q_ref", "qd", "tau", "wrench", "valid"):
        assert _same_bits(getattr(fast, name), getattr(scan, name)), name
    assert fast.notes == scan.notes
    assert np.signbit(fast.q_ref[:, 3]).any()  # the "-0.0" fields kept their sign


def test_other_lines_take_the_pandas_path(tmp_path, robot, rng, monkeypatch):
    rows = _tricky_rows(rng, 40)
    variants = {
        "tabs": [r.replace(" ", "\t") for r in rows],
        "blanks": [r.replace(" ", "  ") for r in rows],
        "crlf": [r + " \r" for r in rows],  # a trailing blank, then CRLF
        "comment": [*rows[:20], "% a comment", *rows[20:]],
    }
    for name, lines in variants.items():
        used = _parse_paths(monkeypatch)
        p = tmp_path / f"{name}.txt"
        p.write_text(SPEC_HEADER + "\n".join(lines) + "\n")
        [log] = read(p, robot)
        assert used == {"arrow": 0, "pandas": 1}, name
        assert log.n == 40, name


def test_nan_payload_is_a_bad_field_not_nan(tmp_path, robot):
    # pyarrow would read "nan(1)" as NaN; Python's float() (and so surfid) does not
    rows = [SPEC_ROW.replace("0.000", f"{k * 0.005:.3f}", 1) for k in range(5)]
    rows[2] = rows[2].replace("-0.012", "nan(1)")
    p = tmp_path / "x.txt"
    p.write_text(SPEC_HEADER + "\n".join(rows) + "\n")
    with pytest.raises(LogFormatError, match="field 26 is 'nan\\(1\\)'") as err:
        read(p, robot)
    assert err.value.line == 9


def test_lone_carriage_return_is_not_a_line_end(tmp_path, robot):
    # pyarrow would split the line at the CR into two good rows
    rows = [SPEC_ROW.replace("0.000", f"{k * 0.005:.3f}", 1) for k in range(6)]
    p = tmp_path / "x.txt"
    p.write_text(SPEC_HEADER + rows[0] + "\n" + rows[1] + "\r" + rows[2] + "\n")
    with pytest.raises(LogFormatError, match="expected 31 fields, got 62") as err:
        read(p, robot)
    assert err.value.line == 8
