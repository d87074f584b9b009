"""Benchmark: ingest a one-hour Exc_handler log and read the session back.

Usage::

    .venv/bin/python benchmarks/bench_ingest.py [--rows N] [--keep]

Generates an Exc_handler text log (default 720 000 rows = one hour at 5 ms,
31 columns, about 200 MB) in a temporary directory and measures

a. the baseline: bare ``pandas.read_csv(path, sep=r"\\s+", comment="%",
   header=None)``;
b. the whole ingest: ``surfid.io.read_log`` (parse, convert, checks) plus
   ``surfid.io.session_file.write_session`` (forward kinematics for /tf, CDR,
   zstd chunks, index, fsync, rename); target <= 2.5 x the baseline. The
   session of the previous run is deleted before each write, outside the
   timing, so that every run writes a new file as ``surfid ingest`` does
   (replacing a 290 MB file costs the file system about 0.1 s more);
c. reading the session back into arrays: surfid's vectorised path versus
   per-message decoding of the same topics with rosbags and with mcap_ros2;
   target >= 5 x faster than rosbags.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

COLUMNS = (
    ["t"]
    + [f"qr{i}" for i in range(1, 7)]
    + [f"q{i}" for i in range(1, 7)]
    + [f"tau{i}" for i in range(1, 7)]
    + [f"qd{i}" for i in range(1, 7)]
    + ["fx", "fy", "fz", "mx", "my", "mz"]
)
TOPICS = ("/joint_states", "/wrench_raw", "/joint_reference")


def generate(path: Path, rows: int, seed: int = 0) -> None:
    """Write a realistic Exc_handler log: circles around the thesis start pose."""
    from surfid.robot import load_robot, motors_from_joints

    robot = load_robot("irb2000")
    rng = np.random.default_rng(seed)
    h = 0.005
    t = np.arange(rows) * h
    phase = 2 * np.pi * t / 80.0  # one circle per 80 s (thesis)
    q0 = np.radians([0.0, 0.0, 0.0, 90.0, 90.0, 0.0])
    amp = np.radians([6.0, 4.0, 3.0, 2.0, 5.0, 3.0])
    q_ref = q0 + amp * np.stack(
        [
            np.sin(phase),
            np.cos(phase) - 1,
            np.sin(2 * phase) / 2,
            np.sin(phase) / 3,
            np.cos(phase) - 1,
            np.sin(phase),
        ],
        axis=1,
    )
    tc = robot.dynamics.time_constants
    q = q_ref - (np.gradient(q_ref, h, axis=0) * tc)  # first-order lag
    q += rng.normal(scale=2e-6, size=q.shape)
    qd = np.gradient(q, h, axis=0)
    m_ref = motors_from_joints(robot, q_ref)
    m = motors_from_joints(robot, q)
    md = motors_from_joints(robot, qd)
    tau = rng.normal(scale=0.05, size=(rows, 6)) + 0.4 * np.sin(phase)[:, None]
    contact = (np.sin(phase * 7) > -0.3).astype(float)
    f = np.column_stack(
        [
            rng.normal(scale=0.25, size=rows),
            rng.normal(scale=0.25, size=rows),
            -4.0 * contact + rng.normal(scale=0.3, size=rows),
            rng.normal(scale=0.02, size=rows),
            rng.normal(scale=0.02, size=rows),
            rng.normal(scale=0.005, size=rows),
        ]
    )
    data = np.column_stack([t, m_ref, m, tau, md, f])
    header = (
        "% Exc_handler log\n% robot: irb2000\n% h: 0.005\n% started: "
        "2000-10-03T10:15:00\n"
        "% trajectory: circle150\n% columns: " + " ".join(COLUMNS) + "\n"
    )
    fmt = " ".join(["%.3f"] + ["%.6f"] * 24 + ["%.4f"] * 6)
    with open(path, "w", buffering=1 << 22) as fh:
        fh.write(header)
        step = 50_000
        for a in range(0, rows, step):
            block = data[a : a + step]
            fh.write("\n".join(fmt % tuple(r) for r in block.tolist()))
            fh.write("\n")


def say(*parts: object) -> None:
    """One line on stdout (flushed: the benchmark runs for minutes)."""
    sys.stdout.write(" ".join(map(str, parts)) + "\n")
    sys.stdout.flush()


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, out


def timed_cpu(fn, *args, **kwargs):
    """Wall time, CPU time of the process (all threads) and the result."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return time.perf_counter() - t0, time.process_time() - c0, out


def _values(topic: str, msg) -> tuple | list:
    """The compared values of one decoded message (either decoder's objects)."""
    if topic == "/wrench_raw":
        f, m = msg.wrench.force, msg.wrench.torque
        return (f.x, f.y, f.z, m.x, m.y, m.z)
    return msg.position


def read_rosbags(path: Path) -> dict[str, np.ndarray]:
    from rosbags.highlevel import AnyReader

    pos: dict[str, list] = {t: [] for t in TOPICS}
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in TOPICS]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            pos[conn.topic].append(_values(conn.topic, msg))
    return {k: np.array(v) for k, v in pos.items()}


