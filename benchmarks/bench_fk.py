"""FK throughput on one hour of 200 Hz samples (720 000 poses).

    .venv/bin/python benchmarks/bench_fk.py [--samples N] [--repeat R]

Compares, in the same run on the same joints:
- surfid's ``forward_kinematics`` (column-wise DH chain, no 4x4 products),
- the naive baseline: the six per-link 4x4 DH matrices built for all samples
  and multiplied with batched ``@`` (``T01 @ T12 @ ... @ T56``),
- a per-sample Python loop of 4x4 products (on a subset; rate extrapolated).
Prints seconds, poses/s and the ratios (target: >= 5x the naive baseline).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from surfid.robot import dh_transforms, forward_kinematics, load_robot


def naive_batched(robot, q):
    th = robot.dh.thetas(q)
    links = dh_transforms(robot.dh.a, robot.dh.alpha, robot.dh.d, th)
    t = links[:, 0]
    for i in range(1, 6):
        t = t @ links[:, i]
    return t


def naive_loop(robot, q):
    out = np.empty((len(q), 4, 4))
    a, al, d = robot.dh.a, robot.dh.alpha, robot.dh.d
    for k, qk in enumerate(robot.dh.thetas(q)):
        t = np.eye(4)
        for i in range(6):
            ct, st, ca, sa = math.cos(qk[i]), math.sin(qk[i]), math.cos(al[i]), math.sin(al[i])
            t = t @ np.array([[ct, -st * ca, st * sa, a[i] * ct],
                              [st, ct * ca, -ct * sa, a[i] * st],
                              [0, sa, ca, d[i]], [0, 0, 0, 1.0]])
        out[k] = t
    return out


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return min(times), res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=720_000)
    ap.add_argument("--loop-samples", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    robot = load_robot("irb2000")
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.5, 1.5, (args.samples, 6))

    t_fast, fast = best_of(lambda: forward_kinematics(robot, q), args.repeat)
    t_sensor, _ = best_of(lambda: forward_kinematics(robot, q, "sensor"), args.repeat)
    t_naive, naive = best_of(lambda: naive_batched(robot, q), args.repeat)
    qs = q[: args.loop_samples]
    t_loop, loop = best_of(lambda: naive_loop(robot, qs), 1)
    err = max(np.abs(fast - naive).max(), np.abs(fast[: len(qs)] - loop).max())
    t_loop_full = t_loop * args.samples / len(qs)

    n = args.samples
    print(f"FK benchmark: {n} samples (flange frame), best of {args.repeat}")
    print(f"  surfid forward_kinematics : {t_fast:8.3f} s  {n / t_fast / 1e6:7.2f} M poses/s")
    print(f"  surfid, sensor frame S    : {t_sensor:8.3f} s  {n / t_sensor / 1e6:7.2f} M poses/s")
    print(f"  naive batched 4x4 chain   : {t_naive:8.3f} s  {n / t_naive / 1e6:7.2f} M poses/s")
    print(f"  naive per-sample loop     : {t_loop_full:8.3f} s  "
          f"{n / t_loop_full / 1e6:7.3f} M poses/s"
          f"  (extrapolated from {len(qs)})")
    print(f"  speed-up vs naive batched : {t_naive / t_fast:6.1f}x  (target >= 5x)")
    print(f"  speed-up vs per-sample    : {t_loop_full / t_fast:6.0f}x")
    print(f"  max |difference|          : {err:.2e}")


if __name__ == "__main__":
    main()
