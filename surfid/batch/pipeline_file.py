"""Pipeline files (TOML): which steps run, with which settings, on which inputs.

:func:`load_pipeline` reads and validates a pipeline file into a frozen
:class:`Pipeline`; every error names the file, the dotted key and what was
expected (:class:`PipelineFileError`). The format is documented in
``pipelines/README.md`` and ``docs/batch.md``. Globs (:func:`glob_regex`) are
``/``-separated, ``**`` spans folders, a glob without ``/`` matches the file
name at any depth.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from surfid.batch.globs import glob_match as glob_match
from surfid.batch.globs import glob_regex as glob_regex
from surfid.batch.pipeline_spec import (
    DEFAULT_PATTERNS,
    DEFAULT_SESSION_TIMEOUT_S,
    FORMAT_VERSION,
    KINDS,
    STEPS,
    TIME_REPAIRS,
    BatchSettings,
    FitStep,
    IngestStep,
    InputSpec,
    OutputSpec,
    PayloadStep,
    Pipeline,
    RobotRule,
    WorkcellStep,
)
from surfid.errors import PipelineError


class PipelineFileError(PipelineError, ValueError):
    """A pipeline file is invalid; the message names the file, key and expectation.

    Parameters
    ----------
    message : str
        What was found.
    path : str
        The pipeline file.
    key : str, optional
        Dotted TOML key, e.g. ``fit.kinds``.
    expected : str, optional
        What the key should hold.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike[str],
        key: str | None = None,
        expected: str | None = None,
    ) -> None:
        self.path = str(path)
        self.key = key
        self.expected = expected
        where = self.path if key is None else f"{self.path}: {key}"
        text = message if expected is None else f"expected {expected}, {message}"
        super().__init__(f"{where}: {text}")


class _Table:
    """Typed access to one TOML table; errors name the file and dotted key."""

    def __init__(self, doc: Mapping[str, Any], path: Path, prefix: str) -> None:
        self.doc = dict(doc)
        self.path = path
        self.prefix = prefix

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, name: str, expected: str, value: Any) -> PipelineFileError:
        return PipelineFileError(
            f"got {value!r}", path=self.path, key=self.key(name), expected=expected
        )

    def check_keys(self, allowed: Iterable[str]) -> None:
        allowed = tuple(allowed)
        for k in self.doc:
            if k not in allowed:
                raise PipelineFileError(
                    "got an unknown key",
                    path=self.path,
                    key=self.key(k),
                    expected="one of " + ", ".join(allowed),
                )

    def bool(self, name: str, default: bool) -> bool:
        v = self.doc.get(name, default)
        if not isinstance(v, bool):
            raise self.fail(name, "true or false", v)
        return v

    def int(self, name: str, default: int | None, minimum: int = 0) -> int | None:
        v = self.doc.get(name, default)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            what = (
                "a non-negative integer" if minimum == 0 else f"an integer >= {minimum}"
            )
            raise self.fail(name, what, v)
        return v

    def number(self, name: str) -> float | None:
        """A positive finite number, or None when absent."""
        v = self.doc.get(name)
        if v is None:
            return None
        if (
            isinstance(v, bool)
            or not isinstance(v, int | float)
            or not (math.isfinite(v) and v > 0)
        ):
            raise self.fail(name, "a positive number", v)
        return float(v)

    def str(
        self, name: str, default: str | None, choices: Sequence[str] = ()
    ) -> str | None:
        v = self.doc.get(name, default)
        if v is None:
            return None
        if not isinstance(v, str):
            raise self.fail(name, "a string", v)
        if choices and v not in choices:
            raise self.fail(name, "one of " + ", ".join(map(repr, choices)), v)
        return v

    def strings(
        self,
        name: str,
        default: Sequence[str],
        choices: Sequence[str] = (),
        nonempty: bool = False,
    ) -> tuple[str, ...]:
        v = self.doc.get(name, list(default))
        what = (
            "a list of strings"
            if not choices
            else ("a list of " + ", ".join(map(repr, choices)))
        )
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.fail(name, what, v)
        if nonempty and not v:
            raise self.fail(name, "a non-empty list", v)
        for x in v:
            if choices and x not in choices:
                raise self.fail(name, what, x)
        if len(set(v)) != len(v):
            raise self.fail(name, what + " without repetitions", v)
        return tuple(v)

    def table(self, name: str) -> _Table:
        v = self.doc.get(name, {})
        if not isinstance(v, dict):
            raise self.fail(name, "a table", v)
        return _Table(v, self.path, f"{self.key(name)}.")

    def file(self, name: str) -> str | None:
        v = self.str(name, None)
        if not v:
            return None
        p = (self.path.parent / v).resolve()
        if not p.is_file():
            raise self.fail(
                name, f"an existing file (relative to {self.path.parent})", v
            )
        return str(p)