def read_mcap_ros2(path: Path) -> dict[str, np.ndarray]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    pos: dict[str, list] = {t: [] for t in TOPICS}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=list(TOPICS)):
            pos[channel.topic].append(_values(channel.topic, msg))
    return {k: np.array(v) for k, v in pos.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--rows", type=int, default=720_000, help="rows of the log (720000 = 1 h)"
    )
    ap.add_argument("--keep", action="store_true", help="keep the temporary directory")
    ap.add_argument(
        "--skip-decoders",
        action="store_true",
        help="skip the (slow) rosbags and mcap_ros2 per-message decoders",
    )
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="runs of (a), (b) and the fast read; the best is reported (the machine "
        "may be shared)",
    )
    args = ap.parse_args(argv)

    import pandas as pd

    from surfid.io import read_log
    from surfid.io.session_file import read_session, write_session
    from surfid.robot import load_robot

    robot = load_robot("irb2000")
    tmp = Path(tempfile.mkdtemp(prefix="surfid-bench-"))
    try:
        log_path = tmp / "exc_1h.txt"
        out = tmp / "exc_1h.mcap"
        dt_gen, _ = timed(generate, log_path, args.rows)
        size = log_path.stat().st_size
        say(f"surfid benchmark, {os.cpu_count()} CPUs, best of {args.repeat} runs")
        say(
            f"generated {log_path.name}: {args.rows} rows x {len(COLUMNS)} columns, "
            f"{size / 1e6:.1f} MB in {dt_gen:.1f} s"
        )
        n = args.rows

        reps = max(1, args.repeat)
        # baseline and ingest interleaved, so that load from other processes on a
        # shared machine hits both alike; the best run of each is reported, and
        # every run's ratio. The CPU seconds show how much of the machine each
        # used: the ingest runs on two threads, so when other jobs take a core its
        # wall time tends to its CPU time while the one-threaded baseline keeps its
        # own.
        best_base = best_ingest = (math.inf,)
        ratios = []
        for _ in range(reps):
            dt, cpu, df = timed_cpu(
                pd.read_csv, log_path, sep=r"\s+", comment="%", header=None
            )
            best_base = min(best_base, (dt, cpu))
            if df.shape != (n, len(COLUMNS)):
                say(f"baseline read {df.shape}, expected {(n, len(COLUMNS))}")
                return 1
            del df
            out.unlink(missing_ok=True)
            t_read, c_read, logs = timed_cpu(read_log, log_path, robot)
            [log] = logs
            t_write, c_write, _ = timed_cpu(write_session, log, out, robot)
            ratios.append((t_read + t_write) / dt)
            run = (t_read + t_write, c_read + c_write, t_read, t_write)
            best_ingest = min(best_ingest, run)
        dt_base, cpu_base = best_base
        dt_ingest, cpu_ingest, dt_read, dt_write = best_ingest
        say(
            f"(a) pandas.read_csv baseline     {dt_base:7.2f} s  {n / dt_base:12,.0f} "
            f"rows/s  [CPU {cpu_base:.2f} s]"
        )
        ratio = dt_ingest / dt_base
        say(
            f"(b) ingest end to end            {dt_ingest:7.2f} s  "
            f"{n / dt_ingest:12,.0f} rows/s"
            f"  = {ratio:.2f} x baseline (target <= 2.5) "
            f"[read_log {dt_read:.2f} s + write_session {dt_write:.2f} s; "
            f"CPU {cpu_ingest:.2f} s = {cpu_ingest / cpu_base:.2f} x baseline's; "
            f"session {out.stat().st_size / 1e6:.1f} MB]"
        )
        say(
            "    ingest / baseline of each run  " + " ".join(f"{r:.2f}" for r in ratios)
        )

        n_msgs = n * len(TOPICS)
        dt_fast = math.inf
        for _ in range(reps):
            dt, (back, meta) = timed(read_session, out)
            dt_fast = min(dt_fast, dt)
        ok = np.array_equal(back.q, log.q) and np.array_equal(back.wrench, log.wrench)
        say(
            f"(c) read back, surfid fast path  {dt_fast:7.2f} s  "
            f"{n_msgs / dt_fast:12,.0f} msgs/s"
            f"  (fast_path={meta.fast_path}, identical={ok})"
        )
        if not args.skip_decoders:
            dt_rb, rb = timed(read_rosbags, out)
            same = np.array_equal(rb["/joint_states"], log.q)
            say(
                f"    rosbags per message          {dt_rb:7.2f} s  "
                f"{n_msgs / dt_rb:12,.0f} msgs/s"
                f"  -> surfid is {dt_rb / dt_fast:.1f} x faster (target >= 5; "
                f"identical={same})"
            )
            del rb
            dt_mr, mr = timed(read_mcap_ros2, out)
            same = np.array_equal(mr["/joint_states"], log.q)
            say(
                f"    mcap_ros2 per message        {dt_mr:7.2f} s  "
                f"{n_msgs / dt_mr:12,.0f} msgs/s"
                f"  -> surfid is {dt_mr / dt_fast:.1f} x faster (identical={same})"
            )
        return 0
    finally:
        if args.keep:
            say(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
