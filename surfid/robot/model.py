"""Frozen dataclasses describing a work cell: robot, drive, sensor, tool, payload.

Everything is stored in SI units and radians (see ``docs/conventions.md``);
:func:`surfid.robot.files.load_robot` builds a :class:`RobotModel` from a
validated TOML file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


def _frozen_array(x, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    arr = np.array(x, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True)
class DHTable:
    """Standard Denavit–Hartenberg parameters of a 6-joint arm.

    ``T(i-1 -> i) = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with
    ``theta = theta_map @ q + theta_offset``.

    Attributes
    ----------
    a, d : ndarray, shape (6,)
        Link length and link offset [m].
    alpha : ndarray, shape (6,)
        Link twist [rad].
    theta_offset : ndarray, shape (6,)
        Constant part of the joint angle [rad].
    theta_map : ndarray, shape (6, 6)
        Linear map from joint angles to DH thetas (the IRB-2000 parallel
        linkage gives ``theta_3 = q3 - q2``).
    """

    a: NDArray[np.float64]
    alpha: NDArray[np.float64]
    d: NDArray[np.float64]
    theta_offset: NDArray[np.float64]
    theta_map: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("a", "alpha", "d", "theta_offset"):
            object.__setattr__(self, name, _frozen_array(getattr(self, name), (6,), name))
        tm = _frozen_array(self.theta_map, (6, 6), "theta_map")
        if abs(np.linalg.det(tm)) < 1e-9:
            raise ValueError("theta_map: expected an invertible 6x6 matrix")
        object.__setattr__(self, "theta_map", tm)

    def thetas(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """DH joint angles [rad], shape (..., 6), from joint angles ``q`` (..., 6)."""
        return q @ self.theta_map.T + self.theta_offset

    def joints_from_thetas(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Inverse of :meth:`thetas`: joint angles [rad] from DH thetas (..., 6)."""
        return (theta - self.theta_offset) @ np.linalg.inv(self.theta_map).T


@dataclass(frozen=True, slots=True, kw_only=True)
class Drive:
    """Gear ratios and motor-to-joint coupling.

    ``q = joint_from_motor @ m`` with
    ``joint_from_motor = diag(1 / gear_ratios) @ coupling``.

    Attributes
    ----------
    gear_ratios : ndarray, shape (6,)
        Motor revolutions per joint revolution [-].
    coupling : ndarray, shape (6, 6)
        Dimensionless motor-to-joint coupling (identity plus the wrist term
        ``q6 = (m6 + m5) / N6`` on the IRB-2000).
    """

    gear_ratios: NDArray[np.float64]
    coupling: NDArray[np.float64]
    joint_from_motor: NDArray[np.float64] = field(init=False)
    motor_from_joint: NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        n = _frozen_array(self.gear_ratios, (6,), "gear_ratios")
        if np.any(n == 0) or not np.all(np.isfinite(n)):
            raise ValueError("gear_ratios: expected six finite non-zero numbers")
        c = _frozen_array(self.coupling, (6, 6), "coupling")
        j_from_m = np.diag(1.0 / n) @ c
        if abs(np.linalg.det(j_from_m)) < 1e-12:
            raise ValueError("coupling: expected an invertible 6x6 matrix")
        m_from_j = np.linalg.inv(j_from_m)
        j_from_m.setflags(write=False)
        m_from_j.setflags(write=False)
        object.__setattr__(self, "gear_ratios", n)
        object.__setattr__(self, "coupling", c)
        object.__setattr__(self, "joint_from_motor", j_from_m)
        object.__setattr__(self, "motor_from_joint", m_from_j)


@dataclass(frozen=True, slots=True, kw_only=True)
class LinearLimit:
    """A limit ``minimum < coefficients . q < maximum`` [rad], e.g. on q2 + q3."""

    name: str
    coefficients: NDArray[np.float64]
    minimum: float
    maximum: float

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "coefficients", _frozen_array(self.coefficients, (6,), "coefficients")
        )
        object.__setattr__(self, "minimum", float(self.minimum))
        object.__setattr__(self, "maximum", float(self.maximum))


