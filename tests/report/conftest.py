"""Fixtures of the report tests: one finished ``run_fit`` on a synthetic log."""

from __future__ import annotations

import json

import pytest

from tests.report.synth import write_synthetic


@pytest.fixture(scope="session")
def fitted(robot, tmp_path_factory):
    """``run_fit`` on a synthetic plane + cylinder-free log: (FitReport, report dict, truth)."""
    from surfid.pipeline import run_fit

    root = tmp_path_factory.mktemp("fitted")
    log_path = root / "plane.txt"
    truth = write_synthetic(log_path, robot, "plane")
    result = run_fit(log_path, root / "out", robot=robot, kinds=["plane", "cylinder"], seed=0)
    report = json.loads((root / "out" / "report.json").read_text(encoding="utf-8"))
    return result, report, truth


@pytest.fixture(scope="session")
def fitted_sphere(robot, tmp_path_factory):
    """``run_fit`` on a synthetic sphere cap."""
    from surfid.pipeline import run_fit

    root = tmp_path_factory.mktemp("fitted_sphere")
    log_path = root / "sphere.txt"
    truth = write_synthetic(log_path, robot, "sphere")
    result = run_fit(log_path, root / "out", robot=robot, kinds=["sphere"], seed=0)
    report = json.loads((root / "out" / "report.json").read_text(encoding="utf-8"))
    return result, report, truth
