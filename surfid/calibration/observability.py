"""Observability of the calibration fits: what the poses determine, and why not the rest.

:class:`Resolution` says when a parameter counts as determined and
:class:`Unobservable` reports one that is not. The machinery shared by
:func:`surfid.calibration.fit_payload` and :func:`surfid.calibration.fit_mount`
lives here too: the truncated-SVD least squares in resolution units (covariance,
numerical rank, condition number, null-space loadings, near-null directions),
the serial-correlation correction of the standard errors, and the explanations
in words from the gravity directions seen in S. See ``docs/wrench.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from surfid._records import json_float
from surfid.robot.model import RobotModel
from surfid.units import DEG


@dataclass(frozen=True, slots=True, kw_only=True)
class Resolution:
    """What "determined" means for the payload and mount fits.

    A parameter is **unobservable** if (a) its direction has a component
    larger than ``loading_tol`` in the numerical null space of the design
    matrix (singular values below ``rcond`` times the largest: the poses do
    not excite it at all), or (b) its standard error exceeds its resolution
    below (the poses excite it so little that the noise decides the number:
    it lies in the statistical near-null space). Either way no number is
    reported for it.

    Attributes
    ----------
    rcond : float
        Relative singular-value threshold of the numerical null space.
    loading_tol : float
        Largest tolerated component (0..1) of a parameter in that null space.
    mass : float
        [kg].
    cog : float
        Per COG component [m].
    force : float
        Force offsets [N].
    torque : float
        Torque offsets [N·m].
    mount_angle : float
        Mount rotation [rad] (the mount fit's matrix entries get
        ``mass * mount_angle``).
    """

    rcond: float = 1e-6
    loading_tol: float = 0.05
    mass: float = 0.05
    cog: float = 2e-3
    force: float = 0.5
    torque: float = 0.05
    mount_angle: float = 0.5 * DEG

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {"rcond": self.rcond, "loading_tol": self.loading_tol, "mass_kg": self.mass,
                "cog_m": self.cog, "force_N": self.force, "torque_Nm": self.torque,
                "mount_angle_rad": self.mount_angle}


@dataclass(frozen=True, slots=True, kw_only=True)
class Unobservable:
    """A parameter the data cannot determine.

    Attributes
    ----------
    parameter : str
        Name, e.g. ``"mc_z"`` (one of the fit's unknowns) or ``"cog_z"``.
    loading : float
        Norm of its component in the numerical null space (0..1; 0 when it
        is only too poorly determined).
    reason : str
        Why, in words (what the poses failed to excite).
    confounded_with : tuple of str
        Unknowns sharing a (near-)null direction with it (empty: never
        excited at all).
    std_error : float
        Its standard error where finite (poorly determined), else NaN.
    """

    parameter: str
    loading: float
    reason: str
    confounded_with: tuple[str, ...] = ()
    std_error: float = math.nan

    def __post_init__(self) -> None:
        object.__setattr__(self, "confounded_with", tuple(self.confounded_with))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"parameter": self.parameter, "loading": self.loading, "reason": self.reason,
                "confounded_with": list(self.confounded_with),
                "std_error": json_float(self.std_error)}


@dataclass(frozen=True, slots=True)
class _Solution:
    values: NDArray[np.float64]  # minimum-norm solution within the numerical rank
    cov: NDArray[np.float64]  # its covariance (NaN-free; null directions excluded)
    structural: NDArray[np.bool_]  # not in the numerical null space
    loadings: NDArray[np.float64]
    singular_values: NDArray[np.float64]  # of the unit-column-scaled design (for cond)
    near_null: NDArray[np.float64]  # (p, k) directions with std above the resolution
    rank: int
    residuals: NDArray[np.float64]

    @property
    def condition_number(self) -> float:
        """Largest over smallest of ``singular_values`` (inf if one is zero)."""
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0 else math.inf

    def std_errors(self, cov: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Standard errors from ``cov`` (default ``self.cov``); NaN in the null space."""
        cov = self.cov if cov is None else cov
        return np.where(self.structural, np.sqrt(np.clip(np.diag(cov), 0, None)), np.nan)


def _observable_lstsq(a, b, resolution_units, rcond: float, loading_tol: float) -> _Solution:
    """Truncated-SVD least squares of noise-weighted rows ``a x = b``.

    The columns are expressed in units of each parameter's resolution, so a
    singular value below 1 means a direction the data determine worse than
    the resolution (near-null), and one below ``rcond`` times the largest a
    direction they do not determine at all (null).
    """
    tol = np.asarray(resolution_units, dtype=np.float64)
    a_t = a * tol
    # singular values and right singular vectors from the small Gram matrix
    # (p x p), so no (rows x p) factor is formed for long logs
    ev, v = np.linalg.eigh(a_t.T @ a_t)
    order = np.argsort(ev)[::-1]
    s = np.sqrt(np.clip(ev[order], 0.0, None))
    vt = v[:, order].T
    keep = s > (rcond * s[0] if s.size and s[0] > 0 else np.inf)
    rank = int(np.count_nonzero(keep))
    v_r, v_0 = vt[keep].T, vt[~keep].T
    inv_s2 = 1.0 / s[keep] ** 2
    x = tol * (v_r @ (inv_s2 * (v_r.T @ (a_t.T @ b))))
    res = b - a @ x
    sigma2 = float(res @ res) / max(a.shape[0] - rank, 1)
    cov = sigma2 * ((v_r * inv_s2) @ v_r.T) * np.outer(tol, tol)
    loadings = np.linalg.norm(v_0, axis=1) if v_0.size else np.zeros(a.shape[1])
    weak = ~keep | (np.sqrt(sigma2) / np.where(s > 0, s, np.inf) > 1.0) | (s == 0)
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    s_unit = np.sqrt(np.clip(np.linalg.eigvalsh((a / scale).T @ (a / scale)), 0.0, None))[::-1]
    return _Solution(
        values=x, cov=cov, structural=loadings <= loading_tol, loadings=loadings,
        singular_values=s_unit, near_null=vt[weak].T, rank=rank, residuals=res,
    )


def _lag1_inflation(res: NDArray[np.float64], groups: Sequence[tuple[int, int]]) -> float:
    """sqrt((1 + rho) / (1 - rho)) from the lag-1 autocorrelation of residuals (n, k).

    Corrects standard errors for serially correlated samples (AR(1)
    approximation), computed within stretches; never below 1.
    """
    num = np.zeros(res.shape[1])
    den = np.zeros(res.shape[1])
    for a, b in groups:
        r = res[a:b] - res[a:b].mean(axis=0)
        if b - a > 2:
            num += np.sum(r[1:] * r[:-1], axis=0)
            den += np.sum(r * r, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    rho = float(np.clip(np.max(rho), 0.0, 0.98))
    return math.sqrt((1 + rho) / (1 - rho))


def _unit(g_sensor: NDArray[np.float64]) -> NDArray[np.float64]:
    return g_sensor / np.linalg.norm(g_sensor, axis=1, keepdims=True)


def _gravity_spread(g_sensor: NDArray[np.float64]):
    """RMS spread of the gravity directions along their principal axes (3,), and the axes."""
    u = _unit(g_sensor)
    _, sv, vt = np.linalg.svd(u - u.mean(axis=0), full_matrices=False)
    spread = np.zeros(3)
    spread[: sv.size] = sv / math.sqrt(len(u))
    return spread, vt


def _sparse_basis(directions: NDArray[np.float64]) -> NDArray[np.float64]:
    """A canonical basis (k, p) of the span of ``directions`` (p, k): reduced row echelon.

    An eigen-solver returns an arbitrary basis of a degenerate null space;
    the echelon form pairs each pivot parameter with the few it trades off
    against, which is what the explanation needs.
    """
    m = np.array(np.asarray(directions).T, dtype=np.float64)
    rows, cols = m.shape
    r = 0
    for c in range(cols):
        if r == rows:
            break
        piv = r + int(np.argmax(np.abs(m[r:, c])))
        if abs(m[piv, c]) < 1e-6:
            continue
        m[[r, piv]] = m[[piv, r]]
        m[r] /= m[r, c]
        for i in range(rows):
            if i != r:
                m[i] -= m[i, c] * m[r]
        r += 1
    m[np.abs(m) < 1e-9] = 0.0
    return m[:r]


def _null_combinations(directions, names, tol: float = 0.05) -> tuple[dict[str, float], ...]:
    out = []
    for v in _sparse_basis(directions):
        v = v / np.max(np.abs(v))
        out.append({n: round(float(c), 3) for n, c in zip(names, v, strict=True) if abs(c) > tol})
    return tuple(out)


def _direction_text(v: NDArray[np.float64]) -> str:
    return "(" + ", ".join(f"{x + 0.0:+.2f}" for x in v) + ")"


def _structural_reason(g_sensor, kind: str) -> str:
    """Why the poses leave a parameter unexcited, from the gravity directions seen."""
    u = _unit(g_sensor)
    spread, vt = _gravity_spread(g_sensor)
    dim = int(np.count_nonzero(spread > 1e-3))
    if dim == 0:
        return (
            f"gravity had a single direction in S {_direction_text(u[0])} in all selected "
            "samples (poses differ only by a rotation about the gravity direction, e.g. "
            "wrist yaw with the tool vertical)"
        )
    if dim == 1:
        return (
            "gravity took only two directions in S; the COG along their difference "
            f"{_direction_text(vt[0])} is confounded with the torque offset"
        )
    if dim == 2 and kind == "mount":
        normal = np.cross(vt[0], vt[1])
        if abs(float(u.mean(axis=0) @ normal)) < 1e-2:
            return (
                "the gravity directions in S lie on one plane through the origin (e.g. a "
                "sweep of one joint), so gravity never acted along its normal "
                f"{_direction_text(normal)} in S"
            )
        return (
            "the gravity directions in S lie on one cone (a rotation about a fixed axis "
            f"{_direction_text(normal)} in S), so the response along that axis is "
            "confounded with the force offset"
        )
    return "the poses do not excite it (null space of the design matrix)"


def _weak_reason(g_sensor, std: float, tol: float, unit: str, scale: float) -> str:
    u = _unit(g_sensor)
    mean = u.mean(axis=0)
    mean /= np.linalg.norm(mean) if np.linalg.norm(mean) > 0 else 1.0
    half = math.degrees(float(np.max(np.arccos(np.clip(u @ mean, -1.0, 1.0)))))
    return (
        f"standard error {std / scale:.3g} {unit} exceeds the resolution {tol / scale:.3g} "
        f"{unit}: the poses barely excite it (gravity directions in S stay within "
        f"{half:.1f}° of their mean)"
    )


def _partners(name: str, names, combos) -> tuple[str, ...]:
    return tuple(p for p in names if p != name and any(name in c and p in c for c in combos))


def _reference_mass(robot: RobotModel) -> float:
    """Nominal mass [kg] that scales the resolution of mass-weighted unknowns (1 if none)."""
    return robot.payload.mass if robot.payload.mass > 0 else 1.0


__all__ = ["Resolution", "Unobservable"]
