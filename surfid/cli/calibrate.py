"""``surfid calibrate``: identify the payload, or the work-cell frames.

The group lives here. ``payload`` is defined in this module; other
calibrations live in their own modules and are listed in
:data:`SUBCOMMANDS`, imported only when run or listed (``workcell`` from
``surfid.cli.workcell``). Heavy imports (numpy, the calibration code, the
readers) happen inside the command bodies.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
from pathlib import Path

import click

from surfid.cli.options import json_opt, overwrite_opt, robot_opt, strict_opt

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "workcell": ("surfid.cli.workcell", "workcell"),
}
"""Subcommands defined in other modules: name -> (module, attribute)."""


def _found(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


class _CalibrateGroup(click.Group):
    """The group, with the subcommands of :data:`SUBCOMMANDS` loaded lazily."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        extra = {n for n, (mod, _) in SUBCOMMANDS.items() if _found(mod)}
        return sorted(set(super().list_commands(ctx)) | extra)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        cmd = super().get_command(ctx, cmd_name)
        if cmd is None and cmd_name in SUBCOMMANDS:
            mod, attr = SUBCOMMANDS[cmd_name]
            if _found(mod):
                cmd = getattr(importlib.import_module(mod), attr, None)
        return cmd


@click.group(cls=_CalibrateGroup)
def calibrate() -> None:
    """Identify the payload or the work-cell frames from logs.

    Example: surfid calibrate payload q5_sweep.txt -o payload.toml
    """


