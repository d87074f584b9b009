"""``surfid batch``: run a pipeline over whole lab archives (Dask)."""

from __future__ import annotations

import click

EXIT_SESSIONS_FAILED = 3
"""Exit status when the batch ran but at least one session failed."""


@click.command()
@click.argument(
    "input_dirs",
    nargs=-1,
    required=True,
    metavar="INPUT_DIR...",
    type=click.Path(exists=True, file_okay=False),
)
@click.option(
    "-p",
    "--pipeline",
    "pipeline_path",
    default=None,
    metavar="PIPELINE",
    type=click.Path(exists=True, dir_okay=False),
    help="Pipeline file (TOML), e.g. pipelines/lab_session.toml [default: the "
    "bundled lab_session pipeline, a copy of pipelines/lab_session.toml].",
)
@click.option(
    "-o",
    "--outdir",
    required=True,
    metavar="OUTDIR",
    type=click.Path(file_okay=False),
    help="Output folder; rerunning into it skips what is done and valid.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    metavar="N",
    help="Worker processes of the local cluster [default: one per core].",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    default=None,
    help="Use an existing Dask cluster, e.g. tcp://host:8786 (every worker "
    "must see the input and output paths).",
)
@click.option(
    "--progress/--no-progress",
    default=True,
    show_default=True,
    help="Progress bar on stderr.",
)
@click.option(
    "--prune",
    is_flag=True,
    help="Remove session folders whose input is no longer selected.",
)
@click.option(
    "--retry-failed",
    is_flag=True,
    help="Rerun the sessions that failed last time although nothing changed.",
)
@click.pass_context
def batch(
    ctx: click.Context,
    input_dirs: tuple[str, ...],
    pipeline_path: str | None,
    outdir: str,
    jobs: int | None,
    scheduler: str | None,
    progress: bool,
    prune: bool,
    retry_failed: bool,
) -> None:
    """Run a pipeline on every matching log below INPUT_DIR... (Dask).

    One task per session on a local cluster (one single-threaded worker
    process per core, loopback only) or on an existing cluster (--scheduler).
    Each session goes to OUTDIR/sessions/<id>/ with a manifest.json; failures
    are listed in OUTDIR/failures.csv (tracebacks in OUTDIR/logs/) and the
    batch goes on. OUTDIR/summary.parquet, summary.csv and index.html
    summarise every surface; a session whose fit identified no surface is a
    result ("no surface"), not a failure. A session running longer than the
    pipeline's [batch] session_timeout_s (default 1800 s) is stopped and
    recorded as timed out. Files that are not regular files (FIFOs, devices)
    and the batch's own outputs are skipped and listed. OUTDIR may lie inside
    an input folder but must not be one or hold one. Without -p the bundled
    lab_session pipeline runs. Exit status: 0 all sessions processed, 1 the
    batch could not run (bad pipeline file, no scheduler, OUTDIR refused), 3
    some sessions failed or timed out. See docs/batch.md.

    \b
    Example:
      surfid batch lab/2000-10 -p pipelines/lab_session.toml -o out/2000-10 -j 4
    """
    import logging

    from surfid.batch import run_batch

    if pipeline_path is None:
        from surfid.batch.pipeline_file import default_pipeline_path

        pipeline_path = str(default_pipeline_path())
        click.echo(
            "surfid batch: no -p given: running the bundled default pipeline "
            f"lab_session ({pipeline_path}; the same as pipelines/lab_session.toml)",
            err=True,
        )
    verbose = (ctx.obj or {}).get("verbose", 0)
    if (
        verbose == 0
    ):  # the scheduler runs in this process: no log noise about dead workers
        import distributed  # noqa: F401 - configures its loggers on import, first

        for name in (
            "distributed",
            "distributed.scheduler",
            "distributed.nanny",
            "distributed.worker",
            "distributed.core",
            "distributed.client",
        ):
            logging.getLogger(name).setLevel(logging.CRITICAL)
    if scheduler and jobs is not None:
        click.echo(
            "surfid batch: --jobs is ignored with --scheduler (the cluster decides)",
            err=True,
        )
    result = run_batch(
        list(input_dirs),
        pipeline_path,
        outdir,
        jobs=jobs,
        scheduler=scheduler,
        progress=progress,
        prune=prune,
        retry_failed=retry_failed,
        verbose=verbose >= 1,
    )
    n = len(result.sessions)
    known = sum(s.known for s in result.sessions)
    if n == 0:
        click.echo(
            "surfid batch: no file below "
            f"{', '.join(input_dirs)} matches the pipeline's [input].patterns",
            err=True,
        )
    for note in result.notes:
        click.echo(f"  {note}", err=True)
    no_surface = result.count_outcome("no surface")
    timed_out = result.count_outcome("timeout")
    click.echo(
        f"{n} session{'s' if n != 1 else ''}: {result.count('done')} done, "
        f"{result.count('skipped')} skipped (up to date), {result.n_failed} failed"
        + (f" ({timed_out} timed out)" if timed_out else "")
        + (
            f" ({known} as before, unchanged: --retry-failed reruns them)"
            if known
            else ""
        )
        + (f"; {no_surface} with no surface identified" if no_surface else "")
        + f" in {result.seconds:.1f} s; summary: {result.outdir}/index.html",
        err=True,
    )
    for s in result.sessions:
        if s.outcome == "no surface":
            click.echo(
                f"  no surface: {s.key} (diagnostic report in "
                f"{result.outdir}/sessions/{s.session_id}/)",
                err=True,
            )
    if not result.ok:
        for s in result.sessions:
            if s.status == "failed":
                click.echo(f"  failed: {s.key}: {s.error}", err=True)
        click.echo(
            f"see {result.outdir}/failures.csv and {result.outdir}/logs/", err=True
        )
        ctx.exit(EXIT_SESSIONS_FAILED)
