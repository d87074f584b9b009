"""The payload's linear least-squares problem on selected free-air samples.

:func:`fit_payload` solves ``f = m g_S + f_0``, ``tau = (m c) x g_S + tau_0``
for the ten unknowns of :data:`PAYLOAD_PARAMETERS` with the observability
checks of :mod:`surfid.calibration.observability`, and returns a
:class:`PayloadFit`; :func:`payload_residuals` gives what it leaves. The
formulation, and the whole procedure on logs, are in
:mod:`surfid.calibration.payload` (where these names are importable too).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen, json_finite, json_float, json_floats
from surfid._validate import as_joints, as_wrench
from surfid.calibration.observability import (
    Resolution,
    Unobservable,
    _gravity_spread,
    _lag1_inflation,
    _null_combinations,
    _observable_lstsq,
    _partners,
    _reference_mass,
    _structural_reason,
    _weak_reason,
)
from surfid.errors import CalibrationError
from surfid.robot.jacobian import skew
from surfid.robot.model import Payload, RobotModel
from surfid.units import MM
from surfid.wrench.gravity import WRENCH_LABELS, gravity_in_sensor

PAYLOAD_PARAMETERS = (
    "mass", "mc_x", "mc_y", "mc_z", "f0_x", "f0_y", "f0_z", "t0_x", "t0_y", "t0_z",
)
"""Unknowns of :func:`fit_payload`: [kg], [kg·m] (3), [N] (3), [N·m] (3)."""


def _payload_design(g_sensor: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows (n, 6, 10) of ``[f; tau] = A [m, mc, f0, tau0]``."""
    n = g_sensor.shape[0]
    a = np.zeros((n, 6, 10))
    a[:, :3, 0] = g_sensor
    a[:, :3, 4:7] = np.eye(3)
    a[:, 3:, 1:4] = -skew(g_sensor)  # (m c) x g = -[g]x (m c)
    a[:, 3:, 7:10] = np.eye(3)
    return a


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadFit:
    """Result of :func:`fit_payload`.

    Attributes
    ----------
    values : ndarray, shape (10,)
        Estimates of :data:`PAYLOAD_PARAMETERS` [kg, kg·m, N, N·m]; NaN where
        unobservable.
    std_errors : ndarray, shape (10,)
        Standard errors; NaN in the numerical null space, finite (and above
        the resolution) for parameters that are merely too poorly determined.
    observable : ndarray of bool, shape (10,)
    loadings : ndarray, shape (10,)
        Component of each parameter's direction in the numerical null space.
    cog, cog_std : ndarray, shape (3,)
        Centre of gravity in S and its standard error [m] (first-order
        propagation of ``m c`` and ``m``); ``cog`` NaN where unobservable.
    cog_observable : ndarray of bool, shape (3,)
    singular_values : ndarray, shape (10,)
        Of the unit-column-scaled, noise-weighted design matrix, descending.
    rank : int
        Numerical rank (singular values above ``resolution.rcond``).
    condition_number : float
        Largest over smallest of ``singular_values`` (inf if one is zero).
    n_samples : int
    residual_rms : ndarray, shape (6,)
        Per channel [N, N·m].
    channel_sigma : ndarray, shape (6,)
        Noise level used to weight each channel [N, N·m].
    std_inflation : float
        Factor applied to the standard errors for serially correlated
        residuals (1 for white noise).
    gravity : float
        [m/s²].
    gravity_spread : ndarray, shape (3,)
        RMS spread of the gravity directions in S along their principal axes
        (0 along axes the poses did not explore).
    unobservable : tuple of Unobservable
        One entry per unobservable unknown, and ``cog_x``... for COG
        components that are undetermined while ``m c`` is not.
    null_combinations : tuple of dict
        Each (near-)null direction as ``{parameter: coefficient}``.
    reset_wrench : ndarray, shape (6,)
        Reset wrench [N, N·m] implied by the fitted payload (NaN where not
        determined).
    resolution : Resolution
    solution : ndarray, shape (10,)
        The minimum-norm least-squares solution, unobservable components
        included (arbitrary; only for predicting the data, as
        :func:`payload_residuals` does).
    """

    values: NDArray[np.float64]
    std_errors: NDArray[np.float64]
    observable: NDArray[np.bool_]
    loadings: NDArray[np.float64]
    cog: NDArray[np.float64]
    cog_std: NDArray[np.float64]
    cog_observable: NDArray[np.bool_]
    singular_values: NDArray[np.float64]
    rank: int
    condition_number: float
    n_samples: int
    residual_rms: NDArray[np.float64]
    channel_sigma: NDArray[np.float64]
    std_inflation: float
    gravity: float
    gravity_spread: NDArray[np.float64]
    unobservable: tuple[Unobservable, ...]
    null_combinations: tuple[dict[str, float], ...]
    reset_wrench: NDArray[np.float64]
    resolution: Resolution = field(default_factory=Resolution)
    solution: NDArray[np.float64] = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("values", "std_errors", "loadings", "cog", "cog_std", "singular_values",
                     "residual_rms", "channel_sigma", "gravity_spread", "reset_wrench",
                     "solution"):
            object.__setattr__(self, name, frozen(getattr(self, name)))
        for name in ("observable", "cog_observable"):
            object.__setattr__(self, name, frozen(getattr(self, name), bool))
        object.__setattr__(self, "unobservable", tuple(self.unobservable))
        object.__setattr__(self, "null_combinations", tuple(self.null_combinations))

    @property
    def mass(self) -> float:
        """Mass [kg] (NaN if unobservable)."""
        return float(self.values[0])

    @property
    def mass_std(self) -> float:
        """Standard error of the mass [kg]."""
        return float(self.std_errors[0])

    @property
    def force_offset(self) -> NDArray[np.float64]:
        """Fitted ``f0`` [N] (includes minus the reset force), shape (3,)."""
        return self.values[4:7].copy()

    @property
    def torque_offset(self) -> NDArray[np.float64]:
        """Fitted ``tau0`` [N·m] (includes minus the reset torque), shape (3,)."""
        return self.values[7:10].copy()

    @property
    def bias(self) -> NDArray[np.float64]:
        """Sensor bias beyond the reset convention, ``[f0; tau0] + reset wrench``, (6,).

        The ``offset`` to give :func:`surfid.wrench.gravity.compensate_gravity`
        together with :meth:`payload`.
        """
        return self.values[4:10] + self.reset_wrench

    @property
    def fully_observable(self) -> bool:
        """Mass and all COG components are determined."""
        return bool(self.observable[0] and np.all(self.cog_observable))

    def unobservable_names(self) -> tuple[str, ...]:
        """Names of the unobservable quantities in user terms (mass, cog_x, ..., f0_x, ...)."""
        out = [] if self.observable[0] else ["mass"]
        out += [f"cog_{a}" for a, ok in zip("xyz", self.cog_observable, strict=True) if not ok]
        out += [n for n, ok in zip(PAYLOAD_PARAMETERS[4:], self.observable[4:], strict=True)
                if not ok]
        return tuple(out)

    def payload(self) -> Payload:
        """The identified :class:`~surfid.robot.model.Payload`.

        Raises
        ------
        CalibrationError
            If the mass or a COG component is unobservable.
        """
        if not self.fully_observable:
            missing = ", ".join(n for n in self.unobservable_names() if n[:2] not in ("f0", "t0"))
            raise CalibrationError(
                f"payload not determined by these poses: {missing} unobservable "
                "(record more orientations of gravity in S; see docs/wrench.md)"
            )
        return Payload(mass=self.mass, cog=self.cog, gravity=self.gravity)

    def to_dict(self) -> dict:
        """JSON-ready dict in SI units (NaN as null)."""
        return {
            "mass_kg": json_float(self.mass),
            "mass_std_kg": json_float(self.mass_std),
            "cog_m": json_floats(self.cog),
            "cog_std_m": json_floats(self.cog_std),
            "force_offset_N": json_floats(self.force_offset),
            "torque_offset_Nm": json_floats(self.torque_offset),
            "bias": json_floats(self.bias),
            "parameters": {
                n: {"value": json_float(v), "std": json_float(s), "observable": bool(o),
                    "loading": float(ld)}
                for n, v, s, o, ld in zip(PAYLOAD_PARAMETERS, self.values, self.std_errors,
                                          self.observable, self.loadings, strict=True)
            },
            "rank": self.rank,
            "condition_number": json_finite(self.condition_number),
            "singular_values": json_floats(self.singular_values),
            "n_samples": self.n_samples,
            "residual_rms": dict(zip(WRENCH_LABELS, json_floats(self.residual_rms),
                                     strict=True)),
            "channel_sigma": dict(zip(WRENCH_LABELS, json_floats(self.channel_sigma),
                                      strict=True)),
            "std_inflation": self.std_inflation,
            "gravity_m_s2": self.gravity,
            "gravity_spread": json_floats(self.gravity_spread),
            "unobservable": [u.to_dict() for u in self.unobservable],
            "unobservable_names": list(self.unobservable_names()),
            "null_combinations": [dict(c) for c in self.null_combinations],
            "resolution": self.resolution.to_dict(),
        }

    def to_toml(self, source: str = "") -> str:
        """A ``[payload]`` section for a robot description file.

        Raises
        ------
        CalibrationError
            If the payload is not fully observable (nothing is written).
        """
        p = self.payload()
        cog_mm = ", ".join(f"{x / MM:.2f}" for x in p.cog)
        std_mm = ", ".join(f"{x / MM:.2g}" for x in self.cog_std)
        lines = [
            "# Payload identified by `surfid calibrate payload`"
            + (f" from {source}" if source else ""),
            f"# mass +- {self.mass_std:.2g} kg, cog +- [{std_mm}] mm (1 sigma); "
            f"{self.n_samples} samples, rank {self.rank}, condition {self.condition_number:.3g}",
            "[payload]",
            f"mass_kg = {p.mass:.4f}",
            f"cog_mm = [{cog_mm}]  # in frame S",
            f"gravity_m_s2 = {p.gravity:g}",
            "",
        ]
        return "\n".join(lines)


