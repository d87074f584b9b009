"""Benchmark: ``surfid ingest`` of a one-hour Exc_handler log, and reading it back.

Usage::

    .venv/bin/python benchmarks/bench_ingest.py [--rows N] [--repeat R] [--keep]

Generates an Exc_handler text log (default 720 000 rows = one hour at 5 ms,
31 columns, about 200 MB) in a temporary directory and measures, in one run,
interleaved so that load from other processes hits them alike:

a. the baseline: bare ``pandas.read_csv(path, sep=r"\\s+", comment="%",
   header=None)``;
b. ``surfid ingest LOG -o OUT.mcap`` end to end, in this process (the click
   command: parse, checks, contact wrench, session chunks made while parsing
   (:mod:`surfid.io.session_stream`), metadata, fsync, rename); target
   <= 1.5 x the baseline;
b'. the same without streaming (read, then write the session: what ``surfid
   ingest`` did before), for comparison; the two sessions must be identical;
c. reading the session back into arrays: surfid's vectorised path versus
   per-message decoding of the same topics with rosbags and with mcap_ros2;
   target >= 5 x faster than rosbags.

Printed: each run's times and ratios, the median ratio, the CPU seconds of
each step (on a busy machine the wall time of a step using two cores tends to
its CPU time) and the load average before and after. No timed assertions:
the numbers are for reading, the machine may be shared.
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


def ingest_cli(log_path: Path, out: Path) -> None:
    """``surfid ingest LOG -o OUT --overwrite -q``, in this process."""
    import contextlib
    import io

    from surfid.cli import main as cli

    with contextlib.redirect_stdout(io.StringIO()):  # its one summary line
        cli.main(["ingest", str(log_path), "-o", str(out), "--overwrite", "-q"],
                 standalone_mode=False)


def ingest_plain(log_path: Path, out: Path, robot) -> None:
    """Read, then write the session (no streaming): the ingest before streaming."""
    from surfid.cli.ingest import contact_topic
    from surfid.io import read_log
    from surfid.io.base import ReadOptions
    from surfid.io.session_file import write_session

    [log] = read_log(log_path, robot, options=ReadOptions())
    write_session(log, out, robot, options=ReadOptions(),
                  extra_topics=contact_topic(log, robot))


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"{one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} CPUs"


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
        help="runs of (a), (b) and (b'); each run's ratios and the medians are "
        "reported (the machine may be shared)",
    )
    args = ap.parse_args(argv)

    import pandas as pd

    from surfid.io import read_log
    from surfid.io.session_file import read_session
    from surfid.robot import load_robot

    robot = load_robot("irb2000")
    tmp = Path(tempfile.mkdtemp(prefix="surfid-bench-"))
    try:
        log_path = tmp / "exc_1h.txt"
        out = tmp / "exc_1h.mcap"
        plain = tmp / "exc_1h_plain.mcap"
        dt_gen, _ = timed(generate, log_path, args.rows)
        size = log_path.stat().st_size
        n = args.rows
        say(f"surfid ingest benchmark, {args.repeat} interleaved runs; load {load()}")
        say(
            f"generated {log_path.name}: {n} rows x {len(COLUMNS)} columns, "
            f"{size / 1e6:.1f} MB in {dt_gen:.1f} s"
        )
        ingest_cli(log_path, out)  # warm-up: imports, page cache
        rows = []
        for k in range(max(1, args.repeat)):
            dt_b, cpu_b, df = timed_cpu(
                pd.read_csv, log_path, sep=r"\s+", comment="%", header=None
            )
            if df.shape != (n, len(COLUMNS)):
                say(f"baseline read {df.shape}, expected {(n, len(COLUMNS))}")
                return 1
            del df
            out.unlink(missing_ok=True)  # a new file, as surfid ingest writes
            dt_i, cpu_i, _ = timed_cpu(ingest_cli, log_path, out)
            plain.unlink(missing_ok=True)
            dt_p, cpu_p, _ = timed_cpu(ingest_plain, log_path, plain, robot)
            rows.append((dt_b, cpu_b, dt_i, cpu_i, dt_p, cpu_p))
            say(
                f"  run {k + 1}: (a) read_csv {dt_b:6.2f} s [CPU {cpu_b:5.2f}]  "
                f"(b) surfid ingest {dt_i:6.2f} s [CPU {cpu_i:5.2f}] = {dt_i / dt_b:.2f} x  "
                f"(b') without streaming {dt_p:6.2f} s [CPU {cpu_p:5.2f}] = "
                f"{dt_p / dt_b:.2f} x   load {os.getloadavg()[0]:.2f}"
            )
        med = np.median(np.array(rows), axis=0)
        r_i = float(np.median([r[2] / r[0] for r in rows]))
        r_p = float(np.median([r[4] / r[0] for r in rows]))
        say(
            f"(a) pandas.read_csv baseline     {med[0]:7.2f} s  {n / med[0]:12,.0f} rows/s"
            f"  [CPU {med[1]:.2f} s]  (medians of the runs)"
        )
        say(
            f"(b) surfid ingest (streaming)    {med[2]:7.2f} s  {n / med[2]:12,.0f} rows/s"
            f"  = {r_i:.2f} x baseline (median of the runs' ratios; target <= 1.5)"
            f"  [CPU {med[3]:.2f} s; session {out.stat().st_size / 1e6:.1f} MB]"
        )
        same = out.read_bytes() == plain.read_bytes()
        say(
            f"(b') read, then write            {med[4]:7.2f} s  {n / med[4]:12,.0f} rows/s"
            f"  = {r_p:.2f} x baseline  [CPU {med[5]:.2f} s]  identical session: {same}"
        )
        say(f"    load after {load()}")
        [log] = read_log(log_path, robot)

        n_msgs = n * len(TOPICS)
        dt_fast = math.inf
        for _ in range(max(1, args.repeat)):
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
