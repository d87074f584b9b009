"""Round trip: simulate -> lab file -> ``surfid ingest`` -> fit recovers the scene.

Issue acceptance: for each built-in scene and each lab format, a simulated
session (the scene's default probing pattern, :func:`surfid.sim.default_trajectory`)
written with the lab writer, ingested into a session file and fitted gives back
the scene within the accuracy targets of :mod:`surfid.sim.accuracy`: every true
surface found once with the right kind, nothing spurious, each error within 3
reported standard errors and within the absolute limits. Errors are computed
from the truth here (``truth_compare``). The seeds are those of
``benchmarks/bench_roundtrip.py`` (which prints the figures).
"""

from __future__ import annotations

import dataclasses

import pytest

from .truth_compare import assert_recovered, true_surfaces

SCENES = ("plane", "cylinder", "sphere", "multi")
FORMATS = ("exc", "mat", "plog")
EXT = {"exc": "txt", "mat": "mat", "plog": "plog"}


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("scene_name", SCENES)
def test_simulate_ingest_fit(scene_name, fmt, robot, tmp_path, runner):
    from surfid.cli import main
    from surfid.io import write_log
    from surfid.pipeline import identify
    from surfid.sim import default_trajectory, load_scene, simulate_probing

    seed = 100 + 10 * SCENES.index(scene_name) + FORMATS.index(fmt)
    scene = load_scene(scene_name, robot)
    res = simulate_probing(robot, scene, default_trajectory(robot, scene_name), rng=seed)
    log = res.log if fmt == "exc" else dataclasses.replace(res.log, q_ref=None, qd=None, tau=None)
    path = tmp_path / f"{scene_name}.{EXT[fmt]}"
    kw = {"force_t": res.force_t, "force_raw": res.force_wrench} if fmt == "plog" else {}
    write_log(log, path, robot, format=fmt, **kw)
    truth = tmp_path / "truth.json"
    res.write_truth(truth)
    session = tmp_path / "session.mcap"
    out = runner.invoke(main, ["ingest", str(path), "-o", str(session)])
    assert out.exit_code == 0, out.output

    report = identify(session, robot=robot, seed=0).report
    truths = true_surfaces(truth)
    surfaces = report["surfaces"]
    assert_recovered(surfaces, truths)
