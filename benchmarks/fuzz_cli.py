"""Long fuzz runs of the ``surfid`` command line (issue 13, "make it last").

Usage::

    .venv/bin/python benchmarks/fuzz_cli.py [--n 10000] [--seed 0] [--jobs 2]
        [--timeout 6] [--mix info=36,ingest=32,calibrate=21.5,fit=10,batch=0.5]
        [--failures FILE] [--replay FILE] [--issue-cases]

Each input is a seed log of one format (``tests/fuzz/seeds.py``: Exc_handler
text, MAT-file, Palsjo, surfid session, ROS 2 bag, rosbag2 folder) with one
seeded mutation (``tests/fuzz/mutators.py``: truncations, byte flips, line
and column edits, special numbers and stamps, encodings, huge lines, bad MAT
variables and Palsjo headers, broken MCAP, frozen sensors, FIFOs and output
paths that are, contain or lie below an input), run through one command
(``info``, ``ingest``, ``fit``, ``calibrate payload`` or ``batch``) in a
worker process and checked against the contract (``tests/fuzz/contract.py``).
Case ``i`` of a run is drawn from ``numpy.random.default_rng([seed, i])``, so
a run is reproducible and any case can be replayed alone.

A worker runs its case in-process (click's ``CliRunner``) under alarms at
the case's time bounds (``tests/fuzz/contract.py``: CPU time, ``--timeout``
seconds for ``calibrate`` on a tiny input, 0.4x for ``info`` and ``ingest``,
3x for ``fit``, 6x for ``batch``, plus 10 s per MB of input; wall-clock time
10x that, 3x for ``batch``; 4 s without any CPU use, but for ``batch``); a
worker that does not answer 15 s after the wall-clock bound (blocked in
native code) is killed with its process group and the case counts as a hang.

Prints the command mix, a summary table per command and per mutation class
(runs, ok, clean errors, tracebacks, hangs, modified inputs, partial outputs,
unclear messages, bad outputs, silent garbage), the distinct failures with a
smallest reproduction each, and the speed; writes every failing case to
``--failures`` (JSON) for ``--replay``. Exit status 0 if no case broke the
contract, 1 otherwise.

The default mix keeps 10 000 inputs within about 25 minutes on 2 cores: most
runs go through the fast commands (a few hundredths of a second each),
``fit`` (0.7-5 s when it finds a surface, the report included) gets 10 % and
``batch`` (a Dask cluster per run, 6-13 s) 0.5 %. Measured on the code of
the day issue 13 was filed, on the 2-core machine shared with other jobs (load
8-12): 2.8 inputs/s with 2 workers, a fifth of the time spent in the hangs
the issue lists.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from multiprocessing.connection import wait
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

DEFAULT_MIX = "info=36,ingest=32,calibrate=21.5,fit=10,batch=0.5"
COLUMNS = (
    ("runs", None),
    ("ok", ("ok",)),
    ("clean err", ("clean_error", "no_surface")),
    ("traceback", ("traceback",)),
    ("hang", ("hang",)),
    ("modified", ("modified_input",)),
    ("partial", ("partial_output",)),
    ("unclear", ("unclear_message",)),
    ("bad out", ("bad_output",)),
    ("garbage", ("garbage",)),
)
HARD_MARGIN = 15.0
RESTART_EVERY = 400


def parse_mix(text: str) -> dict[str, float]:
    mix = {}
    for part in text.split(","):
        name, _, w = part.partition("=")
        mix[name.strip()] = float(w)
    total = sum(mix.values())
    return {k: v / total for k, v in mix.items() if v > 0}


def make_case(seed: int, i: int, mix: dict[str, float]):
    """Case ``i`` of the run with master seed ``seed`` (deterministic)."""
    import numpy as np

    from tests.fuzz.contract import OPTIONS, SEEDS_FOR, Case, mutations_for

    rng = np.random.default_rng([seed, i])
    names = sorted(mix)
    command = names[int(rng.choice(len(names), p=[mix[n] for n in names]))]
    seed_name = SEEDS_FOR[command][int(rng.integers(len(SEEDS_FOR[command])))]
    muts = mutations_for(seed_name, command)
    mutation = muts[int(rng.integers(len(muts)))]
    opts = OPTIONS[command][int(rng.integers(len(OPTIONS[command])))]
    deep = command in ("ingest", "fit") and bool(rng.random() < 0.3)
    return Case(
        command=command,
        seed=seed_name,
        mutation=mutation,
        rng=int(rng.integers(2**32)),
        options=opts,
        deep_out=deep,
    )


# ---------------------------------------------------------------------------
# workers


def _worker(conn, scale: float) -> None:
    os.setpgrp()  # own process group: a hung batch is killed with its Dask processes
    os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
    from tests.fuzz.contract import Case, run_case
    from tests.fuzz.seeds import seeds

    seeds()
    # warm up (imports of the report libraries), so that the first case is timed fairly
    run_case(
        Case(command="fit", seed="exc", mutation="none"),
        Path(tempfile.mkdtemp(prefix="surfid-fuzz-warm-")) / "c",
        scale=10 * scale,
    )
    conn.send(("ready", os.getpid()))
    while True:
        msg = conn.recv()
        if msg is None:
            return
        index, case_dict, root = msg
        case = Case.from_dict(case_dict)
        try:
            outcome = run_case(case, Path(root), scale=scale).to_dict()
        except BaseException as err:  # a harness failure: report it, do not die
            outcome = {
                "status": "harness_error",
                "problems": [repr(err)[:500]],
                "exit_code": None,
                "message": "",
                "seconds": 0.0,
                "size": 0,
                "warnings": [],
            }
        conn.send(("done", index, outcome))


class Slot:
    """One worker process and the case it is running."""

    def __init__(self, ctx, scale: float) -> None:
        self.ctx, self.scale = ctx, scale
        self.start()

    def start(self) -> None:
        self.conn, child = self.ctx.Pipe()
        self.proc = self.ctx.Process(
            target=_worker, args=(child, self.scale), daemon=False
        )
        self.proc.start()
        child.close()
        _, self.pid = self.conn.recv()
        self.job = None  # (index, case, root, deadline)
        self.count = 0

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.pid, signal.SIGKILL)
        self.proc.join(5)
        self.conn.close()

    def stop(self) -> None:
        with contextlib.suppress(OSError, BrokenPipeError):
            self.conn.send(None)
        self.proc.join(10)
        if self.proc.is_alive():
            self.kill()


def _force_remove(root: Path) -> None:
    """Remove a case folder a killed worker left (immutable folders, FIFOs included)."""
    if not root.exists():
        return
    from tests.fuzz.contract import release_fifos

    fifos, dirs = [], [root]
    for dirpath, dirnames, filenames in os.walk(root):
        dirs += [Path(dirpath) / d for d in dirnames]
        for f in filenames:
            p = Path(dirpath) / f
            with contextlib.suppress(OSError):
                if p.is_fifo():
                    fifos.append(p)
    release_fifos(fifos)
    for d in dirs:
        if os.geteuid() == 0 and shutil.which("chattr"):
            subprocess.run(["chattr", "-i", str(d)], capture_output=True, check=False)
        with contextlib.suppress(OSError):
            d.chmod(0o755)
    shutil.rmtree(root, ignore_errors=True)


def run_all(cases, *, jobs: int, scale: float, tmp: Path, progress: bool = True):
    """Run ``cases`` on ``jobs`` workers; yields (index, case, outcome dict)."""
    from tests.fuzz.contract import wall_seconds
    from tests.fuzz.seeds import seeds

    sizes = {name: s.size for name, s in seeds().items()}
    ctx = mp.get_context("spawn")
    slots = [Slot(ctx, scale) for _ in range(max(1, jobs))]
    queue = list(enumerate(cases))[::-1]
    done = 0
    t0 = time.perf_counter()
    try:
        while queue or any(s.job for s in slots):
            for s in slots:
                if s.job is None and queue:
                    if s.count >= RESTART_EVERY:
                        s.stop()
                        s.start()
                    index, case = queue.pop()
                    root = tmp / f"case{index}"
                    size = sizes[case.seed] + (
                        10_000_000 if case.mutation == "huge_line" else 0
                    )
                    deadline = (
                        time.monotonic()
                        + wall_seconds(case.command, size, scale)
                        + HARD_MARGIN
                    )
                    s.conn.send((index, case.to_dict(), str(root)))
                    s.job = (index, case, root, deadline)
                    s.count += 1
            busy = [s for s in slots if s.job]
            timeout = max(0.0, min(s.job[3] for s in busy) - time.monotonic())
            ready = wait([s.conn for s in busy], timeout=min(timeout, 5.0))
            for s in busy:
                index, case, root, deadline = s.job
                if s.conn in ready:
                    try:
                        _, _, outcome = s.conn.recv()
                    except (EOFError, OSError):
                        outcome = {
                            "status": "hang",
                            "problems": ["worker died"],
                            "exit_code": None,
                            "message": "",
                            "seconds": 0.0,
                            "size": 0,
                            "warnings": [],
                        }
                        s.kill()
                        _force_remove(root)
                        s.start()
                    s.job = None
                elif time.monotonic() > deadline:
                    s.kill()
                    _force_remove(root)
                    outcome = {
                        "status": "hang",
                        "problems": [
                            "hang: killed: no answer (blocked in native code?)"
                        ],
                        "exit_code": None,
                        "message": "",
                        "seconds": 0.0,
                        "size": 0,
                        "warnings": [],
                    }
                    s.job = None
                    s.start()
                else:
                    continue
                done += 1
                if progress and (done % 100 == 0 or done == len(cases)):
                    rate = done / (time.perf_counter() - t0)
                    print(
                        f"  {done}/{len(cases)} cases, {rate:.1f}/s",
                        file=sys.stderr,
                        flush=True,
                    )
                yield index, case, outcome
    finally:
        for s in slots:
            if s.job:
                s.kill()
                _force_remove(s.job[2])
            else:
                s.stop()


# ---------------------------------------------------------------------------
# reporting


def _table(title: str, rows: dict[str, Counter]) -> str:
    head = [title] + [c for c, _ in COLUMNS]
    lines = [head]
    total = Counter()
    for key in sorted(rows):
        c = rows[key]
        total.update(c)
        lines.append(
            [key]
            + [
                str(sum(c.values()) if st is None else sum(c[s] for s in st))
                for _, st in COLUMNS
            ]
        )
    lines.append(
        ["total"]
        + [
            str(sum(total.values()) if st is None else sum(total[s] for s in st))
            for _, st in COLUMNS
        ]
    )
    widths = [max(len(r[k]) for r in lines) for k in range(len(head))]
    out = []
    for n, r in enumerate(lines):
        out.append(
            "  ".join(
                x.ljust(w) if k == 0 else x.rjust(w)
                for k, (x, w) in enumerate(zip(r, widths, strict=True))
            )
        )
        if n == 0 or n == len(lines) - 2:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


def signature(outcome: dict) -> str:
    """What a failure is, without paths and numbers (to group equal failures)."""
    mine = [p for p in outcome["problems"] if p.startswith(outcome["status"])]
    text = (mine or outcome["problems"] or [outcome["status"]])[0]
    text = re.sub(r"/[^\s'\":]*", "PATH", text)
    text = re.sub(r"(?<![A-Za-z_])[-+]?\d[\d.e+\-]*", "N", text)
    return text[:220]


def report(results, mix, wall: float, n: int, jobs: int) -> str:
    from tests.fuzz.contract import VIOLATIONS
    from tests.fuzz.mutators import ALL

    by_cmd: dict[str, Counter] = defaultdict(Counter)
    by_cls: dict[str, Counter] = defaultdict(Counter)
    by_mut: dict[str, Counter] = defaultdict(Counter)
    seconds: dict[str, list[float]] = defaultdict(list)
    cpu: dict[str, float] = defaultdict(float)
    groups: dict[tuple[str, str], list] = defaultdict(list)
    warned = Counter()
    warned_by: dict[str, object] = {}  # one case per warning, to replay
    for _, case, o in results:
        by_cmd[case.command][o["status"]] += 1
        by_cls[ALL[case.mutation].cls][o["status"]] += 1
        by_mut[case.mutation][o["status"]] += 1
        seconds[case.command].append(o["seconds"])
        cpu[case.command] += o.get("cpu", 0.0)
        for w in o.get("warnings", []):
            key = re.sub(r"\(.*", "", w)[:100]
            warned[key] += 1
            warned_by.setdefault(key, case)
        if o["status"] in VIOLATIONS or o["status"] == "harness_error":
            groups[(o["status"], case.command, signature(o))].append((case, o))
    out = [
        "command mix: " + ", ".join(f"{k} {v:.0%}" for k, v in sorted(mix.items())),
        "",
    ]
    out += [_table("command", by_cmd), "", _table("mutation class", by_cls), ""]
    bad_muts = {k: v for k, v in by_mut.items() if any(v[s] for s in VIOLATIONS)}
    if bad_muts:
        out += [_table("mutation (with failures)", bad_muts), ""]
    out.append(
        f"{n} inputs in {wall:.0f} s with {jobs} worker(s): {n / wall:.2f} inputs/s"
    )
    for cmd in sorted(seconds):
        s = sorted(seconds[cmd])
        out.append(
            f"  {cmd:<10} {len(s):5d} runs, median {s[len(s) // 2]:.3f} s, "
            f"max {s[-1]:.2f} s, total {sum(s):.0f} s (CPU {cpu[cmd]:.0f} s)"
        )
    if warned:
        out += ["", "Python warnings let through to the user (runs):"]
        out += [f"  {c:5d}  {w}\n         e.g. {warned_by[w]}" for w, c in warned.most_common(8)]
    out += ["", f"distinct failures: {len(groups)}"]
    for (status, cmd, sig), items in sorted(
        groups.items(), key=lambda kv: (kv[0][0], -len(kv[1]))
    ):
        case, o = min(items, key=lambda co: (co[1]["size"], len(str(co[0]))))
        out.append(f"- [{status}] x{len(items)} {cmd}: {sig}")
        out.append(f"    e.g. {case}  (exit {o['exit_code']})")
    return "\n".join(out)


def _issue_cases():
    from tests.fuzz.test_fuzz_cli import ISSUE, MUST_REFUSE, MUST_SUCCEED

    return ISSUE, MUST_SUCCEED, MUST_REFUSE


def _expected(case, status, must, refuse) -> bool:
    if case in must:
        return status == "ok"
    if case in refuse:
        return status == "clean_error"
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--n", type=int, default=10_000, help="inputs (default 10000)")
    ap.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument(
        "--timeout",
        type=float,
        default=6.0,
        help="CPU-time bound [s] of calibrate on a tiny input (info and "
        "ingest 0.4x, fit 3x, batch 6x), plus 10 s/MB; wall-clock "
        "10x (batch 3x) (default 6)",
    )
    ap.add_argument(
        "--mix", default=DEFAULT_MIX, help=f"command weights ({DEFAULT_MIX})"
    )
    ap.add_argument(
        "--failures",
        type=Path,
        default=None,
        help="JSON file for the failing cases (default "
        "fuzz-failures-SEED.json in the current folder)",
    )
    ap.add_argument(
        "--replay",
        type=Path,
        default=None,
        help="rerun the cases of a failures file instead of drawing new ones",
    )
    ap.add_argument(
        "--issue-cases",
        action="store_true",
        help="run the cases listed in issue 13 (tests/fuzz) and list each",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)
    from tests.fuzz.contract import VIOLATIONS, Case
    from tests.fuzz.seeds import seeds

    mix = parse_mix(args.mix)
    scale = args.timeout / 10.0
    names: dict[int, str] = {}
    if args.issue_cases:
        issue, must, refuse = _issue_cases()
        cases = list(issue.values())
        names = dict(enumerate(issue))
        mix = {c: sum(x.command == c for x in cases) / len(cases) for c in mix}
    elif args.replay:
        doc = json.loads(args.replay.read_text(encoding="utf-8"))
        cases = [Case.from_dict(f["case"]) for f in doc["failures"]]
        scale = doc.get("timeout", args.timeout) / 10.0
    else:
        cases = [make_case(args.seed, i, mix) for i in range(args.n)]
    seeds()
    print(
        "command mix: "
        + ", ".join(f"{k} {v:.0%}" for k, v in sorted(mix.items()))
        + f"; {len(cases)} inputs, {args.jobs} worker(s), seed {args.seed}",
        flush=True,
    )
    tmp = Path(tempfile.mkdtemp(prefix="surfid-fuzz-cli-"))
    results = []
    t0 = time.perf_counter()
    try:
        for item in run_all(
            cases, jobs=args.jobs, scale=scale, tmp=tmp, progress=not args.quiet
        ):
            results.append(item)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    wall = time.perf_counter() - t0
    results.sort(key=lambda r: r[0])
    print(report(results, mix, wall, len(cases), args.jobs))
    failing = [
        (i, c, o)
        for i, c, o in results
        if o["status"] in VIOLATIONS or o["status"] == "harness_error"
    ]
    if args.issue_cases:
        print("\nissue 13 cases:")
        for i, c, o in results:
            bad = o["status"] in VIOLATIONS or not _expected(
                c, o["status"], must, refuse
            )
            print(f"  {'FAIL' if bad else 'ok  '} {names[i]:<42} {o['status']:<16} {c}")
            if bad:
                print(f"       {(o['problems'] or [o['message']])[0][:300]}")
        failing = [
            (i, c, o)
            for i, c, o in results
            if o["status"] in VIOLATIONS or not _expected(c, o["status"], must, refuse)
        ]
    out = args.failures or Path(f"fuzz-failures-{args.seed}.json")
    doc = {
        "seed": args.seed,
        "n": len(cases),
        "timeout": args.timeout,
        "mix": mix,
        "failures": [
            {
                "index": i,
                "case": c.to_dict(),
                "status": o["status"],
                "exit_code": o["exit_code"],
                "problems": o["problems"][:3],
                "message": o["message"][:500],
                "seconds": round(o["seconds"], 3),
            }
            for i, c, o in failing
        ],
    }
    out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"\n{len(failing)} failing case(s) written to {out} (replay: --replay {out})")
    return 1 if failing else 0


if __name__ == "__main__":
    sys.exit(main())
