"""End-to-end wall time of ``surfid fit`` against a bare import of its libraries (issue 14, item 4).

    .venv/bin/python benchmarks/bench_fit_e2e.py [LOG] [--repeat R] [--keep DIR] [--importtime]

LOG defaults to the bundled ``sample_logs/thesis_cylinder.txt`` (the 80 s thesis circle
with a lift-off every 10 s: 112 s, 22 417 samples at 200 Hz); without it an 80 s thesis
circle session is simulated into a temporary folder first (not timed).

In one run it prints

- the median wall time of ``surfid fit LOG -o OUT`` as a subprocess (interpreter
  start-up and every import count), over R >= 5 repeats;
- the median wall time of a bare ``python -c "import numpy, scipy.optimize, pandas,
  click"``, the same number of repeats, interleaved with the fits (so that both see
  the same machine load);
- their ratio (target <= 2.0);
- the per-stage ``timing_s`` of the last run's ``report.json`` (in-process) against the
  stage targets: read + wrench + contact <= 0.15 s, fit <= 0.5 s, all outputs <= 0.6 s;
- the load average before and after, and the CPU count.

``--importtime`` also runs the fit once under ``python -X importtime`` and prints the
slowest imports by cumulative time. A benchmark, not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TARGET_RATIO = 2.0
BARE = "import numpy, scipy.optimize, pandas, click"
# stage targets [s] of issue 14, item 4; the keys of report.json's timing_s they sum
STAGES = (
    ("read + wrench + contact", ("read", "wrench", "filter", "segment", "geometry"), 0.15),
    ("fit", ("fit",), 0.5),
    ("outputs", ("meshes", "mcap", "cell", "html"), 0.6),
)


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


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH")
                                     else "")
    return env


def _timed(cmd: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=REPO)
    return time.perf_counter() - t0, proc


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def importtime(log: Path, out: Path, top: int = 15) -> list[tuple[float, float, str]]:
    """(cumulative ms, self ms, module) of the slowest imports of one ``surfid fit``."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "surfid", "fit", str(log),
                           "-o", str(out), "--no-progress"], capture_output=True, text=True,
                          env=_env(), cwd=REPO)
    rows = []
    for line in proc.stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if m:
            rows.append((int(m.group(2)) / 1e3, int(m.group(1)) / 1e3, m.group(4)))
    return sorted(rows, reverse=True)[:top]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=5, help="Repeats of each (at least 5).")
    ap.add_argument("--keep", type=Path, default=None, help="Keep the last output here.")
    ap.add_argument("--importtime", action="store_true",
                    help="Also list the slowest imports of one fit (python -X importtime).")
    args = ap.parse_args()
    repeat = max(5, args.repeat)

    work = Path(tempfile.mkdtemp(prefix="surfid-bench-"))
    try:
        log = args.log or _bundled()
        if log is None:
            t0 = time.perf_counter()
            log = _simulate(work)
            print(f"simulated {log.name} in {time.perf_counter() - t0:.1f} s (not timed)")
        print(f"input: {log} ({log.stat().st_size / 1e6:.1f} MB); {repeat} repeats, "
              f"interleaved with `python -c \"{BARE}\"`")
        load_before = _load()
        fits, bares, report = [], [], None
        for i in range(repeat):
            dt_bare, proc = _timed([sys.executable, "-c", BARE])
            if proc.returncode != 0:
                sys.exit(f"bare import failed:\n{proc.stderr}")
            bares.append(dt_bare)
            out = work / f"out{i}"
            dt_fit, proc = _timed([*_surfid(), "fit", str(log), "-o", str(out), "--no-progress"])
            if proc.returncode != 0:
                sys.exit(f"surfid fit failed:\n{proc.stderr}{proc.stdout}")
            fits.append(dt_fit)
            report = json.loads((out / "report.json").read_text(encoding="utf-8"))
            print(f"  {i + 1}: surfid fit {dt_fit:6.2f} s   bare import {dt_bare:5.2f} s   "
                  f"(load {os.getloadavg()[0]:.2f})")
        load_after = _load()
        assert report is not None
        fit_med, bare_med = statistics.median(fits), statistics.median(bares)
        ratio = fit_med / bare_med
        print(f"median surfid fit: {fit_med:.3f} s (min {min(fits):.3f}, max {max(fits):.3f})")
        print(f"median bare import: {bare_med:.3f} s (min {min(bares):.3f}, max {max(bares):.3f})")
        verdict = "OK" if ratio <= TARGET_RATIO else "above target"
        print(f"ratio fit / bare import: {ratio:.2f} (target <= {TARGET_RATIO:.1f}: {verdict})")
        timing = report.get("timing_s", {})
        print("last run, in-process stage times [s]: "
              + ", ".join(f"{k} {v:.3f}" for k, v in timing.items()))
        for label, keys, target in STAGES:
            got = sum(float(timing.get(k, 0.0)) for k in keys)
            print(f"  {label:<24} {got:6.3f} s  (target <= {target:.2f} s: "
                  f"{'OK' if got <= target else 'above'})")
        print(f"{report['contact']['n_samples']} samples, {report['contact']['n_points']} contact "
              f"points, {len(report['surfaces'])} surface(s)")
        print(f"load average (1, 5, 15 min) before: {load_before}; after: {load_after}; "
              f"{os.cpu_count()} CPUs (wall times grow with the load)")
        if args.importtime:
            print("slowest imports of one `surfid fit` (python -X importtime), cumulative:")
            for cum, own, name in importtime(log, work / "out_importtime"):
                print(f"  {cum:8.1f} ms  (self {own:6.1f} ms)  {name}")
        if args.keep is not None:
            if args.keep.exists():
                shutil.rmtree(args.keep)
            shutil.copytree(work / f"out{repeat - 1}", args.keep)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
