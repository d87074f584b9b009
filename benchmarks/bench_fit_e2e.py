"""End-to-end wall time of ``surfid fit`` on a bundled session, imports included.

    .venv/bin/python benchmarks/bench_fit_e2e.py [LOG] [--repeat R] [--keep DIR]

LOG defaults to the bundled ``sample_logs/thesis_cylinder.*`` if present (the 80 s
thesis circle with a lift-off every 10 s: 112 s, 22 417 samples at 200 Hz);
otherwise an 80 s thesis circle session is simulated into a temporary folder first
(not timed). Each repetition runs ``surfid fit LOG -o OUT`` as a
subprocess (so interpreter start-up and every import count) and prints the wall
time; the per-step times come from the report's ``timing_s``. Target: < 5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 5.0


def _bundled() -> Path | None:
    folder = REPO / "sample_logs"
    for pattern in ("thesis_cylinder*.txt", "thesis_cylinder*.mat", "thesis_cylinder*.plog",
                    "thesis_cylinder*.mcap", "*cylinder*.txt"):
        hits = sorted(p for p in folder.glob(pattern) if not p.name.endswith(".truth.json"))
        if hits:
            return hits[0]
    return None


def _simulate(folder: Path) -> Path:
    from surfid.io import write_log
    from surfid.robot import load_robot
    from surfid.sim import circle_trajectory, load_scene, simulate_probing

    robot = load_robot("irb2000")
    res = simulate_probing(robot, load_scene("cylinder", robot), circle_trajectory(robot),
                           rng=0, duration=80.0)
    path = folder / "thesis_cylinder.txt"
    write_log(res.log, path, robot, format="exc")
    res.write_truth(folder / "thesis_cylinder.truth.json")
    return path


def _surfid() -> list[str]:
    exe = Path(sys.executable).with_name("surfid")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "surfid"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, default=None, help="Keep the last output here.")
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="surfid-bench-"))
    try:
        log = args.log or _bundled()
        if log is None:
            t0 = time.perf_counter()
            log = _simulate(work)
            print(f"simulated {log.name} in {time.perf_counter() - t0:.1f} s (not timed)")
        print(f"input: {log} ({log.stat().st_size / 1e6:.1f} MB)")
        times = []
        report = None
        for i in range(args.repeat):
            out = work / f"out{i}"
            ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            proc = subprocess.run([*_surfid(), "fit", str(log), "-o", str(out), "--no-progress"],
                                  capture_output=True, text=True)
            dt = time.perf_counter() - t0
            if proc.returncode != 0:
                sys.exit(f"surfid fit failed:\n{proc.stderr}{proc.stdout}")
            ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
            times.append(dt)
            report = json.loads((out / "report.json").read_text(encoding="utf-8"))
            print(f"run {i + 1}: {dt:.2f} s wall, {cpu:.2f} s CPU (subprocess, imports included)")
        assert report is not None
        steps = ", ".join(f"{k} {v:.2f}" for k, v in report["timing_s"].items())
        print(f"last run, in-process step times [s]: {steps}")
        print(f"{report['contact']['n_samples']} samples, {report['contact']['n_points']} contact "
              f"points, {len(report['surfaces'])} surface(s)")
        load = os.getloadavg()[0]
        print(f"load average {load:.1f} on {os.cpu_count()} CPUs (wall times grow with it)")
        best = min(times)
        verdict = "OK" if best < TARGET_S else "SLOWER THAN TARGET"
        print(f"best {best:.2f} s, median {sorted(times)[len(times) // 2]:.2f} s "
              f"(target < {TARGET_S:.0f} s): {verdict}")
        if args.keep is not None:
            if args.keep.exists():
                shutil.rmtree(args.keep)
            shutil.copytree(work / f"out{args.repeat - 1}", args.keep)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
