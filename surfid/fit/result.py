"""Result of a surface fit: :class:`SurfaceFit` and, for planes, its :class:`Flatness`.

The covariance and coverage diagnostics of the local parameters
(:func:`uncertainty`, in :mod:`surfid.fit.uncertainty`), the robust BIC
(:func:`robust_bic`, :func:`parameter_penalty`, in :mod:`surfid.fit.bic`) and
the input checks shared by the fitters (:mod:`surfid.fit.checks`) are
importable from here too. Conventions are in ``docs/fitting.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_points
from ..units import DEG, MM
from .bic import _bic_from_residuals as _bic_from_residuals
from .bic import _data_extent as _data_extent
from .bic import _robust_bic as _robust_bic
from .bic import parameter_penalty, robust_bic
from .checks import _classify as _classify
from .checks import check_inputs, check_thresholds, classify
from .local import grouped_stderr
from .primitives import Plane, Primitive
from .uncertainty import ENTANGLEMENT_LIMIT, NORMALS_ONLY_LIMIT, uncertainty
from .uncertainty import _extent as _extent
from .uncertainty import _inverse as _inverse

__all__ = [
    "ENTANGLEMENT_LIMIT",
    "NORMALS_ONLY_LIMIT",
    "Flatness",
    "SurfaceFit",
    "check_inputs",
    "check_thresholds",
    "classify",
    "flatness_of",
    "model_params",
    "parameter_penalty",
    "robust_bic",
    "uncertainty",
]


@dataclass(frozen=True, slots=True, kw_only=True)
class Flatness:
    """How flat a fitted plane's points are, and the curvature that was rejected.

    Attributes
    ----------
    peak_to_valley : float
        Largest minus smallest orthogonal residual of the inliers from the
        fitted plane [m] (noise included).
    rms : float
        RMS of those residuals [m].
    rejected_kind : {"cylinder", "sphere"} or None
        The best curved alternative fitted to the same points (None if no
        curved kind was fitted).
    rejected_radius : float
        Its radius [m] (nan if none).
    rejected_sagitta : float
        Its sagitta over the probed extent [m] (nan if none): how far the
        curved surface departs from flat across the points
        (``docs/fitting.md``, "Systematic floor").
    floor : float
        The systematic floor the sagitta was weighed against [m] (nan if none).
    """

    peak_to_valley: float
    rms: float
    rejected_kind: str | None = None
    rejected_radius: float = math.nan
    rejected_sagitta: float = math.nan
    floor: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (SI; nan as None)."""

        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "peak_to_valley_m": num(self.peak_to_valley),
            "rms_m": num(self.rms),
            "rejected_kind": self.rejected_kind,
            "rejected_radius_m": num(self.rejected_radius),
            "rejected_sagitta_m": num(self.rejected_sagitta),
            "floor_m": num(self.floor),
        }


def flatness_of(
    model: Plane,
    points: ArrayLike,
    *,
    rejected_kind: str | None = None,
    rejected_radius: float = math.nan,
    rejected_sagitta: float = math.nan,
    floor: float = math.nan,
) -> Flatness:
    """Peak-to-valley and RMS of the orthogonal residuals of points from a plane.

    Parameters
    ----------
    model : Plane
    points : array-like, shape (n, 3)
        The plane's inliers [m].
    rejected_kind, rejected_radius, rejected_sagitta, floor : optional
        The curved alternative that was rejected (see :class:`Flatness`).

    Returns
    -------
    Flatness

    Examples
    --------
    >>> f = flatness_of(Plane(normal=[0, 0, 1], offset=0.0),
    ...                 [[0, 0, -1e-3], [1, 0, 2e-3], [0, 1, 0.0]])
    >>> round(f.peak_to_valley * 1e3, 6), round(f.rms * 1e3, 4)
    (3.0, 1.291)
    """
    x = as_points(points, "points").reshape(-1, 3)
    if x.shape[0] == 0:
        return Flatness(peak_to_valley=math.nan, rms=math.nan)
    d = x @ model.normal - model.offset
    return Flatness(
        peak_to_valley=float(np.max(d) - np.min(d)),
        rms=float(np.sqrt(np.mean(d * d))),
        rejected_kind=rejected_kind,
        rejected_radius=float(rejected_radius),
        rejected_sagitta=float(rejected_sagitta),
        floor=float(floor),
    )


