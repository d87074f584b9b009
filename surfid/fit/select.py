"""Fit, choose between kinds, and extract several surfaces from one point set.

- :func:`fit_plane`, :func:`fit_cylinder`, :func:`fit_sphere`: RANSAC with
  normals followed by :func:`~surfid.fit.refine.refine`.
- :func:`fit_surface`: fits each requested kind and keeps the one with the
  lowest robust BIC computed with common noise levels (so a flat board is a
  plane, not a cylinder of huge radius), provided a curved winner's departure
  from the simpler kind (its sagitta over the probed extent) clearly exceeds
  the systematic floor (:func:`systematic_floor`): a bowed real plane is a
  plane "flat to X mm", with its :class:`~surfid.fit.result.Flatness`.
- :func:`extract_surfaces`: sequential extraction; each accepted surface is
  the largest spatially connected part of the winner's inliers (connected
  components of a :class:`scipy.spatial.cKDTree` radius graph), refitted, then
  removed. Every early stop is described by an :class:`ExtractionNote`.

Random streams: an int or Generator ``rng`` is split with
``Generator.spawn`` into one child per kind in :data:`surfid.fit.primitives.KINDS`,
so a kind's result does not depend on which other kinds are requested.

The code lives in :mod:`surfid.fit.floor` (the systematic floor),
:mod:`surfid.fit.surface` (fitting and choosing on one point set) and
:mod:`surfid.fit.extract` (sequential extraction); this module gathers them
under their historical names.
"""

from __future__ import annotations

from .extract import ExtractionNote, extract_surfaces
from .floor import FAR_BEYOND as FAR_BEYOND
from .floor import (
    FLATNESS_RELATIVE,
    SAGITTA_SIGMA,
    curvature_beyond_floor,
    sagitta,
    systematic_floor,
)
from .floor import _axial_sagitta as _axial_sagitta
from .floor import _replacement_fits as _replacement_fits
from .surface import _plane_through as _plane_through
from .surface import _refit_as as _refit_as
from .surface import (
    fit_cylinder,
    fit_plane,
    fit_sphere,
    fit_surface,
    select_model,
    with_flatness,
)

__all__ = [
    "FLATNESS_RELATIVE",
    "SAGITTA_SIGMA",
    "ExtractionNote",
    "curvature_beyond_floor",
    "extract_surfaces",
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "fit_surface",
    "sagitta",
    "select_model",
    "systematic_floor",
    "with_flatness",
]
