"""Guards of the stage architecture (issue 14, items 1 and 7).

The package is a pipeline of stages, each importing only itself and earlier
stages::

    base utilities < robot < io < wrench < contact < fit < cell < report < pipeline

The side branches (``calibration``, ``sim``, ``batch``, ``cli``) may import
anything, but no stage may import a side branch. Every import counts: module
level, function level (lazy) and relative ones. Besides the order, no module
of ``surfid/`` exceeds :data:`MAX_MODULE_LINES` lines, no function of
``surfid/pipeline/`` exceeds :data:`MAX_PIPELINE_FUNCTION_LINES` lines, and
``ruff check`` (the rules of ``pyproject.toml``) is clean.

Each check has an allow-list of the violations known when the guard was
written, all outside the simulator / batch / calibration / cell-frames area
and being fixed in other branches; each entry names its owner area. The lists
are meant to be emptied: ``test_allow_lists_hold_only_current_violations``
names the entries that no longer occur.
"""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "surfid"

MAX_MODULE_LINES = 600
MAX_PIPELINE_FUNCTION_LINES = 80

STAGES = ("base", "robot", "io", "wrench", "contact", "fit", "cell", "report", "pipeline")
"""The stages in pipeline order; a stage's level is its index."""

BASE_MODULES = frozenset({
    "surfid", "surfid.errors", "surfid.units", "surfid._validate", "surfid._files",
    "surfid._records", "surfid.transforms",
})
"""Level 0: the package itself and the utilities every stage shares."""

SIDE_BRANCHES = frozenset({"calibration", "sim", "batch", "cli"})
"""Packages that may import any stage and that no stage may import."""

NOT_CHECKED = frozenset({"surfid.__main__", "surfid.session", "surfid.geometry",
                         "surfid.workcell"})
"""Modules whose own imports are not checked: the entry point and the deprecated aliases."""

ALIAS_TARGETS = {
    "surfid.session": "surfid.io.records",
    "surfid.geometry": "surfid.fit.primitives",
    "surfid.workcell": "surfid.cell.frames",
}
"""Deprecated aliases: importing one counts as importing what it re-exports."""

# --------------------------------------------------------------------------
# allow-lists of known violations (owners in the values); the tests below also
# fail when an entry no longer occurs, so the lists only shrink

PENDING_IMPORTS: dict[tuple[str, str], str] = {}
"""(importing module, imported module) pairs that break the order today -> owner area."""

PENDING_MODULE_SIZES: dict[str, str] = {}
"""Modules over MAX_MODULE_LINES today (path relative to the repository) -> owner area."""

PENDING_PIPELINE_FUNCTIONS: dict[str, str] = {}
"""``path::qualified name`` of pipeline functions over the limit today -> owner area."""

PENDING_RUFF: dict[str, str] = {}
"""Files (relative to the repository) with ``ruff check`` findings today -> owner area."""


# --------------------------------------------------------------------------
# the checks, as functions of a module's source so they can be tested


def module_name(path: Path, package: Path = PACKAGE) -> str:
    """Dotted name of a module file under ``package`` (``__init__`` -> the package)."""
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules(package: Path = PACKAGE) -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    return {module_name(p, package): p for p in sorted(package.rglob("*.py"))}


def layer(module: str) -> tuple[str, int | None]:
    """``(stage or side branch, level)`` of a module of surfid; level None for a side branch.

    Raises
    ------
    LookupError
        For a module that belongs to no stage (a new top-level module must be
        placed in the order here).
    """
    module = ALIAS_TARGETS.get(module, module)
    if module in BASE_MODULES:
        return "base", 0
    parts = module.split(".")
    if len(parts) >= 2 and parts[0] == "surfid":
        top = parts[1]
        if top in SIDE_BRANCHES:
            return top, None
        if top in STAGES[1:]:
            return top, STAGES.index(top)
    raise LookupError(f"{module}: not in the stage order of tests/test_architecture.py")