def model_params(model: Primitive) -> dict[str, Any]:
    """``SurfaceFit.params`` of ``model``: its ``to_dict()`` without the kind, lists as tuples."""
    return {key: (tuple(v) if isinstance(v, list) else v)
            for key, v in model.to_dict().items() if key != "kind"}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class SurfaceFit:
    """A refined surface with its uncertainty.

    Attributes
    ----------
    model : Plane, Cylinder or Sphere
        The refined primitive (SI).
    inliers : ndarray of bool, shape (n,)
        Points used in the fit (both thresholds passed).
    n_inliers : int
    rms_m : float
        RMS orthogonal distance of the inliers [m].
    normal_rms_rad : float
        RMS angle between measured and model normals of the inliers [rad].
    sigma_d, sigma_n : float
        Noise levels used as weights: distance [m] and normal per axis [rad]
        (estimated from the residuals unless given).
    params : mapping
        Physical parameters of ``model`` (``model.to_dict()`` without kind).
    param_names : tuple of str
        Names of the local parameters (``surfid.fit.PARAM_NAMES[kind]``).
    frame : ndarray, shape (4, 4)
        Frame of the local parameters: ``model.frame(points[inliers])``.
    covariance : ndarray, shape (k, k)
        Covariance of the local parameters [rad², m²] (inf if undetermined).
    stderr : mapping of str to float
        Standard errors of the local parameters [rad or m].
    poorly_determined : tuple of str
        Local parameters the probed region fixes poorly: entangled with others
        (marginal/conditional standard error > ``ENTANGLEMENT_LIMIT``) or known
        mainly through the normals (doubling sigma_n would grow its standard
        error by more than ``NORMALS_ONLY_LIMIT``).
    extent : mapping of str to float
        Probed extent: plane ``size_x``, ``size_y`` [m]; cylinder ``angle``
        [rad], ``length`` [m]; sphere ``half_angle`` [rad] about the cap axis.
    bic : float
        Robust Bayesian information criterion (:func:`robust_bic`) over the
        points given to the fit; lower is better.
    n_iterations : int
        Levenberg-Marquardt iterations done.
    flatness : Flatness or None
        Planes chosen by :func:`surfid.fit.fit_surface` (and
        :func:`surfid.fit.fit_plane`): peak-to-valley and RMS of the inliers'
        residuals and the curvature rejected; None for other kinds or fits
        made by :func:`surfid.fit.refine` alone.
    normals_check : NormalsCheck or None
        The consistency test of the normals against the points
        (:mod:`surfid.fit.consistency`); when ``normals_check.flagged`` the
        normals were down-weighted in the directions both fix (by
        ``normals_check.sigma_n_factor``; ``sigma_n`` stays the estimated
        noise) and the covariance widened.
        None if not tested.
    """

    model: Primitive
    inliers: NDArray[np.bool_]
    n_inliers: int
    rms_m: float
    normal_rms_rad: float
    sigma_d: float
    sigma_n: float
    params: Mapping[str, Any]
    param_names: tuple[str, ...]
    frame: NDArray[np.float64]
    covariance: NDArray[np.float64]
    stderr: Mapping[str, float]
    poorly_determined: tuple[str, ...]
    extent: Mapping[str, float]
    bic: float
    n_iterations: int = field(default=0)
    flatness: Flatness | None = None
    normals_check: Any = None

    def __post_init__(self) -> None:
        inl = np.array(self.inliers, dtype=bool)
        k = len(self.param_names)
        frame = np.array(self.frame, dtype=np.float64)
        cov = np.array(self.covariance, dtype=np.float64)
        if inl.ndim != 1:
            raise ValueError(f"inliers: expected shape (n,), got {inl.shape}")
        if frame.shape != (4, 4):
            raise ValueError(f"frame: expected shape (4, 4), got {frame.shape}")
        if cov.shape != (k, k):
            raise ValueError(f"covariance: expected shape ({k}, {k}), got {cov.shape}")
        if int(np.count_nonzero(inl)) != int(self.n_inliers):
            raise ValueError(
                f"n_inliers: {self.n_inliers} does not match the mask ({np.count_nonzero(inl)})"
            )
        for arr in (inl, frame, cov):
            arr.setflags(write=False)
        object.__setattr__(self, "inliers", inl)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "covariance", cov)
        for name in ("params", "stderr", "extent"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    @property
    def kind(self) -> str:
        """``"plane"``, ``"cylinder"`` or ``"sphere"``."""
        return self.model.kind

    def stderr_mm_deg(self) -> dict[str, float]:
        """Standard errors for display: keys suffixed ``_deg`` or ``_mm``."""
        out = {}
        for name, value in self.stderr.items():
            if name.startswith("tilt"):
                out[name + "_deg"] = value / DEG
            else:
                out[name + "_mm"] = value / MM
        return out

    def grouped_stderr(self) -> dict[str, float]:
        """Group standard errors (axis angle, axis position, ...), see
        :func:`surfid.fit.grouped_stderr`."""
        return grouped_stderr(self.kind, self.covariance)
