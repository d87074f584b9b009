"""Surface identification from probed points and normals.

RANSAC with normals (:func:`ransac`), geometric refinement with uncertainty
(:func:`refine`), model selection (:func:`fit_surface`), sequential extraction
of several surfaces (:func:`extract_surfaces`) and the Cramér-Rao bound
(:func:`crlb`). The primitives live in :mod:`surfid.fit.primitives`. Everything is SI
(m, rad); see ``docs/fitting.md``.
"""

from .crlb import CramerRaoBound, crlb, perturb_normals
from .local import (
    PARAM_GROUPS,
    PARAM_NAMES,
    grouped_stderr,
    local_parameters,
    model_from_local,
)
from .ransac import RansacResult, ransac
from .refine import refine
from .result import Flatness, SurfaceFit, classify, parameter_penalty, robust_bic
from .select import (
    ExtractionNote,
    extract_surfaces,
    fit_cylinder,
    fit_plane,
    fit_sphere,
    fit_surface,
    select_model,
    systematic_floor,
)

__all__ = [
    "PARAM_GROUPS",
    "PARAM_NAMES",
    "CramerRaoBound",
    "ExtractionNote",
    "Flatness",
    "RansacResult",
    "SurfaceFit",
    "classify",
    "crlb",
    "extract_surfaces",
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "fit_surface",
    "grouped_stderr",
    "local_parameters",
    "model_from_local",
    "parameter_penalty",
    "perturb_normals",
    "ransac",
    "refine",
    "robust_bic",
    "select_model",
    "systematic_floor",
]
