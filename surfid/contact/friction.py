"""Friction removal from the contact-force direction, for the force normals.

Used by :func:`surfid.contact.contact_geometry`; see ``docs/contact.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

DEFAULT_MAX_DISAGREEMENT = math.radians(20.0)
"""Largest angle [rad] between the two estimators for which ``"auto"`` trusts
the force direction. The thesis' controller zeroes the lateral forces, so with
friction it leaves the tool tilted by atan(mu) from the normal (11° at
mu = 0.2, 17° at mu = 0.3); a larger disagreement is not a plausible contact
(cable drag, a compensation error, an edge), and the tool axis is used."""

_TINY_FORCE = 1e-6  # [N] below this the force direction is undefined
_TINY_SPEED = 1e-9  # [m/s] below this the sliding direction is undefined


def _normalize(v: NDArray[np.float64], tiny: float) -> NDArray[np.float64]:
    """Rows of ``v`` normalised; NaN rows where the norm is below ``tiny``."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > tiny, v / norm, np.nan)


def _rowdot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.einsum("ij,ij->i", a, b)


def _remove_friction(force, u, moving, max_lean=DEFAULT_MAX_DISAGREEMENT):
    """Friction-free force direction: the force turned by the friction angle towards the motion.

    The contact force is ``F = Fn (n - mu s)``, ``s`` the unit sliding
    direction, tangent to the surface. Removing ``F``'s component along the
    measured velocity direction ``u`` is exact only if ``u`` lies in the
    tangent plane: a velocity leaning out of it by ``eta`` tilts the result
    by ``eta`` along the path, and the velocity carries the spring
    compression's noise (1 N is 2.9 mm; its 1 Hz derivative leans a 10 mm/s
    velocity by 3-4° RMS, correlated over a second), which made that
    component of the force normals 2-3 times noisier than the force noise
    alone. Coulomb's ``mu`` is a property of the contact, so it is estimated
    once for the run (the tangent of the median angle between the force and
    the plane across the velocity, over the moving samples, whose lean errors
    average out; clipped at 0), and each sample's
    force direction is turned by ``atan(mu)`` towards ``u`` within the plane
    of ``F`` and ``u``. That plane contains the normal and the sliding
    direction whatever ``u``'s lean, so the lean no longer enters. One value
    per run, not per contact: a median over one contact (10 s, about ten
    independent lean errors) was 0.005-0.01 off, which turns that contact's
    normals by 0.3-0.6° along its path.

    Parameters
    ----------
    force : ndarray, shape (n, 3)
        Contact force [N], base axes.
    u : ndarray, shape (n, 3)
        Unit velocity directions.
    moving : ndarray of bool, shape (n,)
        Samples fast enough across the force to slide.
    max_lean : float
        [rad]. The friction coefficient is the median over the moving samples
        whose velocity leans out of the plane across the force by no more
        than this from the median lean (the friction angle): a cut symmetric
        about the friction angle (one symmetric about the plane across the
        force cut the leans on one side only and biased the median). Every
        moving sample is then corrected, also where the velocity leans far
        out of the tangent plane (the lift-off, the settling after a
        touch-down): the turn is within the plane of the force and the
        velocity, which still holds the normal and the sliding direction, and
        when the velocity runs nearly along the force it can be off by no
        more than the friction angle itself. Removing the force along such a
        velocity left only the friction (normals 30-70° off); falling back to
        the tool axis there gave normals 8-9° off (the tool leans by the
        friction angle and lags), on a tenth of the points of a spiral with a
        lift-off every 10 s, which moved a small cap's radius by millimetres.

    Returns
    -------
    corrected : ndarray, shape (n, 3)
        Forces turned by the friction angle (unchanged where not sliding).
    friction : ndarray, shape (n,)
        Friction coefficient used (NaN where not sliding).
    sliding : ndarray of bool, shape (n,)
        Samples corrected.
    leaning : ndarray of bool, shape (n,)
        Moving samples outside the lean cut (lift-off ramps, settling).
    """
    corrected = np.array(force, dtype=np.float64)
    friction = np.full(force.shape[0], np.nan)
    fu = _rowdot(force, u)
    rest = np.linalg.norm(force - fu[:, None] * u, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        lean = np.arctan2(-fu, rest)  # atan(mu) minus the velocity's lean
    est = np.asarray(moving, bool) & np.isfinite(lean) & (rest > _TINY_FORCE)
    if not np.any(est):
        return corrected, friction, est, np.zeros_like(est)
    mid = float(np.median(lean[est]))
    near = est & (np.abs(lean - mid) <= max_lean)
    if not np.any(near):
        return corrected, friction, near, np.zeros_like(near)
    mu0 = math.tan(float(np.median(lean[near])))
    good = est
    mu = np.full(force.shape[0], max(mu0, 0.0))
    fmag = np.linalg.norm(force, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        fhat = force / fmag[:, None]
        perp = u - _rowdot(u, fhat)[:, None] * fhat
        perp = perp / np.linalg.norm(perp, axis=1, keepdims=True)
    alpha = np.arctan(mu)
    turned = fmag[:, None] * (np.cos(alpha)[:, None] * fhat + np.sin(alpha)[:, None] * perp)
    ok = good & np.isfinite(turned).all(axis=1)
    corrected[ok] = turned[ok]
    friction[ok] = mu[ok]
    return corrected, friction, ok, est & ~near