def _imported(tree: ast.AST, module: str, is_package: bool,
              known: frozenset[str]) -> list[tuple[str, int]]:
    """Modules of surfid imported anywhere in ``tree`` (lazy and relative ones too)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names
                    if a.name == "surfid" or a.name.startswith("surfid.")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target != "surfid" and not target.startswith("surfid."):
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append((sub if sub in known else target, node.lineno))
    return out


def import_violations(module: str, source: str, *, is_package: bool = False,
                      known: frozenset[str] = frozenset()) -> list[tuple[str, str, str]]:
    """Imports of ``module`` that break the stage order.

    Parameters
    ----------
    module : str
        Dotted name of the importing module.
    source : str
        Its Python source.
    is_package : bool
        Whether it is a package's ``__init__`` (for relative imports).
    known : frozenset of str
        Names of the package's modules (so that ``from surfid import sim``
        counts as importing ``surfid.sim``).

    Returns
    -------
    list of (module, imported module, message)
    """
    if module in NOT_CHECKED:
        return []
    stage, level = layer(module)
    if level is None:  # a side branch imports what it likes
        return []
    out = []
    for target, line in _imported(ast.parse(source), module, is_package, known):
        t_stage, t_level = layer(target)
        if t_level is None:
            why = "a stage imports a side branch"
        elif t_level > level:
            why = "an earlier stage imports a later one"
        else:
            continue
        t_where = "side branch" if t_level is None else f"level {t_level}"
        out.append((module, target,
                    f"{module} (stage {stage}, level {level}) imports {target} "
                    f"(stage {t_stage}, {t_where}) at line {line}: {why}"))
    return out


def all_import_violations() -> list[tuple[str, str, str]]:
    mods = package_modules()
    known = frozenset(mods)
    out = []
    for name, path in mods.items():
        out += import_violations(name, path.read_text(encoding="utf-8"),
                                 is_package=path.name == "__init__.py", known=known)
    return out


def oversized_modules() -> dict[str, int]:
    """Modules of surfid over MAX_MODULE_LINES: repository-relative path -> lines."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > MAX_MODULE_LINES:
            out[path.relative_to(ROOT).as_posix()] = n
    return out