def read_logs(path: str, robot, *, strict: bool = False):
    """Read every run of a log (the readers' registry picks the format)."""
    from surfid.io import read_log
    from surfid.io.base import ReadOptions

    return read_log(path, robot, options=ReadOptions(strict=strict))


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`surfid._files.atomic_write_text`).

    Raises
    ------
    OutputPathError
        The file cannot be written there (one line naming the path).
    """
    from surfid._files import atomic_write_text

    atomic_write_text(path, text)


def _pm(value: float, std: float, scale: float, fmt: str) -> str:
    if math.isnan(value):
        return "unobservable"
    text = f"{value / scale:{fmt}}" + ("" if math.isnan(std) else f" ± {std / scale:.2g}")
    return text.replace("-0.00 ", "0.00 ") if text.startswith("-0.00 ") else text


def _ranges_text(ranges, limit: int = 8) -> str:
    parts = [f"{a:.2f}-{b:.2f} s" + (f" (run {r})" if r else "") for r, a, b in ranges[:limit]]
    if len(ranges) > limit:
        parts.append(f"... {len(ranges) - limit} more")
    return ", ".join(parts)


def _report(cal, robot_label: str) -> str:
    """Human-readable report: kg, mm, N, N·m."""
    fit, sel, th = cal.fit, cal.selection, cal.thesis
    mm = 1e-3
    lines = [
        f"payload from {cal.source or 'log'} (robot {robot_label})",
        f"samples: {sel.n_selected} quasi-static free-air of {sel.n_total} "
        f"({sel.n_moving} moving, {sel.n_contact} in contact, {sel.n_invalid} invalid, "
        f"{sel.n_edges} at stretch edges, {sel.n_outliers} outliers); "
        f"{len(sel.ranges)} stretches, {sel.duration:.1f} s",
        f"  time ranges: {_ranges_text(sel.ranges)}",
    ]
    lines += [f"  note: {m}" for m in sel.messages]
    lines += [
        "",
        f"{'':11}{'least squares (1 sigma)':>26}{'thesis eqs. 5-6':>28}{'nominal':>10}",
    ]
    th_mass = "-" if th is None else _pm(th.mass, th.mass_std, 1.0, ".4f")
    lines.append(f"{'mass [kg]':11}{_pm(fit.mass, fit.mass_std, 1.0, '.4f'):>26}"
                 f"{th_mass:>28}{cal.nominal.mass:>10.4f}")
    for i, axis in enumerate("xyz"):
        th_txt = "-"
        if axis == "z" and th is not None:
            th_txt = _pm(th.lever, th.lever_std, mm, ".2f")
            th_txt += "" if th_txt == "unobservable" else " (lever)"
        lines.append(f"{'cog ' + axis + ' [mm]':11}"
                     f"{_pm(fit.cog[i], fit.cog_std[i], mm, '.2f'):>26}"
                     f"{th_txt:>28}{cal.nominal.cog[i] / mm:>10.2f}")
    cond = f"{fit.condition_number:.3g}"
    if fit.rank < fit.values.size:
        cond += " (rank deficient)"
    lines += [
        "",
        f"rank {fit.rank}/10, condition number {cond} (column-scaled, noise-weighted)",
        "residual RMS vs sensor noise: " + ", ".join(
            f"{n} {r:.3g}/{s:.3g}" for n, r, s in zip(
                ("fx", "fy", "fz", "mx", "my", "mz"), fit.residual_rms, cal.noise, strict=True)
        ) + " [N, N·m]",
    ]
    ratio = cal.residual_to_noise
    if any(r > 1.5 for r in ratio if not math.isnan(r)):
        lines.append("  warning: residuals exceed the noise: model mismatch (mount rotation, "
                     "kinematics, drift or contacts); try --mount")
    b = fit.bias
    lines.append("bias beyond the reset convention: force ["
                 + ", ".join("-" if math.isnan(x) else f"{x:.3f}" for x in b[:3])
                 + "] N, torque ["
                 + ", ".join("-" if math.isnan(x) else f"{x:.4f}" for x in b[3:]) + "] N·m")
    if fit.unobservable:
        lines.append("unobservable (not printed): " + ", ".join(fit.unobservable_names()))
        structural = [u for u in fit.unobservable if math.isnan(u.std_error)]
        for reason in dict.fromkeys(u.reason for u in structural):
            lines.append(f"  why: {reason}")
        for u in structural:
            partners = ", ".join(u.confounded_with)
            lines.append(f"  {u.parameter}: " + (f"confounded with {partners}" if partners
                                                 else "never excited"))
        for u in fit.unobservable:
            if not math.isnan(u.std_error):
                lines.append(f"  {u.parameter}: {u.reason}")
        lines.append("  (mc = mass x cog; record more orientations of gravity in S, "
                     "see docs/wrench.md)")
    else:
        lines.append("unobservable: none")
    if cal.mount is not None:
        mf = cal.mount
        if mf.determined:
            rv = [math.degrees(x) for x in mf.rotation_vector]
            sd = max(math.degrees(x) for x in mf.rotation_vector_std)
            lines.append(f"sensor mount: misalignment {math.degrees(mf.angle):.3f}°, "
                         f"rotation vector [{rv[0]:.3f}, {rv[1]:.3f}, {rv[2]:.3f}]° "
                         f"(± {sd:.2g}°) in S (mass from the mount fit {mf.mass:.4f} kg; "
                         "not applied: the robot file holds only rotation_z_deg)")
        else:
            names = ", ".join(u.parameter for u in mf.unobservable)
            why = mf.unobservable[0].reason if mf.unobservable else ""
            lines.append(f"sensor mount: not determined ({names} unobservable)")
            lines.append(f"  why: {why}")
    return "\n".join(lines)


@calibrate.command("payload")
@click.argument("log", type=click.Path(exists=True, dir_okay=True, path_type=Path))
@robot_opt
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the identified [payload] section (TOML) here.")
@click.option("--mount", is_flag=True,
              help="Also estimate a small rotation of the sensor mount.")
@click.option("--max-speed", type=float, default=2.0, show_default=True,
              help="Quasi-static: joint speed below this [deg/s].")
@click.option("--contact-force", type=float, default=3.0, show_default=True,
              help="Samples whose nominally compensated force deviates more [N] are contacts.")
@click.option("--cog-tol", type=float, default=2.0, show_default=True,
              help="A COG component with a larger standard error [mm] is not reported.")
@overwrite_opt
@strict_opt
@json_opt
def payload(log: Path, robot_name: str, output: Path | None, mount: bool, max_speed: float,
            contact_force: float, cog_tol: float, overwrite: bool, strict: bool,
            as_json: bool) -> None:
    """Identify mass, centre of gravity and sensor offsets from free-air samples.

    Any log works: quasi-static samples without contact are selected. Prints
    the least-squares estimate with standard errors (kg, mm), rank, condition
    number, residuals against the sensor noise and the thesis' method side
    by side; parameters the poses do not determine are reported as
    unobservable instead of as numbers. --json gives SI units. -o refuses to
    write an undetermined payload.

    Example: surfid calibrate payload q5_sweep.txt --robot irb2000 -o payload.toml
    """
    from surfid.calibration import Resolution, calibrate_payload
    from surfid.cli.options import load_robot_or_fail
    from surfid.units import DEG, MM

    if cog_tol <= 0:
        raise click.BadParameter("expected a positive length [mm]", param_hint="--cog-tol")
    if max_speed <= 0:
        raise click.BadParameter("expected a positive speed [deg/s]", param_hint="--max-speed")
    if contact_force <= 0:
        raise click.BadParameter("expected a positive force [N]", param_hint="--contact-force")
    if output is not None:
        from surfid._files import check_output_path, guard_outputs, input_paths

        check_output_path(output)
        guard_outputs([output], input_paths(log, robot_name))
        if output.exists() and not overwrite:
            raise click.ClickException(f"{output}: exists (use --overwrite to replace it)")
    model = load_robot_or_fail(robot_name)
    from surfid.errors import SurfidError, name_input

    logs = read_logs(str(log), model, strict=strict)
    try:
        cal = calibrate_payload(model, logs, mount=mount, max_speed=max_speed * DEG,
                                contact_force=contact_force,
                                resolution=Resolution(cog=cog_tol * MM))
    except SurfidError as err:  # "only 3 quasi-static samples ...": say in which log
        raise name_input(err, log) from None
    if as_json:
        d = cal.to_dict()
        d["robot"] = model.name
        d["output"] = None if output is None else str(output)
        click.echo(json.dumps(d, indent=2))
    else:
        click.echo(_report(cal, model.name))
    if output is not None:
        try:
            text = cal.to_toml()  # raises CalibrationError if not determined
        except SurfidError as err:
            raise name_input(err, log) from None
        write_atomic(output, text)
        if not as_json:
            click.echo(f"wrote {output}")
