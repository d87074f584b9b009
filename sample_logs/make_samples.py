"""Regenerate the sample logs in this folder (deterministic: same bytes every run).

    .venv/bin/python sample_logs/make_samples.py [--out DIR]

Each log is simulated with ``surfid.sim`` (fixed seeds), written with the lab
writers of ``surfid.io`` and accompanied by ``<log>.truth.json``. What each file
is, and why it is as long as it is, is in ``README.md`` next to this script.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from surfid.io import write_log
from surfid.robot import load_robot
from surfid.sim import (
    default_trajectory,
    load_scene,
    raster_trajectory,
    simulate_payload_sweep,
    simulate_probing,
)


def _slim(log):
    """Keep t, q and the wrench (the Exc_handler's qr, tau and qd columns dropped)."""
    return dataclasses.replace(log, q_ref=None, qd=None, tau=None)


def _write(out: Path, name: str, result, robot, *, fmt: str, slim: bool, every: int) -> None:
    path = out / name
    log = _slim(result.log) if slim else result.log
    kwargs = {"force_t": result.force_t, "force_raw": result.force_wrench} if fmt == "plog" else {}
    write_log(log, path, robot, format=fmt, **kwargs)
    result.write_truth(out / f"{name}.truth.json", every=every)
    tr = result.truth
    fz = tr.contact_wrench[tr.in_contact, 2]
    stats = f", true Fz {fz.mean():.2f} +- {fz.std():.2f} N" if fz.size else ""
    print(f"{name}: {log.n} samples, {log.duration:.1f} s, "
          f"{path.stat().st_size / 1e6:.2f} MB{stats}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("irb2000")

    # 1. the thesis cylinder and circle (r = 150 mm, 80 s per turn), touch and go: a
    #    guarded approach, then a lift-off into free air every 10 s of circle
    cyl = load_scene("cylinder", robot)
    res = simulate_probing(robot, cyl, default_trajectory(robot, "cylinder"), rng=1)
    _write(out, "thesis_cylinder.txt", res, robot, fmt="exc", slim=True, every=10)

    # 2. the thesis plane (simplan.m), 45 degrees to the tool, 200 mm away: a guarded
    #    approach, the 45 degree reorientation, two vertical raster lines (the default
    #    raster has three lines twice as long)
    plane = load_scene("plane", robot)
    traj = raster_trajectory(robot, start_offset=(0.0, 0.0, -0.025), line_direction=(0, 0, 1),
                             step_direction=(1, 0, 0), line_length=0.05, n_lines=2,
                             spacing=0.04, speed=0.01, lift=0.03, settle=3.0)
    res = simulate_probing(robot, plane, traj, rng=2)
    _write(out, "thesis_plane.mat", res, robot, fmt="mat", slim=True, every=5)

    # 3. the sphere: three vertical lines 150 mm apart, every Exc_handler column
    sph = load_scene("sphere", robot)
    res = simulate_probing(robot, sph, default_trajectory(robot, "sphere"), rng=3)
    _write(out, "sphere.txt", res, robot, fmt="exc", slim=False, every=4)

    # 4. the multi scene: across the groove's two faces, across the post, down the post
    multi = load_scene("multi", robot)
    res = simulate_probing(robot, multi, default_trajectory(robot, "multi"), rng=4)
    _write(out, "multi.txt", res, robot, fmt="exc", slim=True, every=10)

    # 5. the payload sweep of thesis 3.4 (q5 -90..+90 deg by 10 deg), for calibrate payload
    res = simulate_payload_sweep(robot, dwell=1.2, move_time=0.5, rng=5)
    _write(out, "q5_sweep.txt", res, robot, fmt="exc", slim=True, every=1)

    # 6. a Palsjo log with the 1 kHz force signal: touch the thesis plane and reorient
    #    by 45 degrees (thesis 6.1), starting 180 mm further along the tool than the
    #    thesis start pose, so the board is 20 mm away; then two short lines (a single
    #    touch fixes the plane only through the normals)
    start = np.radians([0.0, 0.0, 0.0, 90.0, 90.0, 0.0])
    near = _closer_start(robot, start, 0.18)
    traj = raster_trajectory(robot, q_start=near, start_offset=(0.0, 0.0, 0.0),
                             line_direction=(0, 0, 1), step_direction=(1, 0, 0),
                             line_length=0.03, n_lines=2, spacing=0.03, speed=0.01,
                             lift=0.03, settle=1.5, transfer_speed=0.03)
    res = simulate_probing(robot, plane, traj, rng=6)
    _write(out, "plane_touch.plog", res, robot, fmt="plog", slim=True, every=5)


def _closer_start(robot, q, distance):
    """Joints with the TCP ``distance`` [m] further along the tool axis than at ``q``."""
    from surfid.robot import forward_kinematics, solve_ik

    t = forward_kinematics(robot, q, "tcp")
    t[:3, 3] += distance * t[:3, 2]
    return solve_ik(robot, t, "tcp", seed=q)


if __name__ == "__main__":
    main()
