"""Values no sensor or joint can produce, odd encodings and huge lines, in every reader.

Issue 13: implausible values (NaN/Inf, beyond the sensor's range, joints far
outside their limits) flag the sample invalid with one note naming the
lines/samples and columns; headers in Latin-1 are read; messages quote at
most 80 characters of a line; numeric corner cases raise no stray exception.
"""

from __future__ import annotations

import numpy as np
import pytest

from surfid.errors import LogFormatError
from surfid.io import detect_format, read_log
from surfid.io.base import ReadOptions
from surfid.io.records import ProbeLog

COLS = "t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz"
START = [0.0, 0.0, 0.0, 141.3717, 125.6637, -125.6637]  # motor rad, thesis start pose


def exc_log(path, n=30, edit=None, header="% h: 0.005\n", encoding="utf-8"):
    """A 13-column Exc_handler log; ``edit(rows)`` changes the numbers first."""
    rows = np.column_stack([
        np.arange(n) * 0.005,
        np.tile(START, (n, 1)),
        np.tile([0.1, 0.2, -4.0, 0.01, 0.02, 0.0], (n, 1)),
    ])
    if edit is not None:
        edit(rows)
    text = header + f"% columns: {COLS}\n"
    text += "".join(" ".join(repr(float(v)) for v in r) + "\n" for r in rows)
    path.write_bytes(text.encode(encoding))
    return path


def invalid_notes(log):
    return [n for n in log.notes if n.kind == "invalid"]


# ---------------------------------------------------------------------------
# implausible values flag the sample, with a note naming line and column


def test_exc_force_beyond_the_sensor_range_is_invalid(tmp_path, robot):
    def edit(rows):
        rows[4, 9] = 1e308  # fz, data line 5 = file line 7
        rows[9, 9] = -450.0  # beyond ±400 N (range_N)

    [log] = read_log(exc_log(tmp_path / "f.txt", edit=edit), robot)
    assert np.flatnonzero(~log.valid).tolist() == [4, 9]
    [note] = invalid_notes(log)
    assert note.line == 7 and note.count == 2
    assert "force beyond the sensor range ±400 N" in note.message
    assert "line(s) 7, 12" in note.message and "fz (2, first at line 7)" in note.message


def test_exc_moment_and_joint_far_outside_limits_are_invalid(tmp_path, robot):
    def edit(rows):
        rows[3, 11] = -1e6  # my [N·dm] = 1e5 N·m, beyond range_Nm
        rows[6, 1] = 1e5  # q1 in motor rad: 833 rad, far beyond ±150°

    [log] = read_log(exc_log(tmp_path / "m.txt", edit=edit), robot)
    assert np.flatnonzero(~log.valid).tolist() == [3, 6]
    text = " | ".join(n.message for n in invalid_notes(log))
    assert "moment beyond the sensor range ±40 N·m" in text and "my (1, first at line 6)" in text
    assert "outside the joint limits" in text and "q1 (1, first at line 9)" in text


def test_unlimited_joint_with_an_absurd_angle_is_invalid(tmp_path, robot):
    """Joint 3 has no limits (±inf): a corrupted 1e30 motor rad (the fuzz run's
    9e27 rad) must still flag the sample, a few turns must not."""
    import math

    assert not math.isfinite(robot.limits.maximum[2])

    def edit(rows):
        rows[4, 3] = 1e30  # q3 in motor rad
        rows[5, 3] = 50.0  # a few turns of the motor: fine

    [log] = read_log(exc_log(tmp_path / "u.txt", edit=edit), robot)
    assert np.flatnonzero(~log.valid).tolist() == [4]
    text = " | ".join(n.message for n in invalid_notes(log))
    assert "without limits" in text and "q3 (1, first at line 7)" in text


def test_values_inside_the_limits_stay_valid(tmp_path, robot):
    def edit(rows):
        rows[:, 9] = -399.0  # inside ±400 N

    [log] = read_log(exc_log(tmp_path / "ok.txt", edit=edit), robot)
    assert log.valid.all() and not invalid_notes(log)


def test_torque_range_comes_from_the_robot_file(tmp_path):
    from importlib import resources

    from surfid.robot import load_robot

    text = (resources.files("surfid.robot") / "data" / "irb2000.toml").read_text()
    cell = tmp_path / "cell.toml"
    cell.write_text(text.replace("range_Nm = 40.0", "range_Nm = 5.0"))
    robot = load_robot(cell)
    assert robot.sensor.torque_range == 5.0

    def edit(rows):
        rows[2, 10] = 60.0  # mx = 6 N·m: inside 40, beyond 5

    [log] = read_log(exc_log(tmp_path / "t.txt", edit=edit), robot)
    assert np.flatnonzero(~log.valid).tolist() == [2]
    del_key = text.replace("range_Nm = 40.0\n", "")
    cell.write_text(del_key)
    assert load_robot(cell).sensor.torque_range == pytest.approx(40.0)  # 0.1 m x range_N