def _robot_ref(value: str, base: Path) -> str:
    """A bundled robot name stays a name; what looks like a path is resolved."""
    if value.endswith(".toml") or "/" in value or os.sep in value:
        return str((base / value).resolve())
    return value


def load_pipeline(path: str | os.PathLike[str]) -> Pipeline:
    """Read and validate a pipeline file.

    Parameters
    ----------
    path : path-like
        A TOML file (format in ``docs/batch.md``).

    Returns
    -------
    Pipeline

    Raises
    ------
    PipelineFileError
        The file is missing, not TOML, or a key is unknown or holds the wrong
        kind of value; the message names the file, the dotted key and what
        was expected.
    """
    p = Path(path).resolve()
    try:
        text = p.read_bytes()
    except OSError as err:
        raise PipelineFileError(
            f"cannot read the pipeline file ({err.strerror})", path=p
        ) from err
    try:
        doc = tomllib.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise PipelineFileError(f"not a valid TOML file: {err}", path=p) from err
    top = _Table(doc, p, "")
    top.check_keys(
        ("format_version", "pipeline", "input", "robot", *STEPS, "output", "batch")
    )
    version = doc.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise top.fail("format_version", str(FORMAT_VERSION), version)

    pipe = top.table("pipeline")
    pipe.check_keys(("name", "description", "steps"))
    steps = pipe.strings("steps", ("ingest", "fit"), STEPS, nonempty=True)
    steps = tuple(s for s in STEPS if s in steps)
    if "workcell" in steps and "fit" not in steps:
        raise pipe.fail(
            "steps",
            "'fit' when 'workcell' is given (it uses the fitted surfaces)",
            list(steps),
        )

    inp = top.table("input")
    inp.check_keys(("patterns", "exclude", "formats", "ignore_case"))
    from surfid.io import READERS

    spec = InputSpec(
        patterns=inp.strings("patterns", DEFAULT_PATTERNS, nonempty=True),
        exclude=inp.strings("exclude", ()),
        formats=inp.strings("formats", (), tuple(READERS)),
        ignore_case=inp.bool("ignore_case", True),
    )
    for key, pats in (("patterns", spec.patterns), ("exclude", spec.exclude)):
        for pat in pats:
            if not pat or pat.startswith("/") or ".." in pat.split("/"):
                raise inp.fail(key, "relative globs (no leading '/', no '..')", pat)

    rules_doc = doc.get("robot", [])
    if not isinstance(rules_doc, list):
        raise top.fail(
            "robot", "an array of tables [[robot]] with pattern and file", rules_doc
        )
    rules = []
    for i, rule_doc in enumerate(rules_doc):
        if not isinstance(rule_doc, dict):
            raise top.fail(f"robot[{i}]", "a table with pattern and file", rule_doc)
        rt = _Table(rule_doc, p, f"robot[{i}].")
        rt.check_keys(("pattern", "file"))
        pattern = rt.str("pattern", "**") or "**"
        robot = rt.str("file", None)
        if not robot:
            raise rt.fail("file", "a bundled robot name or a robot TOML path", robot)
        ref = _robot_ref(robot, p.parent)
        if os.path.isabs(ref) and not Path(ref).is_file():
            raise rt.fail(
                "file", f"an existing robot TOML (relative to {p.parent})", robot
            )
        rules.append(RobotRule(pattern=pattern, robot=ref))
    if not any(r.pattern in ("**", "**/*") for r in rules):
        rules.append(RobotRule(pattern="**", robot="irb2000"))

    ing = top.table("ingest")
    ing.check_keys(("skip_bad_lines", "time_repair", "split_runs", "write_session"))
    ingest = IngestStep(
        skip_bad_lines=ing.bool("skip_bad_lines", False),
        time_repair=ing.str("time_repair", "error", TIME_REPAIRS) or "error",
        split_runs=ing.bool("split_runs", False),
        write_session=ing.bool("write_session", True),
    )
    pay = top.table("payload")
    pay.check_keys(("apply", "required", "mount"))
    payload = PayloadStep(
        apply=pay.bool("apply", False),
        required=pay.bool("required", False),
        mount=pay.bool("mount", False),
    )
    ft = top.table("fit")
    ft.check_keys(
        (
            "kinds",
            "seed",
            "nominal",
            "distance_threshold_mm",
            "angle_threshold_deg",
            "min_inliers",
            "max_surfaces",
            "flatness_tolerance_mm",
            "max_radius_m",
            "write_html",
            "write_mesh",
            "write_mcap",
            "write_cell",
        )
    )
    dist = ft.number("distance_threshold_mm")
    angle = ft.number("angle_threshold_deg")
    flat = ft.number("flatness_tolerance_mm")
    fit = FitStep(
        kinds=ft.strings("kinds", KINDS, KINDS, nonempty=True),
        seed=ft.int("seed", 0) or 0,
        nominal=ft.file("nominal"),
        distance_threshold=None if dist is None else dist * 1e-3,
        angle_threshold=None if angle is None else math.radians(angle),
        min_inliers=ft.int("min_inliers", None, minimum=1),
        max_surfaces=ft.int("max_surfaces", None, minimum=1),
        flatness_tolerance=None if flat is None else flat * 1e-3,
        max_radius=ft.number("max_radius_m"),
        write_html=ft.bool("write_html", True),
        write_mesh=ft.bool("write_mesh", True),
        write_mcap=ft.bool("write_mcap", True),
        write_cell=ft.bool("write_cell", True),
    )
    wc = top.table("workcell")
    wc.check_keys(("rapid", "ros2"))
    workcell = WorkcellStep(rapid=wc.bool("rapid", False), ros2=wc.bool("ros2", False))
    out = top.table("output")
    out.check_keys(("summary_csv", "summary_parquet", "index_html"))
    output = OutputSpec(
        summary_csv=out.bool("summary_csv", True),
        summary_parquet=out.bool("summary_parquet", True),
        index_html=out.bool("index_html", True),
    )
    bt = top.table("batch")
    bt.check_keys(("session_timeout_s",))
    timeout = bt.doc.get("session_timeout_s", DEFAULT_SESSION_TIMEOUT_S)
    if (
        isinstance(timeout, bool)
        or not isinstance(timeout, int | float)
        or not (math.isfinite(timeout) and timeout >= 0)
    ):
        raise bt.fail(
            "session_timeout_s", "a number of seconds >= 0 (0: no limit)", timeout
        )
    return Pipeline(
        path=str(p),
        name=pipe.str("name", p.stem) or p.stem,
        description=pipe.str("description", "") or "",
        steps=steps,
        input=spec,
        robots=tuple(rules),
        ingest=ingest,
        payload=payload,
        fit=fit,
        workcell=workcell,
        output=output,
        batch=BatchSettings(session_timeout_s=float(timeout)),
    )


DEFAULT_PIPELINE = "lab_session.toml"
"""The pipeline ``surfid batch`` runs without ``-p`` (a copy of
``pipelines/lab_session.toml`` shipped in the package)."""


def default_pipeline_path() -> Path:
    """The bundled default pipeline file (``surfid/batch/data/lab_session.toml``).

    Raises
    ------
    PipelineError
        The package was installed without its data files.
    """
    from importlib import resources

    path = Path(str(resources.files("surfid.batch") / "data" / DEFAULT_PIPELINE))
    if not path.is_file():
        raise PipelineError(
            f"{path}: the bundled default pipeline is missing (surfid installed "
            "without its package data); give a pipeline file with -p"
        )
    return path
