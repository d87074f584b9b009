"""``surfid simulate``: synthetic lab logs with ground truth.

``surfid simulate --scene ... -o LOG`` runs a probing session;
``surfid simulate payload-sweep -o LOG`` the thesis' q5 sweep. Both write
LOG in a lab format and ``LOG.truth.json`` next to it, each atomically
(temporary file, then rename); nothing is written if the simulation fails, and
an output that is one of the inputs (scene, trajectory, robot file) is refused.
numpy and the simulator are imported inside the command bodies.
"""

from __future__ import annotations

from pathlib import Path

import click

from surfid.cli.options import overwrite_opt, robot_opt, seed_opt

FORMATS = ("exc", "mat", "plog")
_EXT = {".txt": "exc", ".log": "exc", ".dat": "exc", ".mat": "mat", ".plog": "plog"}


def _format_for(output: Path, fmt: str | None) -> str:
    if fmt is not None:
        return fmt
    found = _EXT.get(output.suffix.lower())
    if found is None:
        raise click.BadParameter(
            f"cannot tell the format from {output.name!r}: give --format "
            f"({', '.join(FORMATS)}) or end the name in .txt, .mat or .plog",
            param_hint="--format")
    return found


def truth_path(output: Path) -> Path:
    """Where the truth goes: ``LOG.truth.json`` next to ``LOG``."""
    return output.with_name(output.name + ".truth.json")


def _check_outputs(output: Path, overwrite: bool, inputs: tuple = ()) -> None:
    from surfid._files import check_output_path, guard_outputs, input_paths

    check_output_path(output)
    guard_outputs([output, truth_path(output)], input_paths(*inputs))
    for p in (output, truth_path(output)):
        if p.exists() and not overwrite:
            raise click.ClickException(f"{p}: exists (use --overwrite to replace it)")
    if not output.parent.exists():
        raise click.ClickException(f"{output.parent}: no such folder")


def write_result(result, output: Path, robot, fmt: str) -> None:
    """Write the log in ``fmt`` and the truth next to it (each atomically).

    Both are written under temporary names first; the truth is renamed into
    place just before the log, so a failure leaves neither file half-written
    and a reader never sees a log without its truth.
    """
    import os

    from surfid._files import output_error, temp_path
    from surfid.io import write_log

    tmp = Path(str(temp_path(output, ".partial")) + output.suffix)
    truth = truth_path(output)
    truth_tmp = temp_path(truth)
    try:
        kwargs = {}
        if fmt == "plog":
            kwargs = {"force_t": result.force_t, "force_raw": result.force_wrench}
        write_log(result.log, tmp, robot, format=fmt, **kwargs)
        result.write_truth(truth_tmp)
        try:
            os.replace(truth_tmp, truth)
            os.replace(tmp, output)
        except OSError as err:
            raise output_error(err, output) from err
    finally:
        for p in (tmp, truth_tmp):
            if p.exists():
                p.unlink()


def _echo_summary(result, output: Path, fmt: str) -> None:
    import numpy as np

    tr = result.truth
    log = result.log
    msg = (f"wrote {output} ({fmt}, {log.n} samples, {log.duration:.2f} s) and "
           f"{truth_path(output).name}")
    click.echo(msg)
    if tr.in_contact.any():
        fz = tr.contact_wrench[tr.in_contact, 2]
        click.echo(f"contact: {tr.in_contact.mean() * 100:.1f} % of samples, "
                   f"{len(tr.intervals)} interval(s); true Fz {np.mean(fz):.2f} ± "
                   f"{np.std(fz):.2f} N")
    else:
        click.echo("contact: none")
    for note in log.notes:
        click.echo(f"note: {note.message}", err=True)


@click.group(invoke_without_command=True, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--scene", metavar="NAME|FILE",
              help="Bundled scene (plane, cylinder, sphere, multi) or a scene TOML file.")
@click.option("--trajectory", "trajectory", metavar="circle|touch-and-go|raster|hold|FILE",
              help="Feed-forward: the thesis circle, the circle with a lift-off every "
                   "10 s (touch-and-go), a raster, hold (search and reorient only) or a "
                   "waypoint file. Default: raster for plane, sphere and multi, "
                   "touch-and-go otherwise.")
@click.option("--duration", type=float, default=None,
              help="Session length [s] (default: until the trajectory is done).")
