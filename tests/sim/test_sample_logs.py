"""The bundled sample logs: ``surfid fit`` gives back the simulator's truth.

Issue acceptance: ``surfid fit`` on each bundled sample log produces all outputs
and the values in report.json match the truth file within the accuracy targets
(:mod:`surfid.sim.accuracy`: right kind, nothing spurious, every error within
3 reported standard errors and within the absolute limits). The errors are
computed here from the truth (``truth_compare``), not with surfid's own
nominal comparison. ``q5_sweep.txt`` is checked with ``surfid calibrate payload``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from .truth_compare import assert_recovered, true_surfaces

SAMPLES = ("thesis_cylinder.txt", "thesis_plane.mat", "sphere.txt", "multi.txt",
           "plane_touch.plog")
OUTPUTS = ("report.json", "report.html", "surfaces.glb", "surfaces.ply", "surfaces.stl",
           "contacts.ply", "scene.mcap", "cell.toml", "cell.mod", "cell_tf.yaml")


@pytest.mark.parametrize("name", SAMPLES)
def test_fit_recovers_the_truth(name, repo_dir, tmp_path, runner):
    from surfid.cli import main

    log = repo_dir / "sample_logs" / name
    out = tmp_path / "out"
    res = runner.invoke(main, ["fit", str(log), "-o", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    for f in OUTPUTS:
        assert (out / f).is_file(), f
    report = json.loads((out / "report.json").read_text())
    truths = true_surfaces(log.with_name(name + ".truth.json"))
    surfaces = report["surfaces"]
    assert_recovered(surfaces, truths)


def test_payload_sweep_gives_the_true_payload(repo_dir, runner):
    from surfid.cli import main

    log = repo_dir / "sample_logs" / "q5_sweep.txt"
    res = runner.invoke(main, ["calibrate", "payload", str(log), "--json"])
    assert res.exit_code == 0, res.output
    fit = json.loads(res.output)["fit"]
    true = json.loads(log.with_name("q5_sweep.txt.truth.json").read_text())["payload"]
    # the payload issue's targets: mass within 1 %, COG within 2 mm; and honest stderr
    assert abs(fit["mass_kg"] - true["mass"]) <= 0.01 * true["mass"]
    assert abs(fit["mass_kg"] - true["mass"]) <= 3 * fit["mass_std_kg"]
    d = np.asarray(fit["cog_m"]) - np.asarray(true["cog"])
    assert np.linalg.norm(d) <= 2e-3
    assert math.isfinite(fit["cog_std_m"][2]) and abs(d[2]) <= 3 * fit["cog_std_m"][2]