def _mat(path, robot, **changes):
    import scipy.io

    n = 40
    data = {
        "t": (np.arange(n) * 0.005).reshape(-1, 1),
        "q": np.tile(START, (n, 1)),
        "f": np.tile([0.1, 0.2, -4.0], (n, 1)),
        "m": np.tile([0.01, 0.02, 0.0], (n, 1)),
        "h": 0.005,
    }
    for (var, row, col), value in changes.items():
        data[var][row, col] = value
    scipy.io.savemat(path, data)
    return path


def test_mat_absurd_force_and_nan_joint_are_invalid(tmp_path, robot):
    path = _mat(tmp_path / "x.mat", robot, **{})
    import scipy.io

    data = scipy.io.loadmat(path)
    data["f"][12, 2] = -1e308  # was: ValueError in wrench/bias.py offset during fit
    data["q"][20, 3] = np.nan
    scipy.io.savemat(path, {k: v for k, v in data.items() if not k.startswith("__")})
    [log] = read_log(path, robot)
    assert np.flatnonzero(~log.valid).tolist() == [12, 20]
    text = " | ".join(n.message for n in invalid_notes(log))
    assert "samples 20; column(s) q4 (1, first at sample 20)" in text
    assert "q1" not in text  # a NaN motor 4 reaches joint 4 only
    assert "fz (1, first at sample 12)" in text and "beyond the sensor range" in text


def _plog_with(logs_dir, tmp_path, replace):
    lines = (logs_dir / "plog" / "valid.plog").read_text().splitlines(keepends=True)
    for number, text in replace.items():
        lines[number - 1] = text
    path = tmp_path / "x.plog"
    path.write_text("".join(lines))
    return path, lines


def test_plog_force_of_1e308_is_not_spread_over_valid_samples(logs_dir, tmp_path, robot):
    # was: NaN/Inf force values among the samples counted valid
    path, lines = _plog_with(logs_dir, tmp_path, {})
    k = next(i for i, ln in enumerate(lines, 1) if ln.startswith("force 0.050000"))
    parts = lines[k - 1].split()
    parts[4] = "1e308"
    path, _ = _plog_with(logs_dir, tmp_path, {k: " ".join(parts) + "\n"})
    [log] = read_log(path, robot)
    assert np.isfinite(log.wrench[log.valid]).all()
    assert (~log.valid).sum() <= 2  # only the joint stamps next to the bad sample
    [note] = [n for n in invalid_notes(log) if "force sample(s) flagged" in n.message]
    assert note.line == k and "not used for the alignment" in note.message
    assert f"fz (1, first at line {k})" in note.message


def test_plog_period_of_1e300_is_not_believed(logs_dir, tmp_path, robot):
    # was: LinAlgError in plog.align_force
    path, _ = _plog_with(logs_dir, tmp_path, {
        4: "#signal joints period=1e300 unit=motor_rad fields=j1,j2,j3,j4,j5,j6\n",
    })
    [log] = read_log(path, robot)
    assert log.n == 41 and log.valid.sum() >= 39
    [note] = [n for n in log.notes if "declared sample period" in n.message]
    assert note.kind == "warning" and note.line == 4 and "median time step 0.005 s" in note.message


def test_alignment_refuses_rates_too_far_apart():
    from surfid.io.plog import align_force

    tf = np.arange(0, 10, 0.001)
    with pytest.raises(ValueError, match="more than 1000 times the force period"):
        align_force(np.array([0.0, 5.0]), tf, np.zeros((tf.size, 6)), 5.0, 0.001)


def test_ros2_wrench_beyond_range_is_not_aligned(tmp_path, robot):
    from tests.io.test_ros2 import joints_and_wrench, write_bag

    (tj, q), (tw, w) = joints_and_wrench(rate_w=1000.0)
    w[250, 2] = 1e308
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w))
    [log] = read_log(tmp_path / "b.mcap", robot)
    assert np.isfinite(log.wrench[log.valid]).all() and log.valid.sum() >= 95
    text = " | ".join(n.message for n in log.notes)
    assert "/wrench sample(s) flagged invalid (force beyond the sensor range" in text
    assert "/wrench samples 250" in text


def test_session_file_values_are_checked_like_any_reader(tmp_path, robot):
    from surfid.io.session_file import write_session

    n = 20
    q = np.tile(np.radians([0, 0, 0, 90, 90, 0]), (n, 1))
    w = np.zeros((n, 6))
    w[5, 0] = 1e308  # stored as valid by a damaged or foreign writer
    log = ProbeLog(t=np.arange(n) * 0.005, q=q, wrench=w, valid=np.ones(n, bool))
    write_session(log, tmp_path / "s.mcap", robot)
    [back] = read_log(tmp_path / "s.mcap", robot)
    assert np.flatnonzero(~back.valid).tolist() == [5]
    [note] = invalid_notes(back)
    assert "fx (1, first at sample 5)" in note.message and "s.mcap" in note.message