@dataclass(frozen=True, slots=True, kw_only=True)
class JointLimits:
    """Joint position limits [rad], linear limits and the speed limit [rad/s]."""

    minimum: NDArray[np.float64]
    maximum: NDArray[np.float64]
    max_speed: NDArray[np.float64]
    linear: tuple[LinearLimit, ...] = ()

    def __post_init__(self) -> None:
        for name in ("minimum", "maximum", "max_speed"):
            object.__setattr__(self, name, _frozen_array(getattr(self, name), (6,), name))
        if np.any(self.minimum >= self.maximum):
            raise ValueError("limits: expected minimum < maximum for every joint")
        object.__setattr__(self, "linear", tuple(self.linear))

    def violations(self, q: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which limits ``q`` (..., 6) violates, shape (..., 6 + len(linear)).

        The first six columns are the joint position limits (strict
        inequalities, as in the thesis' ``limitedjoints``), then one column per
        linear limit.
        """
        q = np.asarray(q, dtype=np.float64)
        cols = [(q <= self.minimum) | (q >= self.maximum)]
        for lim in self.linear:
            v = q @ lim.coefficients
            cols.append(((v <= lim.minimum) | (v >= lim.maximum))[..., None])
        return np.concatenate(cols, axis=-1)

    def within(self, q: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True where ``q`` (..., 6) satisfies every position limit, shape (...)."""
        return ~np.any(self.violations(q), axis=-1)

    def names(self) -> tuple[str, ...]:
        """Labels of the columns of :meth:`violations`."""
        return tuple(f"q{i + 1}" for i in range(6)) + tuple(x.name for x in self.linear)


@dataclass(frozen=True, slots=True, kw_only=True)
class Dynamics:
    """Controller sample time [s] and first-order joint time constants [s]."""

    sample_time: float
    time_constants: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "sample_time", float(self.sample_time))
        object.__setattr__(
            self, "time_constants", _frozen_array(self.time_constants, (6,), "time_constants")
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorMount:
    """Force/torque sensor frame S relative to the flange (frame 6).

    Attributes
    ----------
    rotation_z : float
        Rotation of S about z6 [rad] (thesis: +pi/4).
    offset : ndarray, shape (3,)
        Origin of S in frame 6 [m].
    raw_left_handed : bool
        Raw axes are left-handed: raw ``fy`` and ``my`` are negated to get S.
    raw_torque_scale : float
        Factor from the raw torque unit to N·m (0.1 for N·dm).
    raw_torque_unit : str
        Name of the raw torque unit, e.g. ``"N*dm"``.
    force_range : float
        Measuring range of each force component [N]; readings beyond it mark
        the sample invalid when a log is read.
    reset_joints : ndarray, shape (6,)
        Joint angles [rad] at which the sensor was zeroed.
    torque_range : float or None
        Measuring range of each moment component [N·m], likewise; ``None``
        (the default) means ``0.1 m x force_range``.
    noise_force : float
        Stated white noise of each force channel per sample, 1 sigma [N]
        (0: unknown, no test against it).
    noise_torque : float
        Stated white noise of each torque channel per sample, 1 sigma [N·m].
    drift_rate_walk : float
        Smoothness of the force offset's slow (thermal) drift: the density
        [N/s^1.5] of the random walk its rate performs (an integrated random
        walk; the drift's rate changes by this times sqrt(t) over t).
        :func:`surfid.wrench.bias.estimate_bias_drift` smooths the
        free-air knots with it.
    drift_walk : float
        Density [N/sqrt(s)] of a rough random-walk part of the drift on top
        (0: none; a run whose knots scatter more widens both).
    drift_rate_sigma : float
        Prior standard deviation [N/s] of the drift's rate at a run's first
        knot (what a run with one knot extrapolates by).
    """

    rotation_z: float
    offset: NDArray[np.float64]
    raw_left_handed: bool
    raw_torque_scale: float
    raw_torque_unit: str
    force_range: float
    reset_joints: NDArray[np.float64]
    torque_range: float | None = None
    noise_force: float = 0.7
    noise_torque: float = 0.02
    drift_rate_walk: float = 1.4e-3
    drift_walk: float = 0.0
    drift_rate_sigma: float = 0.01

    def __post_init__(self) -> None:
        if self.torque_range is None:
            object.__setattr__(self, "torque_range", 0.1 * float(self.force_range))
        if not (self.force_range > 0 and self.torque_range > 0):
            raise ValueError("sensor ranges: expected positive numbers")
        for name in ("noise_force", "noise_torque", "drift_rate_walk", "drift_walk",
                     "drift_rate_sigma"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a non-negative number, got {v!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "offset", _frozen_array(self.offset, (3,), "offset"))
        object.__setattr__(
            self, "reset_joints", _frozen_array(self.reset_joints, (6,), "reset_joints")
        )

    @property
    def raw_signs(self) -> NDArray[np.float64]:
        """Per-component factor raw -> S, shape (6,), torque unit included."""
        s = np.ones(6)
        if self.raw_left_handed:
            s[[1, 4]] = -1.0
        s[3:] *= self.raw_torque_scale
        return s

    def sensor2flange(self) -> NDArray[np.float64]:
        """Homogeneous transform from S to the flange frame, shape (4, 4)."""
        c, s = np.cos(self.rotation_z), np.sin(self.rotation_z)
        t = np.eye(4)
        t[:2, :2] = [[c, -s], [s, c]]
        t[:3, 3] = self.offset
        return t


@dataclass(frozen=True, slots=True, kw_only=True)
class Tool:
    """Spring-mounted probe along z_S.

    Attributes
    ----------
    free_length : float
        Sensor origin to the centre of the tip ball, unloaded [m].
    spring_constant : float
        Axial spring stiffness [N/m] (thesis: 0.35 N/mm = 350 N/m).
    tip_radius : float
        Radius of the tip ball [m].
    """

    free_length: float
    spring_constant: float
    tip_radius: float

    def __post_init__(self) -> None:
        for name in ("free_length", "spring_constant", "tip_radius"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.spring_constant <= 0:
            raise ValueError("spring_constant: expected a positive number")
        if self.tip_radius < 0:
            raise ValueError("tip_radius: expected a non-negative number")


@dataclass(frozen=True, slots=True, kw_only=True)
class Payload:
    """End-effector load beyond the sensor.

    Attributes
    ----------
    mass : float
        [kg].
    cog : ndarray, shape (3,)
        Centre of gravity in frame S [m].
    gravity : float
        Magnitude of gravitational acceleration [m/s²]; gravity acts along
        base -z.
    """

    mass: float
    cog: NDArray[np.float64]
    gravity: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "gravity", float(self.gravity))
        object.__setattr__(self, "cog", _frozen_array(self.cog, (3,), "cog"))
        if self.mass < 0:
            raise ValueError("mass: expected a non-negative number")


@dataclass(frozen=True, slots=True, kw_only=True)
class Accuracy:
    """What the measuring system (arm, force control, sensor, probe) can do to a
    probed shape: the systematic floor of the model selection.

    A curved kind is chosen over a plane (a sphere over a cylinder) only when
    its sagitta over the probed chord clearly exceeds
    ``min(flatness, flatness_relative * chord)`` (``docs/fitting.md``).

    Attributes
    ----------
    flatness : float
        Largest departure from flatness the system puts on a truly flat
        surface probed over a large patch [m] (kinematic errors, force-control
        and sensor errors along the normal).
    flatness_relative : float
        Largest such departure per unit of probed chord [-]: a smooth
        distortion bows a short patch less than a long one.
    max_radius : float
        Largest radius a cylinder or sphere may have to be identified [m]
        (inf: no limit).
    """

    flatness: float = 1e-3
    flatness_relative: float = 0.002
    max_radius: float = float("inf")

    def __post_init__(self) -> None:
        for name in ("flatness", "flatness_relative", "max_radius"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if not (np.isfinite(self.flatness) and self.flatness >= 0):
            raise ValueError("flatness: expected a finite number >= 0")
        if not (np.isfinite(self.flatness_relative) and self.flatness_relative >= 0):
            raise ValueError("flatness_relative: expected a finite number >= 0")
        if not self.max_radius > 0:
            raise ValueError("max_radius: expected a positive number (or inf)")


@dataclass(frozen=True, slots=True, kw_only=True)
class RobotModel:
    """A whole work cell: arm kinematics, drive, limits, sensor, tool and payload.

    Attributes
    ----------
    name : str
        Short name, e.g. ``"irb2000"``.
    source : str
        File (or bundled name) the model was loaded from.
    placeholders : tuple of str
        Dotted keys whose values are placeholders to be replaced by the cell's
        own calibration.
    accuracy : Accuracy
        The systematic floor of the measurements (``[accuracy]``; defaults
        1 mm, 0.2 %, no radius limit).
    """

    name: str
    description: str
    source: str
    dh: DHTable
    drive: Drive
    limits: JointLimits
    dynamics: Dynamics
    sensor: SensorMount
    tool: Tool
    payload: Payload
    joint_names: tuple[str, ...]
    placeholders: tuple[str, ...] = ()
    toml_text: str = ""
    accuracy: Accuracy = field(default_factory=Accuracy)

    def __post_init__(self) -> None:
        if len(self.joint_names) != 6:
            raise ValueError("joint_names: expected 6 names")
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "placeholders", tuple(self.placeholders))


__all__ = [
    "Accuracy",
    "DHTable",
    "Drive",
    "Dynamics",
    "JointLimits",
    "LinearLimit",
    "Payload",
    "RobotModel",
    "SensorMount",
    "Tool",
]
