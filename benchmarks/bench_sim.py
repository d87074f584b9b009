"""Simulator speed: the thesis' 80 s cylinder session (16 000 controller steps).

    .venv/bin/python benchmarks/bench_sim.py [--scene cylinder] [--speed 1] [--repeat 3]

Runs the thesis cylinder circle (search, contact, 80 s circle at 5 ms with the
physics and the sensor at 1 kHz) and prints the best wall time of the repeats
and its ratio to real time (target: the 80 s session in under 10 s).
"""

from __future__ import annotations

import argparse
import time

from surfid.robot import load_robot
from surfid.sim import load_scene, simulate_probing
from surfid.sim.trajectory import default_trajectory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="cylinder")
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    robot = load_robot("irb2000")
    scene = load_scene(args.scene, robot)
    traj = default_trajectory(robot, scene.name, speed=args.speed)
    best = cpu = float("inf")
    for _ in range(max(1, args.repeat)):
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate_probing(robot, scene, traj, rng=0)
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    sim = res.log.duration
    steps = res.log.n
    ok = "OK" if best < 10.0 * sim / 80.0 else "SLOW"
    print(f"scene {args.scene}, trajectory {traj.name} x{args.speed:g}: "
          f"{sim:.1f} s simulated ({steps} controller steps, {res.force_t.size} sensor samples)")
    print(f"wall time {best:.2f} s (best of {args.repeat}; CPU {cpu:.2f} s), "
          f"{sim / best:.1f}x real time, {best / steps * 1e6:.0f} us per controller step "
          f"[{ok}: target < 10 s per 80 s]")


if __name__ == "__main__":
    main()
