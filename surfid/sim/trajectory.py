"""Feed-forward trajectories for the simulated force controller.

The thesis' circle (section 6.2, with optional lift-offs: touch and go), raster
lines with lift-off and re-approach, holding still, joint- and Cartesian-space
waypoints and waypoint files (format in ``docs/simulator.md``). Each is a
:class:`Trajectory`: one entry per controller sample, with the force-control
and wait-for-contact flags :class:`surfid.sim.controller.ForceController` reads.
"""

from __future__ import annotations

import numpy as np

from surfid.robot.model import RobotModel
from surfid.sim.motion import THESIS_START, Trajectory, TrajectoryFileError
from surfid.sim.patterns import (
    circle_trajectory,
    hold_trajectory,
    raster_trajectory,
    spiral_trajectory,
)
from surfid.sim.waypoints import cartesian_trajectory, joint_trajectory, load_waypoints


def default_trajectory(robot: RobotModel, scene_name: str, *, kind: str | None = None,
                       speed: float = 1.0) -> Trajectory:
    """The trajectory ``surfid simulate`` uses for a scene.

    The defaults are probing patterns that determine their surfaces (the
    sample logs and ``benchmarks/bench_roundtrip.py`` use them): every contact
    ends in a lift-off above the spring compression into free air, at least
    every 10 s, because the sensor offset's slow drift can only be measured
    there; and each path sees its surface's curvature in the directions that
    fix it (``docs/simulator.md``, "Designing a session").

    Parameters
    ----------
    scene_name : str
        ``"plane"``: three vertical raster lines. ``"cylinder"``: the thesis
        circle with a lift-off every 10 s (``"touch-and-go"``). ``"sphere"``:
        three vertical raster lines 150 mm apart (a circle would see a nearly
        planar ring, which fixes the radius only through the normals).
        ``"multi"``: a line across the V-groove, then on the post one across
        near its top, one down its crest and one back across near its
        bottom. Other scenes: ``"touch-and-go"``.
    kind : {"circle", "touch-and-go", "raster", "hold"}, optional
        ``circle``: the thesis circle as in section 6.2 (starting at once,
        the PI searching; no lift-off). ``touch-and-go``: the same circle,
        starting on contact, with a lift-off every 10 s. ``raster``: the
        scene's raster lines (the plane's for scenes without their own).
        ``hold``: search, then stay at the start pose for 60 s / speed
        (thesis 6.1: search and reorient only).
    speed : float
        Speed factor.

    Returns
    -------
    Trajectory
    """
    if not speed > 0:
        raise ValueError(f"speed: expected a positive factor, got {speed!r}")
    if kind is None:
        kind = {"plane": "raster", "multi": "raster", "sphere": "raster"}.get(scene_name,
                                                                               "touch-and-go")
    if kind == "circle":
        return circle_trajectory(robot, speed=speed)
    if kind == "touch-and-go":
        return circle_trajectory(robot, speed=speed, wait_for_contact=True,
                                 approach_speed=0.02, lift_every=10.0 / speed)
    if kind == "hold":
        return hold_trajectory(robot, duration=60.0 / speed)
    if kind != "raster":
        raise ValueError(f"kind: expected circle, touch-and-go, raster or hold, got {kind!r}")
    if scene_name == "multi":
        # up across the groove's two faces (and the concave edge) at x = 100 mm,
        # then across the post near its top (x = 300 to 380 mm, up to its crest at
        # 375 mm), down along it at the crest and back across it near its bottom:
        # two arcs at different heights and a line along the axis
        return raster_trajectory(
            robot, start_offset=(0.0, 0.0, -0.04), line_direction=(0.0, 0.0, 1.0),
            step_direction=(1.0, 0.0, 0.0), lines=np.array([0.10, 0.30, 0.30, 0.30]),
            line_directions=[(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0),
                             (-1.0, 0.0, 0.0)],
            line_length=0.08, speed=0.008 * speed, lift=0.03, settle=1.0,
            transfer_speed=0.05 * speed)
    if scene_name == "sphere":
        # three vertical lines, 150 mm apart towards -x: arcs in three parallel
        # planes, whose depths fix the curvature across them
        return raster_trajectory(
            robot, start_offset=(0.0, 0.0, -0.08), line_direction=(0.0, 0.0, 1.0),
            step_direction=(-1.0, 0.0, 0.0), lines=np.array([0.0, 0.15, 0.30]),
            line_length=0.16, speed=0.025 * speed, lift=0.03, settle=1.0,
            transfer_speed=0.05 * speed)
    # the thesis plane: vertical lines, which keep their depth on it, stepping
    # towards base +x (towards -x joint 1 turns further and the wrist, at
    # q5 of about 20 deg after the 45 deg reorientation, runs into q5 = 0)
    return raster_trajectory(
        robot, start_offset=(0.0, 0.0, -0.05), line_direction=(0.0, 0.0, 1.0),
        step_direction=(1.0, 0.0, 0.0), line_length=0.10, n_lines=3, spacing=0.04,
        speed=0.01 * speed, lift=0.03, transfer_speed=0.03 * speed)


__all__ = [
    "THESIS_START",
    "Trajectory",
    "TrajectoryFileError",
    "cartesian_trajectory",
    "circle_trajectory",
    "default_trajectory",
    "hold_trajectory",
    "joint_trajectory",
    "load_waypoints",
    "raster_trajectory",
    "spiral_trajectory",
]
