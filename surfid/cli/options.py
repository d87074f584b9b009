"""Options shared by several commands, defined once and applied as decorators."""

from __future__ import annotations

import click

robot_opt = click.option(
    "--robot",
    "robot_name",
    default="irb2000",
    show_default=True,
    metavar="NAME|FILE",
    help="Bundled robot name or path to a robot description TOML.",
)
json_opt = click.option(
    "--json", "as_json", is_flag=True, help="Machine-readable JSON on stdout (SI units)."
)
seed_opt = click.option(
    "--seed", type=int, default=0, show_default=True, help="Seed of every random step."
)
overwrite_opt = click.option(
    "--overwrite", is_flag=True, help="Replace existing outputs."
)


def read_options_opt(func):
    """The readers' defect handling (``surfid.io.base.ReadOptions``) as three options:
    ``--skip-bad-lines``, ``--time-repair`` and ``--split-runs``."""
    for opt in reversed((
        click.option("--skip-bad-lines", is_flag=True,
                     help="Skip (and report) data lines with the wrong number of fields."),
        click.option("--time-repair", type=click.Choice(["error", "split", "repair"]),
                     default="error", show_default=True,
                     help="Non-monotonic or duplicated stamps: fail, start a new run, "
                          "or drop."),
        click.option("--split-runs", is_flag=True,
                     help="Split concatenated runs (time restarting) into separate runs."),
    )):
        func = opt(func)
    return func


strict_opt = click.option(
    "--strict", is_flag=True,
    help="Refuse an MCAP file cut short (no summary or footer) instead of recovering "
         "its complete messages with a warning.")


def make_read_options(skip_bad_lines: bool, time_repair: str, split_runs: bool,
                      strict: bool = False):
    """``ReadOptions`` from the values of :func:`read_options_opt` and ``--strict``."""
    from surfid.io.base import ReadOptions

    return ReadOptions(skip_bad_lines=skip_bad_lines, time_repair=time_repair,  # type: ignore[arg-type]
                       split_runs=split_runs, strict=strict)


def parse_floats(value: str, n: int, name: str) -> list[float]:
    """Parse ``"a,b,c"`` into ``n`` floats, or raise ``click.BadParameter``."""
    parts = [p for p in value.replace(" ", "").split(",") if p]
    try:
        vals = [float(p) for p in parts]
    except ValueError as err:
        raise click.BadParameter(f"expected {n} comma-separated numbers, got {value!r}",
                                 param_hint=name) from err
    if len(vals) != n:
        raise click.BadParameter(f"expected {n} comma-separated numbers, got {len(vals)}",
                                 param_hint=name)
    return vals


def load_robot_or_fail(name: str):
    """Load a robot description (errors propagate as SurfidError)."""
    from surfid.robot import load_robot

    return load_robot(name)
