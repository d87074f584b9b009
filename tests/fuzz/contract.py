"""The contract every ``surfid`` command keeps on every input, and its checker.

A :class:`Case` names a command, a seed (:mod:`tests.fuzz.seeds`), a
mutation (:mod:`tests.fuzz.mutators`) with its random seed and variant, and
the options. :func:`prepare` lays it out below a fresh folder (``in/`` holds
the inputs, ``out/`` is where outputs go, unless the case is about output
paths); :func:`run_case` runs the command in-process through click's
``CliRunner`` (``from surfid.cli import main``) under a time bound and checks:

- exit 0 with a valid output (a readable session, a ``report.json``, a TOML
  payload, JSON that parses, finite ranges), or a non-zero exit whose message
  is one ``Error:`` line naming the input (or the output path, for the output
  path cases), at most a few hundred characters (a ``SystemExit``: never
  another exception);
- the input bytes unchanged (every file below ``in/``, a FIFO still a FIFO,
  a pre-existing output without ``--overwrite`` unchanged);
- no partial output: on failure nothing new anywhere (no output, no created
  parent folders, no temporary files), except the documented diagnostic
  report of ``surfid fit`` when no surface is identified; on success nothing
  but the output (and its parents);
- finished within ``bound_seconds`` of CPU and ``wall_seconds`` of wall-clock time
  (both proportional to the input size);
- for ``fit``, a frozen sensor is not fitted (``garbage`` otherwise).

:class:`Outcome` holds the verdict: a status (the worst violation) and every
problem found. Statuses, worst first: see :data:`SEVERITY`.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import math
import os
import shutil
import signal
import stat
import subprocess
import time
import tomllib
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tests.fuzz.mutators import ALL, LAYOUTS, mutate
from tests.fuzz.seeds import REPO, seeds

PIPELINE = REPO / "pipelines" / "lab_session.toml"

SEVERITY = (
    "modified_input",
    "hang",
    "traceback",
    "partial_output",
    "bad_output",
    "garbage",
    "unclear_message",
    "clean_error",
    "no_surface",
    "ok",
)
"""Outcome statuses, worst first. The first seven are contract violations."""

VIOLATIONS = frozenset(SEVERITY[:7])

BOUND_BASE = {"info": 4.0, "ingest": 4.0, "calibrate": 10.0, "fit": 30.0, "batch": 60.0}
"""CPU seconds a command may take on a tiny input; plus :data:`BOUND_PER_MB` per MB.

On the seeds (about 0.1 MB) ``info`` and ``ingest`` take 0.01-0.1 s, ``calibrate
payload`` up to about 1.5 s, ``fit`` up to a few seconds (the first run imports the
report libraries) and ``batch`` about 6 s of wall time. Tests and the benchmark scale
these (``scale``, 0.6 by default).
"""

BOUND_PER_MB = 10.0
"""CPU seconds more per MB of input."""

WALL_FACTOR = {"batch": 3.0}
"""Wall-clock bound over CPU bound (10 unless listed).