# ---------------------------------------------------------------------------
# time stamps and periods


def test_gap_note_survives_an_absurdly_small_period(tmp_path, robot):
    # h = 1e-300: every step is 1e297 periods (was: OverflowError turning inf into int)
    [log] = read_log(exc_log(tmp_path / "h.txt", header="% h: 1e-300\n"), robot)
    assert log.n == 30
    from surfid.io.runs import Locator, gap_note

    note = gap_note(np.array([0.0, 1.7e308]), Locator("x.txt"), 1e-300)
    assert "more than" in note.message and note.count == 1


def test_split_into_too_many_runs_is_refused(tmp_path, robot):
    def edit(rows):  # 120 restarts: time back to 0 every 5 samples
        rows[:, 0] = np.tile(np.arange(5) * 0.005, 120)

    path = exc_log(tmp_path / "many.txt", n=600, edit=edit)
    with pytest.raises(LogFormatError, match=r"would make 120 runs, more than 100"):
        read_log(path, robot, options=ReadOptions(split_runs=True))


def test_a_legitimate_split_is_still_allowed(tmp_path, robot):
    def edit(rows):
        rows[:, 0] = np.tile(np.arange(15) * 0.005, 2)

    logs = read_log(exc_log(tmp_path / "two.txt", edit=edit), robot,
                    options=ReadOptions(split_runs=True))
    assert [x.n for x in logs] == [15, 15]


# ---------------------------------------------------------------------------
# encodings and huge lines


def test_latin1_header_is_detected_and_read(tmp_path, robot):
    # was: "not a recognised log" although --format exc read it
    path = exc_log(tmp_path / "l1.txt", header="% operator: Pålsjö\n% h: 0.005\n",
                   encoding="latin-1")
    assert detect_format(path) == "exc"
    [log] = read_log(path, robot)
    assert log.meta["operator"] == "Pålsjö"
    [note] = [n for n in log.notes if "not valid UTF-8" in n.message]
    assert note.line == 1 and "latin-1" in note.message


def test_latin1_header_of_a_plog(logs_dir, tmp_path, robot):
    text = (logs_dir / "plog" / "valid.plog").read_text()
    path = tmp_path / "l1.plog"
    path.write_bytes(text.replace("#robot irb2000\n", "#operator Pålsjö\n#robot irb2000\n")
                     .encode("latin-1"))
    assert detect_format(path) == "plog"
    [log] = read_log(path, robot)
    assert log.meta["operator"] == "Pålsjö"
    assert any("not valid UTF-8" in n.message and n.line == 2 for n in log.notes)


def test_a_10_mb_line_is_quoted_by_80_characters(tmp_path, robot):
    def huge(path, field):
        lines = exc_log(tmp_path / "base.txt").read_text().splitlines(keepends=True)
        parts = lines[5].split()
        parts[field] = "x" * 10_000_000
        lines[5] = " ".join(parts) + "\n"
        path.write_text("".join(lines))
        return path

    for field in (0, 3):
        path = huge(tmp_path / f"huge{field}.txt", field)
        with pytest.raises(LogFormatError) as err:
            read_log(path, robot)
        assert str(err.value).startswith(f"{path}:6: ")
        assert len(str(err.value)) < 400, len(str(err.value))


def test_a_10_mb_unknown_plog_signal_is_quoted_short(logs_dir, tmp_path, robot):
    path, _ = _plog_with(logs_dir, tmp_path, {30: "y" * 10_000_000 + " 1 2\n"})
    with pytest.raises(LogFormatError, match="unknown signal") as err:
        read_log(path, robot)
    assert len(str(err.value)) < 400


def test_a_long_header_line_of_blanks_is_read_quickly(tmp_path, robot):
    # a lazy regex with a trailing \s*$ took quadratic time on this line
    import time

    path = exc_log(tmp_path / "b.txt", header="% k: a" + " " * 60_000 + "x\n% h: 0.005\n")
    start = time.perf_counter()
    [log] = read_log(path, robot)  # was 27 s (60 000 blanks), quadratic in them
    assert time.perf_counter() - start < 5.0
    assert log.meta["k"] == "a" + " " * 60_000 + "x"


# ---------------------------------------------------------------------------
# numeric robustness downstream


def test_bias_drift_skips_knots_that_overflow(robot):
    # was: ValueError from PchipInterpolator in BiasDrift.offset
    from surfid.wrench.bias import estimate_bias_drift

    n = 2000
    t = np.arange(n) * 0.005
    q = np.tile(np.radians([0, 0, 0, 90, 90, 0]), (n, 1))
    q[:, 0] += np.linspace(0, 0.3, n)
    w = np.zeros((n, 6))
    w[700:1100, 2] = -1e308
    with np.errstate(over="ignore", invalid="ignore"):
        drift = estimate_bias_drift(robot, t, q, w, free_air=np.ones(n, bool))
    assert np.isfinite(drift.knots).all() and np.isfinite(drift.offset(t)).all()
