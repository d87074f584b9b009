"""Simulator of force-controlled probing with the thesis' cell and controller.

Synthetic lab logs with ground truth: the ABB IRB-2000 under the thesis'
force controller (:mod:`~surfid.sim.controller`), a pen on a spring touching
bounded planes, cylinders and spheres (:mod:`~surfid.sim.scene`,
:mod:`~surfid.sim.physics`), and the noisy JR3 sensor
(:mod:`~surfid.sim.sensor`). :func:`simulate_probing` runs a session and
returns the :class:`~surfid.io.records.ProbeLog`, the 1 kHz force signal and the
truth; the log writers of :mod:`surfid.io` turn it into lab files. See
``docs/simulator.md``.
"""

from surfid.sim.controller import ControllerParams, ForceController, LimitEvent, ScalarArm
from surfid.sim.payload_sweep import payload_sweep_trajectory, simulate_payload_sweep
from surfid.sim.physics import Contact, ContactModel, PhysicsParams
from surfid.sim.scene import (
    AxialBounds,
    CapBounds,
    RectBounds,
    Scene,
    SceneFileError,
    SceneSurface,
    bundled_scenes,
    load_scene,
    scene_from_toml,
)
from surfid.sim.sensor import SensorNoise, sensor_readings
from surfid.sim.simulate import (
    ContactInterval,
    LogResolution,
    SimResult,
    SimTruth,
    simulate_probing,
)
from surfid.sim.trajectory import (
    THESIS_START,
    Trajectory,
    TrajectoryFileError,
    cartesian_trajectory,
    circle_trajectory,
    default_trajectory,
    hold_trajectory,
    joint_trajectory,
    load_waypoints,
    raster_trajectory,
    spiral_trajectory,
)

__all__ = [
    "THESIS_START",
    "AxialBounds",
    "CapBounds",
    "Contact",
    "ContactInterval",
    "ContactModel",
    "ControllerParams",
    "ForceController",
    "LimitEvent",
    "LogResolution",
    "PhysicsParams",
    "RectBounds",
    "ScalarArm",
    "Scene",
    "SceneFileError",
    "SceneSurface",
    "SensorNoise",
    "SimResult",
    "SimTruth",
    "Trajectory",
    "TrajectoryFileError",
    "bundled_scenes",
    "cartesian_trajectory",
    "circle_trajectory",
    "default_trajectory",
    "hold_trajectory",
    "joint_trajectory",
    "load_scene",
    "load_waypoints",
    "payload_sweep_trajectory",
    "raster_trajectory",
    "scene_from_toml",
    "sensor_readings",
    "simulate_payload_sweep",
    "simulate_probing",
    "spiral_trajectory",
]