def long_functions(source: str, limit: int) -> dict[str, int]:
    """Functions (methods and nested ones too) longer than ``limit`` lines: qualname -> lines."""
    out: dict[str, int] = {}

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    n = child.end_lineno - child.lineno + 1
                    if n > limit:
                        out[name] = n
                visit(child, f"{name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def long_pipeline_functions() -> dict[str, int]:
    out = {}
    for path in sorted((PACKAGE / "pipeline").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for name, n in long_functions(path.read_text(encoding="utf-8"),
                                      MAX_PIPELINE_FUNCTION_LINES).items():
            out[f"{rel}::{name}"] = n
    return out


def _ruff_command() -> list[str] | None:
    exe = Path(sys.executable).parent / "ruff"
    if exe.exists():
        return [str(exe)]
    try:
        import ruff  # noqa: F401
    except ImportError:
        found = shutil.which("ruff")
        return [found] if found else None
    return [sys.executable, "-m", "ruff"]


def ruff_findings() -> dict[str, list[str]]:
    """``ruff check`` of the repository: repository-relative path -> findings."""
    cmd = _ruff_command()
    if cmd is None:
        pytest.skip("ruff is not installed (dev/setup --test installs it)")
    proc = subprocess.run([*cmd, "check", "--no-cache", "--output-format", "json", "."],
                          cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    if proc.returncode not in (0, 1):
        pytest.fail(f"ruff check failed to run ({proc.returncode}):\n{proc.stderr}")
    out: dict[str, list[str]] = {}
    for f in json.loads(proc.stdout or "[]"):
        rel = Path(f["filename"]).resolve().relative_to(ROOT).as_posix()
        loc = f.get("location") or {}
        out.setdefault(rel, []).append(
            f"{rel}:{loc.get('row')}:{loc.get('column')}: {f['code']} {f['message']}")
    return out


# --------------------------------------------------------------------------
# the guards


def test_every_module_is_in_the_stage_order():
    unplaced = []
    for name in package_modules():
        if name in NOT_CHECKED:
            continue
        try:
            layer(name)
        except LookupError as err:
            unplaced.append(str(err))
    assert not unplaced, "\n".join(unplaced)


def test_no_stage_imports_a_later_stage_or_a_side_branch():
    bad = [msg for mod, target, msg in all_import_violations()
           if (mod, target) not in PENDING_IMPORTS]
    assert not bad, "imports against the stage order:\n" + "\n".join(bad)


def test_no_module_exceeds_the_size_limit():
    bad = [f"{p}: {n} lines (limit {MAX_MODULE_LINES})"
           for p, n in oversized_modules().items() if p not in PENDING_MODULE_SIZES]
    assert not bad, "modules too long:\n" + "\n".join(bad)


def test_no_pipeline_function_exceeds_the_length_limit():
    bad = [f"{name}: {n} lines (limit {MAX_PIPELINE_FUNCTION_LINES})"
           for name, n in long_pipeline_functions().items()
           if name not in PENDING_PIPELINE_FUNCTIONS]
    assert not bad, "orchestration functions too long:\n" + "\n".join(bad)


def test_ruff_check_is_clean():
    findings = ruff_findings()
    bad = [line for path, lines in findings.items() if path not in PENDING_RUFF
           for line in lines]
    assert not bad, "ruff check:\n" + "\n".join(bad)


def test_ruff_allow_list_holds_only_files_with_findings():
    findings = ruff_findings()
    stale = [path for path in PENDING_RUFF if path not in findings]
    assert not stale, "PENDING_RUFF entries now clean (remove them):\n" + "\n".join(stale)


def test_allow_lists_hold_only_current_violations():
    """An entry whose violation is gone must be removed (the lists only shrink)."""
    imports = {(m, t) for m, t, _ in all_import_violations()}
    stale = [f"PENDING_IMPORTS: {k}" for k in PENDING_IMPORTS if k not in imports]
    sizes = oversized_modules()
    stale += [f"PENDING_MODULE_SIZES: {k}" for k in PENDING_MODULE_SIZES if k not in sizes]
    funcs = long_pipeline_functions()
    stale += [f"PENDING_PIPELINE_FUNCTIONS: {k}" for k in PENDING_PIPELINE_FUNCTIONS
              if k not in funcs]
    assert not stale, "allow-list entries that no longer occur:\n" + "\n".join(stale)


def test_allow_lists_hold_nothing_of_the_simulator_batch_calibration_area():
    mine = ("surfid/sim/", "surfid/batch/", "surfid/calibration/", "surfid/cell/frames.py",
            "tests/sim/", "tests/batch/", "tests/calibration/", "tests/test_workcell.py",
            "tests/test_architecture.py")
    entries = [*PENDING_MODULE_SIZES, *PENDING_PIPELINE_FUNCTIONS, *PENDING_RUFF,
               *(m.replace(".", "/") + "/" for m, _ in PENDING_IMPORTS)]
    assert not [e for e in entries if e.startswith(mine)]


# --------------------------------------------------------------------------
# the checks check: synthetic modules


KNOWN = frozenset({"surfid", "surfid.sim", "surfid.sim.scene", "surfid.fit",
                   "surfid.fit.primitives", "surfid.io", "surfid.io.records",
                   "surfid.contact", "surfid.contact.segment", "surfid.wrench",
                   "surfid.wrench.gravity", "surfid.pipeline", "surfid.robot"})


def _violations(module, source, **kw):
    return [msg for _, _, msg in import_violations(module, source, known=KNOWN, **kw)]


def test_a_later_stage_import_is_reported_with_both_levels():
    msgs = _violations("surfid.wrench.synthetic", "from surfid.contact.segment import x\n")
    assert len(msgs) == 1
    assert "surfid.wrench.synthetic (stage wrench, level 3)" in msgs[0]
    assert "surfid.contact.segment (stage contact, level 4)" in msgs[0]
    assert "later" in msgs[0]


def test_lazy_relative_and_package_imports_count():
    src = (
        "import numpy as np\n"
        "def f():\n"
        "    from ..pipeline import run\n"          # lazy and relative: surfid.pipeline
        "    import surfid.fit.primitives\n"       # lazy, later stage
        "from surfid import sim\n"                # a side branch through the package
        "from . import gravity\n"                  # own stage
        "from surfid.robot import load_robot\n"   # earlier stage
    )
    msgs = _violations("surfid.wrench.synthetic", src)
    targets = sorted(m.split(" imports ")[1].split(" ")[0] for m in msgs)
    assert targets == ["surfid.fit.primitives", "surfid.pipeline", "surfid.sim"]
    assert any("side branch" in m and "line 5" in m for m in msgs)


def test_relative_imports_of_a_package_init_resolve_from_the_package():
    assert _violations("surfid.contact", "from .segment import x\n", is_package=True) == []
    msgs = _violations("surfid.io", "from ..contact import segment\n", is_package=True)
    assert len(msgs) == 1 and "surfid.contact.segment" in msgs[0]


def test_side_branches_import_anything_and_aliases_count_as_their_target():
    assert _violations("surfid.sim.synthetic", "from surfid.pipeline import x\n") == []
    msgs = _violations("surfid.io.synthetic", "from surfid.geometry import Plane\n")
    assert len(msgs) == 1 and "stage fit, level 5" in msgs[0]
    assert _violations("surfid.geometry", "from surfid.pipeline import x\n") == []


def test_an_unplaced_module_is_an_error():
    with pytest.raises(LookupError, match="not in the stage order"):
        layer("surfid.newthing")


def test_long_functions_are_found_with_their_qualified_names():
    body = "\n".join(["        x = 1"] * 85)
    src = f"def short():\n    pass\n\nclass C:\n    def long(self):\n{body}\n"
    assert long_functions(src, 80) == {"C.long": 86}
