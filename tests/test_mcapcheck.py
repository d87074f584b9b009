"""Session files pass the independent MCAP validator (Go, Foxglove's go/mcap library).

The validator lives in ``../shared/tools/mcapcheck`` (README there); the
``mcapcheck`` fixture (``tests/conftest.py``) takes the one ``dev/setup --test``
built or builds it once per test session.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from surfid.io.records import Note, ProbeLog
from surfid.io.session_file import write_session


def _check(tool: Path, *files: Path) -> str:
    proc = subprocess.run(
        [str(tool), *map(str, files)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("RESULT: OK") == len(files), proc.stdout
    assert "WARN" not in proc.stdout and "ERROR" not in proc.stdout, proc.stdout
    return proc.stdout


def _log(rng, n, *, optional=True, nan=True):
    t = np.arange(n) * 0.005
    q = np.radians([0, 0, 0, 90, 90, 0]) + rng.normal(size=(n, 6)) * 1e-2
    w = rng.normal(size=(n, 6))
    if nan and n > 5:
        q[3, 1] = np.nan  # no /tf message for this sample
        w[4, 0] = np.nan
    opt = {"q_ref": q, "qd": w, "tau": w} if optional else {}
    return ProbeLog(
        t=t,
        q=q,
        wrench=w,
        meta={"started": "2000-10-03T10:15:00"},
        notes=(Note(kind="info", message="x"),),
        **opt,
    )


@pytest.fixture(scope="module")
def outputs(tmp_path_factory, robot):
    """Session files covering every writer path: {path: (log, extra topics)}."""
    import surfid.io.session_file as sf

    rng = np.random.default_rng(11)
    d = tmp_path_factory.mktemp("check")
    full = _log(rng, 500)
    contact = (full.t[2::3] + 1e-4, rng.normal(size=(len(full.t[2::3]), 6)), "sensor")
    many = (np.arange(1, 4000, 3) * 0.0025, rng.normal(size=(1333, 6)), "tcp")
    cases = {
        "full": (full, {}, {}),
        "extra": (full, {"/wrench_contact": contact}, {}),
        "minimal": (
            _log(rng, 40, optional=False, nan=False),
            {},
            {"compression": "lz4"},
        ),
        "plain": (_log(rng, 40), {}, {"compression": ""}),
        "empty": (_log(rng, 0, nan=False), {}, {}),
        "chunks": (_log(rng, 2000), {"/wrench_contact": many}, {}),
    }
    out = {}
    saved = sf.CHUNK_BYTES
    try:
        for name, (log, extra, kwargs) in cases.items():
            sf.CHUNK_BYTES = 16 * 1024 if name == "chunks" else saved  # many chunks
            path = d / f"{name}.mcap"
            write_session(log, path, robot, extra_topics=extra, **kwargs)
            out[path] = (log, extra)
    finally:
        sf.CHUNK_BYTES = saved
    return out


def _read_with_rosbags(path: Path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader

    got: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, timestamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append(
                (timestamp, reader.deserialize(raw, conn.msgtype))
            )
    return got


def _wrench(msg) -> list[float]:
    f, m = msg.wrench.force, msg.wrench.torque
    return [f.x, f.y, f.z, m.x, m.y, m.z]


def test_every_output_reads_back_with_rosbags(outputs):
    origin = 970568100 * 10**9  # the 'started' header, 2000-10-03T10:15:00 UTC
    for path, (log, extra) in outputs.items():
        got = _read_with_rosbags(path)
        js = got.get("/joint_states", [])
        assert len(js) == log.n, path
        if log.n == 0:
            continue
        stamps = np.array([ts for ts, _ in js])
        np.testing.assert_allclose((stamps - origin) / 1e9, log.t, atol=1e-9)
        np.testing.assert_array_equal([m.position for _, m in js], log.q)
        np.testing.assert_array_equal(
            [_wrench(m) for _, m in got["/wrench_raw"]], log.wrench
        )
        if log.q_ref is not None:
            np.testing.assert_array_equal(
                [m.position for _, m in got["/joint_reference"]], log.q_ref
            )
        assert len(got["/tf"]) == int(np.all(np.isfinite(log.q), axis=1).sum())
        assert len(got["/tf_static"]) == 1  # the constant transforms, latched
        for topic, (t, w, frame) in extra.items():
            np.testing.assert_allclose(
                (np.array([ts for ts, _ in got[topic]]) - origin) / 1e9, t, atol=1e-9
            )
            np.testing.assert_array_equal([_wrench(m) for _, m in got[topic]], w)
            assert {m.header.frame_id for _, m in got[topic]} == {frame}


def test_session_files_pass_mcapcheck(mcapcheck, outputs):
    report = _check(mcapcheck, *outputs)
    assert 'profile="ros2" library="surfid-session/1' in report
    for topic in (
        "/joint_states",
        "/wrench_raw",
        "/joint_reference",
        "/tf",
        "/tf_static",
        "/wrench_contact",
    ):
        assert topic in report
    for line in report.splitlines():
        if line.strip().startswith("ch "):
            assert " cdr " in line and " ros2msg " in line, line  # no JSON channels


def test_sessions_written_by_the_cli_pass_mcapcheck(mcapcheck, runner, tmp_path, robot):
    from surfid.cli import main
    from surfid.io import write_log

    log = _log(np.random.default_rng(2), 120, nan=False)
    src = tmp_path / "lab.txt"
    write_log(log, src, robot, format="exc")
    res = runner.invoke(main, ["ingest", str(src), "-o", str(tmp_path / "lab.mcap")])
    assert res.exit_code == 0, res.output
    _check(mcapcheck, tmp_path / "lab.mcap")
    from surfid.io.session_file import read_session

    back, _ = read_session(tmp_path / "lab.mcap")
    got = _read_with_rosbags(tmp_path / "lab.mcap")
    np.testing.assert_array_equal([m.position for _, m in got["/joint_states"]], back.q)
    np.testing.assert_allclose(back.q, log.q, atol=1e-6)  # the text log rounds


def test_mcapcheck_catches_damage(mcapcheck, outputs, tmp_path):
    # negative control: the validator must notice a damaged chunk
    data = bytearray(next(iter(outputs)).read_bytes())
    data[len(data) // 3] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    proc = subprocess.run(
        [str(mcapcheck), str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 1 and "FAIL" in proc.stdout