def fit_payload(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    *,
    gravity: float | None = None,
    channel_sigma: ArrayLike | None = None,
    groups: Sequence[tuple[int, int]] | None = None,
    resolution: Resolution | None = None,
) -> PayloadFit:
    """Least-squares payload fit on free-air samples (see the module docstring).

    Parameters
    ----------
    robot : RobotModel
        Kinematics (for ``g_S``), the reset pose, and the nominal mass (which
        sets the scale of the ``m c`` resolution).
    q : array-like, shape (n, 6)
        Joint angles [rad] of quasi-static free-air samples.
    wrench_s : array-like, shape (n, 6)
        Measured wrench in S, reset-zeroed [N, N·m].
    gravity : float, optional
        [m/s²]; default ``robot.payload.gravity``.
    channel_sigma : array-like, shape (6,), optional
        Noise of each channel [N, N·m] to weight the rows; default: from the
        residuals of an unweighted first pass.
    groups : sequence of (int, int), optional
        Contiguous stretches (index ranges) for the serial-correlation
        correction of the standard errors; default one stretch.
    resolution : Resolution, optional
        When a parameter counts as determined (defaults of
        :class:`Resolution`).

    Returns
    -------
    PayloadFit

    Raises
    ------
    CalibrationError
        With fewer than 3 samples.

    Examples
    --------
    Two poses only (tool horizontal, then down): the mass is determined, the
    COG is not, and no number is given for it:

    >>> from surfid.robot import load_robot
    >>> from surfid.wrench.gravity import gravity_wrench, reset_wrench
    >>> robot = load_robot("irb2000")
    >>> q = np.zeros((4, 6)); q[2:, 4] = np.pi / 2
    >>> fit = fit_payload(robot, q, gravity_wrench(robot, q) - reset_wrench(robot),
    ...                   channel_sigma=[0.5, 0.5, 0.5, 0.02, 0.02, 0.02])
    >>> round(fit.mass, 6), fit.cog.tolist()
    (7.0, [nan, nan, nan])
    """
    res_cfg = resolution or Resolution()
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    if q.ndim != 2 or w.shape != q.shape:
        raise ValueError(f"q, wrench_s: expected matching shapes (n, 6), got {q.shape}, {w.shape}")
    n = q.shape[0]
    if n < 3:
        raise CalibrationError(f"payload fit needs at least 3 free-air samples, got {n}")
    g = robot.payload.gravity if gravity is None else float(gravity)
    g_s = gravity_in_sensor(robot, q, g)
    a = _payload_design(g_s)
    m_ref = _reference_mass(robot)
    units = np.r_[res_cfg.mass, [m_ref * res_cfg.cog] * 3, [res_cfg.force] * 3,
                  [res_cfg.torque] * 3]
    if channel_sigma is None:
        first = _observable_lstsq(a.reshape(-1, 10), w.reshape(-1), units, res_cfg.rcond,
                                  res_cfg.loading_tol)
        sig = np.sqrt(np.mean(first.residuals.reshape(n, 6) ** 2, axis=0))
    else:
        sig = np.asarray(channel_sigma, dtype=np.float64)
    sig = np.maximum(np.nan_to_num(sig, nan=1.0), np.array([1e-3] * 3 + [1e-5] * 3))
    sol = _observable_lstsq((a / sig[None, :, None]).reshape(-1, 10), (w / sig).reshape(-1),
                            units, res_cfg.rcond, res_cfg.loading_tol)
    resid = sol.residuals.reshape(n, 6) * sig
    infl = _lag1_inflation(resid, groups or [(0, n)])
    x = sol.values
    cov = sol.cov * infl**2
    std = sol.std_errors(cov)
    observable = sol.structural & (std <= units)
    # COG = (m c) / m, first-order error propagation
    with np.errstate(divide="ignore", invalid="ignore"):
        cog = x[1:4] / x[0]
        jac = np.zeros((3, 4))
        jac[:, 0] = -x[1:4] / x[0] ** 2
        jac[:, 1:] = np.eye(3) / x[0]
        cog_std = np.sqrt(np.clip(np.diag(jac @ cov[:4, :4] @ jac.T), 0, None))
    cog_std = np.where(sol.structural[0] & sol.structural[1:4], cog_std, np.nan)
    cog_ok = observable[0] & observable[1:4] & (cog_std <= res_cfg.cog)
    values = np.where(observable, x, np.nan)
    # explanations
    combos = _null_combinations(sol.near_null, PAYLOAD_PARAMETERS)
    structural_why = _structural_reason(g_s, "payload")
    unit_of = ["kg"] + ["kg*mm"] * 3 + ["N"] * 3 + ["N*m"] * 3
    scale_of = [1.0] + [MM] * 3 + [1.0] * 6
    unobs = []
    for j, name in enumerate(PAYLOAD_PARAMETERS):
        if observable[j]:
            continue
        if not sol.structural[j]:
            why = structural_why
        elif 1 <= j <= 3 and np.isfinite(cog_std[j - 1]):
            why = "COG " + _weak_reason(g_s, cog_std[j - 1], res_cfg.cog, "mm", MM)
        else:
            why = _weak_reason(g_s, std[j], units[j], unit_of[j], scale_of[j])
        unobs.append(Unobservable(parameter=name, loading=float(sol.loadings[j]), reason=why,
                                  confounded_with=_partners(name, PAYLOAD_PARAMETERS, combos),
                                  std_error=float(std[j])))
    for k, axis in enumerate("xyz"):
        if not cog_ok[k] and observable[0] and observable[1 + k]:
            unobs.append(Unobservable(
                parameter=f"cog_{axis}", loading=0.0,
                reason=_weak_reason(g_s, cog_std[k], res_cfg.cog, "mm", MM),
                std_error=float(cog_std[k])))
    s = sol.singular_values
    g_reset = gravity_in_sensor(robot, robot.sensor.reset_joints, g)
    reset = np.concatenate([values[0] * g_reset, np.cross(values[1:4], g_reset)])
    return PayloadFit(
        values=values, std_errors=std, observable=observable, loadings=sol.loadings,
        cog=np.where(cog_ok, cog, np.nan), cog_std=cog_std, cog_observable=cog_ok,
        singular_values=s, rank=sol.rank, condition_number=sol.condition_number, n_samples=n,
        residual_rms=np.sqrt(np.mean(resid**2, axis=0)), channel_sigma=sig,
        std_inflation=infl, gravity=g, gravity_spread=_gravity_spread(g_s)[0],
        unobservable=tuple(unobs), null_combinations=combos, reset_wrench=reset,
        resolution=res_cfg, solution=x,
    )


def payload_residuals(robot: RobotModel, fit: PayloadFit, q: ArrayLike,
                      wrench_s: ArrayLike) -> NDArray[np.float64]:
    """Measured minus modelled wrench (n, 6) [N, N·m], with the full LSQ solution."""
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    g_s = gravity_in_sensor(robot, q, fit.gravity)
    return w - _payload_design(g_s) @ fit.solution
