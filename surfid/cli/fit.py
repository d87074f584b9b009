"""``surfid fit``: identify the surfaces in a log or session and write the report.

Numpy and the pipeline are imported inside the command body, so ``surfid
--help`` stays light.
"""

from __future__ import annotations

import json
import sys

import click

from surfid.cli.options import (
    json_opt,
    make_read_options,
    overwrite_opt,
    read_options_opt,
    robot_opt,
    seed_opt,
    strict_opt,
)

KIND_NAMES = ("plane", "cylinder", "sphere")


def _kinds(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    parts = tuple(dict.fromkeys(p.strip().lower() for p in value.split(",") if p.strip()))
    bad = [p for p in parts if p not in KIND_NAMES]
    if bad or not parts:
        raise click.BadParameter(
            f"expected a comma-separated subset of {','.join(KIND_NAMES)}, got {value!r}")
    return parts


class _Progress:
    """A tqdm bar over the pipeline steps, on stderr (silent when not a terminal)."""

    def __init__(self, enabled: bool) -> None:
        self.bar = None
        self.enabled = enabled

    def __call__(self, step: str, index: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, file=sys.stderr, desc="surfid fit", unit="step",
                            leave=False, bar_format="{desc}: {n}/{total} {postfix} [{elapsed}]")
        self.bar.n = index
        self.bar.set_postfix_str(step)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.n = self.bar.total
            self.bar.close()
            self.bar = None


def _summary(result) -> list[str]:
    """Human-readable summary: mm and degrees."""
    import math

    r = result.report
    lines = [f"{len(r['surfaces'])} surface(s) from {r['input']['path']} "
             f"({r['input']['format']}, {r['contact']['n_points']} contact points, "
             f"{len(r['contact']['segments'])} contacts); mm and degrees, ± 1 standard error:"]

    def pm(v, se, scale=1e3, prec=2):
        return f"{v * scale:.{prec}f}" + ("" if se is None else f" ± {se * scale:.{prec}f}")

    for s in r["surfaces"]:
        se = s["stderr"]
        head = (f"  {s['name']}: {s['kind']}, {s['n_inliers']} inliers, "
                f"RMS {s['rms_m'] * 1e3:.3f} mm")
        if s["kind"] == "plane":
            ang = se.get("normal_angle_rad")
            detail = (f"normal ({', '.join(f'{x:.5f}' for x in s['normal'])})"
                      + ("" if ang is None else f" ± {math.degrees(ang):.3f}°")
                      + f", offset {pm(s['offset_m'], se.get('offset_m'))} mm")
            flat = s.get("flatness") or {}
            if flat.get("peak_to_valley_m") is not None:
                detail += (f"\n    flat to {flat['peak_to_valley_m'] * 1e3:.2f} mm (peak to "
                           f"valley), RMS {flat['rms_m'] * 1e3:.2f} mm")
                if flat.get("rejected_kind") and flat.get("rejected_radius_m") is not None:
                    detail += (f"; curvature rejected: {flat['rejected_kind']} R "
                               f"{flat['rejected_radius_m']:.2f} m, sagitta "
                               f"{flat['rejected_sagitta_m'] * 1e3:.2f} mm")
        elif s["kind"] == "cylinder":
            ang = se.get("axis_angle_rad")
            detail = (f"radius {pm(s['radius_m'], se.get('radius_m'))} mm, axis "
                      f"({', '.join(f'{x:.5f}' for x in s['axis_direction'])})"
                      + ("" if ang is None else f" ± {math.degrees(ang):.3f}°")
                      + " through (" + ", ".join(f"{x * 1e3:.1f}" for x in s["axis_point_m"])
                      + ") mm")
        else:
            detail = (f"radius {pm(s['radius_m'], se.get('radius_m'))} mm, centre ("
                      + ", ".join(f"{x * 1e3:.2f}" for x in s["center_m"]) + ") mm")
        lines.append(head)
        lines.append("    " + detail)
        nom = s.get("nominal")
        if nom:
            bits = []
            if nom.get("tilt_rad") is not None:
                bits.append(f"tilt {math.degrees(nom['tilt_rad']):.3f}°")
            for key, label in (("offset_m", "offset"), ("axis_shift_m", "axis shift"),
                               ("center_shift_m", "centre shift"), ("radius_diff_m", "radius")):
                if nom.get(key) is not None:
                    bits.append(f"{label} {nom[key] * 1e3:+.2f} mm")
            lines.append(f"    vs nominal {nom['name']}: " + ", ".join(bits))
        if s.get("poorly_determined"):
            lines.append("    poorly determined: " + ", ".join(s["poorly_determined"]))
    n_warn = len(r["warnings"])
    lines.append(f"{n_warn} warning(s); outputs in {result.outdir}/ (open report.html)")
    return lines


@click.command("fit")
@click.argument("input_path", metavar="INPUT", type=click.Path(exists=True, dir_okay=True))
@click.option("-o", "--output", "outdir", required=True, type=click.Path(file_okay=False),
              metavar="OUTDIR", help="Output folder (must not exist or be empty, see --overwrite).")
@robot_opt
@click.option("--kinds", default="plane,cylinder,sphere", show_default=True,
              callback=_kinds, metavar="LIST", help="Candidate surface kinds, comma-separated.")
@click.option("--nominal", type=click.Path(exists=True, dir_okay=False), default=None,
              metavar="NOMINAL.toml",
              help="Nominal (CAD/simulation) placement to compare with; a simulator scene "
                   "TOML or truth JSON works as it is.")
@seed_opt
@json_opt
@overwrite_opt
@click.option("--format", "fmt", default=None, metavar="NAME",
              help="Input format (default: detected from the content).")
@read_options_opt
@click.option("--flatness-tolerance", type=click.FloatRange(min=0.0), default=None,
              metavar="MM",
              help="Systematic floor [mm]: a cylinder or sphere is identified only when its "
                   "sagitta over the probed chord clearly exceeds it. Given, it is the "
                   "floor whatever the chord; 0: statistics only. Default: the robot's "
                   "accuracy, min(flatness_mm, flatness_relative x chord).")
@click.option("--max-radius", type=click.FloatRange(min=0.0, min_open=True), default=None,
              metavar="M",
              help="Largest radius [m] identified as a cylinder or sphere (larger: a plane). "
                   "Default: the robot's accuracy.max_radius_mm (none: no limit).")
@strict_opt
@click.option("--no-progress", is_flag=True, help="No progress bar on stderr.")
@click.pass_context
def fit(ctx: click.Context, input_path: str, outdir: str, robot_name: str,
        kinds: tuple[str, ...], nominal: str | None, seed: int, as_json: bool,
        overwrite: bool, fmt: str | None, skip_bad_lines: bool, time_repair: str,
        split_runs: bool, flatness_tolerance: float | None, max_radius: float | None,
        strict: bool, no_progress: bool) -> None:
    """Identify the planes, cylinders and spheres probed in INPUT.

    INPUT is a lab log in any supported format (read on the fly, with the
    same defect handling as surfid ingest) or a session file. Writes
    OUTDIR/report.json (SI, schema docs/report.schema.json),
    report.html, surfaces.glb/.ply/.stl, contacts.ply, scene.mcap, cell.toml,
    cell.mod (ABB RAPID) and cell_tf.yaml (ROS 2). Nothing is left in OUTDIR
    (nor any folder created for it) if it fails, and an OUTDIR that is, holds
    or lies inside an input is refused whatever --overwrite says. The summary
    printed is in mm and degrees; --json prints report.json instead.

    Exit status: 0 surfaces identified; 1 error (nothing written); 2 usage
    error; 3 no surface identified: the diagnostic report (report.json,
    report.html with the force plot and the warnings) is still written.

    Example: surfid fit sample_logs/thesis_cylinder.txt -o out/cylinder --nominal cylinder.toml
    """
    from surfid._files import check_output_path, guard_outputs, input_paths
    from surfid.errors import NoSurfaceError
    from surfid.pipeline import FitOptions, run_fit

    # before anything is read (run_fit checks again, for its Python callers)
    check_output_path(outdir, folder=True)
    guard_outputs([outdir], input_paths(input_path, nominal, robot_name), folder=True)
    robot = _robot(ctx, robot_name, input_path, strict)
    quiet = bool((ctx.find_root().params or {}).get("quiet"))
    progress = _Progress(enabled=not (no_progress or quiet) and sys.stderr.isatty())
    try:
        options = FitOptions(
            flatness_tolerance=None if flatness_tolerance is None else flatness_tolerance * 1e-3,
            max_radius=max_radius)
        result = run_fit(input_path, outdir, robot=robot, kinds=kinds, nominal=nominal,
                         seed=seed, progress=progress, format=fmt, overwrite=overwrite,
                         options=options,
                         read_options=make_read_options(skip_bad_lines, time_repair,
                                                        split_runs, strict))
    finally:
        progress.close()
    if as_json:
        click.echo(json.dumps(result.report, indent=2, ensure_ascii=False))
    else:
        for line in _summary(result):
            click.echo(line)
    if not result.surfaces:
        raise NoSurfaceError(
            f"{input_path}: no surface identified; the diagnostic report is in {outdir}/ "
            "(report.html: the force plot and the warnings); exit status 3")


def _robot(ctx: click.Context, name: str, input_path: str, strict: bool = False):
    """The robot given, or the one stored in a session file when --robot is not given."""
    from click.core import ParameterSource

    from surfid.robot import load_robot

    if ctx.get_parameter_source("robot_name") == ParameterSource.DEFAULT:
        try:
            from surfid.io import detect_format

            if detect_format(input_path) == "session":
                from surfid.io.session_file import read_session_meta
                from surfid.robot import robot_from_toml

                meta = read_session_meta(input_path)  # the metadata only, not the samples
                if meta.robot_toml:
                    return robot_from_toml(meta.robot_toml, meta.robot_source or meta.robot_name)
        except ImportError:  # pragma: no cover - session support not installed
            pass
    return load_robot(name)
