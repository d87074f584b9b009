"""The ``surfid`` command line (click).

Commands are loaded lazily from their own modules (``surfid.cli.<module>``),
so ``surfid --help`` imports neither numpy nor any other heavy library. Every
:class:`~surfid.errors.SurfidError` is turned into a one-line message and exit
status 1 (add ``-vv`` for the traceback); an error class may carry its own
``exit_code`` (:class:`~surfid.errors.NoSurfaceError`: 3).
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import os
import sys

import click

from surfid import __version__

# numpy's madvise(MADV_HUGEPAGE) on large arrays makes filling fresh memory
# several times slower on some VMs; the CLI's arrays are large and short-lived.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")

EXIT_ERROR = 1
"""Exit status of an error (a one-line ``Error: ...`` on stderr)."""
EXIT_USAGE = 2
"""Exit status of a usage error (bad option or argument)."""
EXIT_NO_SURFACE = 3
"""Exit status of ``surfid fit`` when it ran and wrote its diagnostic report but
identified no surface (``surfid batch``: some sessions failed)."""

# command name -> (module, attribute, one-line help shown by --help)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "robot": ("surfid.cli.robot", "robot",
              "Show the robot model; forward and inverse kinematics."),
    "ingest": ("surfid.cli.ingest", "ingest",
               "Convert lab logs into canonical session files (MCAP)."),
    "info": ("surfid.cli.ingest", "info", "Summarise a session file or a lab log."),
    "calibrate": ("surfid.cli.calibrate", "calibrate",
                  "Identify the payload or the work-cell frames."),
    "simulate": ("surfid.cli.simulate", "simulate",
                 "Simulate force-controlled probing; write lab logs."),
    "fit": ("surfid.cli.fit", "fit", "Identify surfaces in a log or session; write the report."),
    "batch": ("surfid.cli.batch", "batch", "Run a pipeline over whole lab archives (Dask)."),
}


class LazyGroup(click.Group):
    """A group whose subcommands are imported only when they are run."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return [
            name
            for name, (mod, _, _) in COMMANDS.items()
            if importlib.util.find_spec(mod) is not None
        ]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        mod_name, attr, short = COMMANDS[cmd_name]
        if ctx.resilient_parsing or _help_listing(ctx):
            # listing for --help: do not import the module
            return click.Command(cmd_name, help=short, short_help=short)
        if importlib.util.find_spec(mod_name) is None:
            return None
        return getattr(importlib.import_module(mod_name), attr)

    def invoke(self, ctx: click.Context):
        from surfid.errors import SurfidError

        try:
            return super().invoke(ctx)
        except SurfidError as err:
            verbosity = (ctx.obj or {}).get("verbose", 0)
            if verbosity >= 2:
                raise
            exc = click.ClickException(str(err))
            exc.exit_code = getattr(err, "exit_code", EXIT_ERROR)
            raise exc from err
        except MissingDependencyError as err:
            raise click.ClickException(str(err)) from err


def _help_listing(ctx: click.Context) -> bool:
    # True while click formats the group's own help (command list)
    return getattr(ctx, "_surfid_listing", False)


class MissingDependencyError(RuntimeError):
    """A required library (e.g. open3d and its system library) cannot be loaded."""


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="surfid")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (-vv: tracebacks).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors on stderr.")
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """surfid: identify surfaces from force-controlled robot probing logs.

    Lab logs (Exc_handler text/.mat, Pålsjö .plog, ROS 2 MCAP bags) in,
    identified planes, cylinders and spheres, meshes, reports and work-cell
    calibration out. Human output is in mm and degrees; --json output is SI.

    Example: surfid fit sample_logs/thesis_cylinder.txt -o out/cylinder
    """
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose
    levels = (logging.WARNING, logging.INFO, logging.DEBUG)
    level = logging.ERROR if quiet else levels[min(verbose, 2)]
    logging.basicConfig(level=level, stream=sys.stderr, format="surfid: %(message)s")


_orig_format_commands = main.format_commands


def _format_commands(ctx: click.Context, formatter: click.HelpFormatter) -> None:
    ctx._surfid_listing = True  # type: ignore[attr-defined]
    try:
        _orig_format_commands(ctx, formatter)
    finally:
        ctx._surfid_listing = False  # type: ignore[attr-defined]


main.format_commands = _format_commands  # type: ignore[method-assign]
