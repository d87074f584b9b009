"""Forward kinematics, gravity compensation and filtering run once per run (issue 14).

A counter replaces each function in every ``surfid`` module that holds it
(the defining module and every ``from ... import`` binding), so it sees all
call sites. What is proved, for ``identify`` and ``analyse_logs``:

- forward kinematics: ``runs + 1`` calls, one over each run's samples (the
  run's poses, shared by the gravity compensation, the free-air test, the
  contact geometry and the contact points' sensor rotations) and one at the
  reset pose (the wrench the sensor was zeroed at); ``run_fit`` adds one, the
  robot poses that ``scene.mcap`` draws;
- gravity: :func:`surfid.wrench.gravity.compensate_gravity` is not called,
  the payload's weight is computed once per run from the poses
  (:func:`surfid.wrench.record.gravity_from_poses`), and
  :func:`surfid.wrench.gravity.gravity_in_sensor` (its forward-kinematics
  variant) only once, at the reset pose;
- filtering: the six-channel wrench is low-passed once per run; with the
  bias drift removed the normal force alone is filtered once more before it
  (the free-air test needs it before the offset is known).
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import surfid.contact.geometry
import surfid.pipeline
import surfid.robot.kinematics
import surfid.wrench.filtering
import surfid.wrench.gravity
import surfid.wrench.record

ROOT = Path(__file__).resolve().parents[1]

COUNTED = (
    (surfid.robot.kinematics, "forward_kinematics"),
    (surfid.wrench.gravity, "compensate_gravity"),
    (surfid.wrench.gravity, "gravity_in_sensor"),
    (surfid.wrench.record, "gravity_from_poses"),
    (surfid.wrench.filtering, "lowpass"),
    (surfid.wrench.filtering, "lowpass_wrench"),
)


@pytest.fixture
def calls(monkeypatch):
    """``calls[name]``: the shape of the last array argument of each call (the
    joints of the kinematics, the signal of the filters)."""
    seen: dict[str, list[tuple[int, ...]]] = defaultdict(list)
    for module, name in COUNTED:
        original = getattr(module, name)

        def counting(*args, _name=name, _original=original, **kwargs):
            arrays = [a for a in args if isinstance(a, np.ndarray)]
            seen[_name].append(arrays[-1].shape if arrays else ())
            return _original(*args, **kwargs)

        for mod in list(sys.modules.values()):
            if (getattr(mod, "__name__", "") or "").startswith("surfid") and \
                    getattr(mod, name, None) is original:
                monkeypatch.setattr(mod, name, counting)
    return seen


def test_the_counter_sees_a_module_bound_name(calls, robot):
    # contact.geometry did `from surfid.robot.kinematics import forward_kinematics`
    t = np.arange(3) * 0.005
    q = np.tile(np.radians([0, 0, 0, 90, 90, 0]), (3, 1))
    w = np.tile([0.0, 0.0, -4.0, 0.0, 0.0, 0.0], (3, 1))
    surfid.contact.geometry.contact_geometry(robot, t, q, w, estimator="tool")
    assert len(calls["forward_kinematics"]) == 1


@pytest.mark.parametrize("sample", ["thesis_plane.mat", "thesis_cylinder.txt"])
def test_identify_computes_each_thing_once(calls, robot, sample):
    res = surfid.pipeline.identify(ROOT / "sample_logs" / sample, robot=robot, kinds=["plane"])
    runs = res.report["input"]["runs"]
    n = [r["n_samples"] for r in runs]
    fk = calls["forward_kinematics"]
    assert len(fk) == len(runs) + 1
    assert sorted(s[0] for s in fk if len(s) == 2) == sorted(n)  # once over each run
    assert [s for s in fk if len(s) != 2] == [(6,)]  # the reset pose
    assert calls["compensate_gravity"] == []
    assert calls["gravity_in_sensor"] == [(6,)]
    assert len(calls["gravity_from_poses"]) == len(runs)
    assert sorted(s for s in calls["lowpass_wrench"]) == sorted((k, 6) for k in n)
    # the normal force alone, before the bias drift is known, and the wrench
    assert sorted(calls["lowpass"]) == sorted([(k,) for k in n] + [(k, 6) for k in n])


def test_analyse_logs_runs_fk_once_per_run(calls, robot):
    from tests.report.synth import synthetic_log

    a, _ = synthetic_log(robot, "plane", duration=6.0, seed=1)
    b, _ = synthetic_log(robot, "plane", duration=5.0, seed=2)
    calls.clear()  # building the logs used the kinematics too
    surfid.pipeline.analyse_logs([a, b], robot, kinds=["plane"],
                                 options=surfid.pipeline.FitOptions(remove_bias=False))
    fk = calls["forward_kinematics"]
    assert sorted(s for s in fk if len(s) == 2) == sorted([(a.n, 6), (b.n, 6)])
    assert len(fk) == 3
    assert calls["compensate_gravity"] == []
    assert len(calls["lowpass"]) == 2  # the wrench of each run, nothing else


def test_run_fit_adds_only_the_scene_poses(calls, robot, tmp_path):
    res = surfid.pipeline.run_fit(ROOT / "sample_logs" / "thesis_plane.mat", tmp_path / "o",
                                  robot=robot, kinds=["plane"])
    runs = res.report["input"]["runs"]
    assert "scene.mcap" in res.report["outputs"]
    assert len(calls["forward_kinematics"]) == len(runs) + 2
    assert calls["compensate_gravity"] == []
    assert len(calls["lowpass_wrench"]) == len(runs)
