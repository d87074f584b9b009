"""Run a pipeline over whole lab archives, locally or on a Dask cluster.

:func:`load_pipeline` reads a pipeline file (TOML; ``pipelines/README.md``,
``docs/batch.md``) into a frozen :class:`Pipeline`. :func:`run_batch` finds
every matching log below the input folders and submits one task per session
(:func:`run_session`) to a Dask ``distributed`` client: a new
:class:`~distributed.LocalCluster` of single-threaded worker processes on the
loopback interface, or an existing cluster given by its scheduler address,
with one code path for both.

Each session is written into its own folder ``OUTDIR/sessions/<id>/``, built
under a temporary name and renamed into place, with a ``manifest.json``
(input SHA-256, pipeline hash, robot hash, surfid version, the SHA-256 of
every output). A rerun skips the sessions whose manifest still matches and
redoes the others, so a batch killed at any moment and run again ends with
the outputs of an uninterrupted run. A file that fails, or crashes its
worker, is listed in ``OUTDIR/failures.csv`` with its traceback in
``OUTDIR/logs/<id>.log``, and the batch goes on; so does one that runs longer
than ``[batch] session_timeout_s`` (stopped, recorded as timed out). The summary
(``summary.parquet``, ``summary.csv``, ``index.html``) is written last, each
file atomically.

Modules: :mod:`~surfid.batch.pipeline_file` (the pipeline format),
:mod:`~surfid.batch.session` (discovery, one session on a worker),
:mod:`~surfid.batch.engine` (the Dask client, gathering, failures),
:mod:`~surfid.batch.summary` (tables and index page),
:mod:`~surfid.batch.files` (hashes, atomic writes).
"""

from surfid.batch.engine import BatchResult, dask_client, execute, run_batch, run_guarded
from surfid.batch.files import atomic_write_bytes, clean_stale, file_sha256
from surfid.batch.pipeline_file import (
    DEFAULT_SESSION_TIMEOUT_S,
    FORMAT_VERSION,
    STEPS,
    BatchSettings,
    FitStep,
    IngestStep,
    InputSpec,
    OutputSpec,
    PayloadStep,
    Pipeline,
    PipelineFileError,
    RobotRule,
    WorkcellStep,
    default_pipeline_path,
    load_pipeline,
)
from surfid.batch.session import (
    MANIFEST_VERSION,
    KnownFailure,
    SessionResult,
    SessionTask,
    compact_report,
    discover_sessions,
    is_batch_outdir,
    run_session,
    session_id,
    verify_session,
)
from surfid.batch.summary import (
    overview_png,
    render_index,
    summary_frame,
    summary_rows,
    write_summary,
)

__all__ = [
    "DEFAULT_SESSION_TIMEOUT_S",
    "FORMAT_VERSION",
    "MANIFEST_VERSION",
    "STEPS",
    "BatchResult",
    "BatchSettings",
    "FitStep",
    "IngestStep",
    "InputSpec",
    "KnownFailure",
    "OutputSpec",
    "PayloadStep",
    "Pipeline",
    "PipelineFileError",
    "RobotRule",
    "SessionResult",
    "SessionTask",
    "WorkcellStep",
    "atomic_write_bytes",
    "clean_stale",
    "compact_report",
    "dask_client",
    "default_pipeline_path",
    "discover_sessions",
    "execute",
    "file_sha256",
    "is_batch_outdir",
    "load_pipeline",
    "overview_png",
    "render_index",
    "run_batch",
    "run_guarded",
    "run_session",
    "session_id",
    "summary_frame",
    "summary_rows",
    "verify_session",
    "write_summary",
]