A backstop: the CPU bound catches a spinning command and the stall bound a blocked
one, whatever the machine's load (a 2-core machine at load 17 made a 0.06 s run take
14 s); ``batch`` works in its Dask workers, so for it the wall clock is the bound (a
6 s batch took 40-60 s at that load)."""

STALL_SECONDS = 4.0
"""A command (but batch, which waits for workers) using no CPU this long is blocked."""

MESSAGE_LIMIT = 800
"""Characters an error line may have besides the paths it names."""

FROZEN = frozenset({"frozen_wrench", "mat_frozen"})


OPTIONS: dict[str, tuple[tuple[str, ...], ...]] = {
    "info": ((), ("--json",)),
    "ingest": (
        (),
        ("--skip-bad-lines",),
        ("--time-repair", "split"),
        ("--time-repair", "repair"),
        ("--split-runs",),
        ("--overwrite",),
    ),
    "calibrate": ((), ("-o",), ("--json",), ("-o", "--json")),
    "fit": (
        (),
        ("--time-repair", "repair"),
        ("--skip-bad-lines",),
        ("--kinds", "plane"),
        ("--json",),
    ),
    "batch": ((),),
}
"""Option sets each command is run with (``-o`` for calibrate: write a payload file)."""

SEEDS_FOR: dict[str, tuple[str, ...]] = {
    "info": ("exc", "exc31", "sweep", "mat", "plog", "session", "ros2", "bag"),
    "ingest": ("exc", "exc31", "sweep", "mat", "plog", "session", "ros2", "bag"),
    "calibrate": ("sweep", "exc", "mat", "plog", "session", "ros2", "bag"),
    "fit": ("exc", "exc31", "mat", "plog", "session", "ros2", "bag"),
    "batch": ("exc", "sweep", "mat", "plog"),
}
"""Seeds each command is fuzzed with (batch: the formats its pipeline selects)."""


def mutations_for(seed_name: str, command: str) -> tuple[str, ...]:
    """Names of the mutations (bytes and layouts) that apply to a seed and command."""
    seed = seeds()[seed_name]
    return tuple(name for name, m in ALL.items() if m.applies(seed, command))


def bound_seconds(command: str, size: int, scale: float = 1.0) -> float:
    """The CPU-time bound of ``command`` on ``size`` bytes of input [s]."""
    return scale * BOUND_BASE[command] + BOUND_PER_MB * size / 1e6


def wall_seconds(command: str, size: int, scale: float = 1.0) -> float:
    """The wall-clock bound [s]: :data:`WALL_FACTOR` times the CPU bound."""
    return WALL_FACTOR.get(command, 10.0) * bound_seconds(command, size, scale)


@dataclass(frozen=True, slots=True, kw_only=True)
class Case:
    """One fuzz input through one command; everything needed to replay it."""

    command: str
    seed: str
    mutation: str
    rng: int = 0
    param: str = ""
    options: tuple[str, ...] = ()
    deep_out: bool = False
    """Output below folders that do not exist yet (they must not stay on failure)."""

    def to_dict(self) -> dict:
        """JSON-able form (for the replay files)."""
        d = asdict(self)
        d["options"] = list(self.options)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Case:
        """Inverse of :meth:`to_dict`."""
        return cls(**{**d, "options": tuple(d.get("options", ()))})

    def __str__(self) -> str:
        bits = [self.command, self.seed, f"{self.mutation}#{self.rng}"]
        if self.param:
            bits.append(f"[{self.param}]")
        bits += list(self.options)
        if self.deep_out:
            bits.append("(deep -o)")
        return " ".join(bits)


@dataclass(slots=True, kw_only=True)
class Prepared:
    """A case laid out on disk: the command lines and what to check afterwards."""

    root: Path
    runs: list[list[str]]
    inputs: list[Path]
    output: Path | None
    names: list[str]
    size: int
    fifos: list[Path] = field(default_factory=list)
    immutable: list[tuple[Path, str]] = field(default_factory=list)
    protected: dict[str, str] = field(default_factory=dict)
    before: set[str] = field(default_factory=set)


@dataclass(slots=True, kw_only=True)
class Outcome:
    """The verdict on one case."""

    status: str
    problems: list[str]
    exit_code: int | None
    message: str
    seconds: float
    size: int
    warnings: list[str] = field(default_factory=list)
    """Python warnings the command let through (shown to users; not a violation)."""
    cpu: float = 0.0
    """CPU seconds of this process (not of batch's Dask workers)."""

    def to_dict(self) -> dict:
        """JSON-able form."""
        return asdict(self)


class FuzzTimeout(BaseException):
    """Raised by the alarm when a command exceeds its time bound.

    A ``BaseException``, so that neither surfid's handlers nor ``CliRunner``
    swallow it.
    """


# ---------------------------------------------------------------------------
# layout


def _sha256(p: Path) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def _fingerprint(p: Path) -> str:
    st = p.lstat()
    if stat.S_ISFIFO(st.st_mode):
        return "fifo"
    if stat.S_ISDIR(st.st_mode):
        return "dir"
    if stat.S_ISLNK(st.st_mode):
        return "link:" + os.readlink(p)
    return _sha256(p)


def _tree(root: Path) -> set[str]:
    """Every path below ``root`` (relative, as strings), folders included."""
    out = set()
    for dirpath, dirnames, filenames in os.walk(root):
        rel = Path(dirpath).relative_to(root)
        for n in dirnames + filenames:
            out.add(str(rel / n))
    return out


def _write(root: Path, files: dict[str, bytes], main: str, folder: bool) -> Path:
    base = root / main if folder else root
    base.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (base / name).write_bytes(data)
    return base if folder else root / main


def _make_immutable(p: Path) -> str:
    """Make the folder ``p`` unwritable: ``chattr +i`` as root, else mode 0555."""
    if os.geteuid() == 0 and shutil.which("chattr"):
        r = subprocess.run(["chattr", "+i", str(p)], capture_output=True, check=False)
        if r.returncode == 0:
            return "chattr"
    p.chmod(0o555)
    return "chmod"


def _undo_immutable(p: Path, how: str) -> None:
    if how == "chattr":
        subprocess.run(["chattr", "-i", str(p)], capture_output=True, check=False)
    with contextlib.suppress(OSError):
        p.chmod(0o755)


def release_fifos(fifos) -> None:
    """Open each FIFO for writing and close it: a reader blocked on it gets EOF."""
    for p in fifos:
        with contextlib.suppress(OSError):
            fd = os.open(p, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)


def _out_name(command: str) -> str:
    return {
        "ingest": "session.mcap",
        "fit": "report",
        "calibrate": "payload.toml",
        "batch": "batch",
    }.get(command, "")


def prepare(case: Case, root: Path) -> Prepared:
    """Lay ``case`` out below the empty folder ``root``; nothing is run yet."""
    seed = seeds()[case.seed]
    layout = case.mutation if case.mutation in LAYOUTS else ""
    files = mutate(seed, case.mutation, case.rng, case.param)
    folder = seed.kind == "bag"
    indir, outdir = root / "in", root / "out"
    indir.mkdir(parents=True)
    outdir.mkdir()
    main_name = seed.main
    if layout == "out_is_input" and case.command == "ingest" and not folder:
        main_name = Path(seed.main).stem + ".mcap"  # content decides the format
    fifos: list[Path] = []
    if layout == "fifo_input":
        target = (indir / main_name / "bag_0.mcap") if folder else indir / main_name
        if folder:
            _write(
                indir,
                {k: v for k, v in files.items() if k != "bag_0.mcap"},
                main_name,
                folder=True,
            )
        os.mkfifo(target)
        fifos.append(target)
        src = indir / main_name
    else:
        src = _write(indir, files, main_name, folder)
    inputs = [src]
    size = sum(len(v) for v in files.values())
    out_parent = outdir / "a" / "b" if case.deep_out else outdir
    output: Path | None = out_parent / _out_name(case.command)
    cmd = case.command
    extra_inputs: list[Path] = []
    if layout == "out_is_input":
        output = indir if cmd == "batch" else src
    elif layout == "out_contains_input":
        if cmd == "ingest":
            output = indir
            if src.suffix != ".mcap":
                other = indir / (Path(main_name).stem + ".mcap")
                other.write_bytes(seeds()["session"].files["session.mcap"])
                extra_inputs.append(other)
        elif cmd == "batch":
            output = indir / "out"
        else:
            output = indir
    elif layout == "out_below_input":
        output = src / _out_name(cmd)
    elif layout == "out_below_file":
        blocker = outdir / "file.txt"
        blocker.write_bytes(b"a regular file\n")
        output = blocker / _out_name(cmd)
    elif layout == "out_long_name":
        name = _out_name(cmd)
        output = outdir / ("x" * 300 + (Path(name).suffix or ""))
    elif layout == "out_exists":
        if cmd == "fit":
            output.mkdir(parents=True)
            (output / "keep.txt").write_bytes(b"results of another run\n")
        else:
            output.parent.mkdir(parents=True, exist_ok=True)
            output.write_bytes(b"an older output\n")
    immutable: list[tuple[Path, str]] = []
    runs = _argv(case, [*inputs, *extra_inputs], output)
    if layout in ("out_contains_input", "out_is_input") and cmd == "batch":
        runs.append([*runs[0], "--prune"])  # a rerun that prunes must not touch inputs
    names = [str(p) for p in [*inputs, *extra_inputs]] + [p.name for p in inputs]
    if layout and output is not None:
        # an error about the output may name it or the folder it could not make
        names += [str(output), output.name]
        names += [
            str(a) for a in output.parents if a.is_relative_to(root) and a != root
        ]
    if layout == "out_below_file":
        names += ["file.txt"]
    prepared = Prepared(
        root=root,
        runs=runs,
        inputs=[*inputs, *extra_inputs],
        output=output if _writes(case) else None,
        names=names,
        size=size,
        fifos=fifos,
    )
    # everything that exists now is protected, outputs of other runs included
    for rel in sorted(_tree(root)):
        p = root / rel
        prepared.protected[rel] = _fingerprint(p)
    prepared.before = set(prepared.protected)
    if layout == "out_exists" and "--overwrite" in case.options and output is not None:
        # replacing an older output is what --overwrite asks for
        out_rel = output.relative_to(root)
        prepared.protected = {
            rel: fp
            for rel, fp in prepared.protected.items()
            if rel != str(out_rel) and out_rel not in Path(rel).parents
        }
    if layout == "out_immutable":
        immutable.append((outdir, _make_immutable(outdir)))
        prepared.immutable = immutable
    return prepared


def _writes(case: Case) -> bool:
    return case.command != "info" and (
        case.command != "calibrate" or "-o" in case.options
    )


def _argv(case: Case, inputs: list[Path], output: Path | None) -> list[list[str]]:
    cmd, opts = case.command, list(case.options)
    ins = [str(p) for p in inputs]
    overwrite = (
        ["--overwrite"]
        if case.mutation in ("out_is_input", "out_contains_input", "out_below_input")
        else []
    )
    if cmd == "info":
        return [["info", ins[0], *opts]]
    if cmd == "ingest":
        return [["ingest", *ins, "-o", str(output), *overwrite, *opts]]
    if cmd == "calibrate":
        if "-o" in opts:
            opts = [o for o in opts if o != "-o"] + ["-o", str(output)]
        return [["calibrate", "payload", ins[0], *overwrite, *opts]]
    if cmd == "fit":
        return [["fit", ins[0], "-o", str(output), "--no-progress", *overwrite, *opts]]
    if cmd == "batch":
        return [
            [
                "batch",
                str(inputs[0].parent),
                "-p",
                str(PIPELINE),
                "-o",
                str(output),
                "--jobs",
                "1",
                "--no-progress",
                *opts,
            ]
        ]
    raise ValueError(f"unknown command {cmd!r}")


def cleanup(prepared: Prepared) -> None:
    """Undo what blocks removal (immutable folders, FIFOs); remove the case folder."""
    release_fifos(prepared.fifos)
    for p, how in prepared.immutable:
        _undo_immutable(p, how)
    for dirpath, dirnames, _ in os.walk(prepared.root):
        for d in dirnames:
            with contextlib.suppress(OSError):
                (Path(dirpath) / d).chmod(0o755)
    shutil.rmtree(prepared.root, ignore_errors=True)


# ---------------------------------------------------------------------------
# running


@contextlib.contextmanager
def time_limit(
    seconds: float, fifos=(), *, wall: float | None = None, stall: float | None = None
):
    """Raise :class:`FuzzTimeout` in the main thread past a CPU or a wall-clock bound.

    ``seconds`` bounds the CPU time of this process (a spinning command; the
    machine's load does not count), ``wall`` (default ``3 * seconds``) the
    elapsed time (a command waiting for its workers), ``stall`` the time
    without any CPU used (a command blocked, e.g. opening a FIFO; not for
    commands that wait for worker processes). At any alarm blocked FIFO
    readers are released first, so that no worker process stays blocked; the
    exception records where the command was.
    """
    if seconds <= 0 or not hasattr(signal, "setitimer"):
        yield
        return
    import threading

    main = threading.main_thread()
    if threading.current_thread() is not main:
        yield
        return
    wall = 3 * seconds if wall is None else wall
    stalled = threading.Event()
    finished = threading.Event()

    def on_alarm(signum, frame):
        release_fifos(fifos)
        what = (
            f"{seconds:.0f} s of CPU"
            if signum == signal.SIGPROF
            else f"{stall:.0f} s without CPU (blocked)"
            if stalled.is_set()
            else f"{wall:.0f} s"
        )
        where = [
            f"{fs.filename.split('/surfid/')[-1]}:{fs.lineno} {fs.name}"
            for fs in traceback.extract_stack(frame)
            if "/surfid/" in fs.filename
        ]
        raise FuzzTimeout(
            f"no result after {what}; at " + (" <- ".join(reversed(where[-4:])) or "?")
        )

    def watch():
        last, since = time.process_time(), time.monotonic()
        while not finished.wait(0.5):
            now = time.process_time()
            if now - last > 0.02:
                last, since = now, time.monotonic()
            elif time.monotonic() - since > stall:
                stalled.set()
                signal.pthread_kill(main.ident, signal.SIGALRM)
                return

    old = {
        sig: signal.signal(sig, on_alarm) for sig in (signal.SIGALRM, signal.SIGPROF)
    }
    signal.setitimer(signal.ITIMER_PROF, seconds)
    signal.setitimer(signal.ITIMER_REAL, wall)
    watcher = None
    if stall:
        watcher = threading.Thread(target=watch, name="fuzz-stall-watch", daemon=True)
        watcher.start()
    try:
        yield
    finally:
        finished.set()
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.setitimer(signal.ITIMER_PROF, 0)
        if watcher is not None:
            watcher.join()
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _invoke(argv: list[str], caught: list[str]):
    """Run ``surfid ARGV`` in-process; Python warnings are recorded, not raised.

    (The test suite turns warnings into errors; a user only sees them printed.)
    """
    import warnings

    from click.testing import CliRunner

    from surfid.cli import main

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        result = CliRunner().invoke(main, argv, catch_exceptions=True)
    for w in seen:
        where = f"{Path(w.filename).name}:{w.lineno}"
        text = f"{w.category.__name__}: {str(w.message)[:120]} ({where})"
        if text not in caught:
            caught.append(text)
    return result


def _tb_text(result) -> str:
    exc_info = result.exc_info
    if not exc_info:
        return repr(result.exception)
    lines = traceback.format_exception(*exc_info)
    text = "".join(lines).strip().splitlines()
    frames = [s.strip() for s in text if s.strip().startswith("File ")]
    return " | ".join([*(frames[-2:]), text[-1]])


def run_case(case: Case, root: Path, *, scale: float = 1.0) -> Outcome:
    """Prepare, run and check ``case`` below ``root`` (created, then removed)."""
    root.mkdir(parents=True, exist_ok=True)
    prepared = prepare(case, root)
    try:
        return check_run(case, prepared, scale=scale)
    finally:
        cleanup(prepared)


def check_run(case: Case, prepared: Prepared, *, scale: float = 1.0) -> Outcome:
    """Run the prepared case and judge it against the contract."""
    bound = bound_seconds(case.command, prepared.size, scale)
    wall = wall_seconds(case.command, prepared.size, scale)
    problems: list[tuple[str, str]] = []
    result = None
    caught: list[str] = []
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with time_limit(
            bound,
            prepared.fifos,
            wall=wall,
            stall=None if case.command == "batch" else STALL_SECONDS,
        ):
            for argv in prepared.runs:
                result = _invoke(argv, caught)
                if result.exit_code not in (0, 3) or (
                    result.exception is not None
                    and not isinstance(result.exception, SystemExit)
                ):
                    break
    except FuzzTimeout as err:
        problems.append(("hang", str(err)))
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    for p, how in prepared.immutable:
        _undo_immutable(p, how)
    release_fifos(prepared.fifos)
    exit_code = None if result is None else result.exit_code
    message = ""
    status_hint = ""
    if result is not None and not problems:
        message, status_hint = _judge_result(case, prepared, result, problems)
    problems += _check_inputs(prepared)
    if not any(k == "hang" for k, _ in problems):
        problems += _check_outputs(case, prepared, status_hint)
    order = {s: i for i, s in enumerate(SEVERITY)}
    kinds = sorted({k for k, _ in problems}, key=order.__getitem__)
    status = kinds[0] if kinds else (status_hint or "ok")
    return Outcome(
        status=status,
        problems=[f"{k}: {v}" for k, v in problems],
        exit_code=exit_code,
        message=message[:2000],
        seconds=seconds,
        size=prepared.size,
        warnings=caught[:5],
        cpu=cpu,
    )


def _error_line(stderr: str) -> tuple[str | None, list[str]]:
    lines = [s for s in stderr.splitlines() if s.strip()]
    errs = [i for i, s in enumerate(lines) if s.startswith("Error:")]
    if not errs:
        return None, lines
    return lines[errs[-1]], lines[errs[-1] + 1 :]


def _names_input(prepared: Prepared, text: str) -> bool:
    return any(n and n in text for n in prepared.names)


def _judge_result(case, prepared, result, problems) -> tuple[str, str]:
    """Check exit status, message and output; returns (message, status hint)."""
    exc = result.exception
    if exc is not None and not isinstance(exc, SystemExit):
        problems.append(("traceback", _tb_text(result)))
        return _tb_text(result), ""
    stderr = result.stderr or ""
    if result.exit_code == 0 or (case.command == "batch" and result.exit_code == 3):
        _check_success(case, prepared, result, problems)
        return stderr.strip().splitlines()[-1] if stderr.strip() else "", "ok"
    line, after = _error_line(stderr)
    if line is None:
        problems.append(
            (
                "unclear_message",
                f"exit {result.exit_code} without an 'Error:' line: "
                f"{stderr.strip()[-300:]!r}",
            )
        )
        return stderr[-300:], "clean_error"
    hint = "clean_error"
    if (
        case.command == "fit"
        and "no surface" in line
        and prepared.output is not None
        and (prepared.output / "report.json").is_file()
    ):
        hint = "no_surface"
    if after:
        problems.append(
            ("unclear_message", f"error message is not one line: {after[:2]!r}")
        )
    named = sum(len(n) for n in prepared.names if n in line)
    if len(line) - named > MESSAGE_LIMIT:
        problems.append(
            (
                "unclear_message",
                f"error line of {len(line)} characters: {line[:160]!r}...",
            )
        )
    if not _names_input(prepared, line):
        problems.append(
            ("unclear_message", f"error does not name the input: {line[:300]!r}")
        )
    return line, hint


def _finite_ranges(report: dict) -> list[str]:
    bad = []
    for r in report.get("runs", []):
        for key in ("joint_ranges", "force_ranges", "moment_ranges"):
            for lo, hi in r.get(key) or []:
                if (
                    not (math.isfinite(lo) and math.isfinite(hi))
                    or max(abs(lo), abs(hi)) > 1e6
                ):
                    bad.append(f"run {r.get('run')} {key} [{lo}, {hi}]")
    return bad


def _check_success(case, prepared, result, problems) -> None:
    cmd, out = case.command, prepared.output
    stdout = result.stdout or ""
    as_json = "--json" in case.options
    if as_json:
        try:
            doc = json.loads(stdout)
        except ValueError as err:
            problems.append(("bad_output", f"--json output does not parse: {err}"))
            doc = None
        if cmd == "info" and doc is not None:
            bad = _finite_ranges(doc)
            if bad:
                problems.append(
                    (
                        "garbage",
                        "non-finite or absurd ranges of valid samples: "
                        + "; ".join(bad[:3]),
                    )
                )
    elif cmd in ("info", "calibrate") and not stdout.strip():
        problems.append(("bad_output", "exit 0 with nothing on stdout"))
    if cmd == "ingest":
        made = {p for p in _new_paths(prepared) if p.endswith(".mcap")}
        if out is not None and out.is_file() and out.is_relative_to(prepared.root):
            made.add(str(out.relative_to(prepared.root)))  # replaced with --overwrite
        made = sorted(made)
        if not made:
            problems.append(("bad_output", "exit 0 but no session file written"))
        from surfid.io.session_file import read_session

        for rel in made:
            try:
                log, _ = read_session(prepared.root / rel)
                if log.n == 0:
                    problems.append(("bad_output", f"{rel}: session without samples"))
            except Exception as err:  # any failure to read back is a bad output
                problems.append(
                    ("bad_output", f"{rel} does not read back: {err!r}"[:300])
                )
    elif cmd == "fit":
        try:
            report = json.loads((out / "report.json").read_text(encoding="utf-8"))
            frozen = case.mutation in FROZEN or (case.mutation, case.seed) == (
                "frozen_joints",
                "exc31",
            )  # the seed that logs the reference joints
            if frozen and report.get("surfaces"):
                problems.append(
                    (
                        "garbage",
                        f"a frozen sensor gave {len(report['surfaces'])} "
                        "surface(s) with exit 0",
                    )
                )
        except (OSError, ValueError) as err:
            problems.append(("bad_output", f"exit 0 but no valid report.json: {err}"))
    elif cmd == "calibrate" and out is not None:
        try:
            tomllib.loads(out.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            problems.append(("bad_output", f"exit 0 but -o is not valid TOML: {err}"))
    elif cmd == "batch":
        _check_batch(prepared, problems)


def _check_batch(prepared, problems) -> None:
    from surfid.errors import SurfidError

    out = prepared.output
    if not (out / "index.html").is_file():
        problems.append(("bad_output", "batch finished without index.html"))
    failures = out / "failures.csv"
    if not failures.is_file():
        return
    surfid_errors = {c.__name__ for c in _subclasses(SurfidError)}
    with open(failures, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            log = out / (row.get("log") or "")
            text = (
                log.read_text(encoding="utf-8", errors="replace")
                if row.get("log") and log.is_file()
                else ""
            )
            last = text.strip().splitlines()[-1] if text.strip() else ""
            exc_name = last.split(":", 1)[0].rsplit(".", 1)[-1]
            raised = "Traceback (most recent call last)" in text
            if row.get("kind") == "crash" or (raised and exc_name not in surfid_errors):
                problems.append(
                    (
                        "traceback",
                        f"batch session {row.get('session')}: "
                        f"{last or row.get('error')}"[:400],
                    )
                )
            elif not any(
                Path(n).name in (row.get("error") or "") for n in prepared.names
            ):
                problems.append(
                    (
                        "unclear_message",
                        "batch failure does not name the "
                        f"input: {row.get('error', '')[:300]!r}",
                    )
                )


def _subclasses(cls):
    out = {cls}
    for sub in cls.__subclasses__():
        out |= _subclasses(sub)
    return out


def _new_paths(prepared: Prepared) -> list[str]:
    return sorted(_tree(prepared.root) - prepared.before)


def _check_inputs(prepared: Prepared) -> list[tuple[str, str]]:
    """Every file that existed before is still there, with the same bytes."""
    problems = []
    for rel, fp in prepared.protected.items():
        p = prepared.root / rel
        if fp == "dir":
            if not p.is_dir():
                problems.append(("modified_input", f"folder {rel} removed or replaced"))
            continue
        try:
            now = _fingerprint(p)
        except OSError:
            problems.append(("modified_input", f"{rel} deleted"))
            continue
        if now != fp:
            problems.append(
                ("modified_input", f"{rel} changed ({fp[:12]} -> {now[:12]})")
            )
    return problems


def _check_outputs(case, prepared, status_hint) -> list[tuple[str, str]]:
    """Nothing new on failure (but the no-surface report); else only the output."""
    new = _new_paths(prepared)
    out = prepared.output
    out_rel = (
        None
        if out is None
        else str(out.relative_to(prepared.root))
        if out.is_relative_to(prepared.root)
        else None
    )

    def inside(rel: str) -> bool:
        if out_rel is None:
            return False
        if case.command == "ingest":
            # one input: OUT or OUT_run<k>; several: files inside the folder OUT
            stem = Path(out_rel).with_suffix("")
            if rel == out_rel or (
                rel.startswith(str(stem) + "_run") and rel.endswith(".mcap")
            ):
                return True
            return Path(out_rel) in Path(rel).parents and not Path(rel).name.startswith(
                "."
            )
        return rel == out_rel or Path(out_rel) in Path(rel).parents

    def ancestor(rel: str) -> bool:
        return out_rel is not None and Path(rel) in Path(out_rel).parents

    ok = status_hint in ("ok", "no_surface")
    problems = []
    if ok:
        stray = [r for r in new if not (inside(r) or ancestor(r))]
        temp = [
            r
            for r in new
            if inside(r)
            and Path(r).name.startswith(".")
            and "tmp" in Path(r).name.lower()
        ]
        if stray or temp:
            problems.append(
                ("partial_output", f"left besides the output: {(stray + temp)[:4]}")
            )
    elif new:
        problems.append(
            (
                "partial_output",
                f"failed but left {new[:4]}"
                + (f" (+{len(new) - 4})" if len(new) > 4 else ""),
            )
        )
    return problems


# ---------------------------------------------------------------------------
# the readers, without the CLI


def check_reader(
    seed_name: str, mutation: str, rng: int, param: str, root: Path, options=None
) -> list[str]:
    """``read_log`` on a mutated seed: logs with finite valid samples, or a SurfidError.

    Returns the contract violations (empty: kept).
    """
    import numpy as np

    from surfid.errors import SurfidError
    from surfid.io import read_log
    from surfid.robot import load_robot

    seed = seeds()[seed_name]
    files = mutate(seed, mutation, rng, param)
    root.mkdir(parents=True, exist_ok=True)
    try:
        src = _write(root, files, seed.main, seed.kind == "bag")
        before = {rel: _fingerprint(root / rel) for rel in _tree(root)}
        problems = []
        try:
            with time_limit(bound_seconds("info", sum(map(len, files.values())))):
                logs = read_log(src, load_robot("irb2000"), options=options)
        except FuzzTimeout as err:
            problems.append(f"hang: {err}")
            logs = []
        except SurfidError as err:
            text = str(err)
            if src.name not in text:
                problems.append(
                    f"unclear_message: error does not name {src.name}: {text[:200]!r}"
                )
            if len(text) - len(str(src)) > MESSAGE_LIMIT or "\n" in text.strip():
                problems.append(
                    f"unclear_message: {len(text)} characters or several lines"
                )
            logs = []
        except Exception as err:  # the contract: nothing but SurfidError
            tb = traceback.extract_tb(err.__traceback__)[-1]
            problems.append(
                f"traceback: {type(err).__name__}: {str(err)[:200]} "
                f"({tb.filename.split('/surfid/')[-1]}:{tb.lineno} {tb.name})"
            )
            logs = []
        for log in logs:
            ok = log.valid
            for what, a in (
                ("t", log.t[:, None]),
                ("q", log.q),
                ("wrench", log.wrench),
            ):
                v = a[ok] if what != "t" else a
                with np.errstate(invalid="ignore"):
                    if not np.isfinite(v).all() or (
                        v.size and np.abs(v).max() > 1e6 and what != "t"
                    ):
                        problems.append(
                            f"garbage: run {log.run}: non-finite or absurd {what} "
                            "among the samples counted valid"
                        )
        after = {rel: _fingerprint(root / rel) for rel in _tree(root)}
        if after != before:
            problems.append("modified_input: the reader changed its input")
        return problems
    finally:
        shutil.rmtree(root, ignore_errors=True)


__all__ = [
    "OPTIONS",
    "PIPELINE",
    "SEEDS_FOR",
    "SEVERITY",
    "VIOLATIONS",
    "Case",
    "FuzzTimeout",
    "Outcome",
    "Prepared",
    "bound_seconds",
    "check_reader",
    "check_run",
    "cleanup",
    "mutations_for",
    "prepare",
    "release_fifos",
    "run_case",
    "time_limit",
    "wall_seconds",
]