@click.option("--speed", type=float, default=1.0, show_default=True,
              help="Trajectory speed factor (2: the thesis' double speed).")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default=None,
              help="Log format (default from the extension of -o).")
@click.option("--noise", type=float, default=None, metavar="SIGMA",
              help="White force noise [N] per sample (default 0.7; 0: no noise or drift).")
@seed_opt
@robot_opt
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="The log to write; the truth goes to OUTPUT.truth.json.")
@overwrite_opt
@click.pass_context
def simulate(ctx: click.Context, scene: str | None, trajectory: str | None,
             duration: float | None, speed: float, fmt: str | None, noise: float | None,
             seed: int, robot_name: str, output: Path | None, overwrite: bool) -> None:
    """Simulate force-controlled probing and write a lab log plus its truth.

    The thesis cell (IRB-2000, JR3, pen on a 0.35 N/mm spring) under the
    thesis controller at 5 ms, against bounded planes, cylinders and
    spheres; forces at 1 kHz with noise and drift. Deterministic for a seed.
    See docs/simulator.md.

    Example: surfid simulate --scene cylinder --trajectory circle --seed 1 -o cyl.txt
    """
    if ctx.invoked_subcommand is not None:
        return
    if scene is None or output is None:
        raise click.UsageError("give --scene and -o (or a subcommand: payload-sweep)")
    if speed <= 0:
        raise click.BadParameter("expected a positive factor", param_hint="--speed")
    if duration is not None and duration <= 0:
        raise click.BadParameter("expected a positive time [s]", param_hint="--duration")
    if noise is not None and noise < 0:
        raise click.BadParameter("expected a non-negative force [N]", param_hint="--noise")
    fmt = _format_for(output, fmt)
    _check_outputs(output, overwrite, (scene, trajectory, robot_name))

    from surfid.cli.options import load_robot_or_fail
    from surfid.sim import SensorNoise, load_scene, simulate_probing
    from surfid.sim.trajectory import default_trajectory, load_waypoints

    robot = load_robot_or_fail(robot_name)
    sc = load_scene(scene, robot)
    if trajectory is not None and trajectory not in ("circle", "touch-and-go", "raster", "hold"):
        traj = load_waypoints(robot, trajectory, speed=speed)
    else:
        traj = default_trajectory(robot, sc.name, kind=trajectory, speed=speed)
    if noise is None:
        sn = SensorNoise()
    elif noise == 0:
        sn = SensorNoise.none()
    else:
        sn = SensorNoise(force_sigma=noise)
    result = simulate_probing(robot, sc, traj, duration=duration, noise=sn, rng=seed,
                              meta={"trajectory": traj.name})
    write_result(result, output, robot, fmt)
    _echo_summary(result, output, fmt)


@simulate.command("payload-sweep")
@click.option("--dwell", type=float, default=2.0, show_default=True,
              help="Time at each pose [s].")
@click.option("--move-time", type=float, default=1.0, show_default=True,
              help="Time of each 10° move [s].")
@click.option("--format", "fmt", type=click.Choice(FORMATS), default=None,
              help="Log format (default from the extension of -o).")
@seed_opt
@robot_opt
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The log to write; the truth goes to OUTPUT.truth.json.")
@overwrite_opt
def payload_sweep(dwell: float, move_time: float, fmt: str | None, seed: int, robot_name: str,
                  output: Path, overwrite: bool) -> None:
    """The thesis' payload sweep: q5 from -90° to +90° in 10° steps, other joints 0.

    Free air, position control, a dwell at each pose (thesis 3.4); feed the
    log to `surfid calibrate payload`.

    Example: surfid simulate payload-sweep --seed 3 -o q5_sweep.txt
    """
    if dwell <= 0 or move_time <= 0:
        raise click.BadParameter("expected positive times [s]",
                                 param_hint="--dwell/--move-time")
    fmt = _format_for(output, fmt)
    _check_outputs(output, overwrite, (robot_name,))

    from surfid.cli.options import load_robot_or_fail
    from surfid.sim import simulate_payload_sweep

    robot = load_robot_or_fail(robot_name)
    try:
        result = simulate_payload_sweep(robot, dwell=dwell, move_time=move_time, rng=seed)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--move-time") from err
    write_result(result, output, robot, fmt)
    _echo_summary(result, output, fmt)
