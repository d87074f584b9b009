"""Fuzz: mutated logs of every format through the readers and the CLI (issue 13).

Hypothesis draws a seed input (``tests/fuzz/seeds.py``), a mutation
(``tests/fuzz/mutators.py``) with its random seed, and the options, and
``tests/fuzz/contract.py`` runs the command in-process and checks the
contract: exit 0 with a valid output, or a one-line ``Error:`` naming the
input; never another exception; the input bytes unchanged; no partial
output; done within a time bound. Deterministic (``derandomize=True``, no
example database), no shrinking (a case is one named defect already).
Every case listed in issue 13 is an explicit ``@example``; the long runs
are ``benchmarks/fuzz_cli.py``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from tests.fuzz.contract import (
    OPTIONS,
    SEEDS_FOR,
    VIOLATIONS,
    Case,
    check_reader,
    mutations_for,
    run_case,
)
from tests.fuzz.mutators import ALL, MUTATIONS, mutate
from tests.fuzz.seeds import seeds

SCALE = 0.6
"""Time bounds of the in-process runs, as a fraction of ``contract.BOUND_BASE``."""

READ_OPTIONS = (
    {},
    {"skip_bad_lines": True},
    {"time_repair": "split"},
    {"time_repair": "repair"},
    {"split_runs": True},
)


def fuzz_settings(n: int):
    """Deterministic, no deadline, no shrinking: ``n`` generated examples (0: explicit
    examples only)."""
    phases = (Phase.explicit, Phase.generate) if n else (Phase.explicit,)
    return settings(
        max_examples=max(n, 1),
        deadline=None,
        derandomize=True,
        database=None,
        phases=phases,
        report_multiple_bugs=True,
        suppress_health_check=list(HealthCheck),
    )


@st.composite
def cases(draw, command: str) -> Case:
    """A seed, a mutation that applies to it, a mutation seed and options."""
    seed = draw(st.sampled_from(SEEDS_FOR[command]))
    mutation = draw(st.sampled_from(mutations_for(seed, command)))
    return Case(
        command=command,
        seed=seed,
        mutation=mutation,
        rng=draw(st.integers(0, 2**32 - 1)),
        options=draw(st.sampled_from(OPTIONS[command])),
        deep_out=command in ("ingest", "fit") and draw(st.booleans()),
    )


@st.composite
def reader_cases(draw):
    seed = draw(st.sampled_from(sorted(SEEDS_FOR["info"])))
    names = [n for n, m in MUTATIONS.items() if m.applies(seeds()[seed], "info")]
    return (
        seed,
        draw(st.sampled_from(names)),
        draw(st.integers(0, 2**32 - 1)),
        "",
        draw(st.sampled_from(READ_OPTIONS)),
    )


# The cases of issue 13, by the behaviour they reproduce on the code of the day
# the issue was filed. MUST_SUCCEED: valid input the issue says must be read;
# MUST_REFUSE: sensor faults, which must be refused with a clear error.
C = Case
ISSUE = {
    # inputs destroyed
    "fit -o holds the input": C(
        command="fit", seed="mat", mutation="out_contains_input"
    ),
    "ingest -o is the input": C(
        command="ingest", seed="session", mutation="out_is_input"
    ),
    "calibrate -o is the input": C(
        command="calibrate", seed="sweep", mutation="out_is_input", options=("-o",)
    ),
    "batch -o inside the input, rerun --prune": C(
        command="batch", seed="exc", mutation="out_contains_input"
    ),
    # hangs
    "FIFO input": C(command="info", seed="exc", mutation="fifo_input"),
    "reversed stamps, --time-repair split": C(
        command="ingest",
        seed="exc",
        mutation="time_reverse",
        param="x4",
        options=("--time-repair", "split"),
    ),
    "batch folder with a FIFO": C(command="batch", seed="exc", mutation="fifo_input"),
    # tracebacks
    "huge last stamp: gap_note (info)": C(
        command="info", seed="exc", mutation="time_special", param="1.7e308@last"
    ),
    "huge last stamp: gap_note (ingest)": C(
        command="ingest", seed="plog", mutation="time_special", param="1e308@last"
    ),
    "huge last stamp: gap_note (calibrate)": C(
        command="calibrate", seed="sweep", mutation="time_special", param="1.7e308@last"
    ),
    "stamps + 1e12 s: write_scene": C(
        command="fit", seed="exc", mutation="time_offset", param="1e12"
    ),
    "a stamp of 1e300 with repair: _ns": C(
        command="fit",
        seed="exc",
        mutation="time_special",
        param="1e300@one",
        options=("--time-repair", "repair"),
    ),
    "plog period=1e300: align_force": C(
        command="info", seed="plog", mutation="plog_header", param="period=1e300@joints"
    ),
    "mat force column -1e308: bias offset": C(
        command="fit", seed="mat", mutation="mat_force_column", param="-1e308"
    ),
    "output below a regular file": C(
        command="ingest", seed="exc", mutation="out_below_file"
    ),
    "output below the input file (calibrate)": C(
        command="calibrate", seed="sweep", mutation="out_below_input", options=("-o",)
    ),
    "300-character output name (ingest)": C(
        command="ingest", seed="exc", mutation="out_long_name"
    ),
    "300-character output name (fit)": C(
        command="fit", seed="exc", mutation="out_long_name"
    ),
    "immutable output folder": C(
        command="calibrate", seed="sweep", mutation="out_immutable", options=("-o",)
    ),
    # found by the fuzzer, not in the issue's list
    "one force value 1e308: fit ValueError": C(
        command="fit", seed="exc", mutation="force_value", rng=1181967785
    ),
    "immutable output folder (ingest)": C(
        command="ingest", seed="exc", mutation="out_immutable", deep_out=True
    ),
    # silent garbage, sensor faults
    "plog force 1e308 counted valid": C(
        command="info",
        seed="plog",
        mutation="force_value",
        param="1e308",
        options=("--json",),
    ),
    "frozen wrench fitted": C(
        command="fit", seed="exc", mutation="frozen_wrench", param="first"
    ),
    "joints frozen while the reference moves": C(
        command="fit", seed="exc31", mutation="frozen_joints"
    ),
    # encodings
    "Latin-1 first header line": C(
        command="info", seed="exc", mutation="latin1_header", param="first"
    ),
    # partial output
    "fit into missing parents fails": C(
        command="fit", seed="exc", mutation="header_only", deep_out=True
    ),
    # unclear errors
    "10 MB line echoed (unknown signal)": C(
        command="ingest", seed="plog", mutation="huge_line", param="10000000@digits"
    ),
    "10 MB line echoed (signal redeclared)": C(
        command="info", seed="plog", mutation="huge_line", param="10000000@signal"
    ),
    "calibrate error without the file": C(
        command="calibrate", seed="exc", mutation="none", options=("-o",)
    ),
    "fit error without the file": C(command="fit", seed="sweep", mutation="none"),
    # truncated bags
    "bag cut at 50 %": C(
        command="info", seed="ros2", mutation="mcap_truncate_frac", param="0.5"
    ),
    "bag cut at 90 %": C(
        command="ingest", seed="ros2", mutation="mcap_truncate_frac", param="0.9"
    ),
    "bag cut at 99 %": C(
        command="info", seed="ros2", mutation="mcap_truncate_frac", param="0.99"
    ),
    "bag without summary": C(
        command="info", seed="bag", mutation="mcap_no_summary", param="before_data_end"
    ),
}
MUST_SUCCEED = {
    ISSUE[k]
    for k in (
        "Latin-1 first header line",
        "bag cut at 50 %",
        "bag cut at 90 %",
        "bag cut at 99 %",
        "bag without summary",
    )
}
MUST_REFUSE = {
    ISSUE[k]
    for k in ("frozen wrench fitted", "joints frozen while the reference moves")
}
"""Sensor faults: a clear refusal (not a fit, not just "no surface")."""


def _examples(command: str):
    """Decorator: every issue case of ``command`` as an explicit example."""

    def deco(fn):
        for case in (c for c in ISSUE.values() if c.command == command):
            fn = example(case=case)(fn)
        return fn

    return deco


def assert_contract(case: Case) -> None:
    root = Path(tempfile.mkdtemp(prefix="surfid-fuzz-"))
    outcome = run_case(case, root / "case", scale=SCALE)
    detail = (
        f"{case}: {outcome.status} (exit {outcome.exit_code}): "
        f"{'; '.join(outcome.problems) or outcome.message}"
    )
    assert outcome.status not in VIOLATIONS, detail
    if case in MUST_SUCCEED:
        assert outcome.status == "ok", detail
    if case in MUST_REFUSE:
        assert outcome.status == "clean_error", detail


# (seed, mutation, rng, param, read options) of issue 13 at the reader level
READER_ISSUE = {
    "plog force 1e308 counted valid": ("plog", "force_value", 0, "1e308", {}),
    "mat force 1e308 counted valid": ("mat", "mat_values", 0, "1e308@f@cells", {}),
    "mat NaN in q flagged": ("mat", "mat_values", 0, "nan@q@cells", {}),
    "huge last stamp: gap_note": ("exc", "time_special", 0, "1.7e308@last", {}),
    "plog period=1e300: align_force": (
        "plog",
        "plog_header",
        0,
        "period=1e300@joints",
        {},
    ),
    "10 MB line echoed (unknown signal)": (
        "plog",
        "huge_line",
        0,
        "10000000@digits",
        {},
    ),
}


def _reader_examples(fn):
    for args in READER_ISSUE.values():
        fn = example(args)(fn)
    return fn


@fuzz_settings(100)
@_reader_examples
@given(reader_cases())
def test_readers_keep_the_contract(args):
    """read_log: logs with finite valid samples, or a SurfidError naming the file."""
    from surfid.io.base import ReadOptions

    seed, mutation, rng, param, options = args
    root = Path(tempfile.mkdtemp(prefix="surfid-fuzz-read-"))
    problems = check_reader(
        seed, mutation, rng, param, root, options=ReadOptions(**options)
    )
    assert not problems, f"{seed} {mutation}#{rng} [{param}] {options}: {problems}"


@fuzz_settings(40)
@_examples("info")
@given(case=cases("info"))
def test_info_keeps_the_contract(case):
    assert_contract(case)


@fuzz_settings(40)
@_examples("ingest")
@given(case=cases("ingest"))
def test_ingest_keeps_the_contract(case):
    assert_contract(case)


@fuzz_settings(25)
@_examples("calibrate")
@given(case=cases("calibrate"))
def test_calibrate_payload_keeps_the_contract(case):
    assert_contract(case)


@fuzz_settings(6)
@_examples("fit")
@given(case=cases("fit"))
def test_fit_keeps_the_contract(case):
    assert_contract(case)


@fuzz_settings(0)  # a Dask cluster per run (~6 s): random batches are for the benchmark
@_examples("batch")
@given(case=cases("batch"))
def test_batch_keeps_the_contract(case):
    assert_contract(case)


# ---------------------------------------------------------------------------
# the harness itself: valid seeds pass, and the checker catches what it must


@pytest.mark.parametrize(
    "command,seed",
    [("info", s) for s in SEEDS_FOR["info"]]
    + [("ingest", "exc"), ("ingest", "plog"), ("calibrate", "sweep"), ("fit", "mat")],
)
def test_seeds_are_valid_inputs(command, seed):
    """Unmutated seeds succeed (the mutations start from valid files)."""
    opts = ("-o",) if command == "calibrate" else ()
    case = Case(command=command, seed=seed, mutation="none", options=opts)
    outcome = run_case(
        case, Path(tempfile.mkdtemp(prefix="surfid-fuzz-")) / "c", scale=SCALE
    )
    assert outcome.status == "ok", f"{case}: {outcome.problems} {outcome.message}"


def test_the_fit_seed_has_a_surface():
    """Else the fit fuzzing would only ever see failures."""
    import json

    from click.testing import CliRunner

    from surfid.cli import main

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cylinder.txt"
        p.write_bytes(seeds()["exc"].files["cylinder.txt"])
        res = CliRunner().invoke(
            main, ["fit", str(p), "-o", f"{d}/r", "--json", "--no-progress"]
        )
        assert res.exit_code == 0, res.output
        assert json.loads(res.stdout)["surfaces"]


def test_mutations_are_deterministic_and_change_the_input():
    for name, m in ALL.items():
        if m.fn is None or name == "none":
            continue
        for seed in seeds().values():
            if not m.applies(seed, "info") and not m.applies(seed, "fit"):
                continue
            a, b = mutate(seed, name, 7), mutate(seed, name, 7)
            assert a == b, f"{name} on {seed.name} is not deterministic"
            if name not in ("blank_comment_lines",):
                assert a != seed.files or name.startswith("bag_"), (
                    f"{name} on {seed.name} changed nothing"
                )


def _run(case):
    return run_case(
        case, Path(tempfile.mkdtemp(prefix="surfid-fuzz-")) / "c", scale=SCALE
    )


def test_checker_flags_a_traceback(monkeypatch):
    seeds()  # built with the real readers, before any is replaced
    import surfid.io.exc

    def boom(*args, **kwargs):
        raise KeyError("planted")

    monkeypatch.setattr(surfid.io.exc, "read", boom)
    outcome = _run(Case(command="info", seed="exc", mutation="none"))
    assert outcome.status == "traceback" and "planted" in outcome.problems[0]


def test_checker_flags_a_modified_input(monkeypatch):
    seeds()  # built with the real readers, before any is replaced
    import surfid.io.exc

    real = surfid.io.exc.read

    def spoil(path, robot, options):
        logs = real(path, robot, options)
        with open(path, "ab") as f:
            f.write(b"% spoiled\n")
        return logs

    monkeypatch.setattr(surfid.io.exc, "read", spoil)
    outcome = _run(Case(command="info", seed="exc", mutation="none"))
    assert outcome.status == "modified_input", outcome


def test_checker_flags_partial_output_and_unclear_errors(monkeypatch):
    seeds()  # built with the real readers, before any is replaced
    import surfid.io.session_file
    from surfid.errors import SurfidError

    def half(log, path, robot, **kwargs):
        Path(path).write_bytes(b"half")
        (Path(path).parent / ".stray.tmp").write_bytes(b"x")
        raise SurfidError("disk full")

    monkeypatch.setattr(surfid.io.session_file, "write_session", half)
    outcome = _run(Case(command="ingest", seed="exc", mutation="none"))
    assert outcome.status == "partial_output", outcome
    assert any("does not name the input" in p for p in outcome.problems), outcome


def test_checker_flags_a_hang(monkeypatch):
    seeds()  # built with the real readers, before any is replaced
    import time

    import surfid.io.exc

    monkeypatch.setattr(surfid.io.exc, "read", lambda *a: time.sleep(60))
    monkeypatch.setattr("tests.fuzz.contract.BOUND_BASE", {"info": 1.0})
    outcome = _run(Case(command="info", seed="exc", mutation="none"))
    assert outcome.status == "hang", outcome
    # the stall watch, or on a loaded machine (other threads of this process use
    # CPU, so the process is never idle for the watch's 4 s) the wall-clock bound
    assert ("without CPU (blocked)" in outcome.problems[0]
            or "no result after" in outcome.problems[0]), outcome


def test_checker_flags_a_spin(monkeypatch):
    seeds()  # built with the real readers, before any is replaced
    import surfid.io.exc

    def spin(*args):
        while True:
            pass

    monkeypatch.setattr(surfid.io.exc, "read", spin)
    monkeypatch.setattr("tests.fuzz.contract.BOUND_BASE", {"info": 1.0})
    outcome = _run(Case(command="info", seed="exc", mutation="none"))
    assert outcome.status == "hang", outcome
    assert "s of CPU" in outcome.problems[0], outcome  # the CPU-time bound
