"""The systematic floor of the model selection: how much a curved kind must curve.

A measuring system's smooth distortions bow a flat patch by up to a floor
(:func:`systematic_floor`: 1 % of the chord, or a stated tolerance); a curved
fit is kept over the simpler kind only when its departure from it, the
sagitta over the probed extent (:func:`sagitta`; along a cylinder's axis for
a sphere, :func:`_axial_sagitta`), clearly exceeds that floor
(:func:`curvature_beyond_floor`), and a simpler kind standing in for a
rejected curved one must stay within it (:func:`_replacement_fits`). Used by
:func:`surfid.fit.select_model` and :func:`surfid.fit.probing.reselect_models`;
see ``docs/fitting.md``, "Systematic floor".
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .local import residuals
from .primitives import Cylinder, Sphere
from .result import SurfaceFit

__all__ = [
    "FAR_BEYOND",
    "FLATNESS_RELATIVE",
    "SAGITTA_SIGMA",
    "curvature_beyond_floor",
    "sagitta",
    "systematic_floor",
]

FLATNESS_RELATIVE = 0.01
"""Default relative systematic floor: a smooth distortion of the measuring system
is taken to bow a flat patch by at most 1 % of its extent (a sagitta of 1 % of
the chord is a circular arc whose normal turns by 4.6°). See
:func:`systematic_floor` and ``docs/fitting.md``."""

SAGITTA_SIGMA = 3.0
"""Standard errors by which a curved kind's sagitta must exceed the systematic
floor in :func:`surfid.fit.select_model` (one-sided 0.13 %; the BIC has already judged the
curvature against zero)."""


FAR_BEYOND = 2.0
"""A simpler kind replacing a rejected curved fit is refused when the
peak-to-valley of its inliers' distances exceeds this factor times the most a
surface within the floor can show, ``2 (distance_threshold + floor + z
stderr(sagitta))`` (see :func:`_replacement_fits`)."""


def systematic_floor(
    extent: float,
    flatness_tolerance: float | None = None,
    flatness_relative: float | None = None,
) -> float:
    """Largest sagitta [m] the measuring system can put on a flat patch.

    Which terms apply depends on what the caller stated:

    - neither (both defaults): ``FLATNESS_RELATIVE * extent`` (1 % of the
      chord, scale-free);
    - ``flatness_tolerance`` only: that tolerance, **the** floor in absolute
      terms whatever the extent (a caller who states an accuracy means it);
    - ``flatness_relative`` only: ``flatness_relative * extent``;
    - both: ``min(flatness_tolerance, flatness_relative * extent)``, the
      physical model of a robot description's ``[accuracy]``: a smooth
      distortion (kinematic errors, sensor distortion, slow controller
      errors) bows a short patch less than a long one, by at most
      ``flatness_relative`` of its extent, and the stated accuracy bounds the
      error anywhere.

    Parameters
    ----------
    extent : float
        Chord of the probed patch along the curvature [m].
    flatness_tolerance : float or None, optional
        Absolute floor [m]; None: none stated. 0 switches the floor off.
    flatness_relative : float or None, optional
        Relative floor (fraction of the extent); None: none stated
        (:data:`FLATNESS_RELATIVE`, 1 %, when no tolerance is stated either).

    Returns
    -------
    floor : float
        [m]

    Examples
    --------
    >>> systematic_floor(1.08)            # default: 1 % of 1.08 m
    0.0108
    >>> systematic_floor(1.08, 1e-3)      # a stated 1 mm is the floor
    0.001
    >>> systematic_floor(0.6, 20e-3)      # ... also above 1 % of the chord
    0.02
    >>> round(systematic_floor(0.04, 1e-3, 0.01), 6)  # [accuracy]: 1 % of 40 mm
    0.0004
    """
    ext = max(float(extent), 0.0)
    if flatness_relative is None:
        if flatness_tolerance is None:
            return float(FLATNESS_RELATIVE * ext)
        return float(flatness_tolerance)
    tol = math.inf if flatness_tolerance is None else float(flatness_tolerance)
    return float(min(tol, float(flatness_relative) * ext))


def _check_floor_args(
    flatness_tolerance: float | None,
    flatness_relative: float | None,
    max_radius: float | None,
) -> float:
    if flatness_tolerance is not None and not (float(flatness_tolerance) >= 0.0):
        raise ValueError(
            "flatness_tolerance: expected a value >= 0 [m] or None, got "
            f"{flatness_tolerance!r}"
        )
    rel = 0.0 if flatness_relative is None else float(flatness_relative)
    if not (math.isfinite(rel) and rel >= 0.0):
        raise ValueError(
            "flatness_relative: expected a finite value >= 0, got "
            f"{flatness_relative!r}"
        )
    r_max = math.inf if max_radius is None else float(max_radius)
    if not r_max > 0.0:
        raise ValueError(
            f"max_radius: expected a value > 0 [m] or None, got {max_radius!r}"
        )
    return r_max


def sagitta(fit: SurfaceFit) -> tuple[float, float]:
    """Sagitta and chord [m] of a curved fit over its probed extent.

    How far the fitted surface departs from flat across its inliers:
    cylinder ``R (1 - cos(phi / 2))`` over the chord ``2 R sin(phi / 2)``
    with phi the probed angle about the axis (at most pi); sphere
    ``R (1 - cos a)`` over ``2 R sin a`` with a the cap's half-angle (at most
    pi / 2). For a shallow arc both are ``chord² / (8 R)``, the
    peak-to-valley of the best plane through the curved surface. A plane
    gives (0, nan).

    Examples
    --------
    A 400 mm drum probed over 44° (300 mm chord) departs 29 mm from flat:

    >>> from surfid.fit import fit_cylinder
    >>> import numpy as np
    >>> t = np.radians(np.linspace(-22, 22, 400))
    >>> z = np.tile(np.linspace(0, 0.1, 10), 40)
    >>> nrm = np.column_stack([np.zeros(400), np.sin(t), np.cos(t)])
    >>> pts = 0.4 * nrm + np.column_stack([z, np.zeros((400, 2))])
    >>> f = fit_cylinder(pts, nrm, distance_threshold=1e-3, angle_threshold=0.1, rng=0)
    >>> [round(v * 1e3) for v in sagitta(f)]  # 0.4 (1 - cos 22°), 0.8 sin 22°
    [29, 300]
    """
    model = fit.model
    if isinstance(model, Cylinder):
        half = 0.5 * min(float(fit.extent.get("angle", 0.0)), math.pi)
    elif isinstance(model, Sphere):
        half = min(float(fit.extent.get("half_angle", 0.0)), 0.5 * math.pi)
    else:
        return 0.0, math.nan
    r = float(model.radius)
    return r * (1.0 - math.cos(half)), 2.0 * r * math.sin(half)


def _axial_sagitta(
    sphere: SurfaceFit, cylinder: Cylinder, x: NDArray[np.float64]
) -> tuple[float, float]:
    """Sagitta and length [m] of a sphere along a cylinder's axis, over the
    sphere's inliers: the curvature the sphere has and the cylinder has not."""
    pts = x[np.asarray(sphere.inliers, bool)]
    if pts.shape[0] == 0:
        return 0.0, 0.0
    length = float(np.ptp((pts - cylinder.axis_point) @ cylinder.axis_direction))
    r = float(sphere.model.radius)
    half = 0.5 * min(length, 2.0 * r)
    return r - math.sqrt(max(r * r - half * half, 0.0)), length


