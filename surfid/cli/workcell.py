"""``surfid calibrate workcell``: object frames of probed surfaces for the cell.

The click command ``workcell`` is attached to the ``calibrate`` group by the
CLI (``surfid calibrate workcell``). Heavy imports happen in the body.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from surfid.cli.options import json_opt, overwrite_opt, robot_opt, seed_opt


def _write_atomic(path: Path, text: str, overwrite: bool) -> None:
    from surfid._files import atomic_write_text
    from surfid.errors import SurfidError

    if path.exists() and not overwrite:
        raise SurfidError(f"{path}: exists (use --overwrite to replace it)")
    atomic_write_text(path, text)


def _is_report(path: Path) -> bool:
    """A ``.json`` file that starts like a JSON object (a report.json of surfid fit)."""
    if path.suffix.lower() != ".json" or not path.is_file():
        return False
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except OSError:
        return False
    return head.startswith(b"{")


def _frames_of(path: Path, robot, kinds, nominal, seed, notes: list[str]):
    """Object frames (and the report) of one input: a report.json, a log or a session."""
    from surfid.cell.frames import frames_from_report
    from surfid.errors import SurfidError

    if _is_report(path):
        try:
            report = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise SurfidError(f"{path}: cannot read the report: {err}") from err
        if not isinstance(report, dict) or "surfaces" not in report:
            raise SurfidError(f"{path}: not a report.json of surfid fit (no 'surfaces')")
        if not str(report.get("schema_version", "")).startswith("1."):
            raise SurfidError(f"{path}: report schema_version {report.get('schema_version')!r} "
                              "is not supported (expected 1.x)")
        if nominal is not None:
            notes.append(f"{path}: a report.json keeps the nominal comparison it was made with")
        return frames_from_report(report, source=str(path)), report
    from surfid.pipeline import identify

    result = identify(path, robot=robot, kinds=kinds, nominal=nominal, seed=seed)
    for w in result.warnings:
        if w["kind"] in ("warning", "invalid", "skip", "gap"):
            notes.append(f"{path}: {w['step']}: {w['message']}")
    return frames_from_report(result.report, source=str(path)), result.report


def _precision(frame) -> float:
    """Largest finite standard error of a frame (m and rad mixed; for ranking only)."""
    vals = [v for v in (*frame.position_stderr, *frame.rotation_stderr) if math.isfinite(v)]
    return max(vals) if vals else math.inf


@click.command("workcell")
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True,
                type=click.Path(exists=True, dir_okay=True))
@click.option("-o", "--output", "output", required=True, type=click.Path(dir_okay=False),
              metavar="CELL.toml", help="Work-cell file to write (docs/fit.md).")
@robot_opt
@click.option("--kinds", default="plane,cylinder,sphere", show_default=True, metavar="LIST",
              help="Candidate surface kinds for logs and sessions.")
@click.option("--nominal", type=click.Path(exists=True, dir_okay=False), default=None,
              metavar="NOMINAL.toml", help="Nominal placement: names the frames and adds "
              "each surface's deviation from it.")
@click.option("--rapid", type=click.Path(dir_okay=False), default=None, metavar="FILE.mod",
              help="Also write an ABB RAPID module with wobjdata and loaddata.")
@click.option("--ros2", type=click.Path(dir_okay=False), default=None,
              metavar="FILE.yaml|FILE.launch.py",
              help="Also write ROS 2 static transforms (YAML, or a Python launch file).")
@seed_opt
@json_opt
@overwrite_opt
def workcell(inputs: tuple[str, ...], output: str, robot_name: str, kinds: str,
             nominal: str | None, rapid: str | None, ros2: str | None, seed: int,
             as_json: bool, overwrite: bool) -> None:
    """Calibrate the work cell: each probed object's frame in the robot base frame.

    INPUT... are lab logs, session files or report.json files from
    `surfid fit`. Surfaces from logs and sessions are identified as in
    `surfid fit`. With --nominal, frames take the nominal surfaces' names and
    the deviation from the nominal is recorded; when several inputs give the
    same named surface, the most precise is kept. Printed values are in mm
    and degrees; the files hold SI (cell.toml) or RAPID units (mm).

    Examples:

    \b
      surfid calibrate workcell run1.txt run2.txt -o cell.toml --nominal scene.toml
      surfid calibrate workcell run1.txt -o cell.toml --rapid cell.mod --ros2 cell_tf.yaml
    """
    from surfid.cell.files import cell_toml, rapid_module, ros2_launch_py, ros2_static_yaml
    from surfid.cli.fit import KIND_NAMES
    from surfid.errors import SurfidError
    from surfid.robot import load_robot

    kind_list = tuple(dict.fromkeys(k.strip().lower() for k in kinds.split(",") if k.strip()))
    if not kind_list or any(k not in KIND_NAMES for k in kind_list):
        raise click.BadParameter(f"expected a subset of {','.join(KIND_NAMES)}, got {kinds!r}",
                                 param_hint="--kinds")
    from surfid._files import check_output_path, guard_outputs, input_paths

    out = Path(output)
    targets = [p for p in (out, Path(rapid) if rapid else None, Path(ros2) if ros2 else None)
               if p is not None]
    for p in targets:
        check_output_path(p)
    guard_outputs(targets, input_paths(*inputs, nominal, robot_name))
    for p in targets:
        if p.exists() and not overwrite:
            raise SurfidError(f"{p}: exists (use --overwrite to replace it)")
    robot = load_robot(robot_name)
    notes: list[str] = []
    chosen: dict[str, object] = {}
    order: list[str] = []
    payload = None
    for item in inputs:
        path = Path(item)
        frames, report = _frames_of(path, robot, kind_list, nominal, seed, notes)
        if payload is None:
            payload = report.get("payload")
        if not frames:
            notes.append(f"{path}: no surface identified")
        stem = path.stem.replace(".", "_")
        for f in frames:
            # nominal names identify the object; otherwise the input makes it unique
            name = f.name if f.nominal else f"{stem}_{f.name}"
            if f.name != name:
                from dataclasses import replace

                f = replace(f, name=name)
            if name in chosen:
                old = chosen[name]
                keep_new = _precision(f) < _precision(old)
                notes.append(f"{name}: identified in {old.source} and {f.source}; kept "
                             f"{f.source if keep_new else old.source} (smaller standard errors)")
                if keep_new:
                    chosen[name] = f
            else:
                chosen[name] = f
                order.append(name)
    frames = [chosen[n] for n in order]
    if not frames:
        raise SurfidError("no surface identified in " + ", ".join(inputs))
    sources = [str(Path(i)) for i in inputs]
    texts = {out: cell_toml(frames, robot=robot.name, payload=payload, sources=sources,
                            comments=notes)}
    if rapid:
        pd = dict(payload or {})
        if pd:
            pd["sensor2flange"] = robot.sensor.sensor2flange().tolist()
        module = Path(rapid).stem
        texts[Path(rapid)] = rapid_module(frames, payload=pd or None, sources=sources,
                                          module_name=module)
    if ros2:
        texts[Path(ros2)] = (ros2_launch_py(frames) if ros2.endswith(".py")
                             else ros2_static_yaml(frames))
    for path, text in texts.items():  # every text is made before the first file is written
        _write_atomic(path, text, overwrite)
    if as_json:
        click.echo(json.dumps({"frames": [f.to_dict() | {"source": f.source} for f in frames],
                               "notes": notes, "output": str(out)}, indent=2))
        return
    click.echo(f"{len(frames)} object frame(s) in the robot base frame -> {out} "
               "(mm and degrees; ± 1 standard error, 'free' = fixed by convention):")
    for f in frames:
        pos = ", ".join(f"{x * 1e3:.2f}" for x in f.position)
        se_p = ", ".join("free" if not math.isfinite(v) else f"{v * 1e3:.3f}"
                         for v in f.position_stderr)
        se_r = ", ".join("free" if not math.isfinite(v) else f"{math.degrees(v):.4f}"
                         for v in f.rotation_stderr)
        q = ", ".join(f"{x:.6f}" for x in f.quaternion_xyzw)
        click.echo(f"  {f.name} ({f.kind}): origin ({pos}) mm, quaternion xyzw ({q})")
        click.echo(f"    stderr position ({se_p}) mm, rotation ({se_r}) deg")
        if f.nominal:
            nom = f.nominal
            bits = []
            if nom.get("tilt_rad") is not None:
                bits.append(f"tilt {math.degrees(nom['tilt_rad']):.3f}°")
            for key, label in (("offset_m", "offset"), ("axis_shift_m", "axis shift"),
                               ("center_shift_m", "centre shift"), ("radius_diff_m", "radius")):
                if nom.get(key) is not None:
                    bits.append(f"{label} {nom[key] * 1e3:+.2f} mm")
            click.echo("    vs nominal: " + ", ".join(bits))
    for n in notes:
        click.echo(f"note: {n}", err=True)
