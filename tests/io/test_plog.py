"""Pålsjö logs: signals, units, alignment of the forces, defects, round trips."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from surfid.errors import LogFormatError
from surfid.io import plog
from surfid.io.base import ReadOptions
from surfid.io.records import ProbeLog
from surfid.robot import joints_from_motors

HEADER = (
    "#PALSJO 1\n#robot irb2000\n#start 2000-10-03T10:15:00\n"
    "#signal joints period=0.005 unit=motor_rad fields=j1,j2,j3,j4,j5,j6\n"
    "#signal force period=0.001 unit=N,Ndm fields=fx,fy,fz,mx,my,mz\n"
)


def read(path, robot, **opts):
    return plog.read(path, robot, ReadOptions(**opts))


def kinds(log, kind):
    return [n for n in log.notes if n.kind == kind]


def test_valid_file(logs_dir, robot, ref):
    path = logs_dir / "plog" / "valid.plog"
    [log] = read(path, robot)
    joints = ref.signal(path, "joints")
    assert log.n == 41 and log.format == "plog" and log.robot == "irb2000"
    assert log.source_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert_array_equal(log.t, joints[:, 0])  # the joint stamps are kept exactly
    assert_allclose(log.q, joints_from_motors(robot, joints[:, 1:]), atol=1e-12)
    assert_allclose(log.q[0], np.radians([0, 0, 0, 90, 90, 0]), atol=1e-4)
    assert log.valid.all()
    # make_logs.py: raw force (0.1, -0.2, fz, 0.01, 0.02, -0.005) [N, N*dm], with
    # fz = -4 + 0.2 sin(2 pi 5 t) + 0.3 sin(2 pi 300 t); the 300 Hz part is above the
    # joint Nyquist frequency and must be filtered out, the 5 Hz part kept.
    truth = -4 + 0.2 * np.sin(2 * np.pi * 5 * log.t)
    assert_allclose(log.wrench[:, 2], truth, atol=2e-3)
    assert_allclose(
        log.wrench[:, [0, 1, 3, 4, 5]],
        np.tile([0.1, 0.2, 0.001, -0.002, -0.0005], (41, 1)),
        atol=1e-9,
    )
    assert log.meta["start"] == "2000-10-03T10:15:00" and log.meta["palsjo"] == "1"
    assert "sosfiltfilt" in log.meta["alignment"]
    [info] = kinds(log, "info")
    assert "Butterworth" in info.message and "80 Hz" in info.message


def test_nearest_sample_would_alias_but_alignment_does_not():
    # a 290 Hz force at 1 kHz aliases to 90 Hz at the 200 Hz joint stamps
    tf = np.arange(2000) * 0.001
    tj = np.arange(400) * 0.005
    w = np.zeros((tf.size, 6))
    w[:, 2] = np.sin(2 * np.pi * 290 * tf)
    nearest = w[np.searchsorted(tf, tj), 2]
    assert np.abs(nearest).max() > 0.5
    out, ok, _ = plog.align_force(tj, tf, w, 0.005, 0.001)
    assert ok.all()
    assert np.abs(out[5:-5, 2]).max() < 0.01  # filtfilt edge transients aside
    assert np.abs(out[:, 2]).max() < 0.1


def test_align_same_rate_is_exact():
    t = np.arange(10) * 0.005
    w = np.random.default_rng(0).normal(size=(10, 6))
    out, ok, method = plog.align_force(t, t, w, 0.005, 0.005)
    assert ok.all() and "interpolation" in method
    assert_array_equal(out, w)


def test_align_does_not_extrapolate_or_bridge_gaps():
    tf = np.concatenate([np.arange(0.01, 0.05, 0.001), np.arange(0.08, 0.12, 0.001)])
    tj = np.arange(0, 0.15, 0.005)
    w = np.ones((tf.size, 6))
    out, ok, _ = plog.align_force(tj, tf, w, 0.005, 0.001)
    inside = ((tj >= 0.01) & (tj <= tf[39])) | ((tj >= 0.08) & (tj <= tf[-1]))
    assert_array_equal(ok, inside)
    assert np.isnan(out[~ok]).all()
    assert_allclose(out[ok], 1.0, atol=1e-9)


def test_joint_degrees_and_newton_metres(logs_dir, robot, ref):
    path = logs_dir / "plog" / "joint_deg.plog"
    [log] = read(path, robot)
    joints = ref.signal(path, "joints")
    assert_allclose(
        log.q, np.radians(joints[:, 1:]), atol=1e-12
    )  # no gear ratio, no coupling
    assert_allclose(
        log.wrench[:, 3:], np.tile([0.01, -0.02, -0.005], (41, 1)), atol=1e-9
    )


def test_other_signals_are_listed_and_ignored(logs_dir, robot):
    [log] = read(logs_dir / "plog" / "extra_signal.plog", robot)
    assert log.n == 41
    assert "samples=1" in log.meta["signal.temp"]
    assert any("'temp'" in n.message for n in kinds(log, "info"))


def test_truncated_last_line(logs_dir, robot):
    path = logs_dir / "plog" / "truncated_last.plog"
    [log] = read(path, robot)
    [note] = kinds(log, "repair")
    assert note.line == 247 and f"{path}:247" in note.message
    # the last joint sample has no force after it any more: kept, flagged invalid
    assert not log.valid[-1] and log.valid[:-1].all()


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("bad_fields.plog", r"signal force: expected 7 fields, got 4"),
        ("unknown_signal.plog", r"unknown signal 'torque'"),
    ],
)
def test_bad_line_in_the_middle(logs_dir, robot, name, what):
    path = logs_dir / "plog" / name
    with pytest.raises(LogFormatError, match=what) as err:
        read(path, robot)
    assert err.value.line == 56 and str(err.value).startswith(f"{path}:56: ")
    [log] = read(path, robot, skip_bad_lines=True)
    [note] = kinds(log, "skip")
    assert note.line == 56 and note.count == 1
    assert log.n == 41


def test_non_monotonic_joint_time(logs_dir, robot):
    path = logs_dir / "plog" / "non_monotonic.plog"
    with pytest.raises(
        LogFormatError, match=r"joints time stamp 0\.03 s is before"
    ) as err:
        read(path, robot)
    assert err.value.line == 66
    [log] = read(path, robot, time_repair="repair")
    assert log.n == 40 and kinds(log, "repair")[0].line == 66


def test_concatenated_runs(logs_dir, robot):
    path = logs_dir / "plog" / "two_runs.plog"
    with pytest.raises(LogFormatError, match=r"time restarts .*split_runs") as err:
        read(path, robot)
    assert err.value.line == 128
    logs = read(path, robot, split_runs=True)
    assert [x.n for x in logs] == [21, 21] and [x.run for x in logs] == [0, 1]
    assert_allclose(logs[0].wrench, logs[1].wrench)


def test_nan_force_sample(logs_dir, robot):
    [log] = read(logs_dir / "plog" / "nan.plog", robot)
    assert_array_equal(np.flatnonzero(~log.valid), [20])  # the joint stamp at t = 0.1 s
    assert np.isfinite(log.wrench[log.valid]).all()
    assert {n.line for n in kinds(log, "invalid")} == {126, 127}


def test_gaps(logs_dir, robot):
    [log] = read(logs_dir / "plog" / "gaps.plog", robot)
    assert log.n == 38
    [note] = kinds(log, "gap")
    assert (
        note.count == 1
        and "joints" in note.message
        and "3 lost samples" in note.message
    )


@pytest.mark.parametrize(
    ("name", "what"),
    [
        ("missing_force.plog", r"no 'force' signal: expected a '#signal force"),
        ("header_only.plog", r"no 'joints' samples"),
    ],
)
def test_missing_signals(logs_dir, robot, name, what):
    with pytest.raises(LogFormatError, match=what):
        read(logs_dir / "plog" / name, robot)


@pytest.mark.parametrize(
    ("content", "what"),
    [
        (b"", r"empty file: expected a P\u00e5lsj\u00f6 log"),
        (b"% Exc_handler log\n0 1 2\n", r"x\.plog:1: expected a P\u00e5lsj\u00f6 log"),
        (b"\x00\x01\x02garbage", "found binary data"),
        (
            HEADER.replace("period=0.005", "period=fast").encode(),
            r"x\.plog:4: .*period",
        ),
        (
            HEADER.replace("motor_rad", "furlongs").encode()
            + b"joints 0 1 2 3 4 5 6\nforce 0 1 2 3 4 5 6\n",
            "unit: expected one of motor_rad",
        ),
        (
            HEADER.replace("N,Ndm", "lbf").encode()
            + b"joints 0 1 2 3 4 5 6\nforce 0 1 2 3 4 5 6\n",
            "unit: expected N,Ndm or N,Nm",
        ),
        (HEADER.encode() + b"#signal joints period=0.01 fields=a\n", "declared again"),
        (
            HEADER.replace("fields=j1,j2,j3,j4,j5,j6", "fields=j1,j2").encode()
            + b"joints 0 1 2\nforce 0 1 2 3 4 5 6\n",
            "signal joints: expected 6 fields",
        ),
        (HEADER.replace(" fields=fx,fy,fz,mx,my,mz", "").encode(), "expected fields="),
    ],
)
def test_broken_files(tmp_path, robot, content, what):
    p = tmp_path / "x.plog"
    p.write_bytes(content)
    with pytest.raises(LogFormatError, match=what):
        read(p, robot)


def test_byte_order_mark_and_comments(tmp_path, robot):
    p = tmp_path / "x.plog"
    p.write_bytes(
        b"\xef\xbb\xbf"
        + (
            HEADER + "# a comment\njoints 0 0 0 0 0 0 0\n\nforce 0 0 0 -4 0 0 0\n"
        ).encode()
    )
    assert plog.sniff(p.read_bytes())
    [log] = read(p, robot)
    assert log.n == 1 and log.wrench[0, 2] == -4


def test_force_fields_by_name(tmp_path, robot):
    p = tmp_path / "x.plog"
    p.write_text(
        HEADER.replace("fields=fx,fy,fz,mx,my,mz", "fields=fz,fx,fy,mz,mx,my")
        + "joints 0 0 0 0 0 0 0\nforce 0 -4 1 2 0.3 0.1 0.2\n"
    )
    [log] = read(p, robot)
    assert_allclose(log.wrench[0], [1, -2, -4, 0.01, -0.02, 0.03], atol=1e-12)


def test_write_read_round_trip_same_stamps(logs_dir, tmp_path, robot):
    [log] = read(logs_dir / "plog" / "valid.plog", robot)
    out = tmp_path / "out.plog"
    plog.write(log, out, robot)
    [back] = read(out, robot)
    assert_array_equal(back.t, log.t)
    assert_allclose(back.q, log.q, rtol=1e-13, atol=1e-13)
    assert_allclose(
        back.wrench, log.wrench, rtol=1e-13, atol=1e-15
    )  # no filtering at equal rates
    assert back.meta["start"] == log.meta["start"] and back.robot == "irb2000"
    again = tmp_path / "again.plog"
    plog.write(log, again, robot)
    assert again.read_bytes() == out.read_bytes()


def test_write_fast_force_signal(tmp_path, robot):
    tj = np.arange(41) * 0.005
    tf = np.arange(201) * 0.001
    force = np.zeros((tf.size, 6))
    force[:, 2] = -4 + 0.2 * np.sin(2 * np.pi * 5 * tf)
    force[:, 4] = 0.05
    log = ProbeLog(
        t=tj,
        q=np.tile(np.radians([0, 0, 0, 90, 90, 0]), (41, 1)),
        wrench=np.zeros((41, 6)),
    )
    out = tmp_path / "sim.plog"
    plog.write(log, out, robot, force_t=tf, force_raw=force)
    text = out.read_text().splitlines()
    assert "#signal force period=0.001 unit=N,Ndm fields=fx,fy,fz,mx,my,mz" in text
    assert sum(x.startswith("force ") for x in text) == 201
    first_force = next(x for x in text if x.startswith("force "))
    assert first_force.split()[6] == "-0.5"  # my = 0.05 N*m in S -> -0.5 N*dm raw
    [back] = read(out, robot)
    assert_allclose(back.wrench[:, 2], -4 + 0.2 * np.sin(2 * np.pi * 5 * tj), atol=2e-3)
    assert_allclose(back.q, log.q, atol=1e-13)


def test_write_arguments(tmp_path, robot):
    log = ProbeLog(t=[0.0], q=np.zeros((1, 6)), wrench=np.zeros((1, 6)))
    with pytest.raises(ValueError, match="both or neither"):
        plog.write(log, tmp_path / "x.plog", robot, force_t=[0.0])
    with pytest.raises(ValueError, match="strictly increasing"):
        plog.write(
            log,
            tmp_path / "x.plog",
            robot,
            force_t=[0.0, 0.0],
            force_raw=np.zeros((2, 6)),
        )
    assert not (tmp_path / "x.plog").exists()


def test_sniff():
    assert plog.sniff(HEADER.encode())
    assert plog.sniff(b"#signal joints fields=a\n")
    assert not plog.sniff(b"# just a comment\n1 2 3\n")
    assert not plog.sniff(b"% Exc_handler log\n")