def curvature_beyond_floor(
    sagitta_m: float, radius: float, radius_stderr: float, floor: float, z: float
) -> bool:
    """Whether a sagitta clearly exceeds the systematic floor.

    ``sagitta - floor > z * stderr(sagitta)``, with ``stderr(sagitta) =
    sagitta * stderr(R) / R`` (the sagitta over a fixed chord goes as 1/R).
    The floor bounds what the measuring system can do to a flat surface; the
    z standard errors keep the noise from pushing a surface bowed just up to
    the floor over it. With a zero floor it is the test
    ``R > z * stderr(R)``.

    Examples
    --------
    >>> curvature_beyond_floor(7.3e-3, 19.9, 0.1, 10.8e-3, 3.0)   # bowed plane
    False
    >>> curvature_beyond_floor(29e-3, 0.4, 1e-3, 1e-3, 5.0)       # a drum
    True
    """
    if not (math.isfinite(sagitta_m) and math.isfinite(radius) and radius > 0.0):
        return False
    se = sagitta_m * float(radius_stderr) / radius
    if not math.isfinite(se):
        return False
    return sagitta_m - floor > z * se



def _replacement_fits(
    cand: SurfaceFit,
    x: NDArray[np.float64],
    *,
    td: float,
    floor: float,
    sagitta_m: float,
    radius: float,
    radius_stderr: float,
    z: float,
) -> bool:
    """Whether a simpler kind's refit is consistent with the floor it claims.

    The curved fit was rejected because its departure from the simpler kind
    (``sagitta_m``) is within ``floor`` plus ``z`` standard errors. Its
    inliers lie within ``td`` of it, so a simpler surface that truly stands
    in for it has its inliers' distances within a band of about
    ``2 (td + floor + z stderr)`` (``stderr`` taken as 0 when not finite: an
    undetermined radius is no licence to flatten a sphere). A refit whose
    peak-to-valley exceeds :data:`FAR_BEYOND` times that band has not
    absorbed a systematic bow: it has cut a curved surface (e.g. half a
    noise-free cylinder as a "plane" 1 m from peak to valley against a 20 mm
    floor) and is refused.
    """
    inl = np.asarray(cand.inliers, bool)
    if not np.any(inl):
        return False
    d, _ = residuals(cand.model, x[inl], None)
    ptv = float(np.max(d) - np.min(d))
    se = sagitta_m * float(radius_stderr) / radius if radius > 0.0 else math.inf
    if not math.isfinite(se):
        se = 0.0
    return ptv <= FAR_BEYOND * 2.0 * (td + floor + z * se)
