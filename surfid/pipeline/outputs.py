"""Stage 6, outputs: meshes, scene.mcap, cell files and report.html, and the
output folder's safe replacement (a temporary folder moved into place)."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from surfid.errors import PipelineError
from surfid.pipeline.notes import Collector
from surfid.pipeline.options import FitOptions

__all__ = ["make_tmpdir", "move_into_place", "prepare_outdir", "write_outputs"]


def prepare_outdir(outdir: Path, overwrite: bool, inputs: Sequence[str | os.PathLike[str]]
                    ) -> None:
    """Refuse, before any work, an output folder that cannot or must not be written.

    Nothing is created here: the missing parents are made only when the
    outputs are written, and removed again if that fails.
    """
    from surfid._files import check_output_path, guard_outputs

    check_output_path(outdir, folder=True)
    guard_outputs([outdir], inputs, folder=True)
    if outdir.is_dir() and any(outdir.iterdir()) and not overwrite:
        raise PipelineError(f"{outdir}: exists and is not empty (use --overwrite to replace it)")


def make_tmpdir(outdir: Path) -> Path:
    """A new hidden folder beside the output (``surfid._files.make_temp_dir``)."""
    from surfid._files import make_temp_dir

    return make_temp_dir(outdir)


def move_into_place(tmp: Path, outdir: Path) -> None:
    """Replace ``outdir`` by ``tmp`` (both in the same parent folder)."""
    from surfid._files import output_error, replace_dir

    try:
        replace_dir(tmp, outdir)
    except OSError as err:
        raise output_error(err, outdir, "cannot move the outputs into place") from err


def write_outputs(tmp: Path, report: dict, data, frames: Sequence, opts: FitOptions,
                  col: Collector, robot, input_path: Path) -> list[Path]:
    """Write every output but ``report.json`` into ``tmp``; the files written.

    ``frames`` are the surfaces' object frames (built once with the report).
    """
    files: list[Path] = []
    t0 = time.perf_counter()
    if opts.write_mesh:
        from surfid.report.mesh import write_contacts, write_surfaces

        files += write_surfaces(tmp, data, report)
        contact_files, skipped = write_contacts(tmp, data)
        files += contact_files
        for s in skipped:
            col.add("info", "outputs", s)
    t1 = time.perf_counter()
    if opts.write_mcap:
        from surfid.report.scene_mcap import write_scene

        files.append(write_scene(tmp / "scene.mcap", report, data))
    t2 = time.perf_counter()
    if opts.write_cell and data.fits:
        from surfid.cell.files import cell_toml, rapid_module, ros2_static_yaml

        frames = list(frames)
        payload = dict(report["payload"])
        payload["sensor2flange"] = robot.sensor.sensor2flange().tolist()
        toml = cell_toml(frames, robot=robot.name, payload=report["payload"],
                         sources=[str(input_path)])
        (tmp / "cell.toml").write_text(toml, encoding="utf-8")
        (tmp / "cell.mod").write_text(rapid_module(frames, payload=payload,
                                                   sources=[str(input_path)]), encoding="utf-8")
        (tmp / "cell_tf.yaml").write_text(ros2_static_yaml(frames), encoding="utf-8")
        files += [tmp / "cell.toml", tmp / "cell.mod", tmp / "cell_tf.yaml"]
    t3 = time.perf_counter()
    if opts.write_html:
        from surfid.report.html import write_html

        # the page shows the warnings gathered so far (all steps but its own)
        report["warnings"] = col.notes
        files.append(write_html(tmp / "report.html", report, data))
    t4 = time.perf_counter()
    col.timing.update(meshes=t1 - t0, mcap=t2 - t1, cell=t3 - t2, html=t4 - t3)
    return files
