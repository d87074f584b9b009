"""Per-sample contact geometry: tip-ball centre, contact point, surface normal.

For every sample of a probing run (joint angles and the filtered contact
wrench in S) this module computes, in the base frame:

- the **tip-ball centre**: on z_S at ``free_length - compression`` from the
  origin of S, with ``compression = max(-Fz, 0) / spring_constant`` (the spring
  carries the axial force; 11.4 mm at 4 N with 0.35 N/mm);
- the **surface normal** (outward, pointing towards the tool), by two
  estimators: (a) the tool axis ``-z_S``, exact only once the controller has
  reoriented the tool to the surface; (b) the direction of the contact force
  with its friction component removed. Friction acts along the sliding
  velocity, which is tangent to the surface, so the component of the force
  along the (smoothed, zero-phase differentiated) ball-centre velocity is
  removed and the rest normalised;
- the **contact point**: one tip radius from the ball centre along the inward
  normal, ``centre - tip_radius * n_out``. The fitters get contact points, so
  the fitted surface is the real one (fitting ball centres would give the
  offset surface, radius ± tip radius);
- a per-sample **weight** (low at low force, and, for estimator (b), low at
  low speed, where the friction direction is undefined).

Conventions, defaults and a worked example: ``docs/contact.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints, as_wrench
from surfid.contact.friction import (
    _TINY_FORCE,
    _TINY_SPEED,
    DEFAULT_MAX_DISAGREEMENT,
    _normalize,
    _remove_friction,
    _rowdot,
)
from surfid.contact.velocity import (
    DEFAULT_VELOCITY_CUTOFF_HZ,
    MOTION_CUTOFF_HZ,
    savgol_window,
    tip_velocity,
)
from surfid.robot.kinematics import forward_kinematics, tcp2sensor
from surfid.robot.model import RobotModel
from surfid.robot.poses import RunPoses

Estimator = Literal["tool", "force", "auto"]
ESTIMATORS: tuple[str, ...] = ("tool", "force", "auto")

DEFAULT_SPEED_SCALE = 2e-3
"""Speed [m/s] at which the friction-direction weight is 1/2. The thesis'
circle runs at about 12 mm/s (weight 0.97); below a few mm/s the contact may
stick and the friction force can point anywhere inside its cone, so the
force direction says little about the normal."""

DEFAULT_FORCE_SCALE = 2.0
"""Normal force [N] at which the force weight is 1/2: the contact threshold
of the segmentation, half the thesis' 4 N reference (weight 0.8 there). The
angular noise of the force direction grows as 1/|F|."""

DEFAULT_MAX_TURN_RATE = math.radians(2.0)
"""Angular rate [rad/s] of the tool axis above which ``"auto"`` does not take
the tool axis as the normal (the controller is still reorienting the tool;
the thesis' reorientation turns it by up to 45° in a few seconds)."""

LEANING_WEIGHT = 0.0
"""Weight factor of moving samples whose velocity leans out of the tangent plane
by more than ``max_disagreement`` from the run's median lean (the lift-off
ramps and the settling after touch-downs, :func:`_remove_friction`): zero,
they are left out of the fit."""

def _readonly(x: NDArray) -> NDArray:
    x = np.array(x)
    x.setflags(write=False)
    return x


@dataclass(frozen=True, slots=True, kw_only=True)
class ContactGeometry:
    """Contact points and normals of a probing run, per sample, in the base frame.

    Attributes
    ----------
    centers_base : ndarray, shape (n, 3)
        Tip-ball centres [m] (spring compression applied if
        ``compensate_spring``).
    points_base : ndarray, shape (n, 3)
        Contact points ``centers_base - tip_radius * normals_base`` [m].
    normals_base : ndarray, shape (n, 3)
        Outward unit normals used (per ``use_force``).
    normals_tool : ndarray, shape (n, 3)
        Estimator (a): the tool axis ``-z_S``.
    normals_force : ndarray, shape (n, 3)
        Estimator (b): the contact-force direction, friction removed if
        ``remove_friction``; NaN where the force vanishes.
    velocity_base : ndarray, shape (n, 3)
        Smoothed ball-centre velocity [m/s], differentiated within the
        stretches of the mask; NaN outside them.
    force_base : ndarray, shape (n, 3)
        Contact force on the tool [N] in base axes.
    normal_force : ndarray, shape (n,)
        ``-Fz`` [N].
    compression : ndarray, shape (n,)
        Spring compression ``max(-Fz, 0) / k`` [m] (computed even when not
        applied).
    angle : ndarray, shape (n,)
        Angle between ``normals_tool`` and ``normals_force`` [rad].
    use_force : ndarray of bool, shape (n,)
        Samples whose normal is the force estimate.
    weights : ndarray, shape (n,)
        Per-sample quality weight in [0, 1]; zero outside the mask and where
        anything is undefined.
    estimator : {"tool", "force", "auto"}
    compensate_spring, remove_friction : bool
        Settings used.
    tip_radius : float
        Radius of the tip ball [m].
    friction : ndarray, shape (n,)
        Coulomb friction coefficient the force normal was corrected with
        (estimated per run, :func:`_remove_friction`); NaN where no friction
        was removed.
    """

    centers_base: NDArray[np.float64]
    points_base: NDArray[np.float64]
    normals_base: NDArray[np.float64]
    normals_tool: NDArray[np.float64]
    normals_force: NDArray[np.float64]
    velocity_base: NDArray[np.float64]
    force_base: NDArray[np.float64]
    normal_force: NDArray[np.float64]
    compression: NDArray[np.float64]
    angle: NDArray[np.float64]
    use_force: NDArray[np.bool_]
    weights: NDArray[np.float64]
    estimator: Estimator
    compensate_spring: bool
    remove_friction: bool
    tip_radius: float
    friction: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.friction is None:
            object.__setattr__(self, "friction", np.full(np.shape(self.weights)[0], np.nan))
        for name in ("centers_base", "points_base", "normals_base", "normals_tool",
                     "normals_force", "velocity_base", "force_base", "normal_force",
                     "compression", "angle", "weights", "friction"):
            object.__setattr__(self, name, _readonly(np.asarray(getattr(self, name), float)))
        object.__setattr__(self, "use_force", _readonly(np.asarray(self.use_force, bool)))
        n = self.weights.shape[0]
        for name in ("centers_base", "points_base", "normals_base", "normals_tool",
                     "normals_force", "velocity_base", "force_base"):
            shape = getattr(self, name).shape
            if shape != (n, 3):
                raise ValueError(f"{name}: expected shape ({n}, 3), got {shape}")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.weights.shape[0])

    @property
    def speed(self) -> NDArray[np.float64]:
        """Ball-centre speed [m/s], shape (n,)."""
        return np.linalg.norm(self.velocity_base, axis=1)

    def fit_inputs(
        self, mask: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Contact points, normals and weights of the samples with positive weight.

        Parameters
        ----------
        mask : array-like of bool, shape (n,), optional
            Restrict further (e.g. one segment).

        Returns
        -------
        points : ndarray, shape (m, 3)
            Contact points [m] (the real surface, not the ball centres).
        normals : ndarray, shape (m, 3)
            Outward unit normals.
        weights : ndarray, shape (m,)
        """
        keep = self.weights > 0
        if mask is not None:
            m = np.asarray(mask, bool)
            if m.shape != (self.n,):
                raise ValueError(f"mask: expected shape ({self.n},), got {m.shape}")
            keep &= m
        return self.points_base[keep], self.normals_base[keep], self.weights[keep]

    def summary(self) -> dict[str, Any]:
        """Disagreement and compression statistics over the weighted samples (SI).

        Keys: ``n_weighted``, ``fraction_force`` (of them using the force
        estimate), ``angle_median_rad``, ``angle_p95_rad``, ``angle_max_rad``,
        ``angle_mean_rad`` (weighted mean) of the tool/force disagreement,
        ``compression_median_m``, ``compression_max_m``, ``speed_median_m_s``
        and ``friction_median`` (the friction coefficient removed). Statistics
        are None when no sample is weighted.
        """
        w = self.weights > 0
        keep = w & np.isfinite(self.angle)
        n_w = int(np.count_nonzero(w))
        out: dict[str, Any] = {"n_weighted": n_w}
        out["fraction_force"] = np.count_nonzero(self.use_force & w) / n_w if n_w else None
        a = self.angle[keep]
        if a.size:
            out.update(
                angle_median_rad=float(np.median(a)),
                angle_p95_rad=float(np.percentile(a, 95)),
                angle_max_rad=float(a.max()),
                angle_mean_rad=float(np.average(a, weights=self.weights[keep])),
            )
        else:
            out.update(angle_median_rad=None, angle_p95_rad=None, angle_max_rad=None,
                       angle_mean_rad=None)
        c = self.compression[w]
        s = self.speed[w]
        s = s[np.isfinite(s)]
        out["compression_median_m"] = float(np.median(c)) if c.size else None
        out["compression_max_m"] = float(c.max()) if c.size else None
        out["speed_median_m_s"] = float(np.median(s)) if s.size else None
        mu = self.friction[w & np.isfinite(self.friction)]
        out["friction_median"] = float(np.median(mu)) if mu.size else None
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings and :meth:`summary` for the report."""
        return {
            "estimator": self.estimator,
            "compensate_spring": self.compensate_spring,
            "remove_friction": self.remove_friction,
            "tip_radius_m": self.tip_radius,
            "fitted_points": "contact points (ball centre - tip radius * outward normal)",
            **self.summary(),
        }


def contact_geometry(
    robot: RobotModel,
    t: ArrayLike,
    q: ArrayLike,
    wrench: ArrayLike,
    *,
    mask: ArrayLike | None = None,
    estimator: Estimator = "auto",
    compensate_spring: bool = True,
    remove_friction: bool = True,
    velocity_cutoff: float = DEFAULT_VELOCITY_CUTOFF_HZ,
    speed_scale: float = DEFAULT_SPEED_SCALE,
    force_scale: float = DEFAULT_FORCE_SCALE,
    max_disagreement: float = DEFAULT_MAX_DISAGREEMENT,
    max_gap: float | None = None,
    max_turn_rate: float = DEFAULT_MAX_TURN_RATE,
    poses: RunPoses | None = None,
) -> ContactGeometry:
    """Tip-ball centres, contact points, normals and weights of a probing run.

    Parameters
    ----------
    robot : RobotModel
        Kinematics and ``robot.tool`` (free length, spring constant, tip
        radius).
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    q : array-like, shape (n, 6)
        Joint angles [rad].
    wrench : array-like, shape (n, 6)
        **Filtered** contact wrench [N, N·m] in S
        (:func:`surfid.contact.filtered_contact_wrench`).
    mask : array-like of bool, shape (n,), optional
        Samples that may get a weight, normally
        ``ContactSegmentation.used``; default: every valid sample with a
        positive normal force. Geometry is computed for all samples.
    estimator : {"tool", "force", "auto"}
        Normal used for the contact points: the tool axis, the
        friction-corrected force direction, or, per sample, the force
        direction where it is trustworthy (speed at least ``speed_scale`` when
        friction is removed, and within ``max_disagreement`` of the tool
        axis) or where the tool axis is still turning (faster than
        ``max_turn_rate``: the reorientation), and the tool axis elsewhere.
        Below ``speed_scale`` (sticking) no friction is removed: the raw
        force direction lies within atan(mu) of the normal.
    compensate_spring : bool
        Apply the spring compression to the ball centres (switch off only to
        see its effect: about 11 mm at 4 N).
    remove_friction : bool
        Remove the force component along the sliding velocity before taking
        the force direction.
    velocity_cutoff : float
        Low-pass cut-off [Hz] of the smoothing differentiator on the spring
        compression's part of the ball-centre velocity (the tool's own motion
        from the joints is smoothed at :data:`MOTION_CUTOFF_HZ`).
    speed_scale : float
        Speed [m/s] at which the friction-direction weight is 1/2.
    force_scale : float
        Normal force [N] at which the force weight is 1/2.
    max_disagreement : float
        Angle [rad] between the estimators above which ``"auto"`` uses the
        tool axis.
    max_gap : float, optional
        Time step [s] that splits the path for differentiation.
    max_turn_rate : float
        Angular rate [rad/s] of the tool axis above which ``"auto"`` does not
        trust the tool axis.
    poses : RunPoses, optional
        The run's poses (:meth:`RunPoses.from_joints` of ``q``), when the
        caller has them: forward kinematics is then not run again.

    Returns
    -------
    ContactGeometry

    Raises
    ------
    ValueError
        On bad shapes or an unknown estimator.

    Notes
    -----
    The velocity is that of the ball centre **with** the compression applied
    (the physical tip), whatever ``compensate_spring`` says: friction acts
    along the motion of the tip over the surface. It is differentiated within
    the stretches of ``mask`` only, so that no smoothing window reaches into
    the approach or the lift-off (which move along the normal). It is not
    projected onto
    the plane across the tool axis, because with friction the thesis'
    controller leaves the tool tilted by atan(mu) and such a projection would
    bring that tilt back into the corrected normal.

    The weights are ``w_f = f² / (f² + force_scale²)`` with ``f = max(-Fz, 0)``,
    times, for samples using the friction-corrected force estimate,
    ``w_v = s² / (s² + speed_scale²)`` with ``s`` the speed across the force.

    Examples
    --------
    At the thesis' start pose z_S points along base +y; pressing a wall
    y = const with 4 N compresses the spring by 4 / 350 m:

    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> t = np.arange(3) * 0.005
    >>> q = np.tile(np.radians([0, 0, 0, 90, 90, 0]), (3, 1))
    >>> w = np.tile([0.0, 0.0, -4.0, 0.0, 0.0, 0.0], (3, 1))
    >>> geo = contact_geometry(robot, t, q, w, estimator="tool")
    >>> np.round(geo.centers_base[0] * 1000, 3).tolist()
    [850.0, 318.571, 1585.0]
    >>> np.round(geo.points_base[0] * 1000, 3).tolist()
    [850.0, 319.571, 1585.0]
    >>> (geo.normals_base[0].round(12) + 0.0).tolist()
    [0.0, -1.0, 0.0]
    """
    if estimator not in ESTIMATORS:
        raise ValueError(
            f"estimator: expected one of {', '.join(ESTIMATORS)}, got {estimator!r}"
        )
    for name, value in (("velocity_cutoff", velocity_cutoff), ("speed_scale", speed_scale),
                        ("force_scale", force_scale), ("max_disagreement", max_disagreement)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")
    t = np.ascontiguousarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (n,), got {t.shape}")
    n = t.shape[0]
    q = as_joints(q)
    w = as_wrench(wrench)
    if q.shape != (n, 6):
        raise ValueError(f"q: expected shape ({n}, 6), got {q.shape}")
    if w.shape != (n, 6):
        raise ValueError(f"wrench: expected shape ({n}, 6), got {w.shape}")
    ok = np.isfinite(t) & np.isfinite(q).all(axis=1) & np.isfinite(w[:, :3]).all(axis=1)
    tool = robot.tool

    fz = np.where(ok, w[:, 2], np.nan)
    normal_force = -fz
    compression = np.where(ok, np.maximum(normal_force, 0.0), np.nan) / tool.spring_constant

    if poses is None:
        s2b = forward_kinematics(robot, np.where(ok[:, None], q, 0.0), "sensor")
    else:  # computed once by the caller (rows that are not ok are masked below)
        s2b = poses.sensor2base
        if s2b.shape != (n, 4, 4):
            raise ValueError(f"poses: expected {n} samples, got {s2b.shape[0]}")
    rot = s2b[:, :3, :3]
    nan3 = np.where(ok[:, None], 0.0, np.nan)
    # ball centre in S: the unloaded position minus the compression times the
    # direction the tip is pushed (both from tcp2sensor, which is affine in c)
    free_s = tcp2sensor(robot, 0.0)[:3, 3]
    push_s = free_s - tcp2sensor(robot, 1.0)[:3, 3]
    free_base = s2b[:, :3, 3] + rot @ free_s
    push_base = rot @ push_s
    centers_true = free_base - np.nan_to_num(compression)[:, None] * push_base + nan3
    centers = centers_true if compensate_spring else free_base + nan3

    normals_tool = -rot[:, :, 2] + nan3
    force_base = np.einsum("nij,nj->ni", rot, np.where(ok[:, None], w[:, :3], 0.0)) + nan3
    allowed = ok & (normal_force > 0) if mask is None else ok & _mask(mask, n)
    # differentiate within contact stretches only: a window reaching into the
    # approach or the lift-off would give the velocity a normal component
    # the ball centre's velocity in two parts: the tool's motion from the joints
    # (little noise: smoothed at MOTION_CUTOFF_HZ, so a sweep's start and a
    # reorientation show up where they happen) and the spring compression's
    # change from the force (noisy: smoothed at velocity_cutoff)
    velocity = tip_velocity(t, free_base, cutoff=max(MOTION_CUTOFF_HZ, velocity_cutoff),
                            valid=allowed, max_gap=max_gap)
    if compensate_spring:
        velocity -= tip_velocity(t, np.nan_to_num(compression)[:, None] * push_base + nan3,
                                 cutoff=velocity_cutoff, valid=allowed, max_gap=max_gap)
    corrected = force_base
    # sliding happens in the tangent plane: a velocity mostly along the force
    # (within the friction cone, atan(mu), of the normal) is the spring and the
    # joints settling after a touch-down, not sliding (1 N of force change is
    # 2.9 mm of compression; the smoothed velocity also reaches half a window
    # into each contact's ends). Sliding needs speed_scale across the force.
    vel = np.nan_to_num(velocity)
    f_dir = np.nan_to_num(_normalize(np.where(np.isfinite(force_base), force_base, 0.0),
                                     _TINY_FORCE))
    along = np.abs(_rowdot(vel, f_dir))
    s = np.linalg.norm(vel - _rowdot(vel, f_dir)[:, None] * f_dir, axis=1)
    # sliding: fast enough across the force, and the velocity in the tangent
    # plane up to the friction tilt (the force leans by atan(mu) from the
    # normal, so a sliding velocity leans by as much from the plane normal to
    # the force; max_disagreement bounds that tilt, as below)
    sliding = (s >= speed_scale) & (along <= s * math.tan(max_disagreement))
    friction = np.full(n, np.nan)
    leaning = np.zeros(n, bool)
    if remove_friction:
        # friction acts along the sliding direction (the smoothed velocity,
        # tangent to the surface). When sticking that direction is unknown and
        # the raw force, inside the friction cone, is kept: removing a force
        # component along a noise direction gave normals 20-70° off.
        u_all = np.nan_to_num(_normalize(velocity, _TINY_SPEED))
        corrected, friction, sliding, leaning = _remove_friction(
            force_base, u_all, s >= speed_scale, max_disagreement)
    normals_force = _normalize(corrected, _TINY_FORCE)
    angle = np.arccos(np.clip(_rowdot(normals_tool, normals_force), -1.0, 1.0))
    # the tool axis is no normal while the controller is still turning it
    # (reorientation after touch-down): its angular rate
    turn = np.linalg.norm(tip_velocity(t, np.where(allowed[:, None], normals_tool, np.nan),
                                       cutoff=velocity_cutoff, valid=allowed,
                                       max_gap=max_gap), axis=1)
    turning = np.nan_to_num(turn) > max_turn_rate

    f_pos = np.nan_to_num(np.maximum(normal_force, 0.0))
    w_force = f_pos**2 / (f_pos**2 + force_scale**2)
    force_ok = np.isfinite(normals_force).all(axis=1)
    if estimator == "tool":
        use_force = np.zeros(n, bool)
    elif estimator == "force":
        use_force = force_ok.copy()
    else:
        # the force direction where it is plausible (within max_disagreement
        # of the tool axis), and also where the tool axis is still turning
        # (there the tool lags the surface by up to the reorientation angle)
        use_force = force_ok & (np.nan_to_num(angle, nan=np.inf) <= max_disagreement)
        if remove_friction:
            use_force &= sliding
        use_force |= force_ok & turning
    normals = np.where(use_force[:, None], normals_force, normals_tool)
    if estimator == "force":
        normals = normals_force
    points = centers - tool.tip_radius * normals

    w_speed = s**2 / (s**2 + speed_scale**2)
    weights = w_force * np.where(use_force & remove_friction, w_speed, 1.0)
    # the lift-off ramp and the settling after a touch-down: the ball-centre
    # velocity leans far out of the tangent plane there because the tool moves
    # fast along the force and the compression's estimate does not follow it;
    # their points and normals carried a systematic error (0.3 mm outwards,
    # 1-2° towards the path's inside on a spiral), which bent a small cap
    weights = np.where(leaning, weights * LEANING_WEIGHT, weights)
    allowed &= np.isfinite(points).all(axis=1) & np.isfinite(normals).all(axis=1)
    weights = np.where(allowed, weights, 0.0)

    return ContactGeometry(
        centers_base=centers, points_base=points, normals_base=normals,
        normals_tool=normals_tool, normals_force=normals_force, velocity_base=velocity,
        force_base=force_base, normal_force=normal_force, compression=compression,
        angle=angle, use_force=use_force, weights=weights, estimator=estimator,
        compensate_spring=bool(compensate_spring), remove_friction=bool(remove_friction),
        tip_radius=float(tool.tip_radius), friction=friction,
    )


def _mask(mask: ArrayLike, n: int) -> NDArray[np.bool_]:
    m = np.asarray(mask, bool)
    if m.shape != (n,):
        raise ValueError(f"mask: expected shape ({n},), got {m.shape}")
    return m


__all__ = [
    "DEFAULT_FORCE_SCALE",
    "DEFAULT_MAX_DISAGREEMENT",
    "DEFAULT_MAX_TURN_RATE",
    "DEFAULT_SPEED_SCALE",
    "DEFAULT_VELOCITY_CUTOFF_HZ",
    "ESTIMATORS",
    "ContactGeometry",
    "Estimator",
    "contact_geometry",
    "savgol_window",
    "tip_velocity",
]
