"""Stage 2, wrench: poses once, gravity compensation, filtering, bias drift, per run.

The library work is :class:`surfid.robot.poses.RunPoses` and
:func:`surfid.wrench.record.run_wrench`; this module adds the run's notes.
"""

from __future__ import annotations

import numpy as np

from surfid.io.records import ProbeLog
from surfid.pipeline.notes import Collector
from surfid.robot.poses import RunPoses
from surfid.wrench.record import RunWrench, run_wrench

__all__ = ["wrench_stage"]


def wrench_stage(i: int, log: ProbeLog, robot, *, cutoff: float, enter_force: float,
                 exit_force: float, remove_bias: bool, reset: np.ndarray, run: int | None,
                 col: Collector) -> tuple[RunPoses, RunWrench] | None:
    """Poses and contact wrench of run ``i``; None (and a note) if it is too short.

    ``run`` is the run index the notes carry (None for a single run).
    """
    for note in log.notes:
        col.add_note(note, run=run)
    if log.n < 3:
        col.add("skip", "read", f"run {i}: only {log.n} samples, skipped", count=log.n, run=run)
        return None
    n_invalid = int(np.count_nonzero(~log.valid))
    if n_invalid:
        col.add("invalid", "read", f"{n_invalid} invalid samples (NaN/Inf, beyond the "
                "sensor range or far outside the joint limits) left out",
                count=n_invalid, run=run)
    with col.timed("wrench"):
        poses = RunPoses.from_joints(robot, log.q, log.valid)
        wrench = run_wrench(robot, log, poses, cutoff=cutoff, enter_force=enter_force,
                            exit_force=exit_force, remove_bias=remove_bias, reset=reset)
    if wrench.bias is not None:
        col.add_note(wrench.bias.note(), run=run)
    elif wrench.bias_error is not None:
        col.add("warning", "wrench", f"sensor bias drift not removed: {wrench.bias_error}",
                run=run)
    return poses, wrench
