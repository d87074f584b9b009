"""What a pipeline file says, validated: the frozen :class:`Pipeline` and its steps.

:func:`surfid.batch.pipeline_file.load_pipeline` reads a file into these
classes (all importable from :mod:`surfid.batch.pipeline_file`); the format
is documented in ``pipelines/README.md`` and ``docs/batch.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from surfid.batch.files import file_sha256_or_none, json_sha256
from surfid.batch.globs import glob_match

FORMAT_VERSION = 1
"""Version of the pipeline file format this module reads."""

STEPS = ("ingest", "payload", "fit", "workcell")
"""Steps a pipeline can run, in the order they run."""

KINDS = ("plane", "cylinder", "sphere")
TIME_REPAIRS = ("error", "split", "repair")

DEFAULT_PATTERNS = ("*.txt", "*.log", "*.dat", "*.mat", "*.plog")
"""Input globs of a pipeline without ``[input].patterns``: every lab log format."""


@dataclass(frozen=True, slots=True, kw_only=True)
class InputSpec:
    """Which files below an input folder are sessions.

    Attributes
    ----------
    patterns : tuple of str
        Globs on the path relative to the input folder (``/``-separated;
        ``**`` spans folders; a pattern without ``/`` matches the file name
        at any depth).
    exclude : tuple of str
        Globs of files to leave out.
    formats : tuple of str
        Formats accepted (a matching file in another format fails); empty
        means every format surfid reads.
    ignore_case : bool
        Match the globs case-insensitively.
    """

    patterns: tuple[str, ...] = DEFAULT_PATTERNS
    exclude: tuple[str, ...] = ()
    formats: tuple[str, ...] = ()
    ignore_case: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class RobotRule:
    """Robot description for the sessions whose relative path matches ``pattern``."""

    pattern: str
    robot: str
    """Bundled robot name or absolute path of a robot TOML."""


@dataclass(frozen=True, slots=True, kw_only=True)
class IngestStep:
    """Read the log (defect handling) and optionally store it as session files."""

    skip_bad_lines: bool = False
    time_repair: str = "error"
    split_runs: bool = False
    write_session: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadStep:
    """Identify the payload from the session's free-air samples."""

    apply: bool = False
    """Use the identified payload (mass, COG) for this session's fit."""
    required: bool = False
    """Fail the session when the payload cannot be identified (else warn)."""
    mount: bool = False
    """Also estimate a small rotation of the sensor mount."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FitStep:
    """Identify surfaces (:func:`surfid.pipeline.run_fit`).

    ``None`` thresholds keep the defaults of :class:`surfid.pipeline.FitOptions`.
    """

    kinds: tuple[str, ...] = KINDS
    seed: int = 0
    nominal: str | None = None
    """Absolute path of a nominal-placement file, or None."""
    distance_threshold: float | None = None
    """Inlier limit on the orthogonal distance [m] (``distance_threshold_mm``)."""
    angle_threshold: float | None = None
    """Inlier limit on the normal angle [rad] (``angle_threshold_deg`` in the file)."""
    min_inliers: int | None = None
    max_surfaces: int | None = None
    flatness_tolerance: float | None = None
    """Systematic floor of the model selection [m] (``flatness_tolerance_mm``),
    the floor whatever the chord; None: the robot description's ``accuracy``,
    ``min(flatness_mm, flatness_relative * chord)``."""
    max_radius: float | None = None
    """Largest radius identified as a cylinder or sphere [m] (``max_radius_m``)."""
    write_html: bool = True
    write_mesh: bool = True
    write_mcap: bool = True
    write_cell: bool = True

    def options(self):
        """The :class:`surfid.pipeline.FitOptions` of this step."""
        from surfid.pipeline import FitOptions

        given = {
            "distance_threshold": self.distance_threshold,
            "angle_threshold": self.angle_threshold,
            "min_inliers": self.min_inliers,
            "max_surfaces": self.max_surfaces,
            "flatness_tolerance": self.flatness_tolerance,
            "max_radius": self.max_radius,
        }
        return FitOptions(
            **{k: v for k, v in given.items() if v is not None},
            write_html=self.write_html,
            write_mesh=self.write_mesh,
            write_mcap=self.write_mcap,
            write_cell=self.write_cell,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class WorkcellStep:
    """Collect the object frames of every surface fitted in the batch (batch level).

    Writes ``OUTDIR/workcell/cell.toml`` (:func:`surfid.cell.files.cell_toml`),
    optionally a RAPID module and ROS 2 static transforms. Frames are named
    after their session.
    """

    rapid: bool = False
    ros2: bool = False


DEFAULT_SESSION_TIMEOUT_S = 1800.0
"""Default of ``[batch] session_timeout_s``: half an hour for one session."""


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchSettings:
    """How the batch runs its sessions (not part of a session's hash).

    Attributes
    ----------
    session_timeout_s : float
        A session still running after this many seconds [s] is stopped and
        recorded as timed out (``failures.csv`` kind ``timeout``); 0: no limit.
    """

    session_timeout_s: float = DEFAULT_SESSION_TIMEOUT_S


@dataclass(frozen=True, slots=True, kw_only=True)
class OutputSpec:
    """Batch-level outputs."""

    summary_csv: bool = True
    summary_parquet: bool = True
    index_html: bool = True


@dataclass(frozen=True, slots=True, kw_only=True)
class Pipeline:
    """A validated pipeline file (see ``docs/batch.md``).

    Attributes
    ----------
    path : str
        The pipeline file (absolute).
    name, description : str
    steps : tuple of str
        Steps to run, in :data:`STEPS` order.
    input : InputSpec
    robots : tuple of RobotRule
        First matching rule wins; a final catch-all is the bundled irb2000
        unless a rule already matches everything.
    ingest, payload, fit, workcell : step settings
    output : OutputSpec
    batch : BatchSettings
    """

    path: str
    name: str
    description: str = ""
    steps: tuple[str, ...] = ("ingest", "fit")
    input: InputSpec = field(default_factory=InputSpec)
    robots: tuple[RobotRule, ...] = (RobotRule(pattern="**", robot="irb2000"),)
    ingest: IngestStep = field(default_factory=IngestStep)
    payload: PayloadStep = field(default_factory=PayloadStep)
    fit: FitStep = field(default_factory=FitStep)
    workcell: WorkcellStep = field(default_factory=WorkcellStep)
    output: OutputSpec = field(default_factory=OutputSpec)
    batch: BatchSettings = field(default_factory=BatchSettings)

    def session_config(self) -> dict[str, Any]:
        """What determines a session's outputs (hashed into its manifest)."""
        return {
            "format_version": FORMAT_VERSION,
            "steps": [s for s in self.steps if s != "workcell"],
            "formats": list(self.input.formats),
            # the read options also apply to the payload step
            "ingest": asdict(self.ingest)
            if {"ingest", "payload"} & set(self.steps)
            else None,
            "payload": asdict(self.payload) if "payload" in self.steps else None,
            "fit": asdict(self.fit) if "fit" in self.steps else None,
            "nominal_sha256": file_sha256_or_none(self.fit.nominal)
            if "fit" in self.steps
            else None,
        }

    @property
    def sha256(self) -> str:
        """SHA-256 of :meth:`session_config` (canonical JSON)."""
        return json_sha256(self.session_config())

    def robot_for(self, relpath: str) -> str:
        """The robot (name or path) of the session at ``relpath``."""
        for rule in self.robots:
            if glob_match(rule.pattern, relpath, self.input.ignore_case):
                return rule.robot
        return "irb2000"
