"""Settings of the fit pipeline: :class:`FitOptions`, the step names and output files."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["OUTPUT_FILES", "STEPS", "FitOptions", "Progress"]

STEPS = ("read", "wrench", "filter", "segment", "geometry", "fit", "outputs")
"""Step names, in order, as passed to the ``progress`` callback."""

OUTPUT_FILES = (
    "report.json", "report.html", "surfaces.glb", "surfaces.ply", "surfaces.stl",
    "contacts.ply", "contacts_mesh.ply", "scene.mcap", "cell.toml", "cell.mod", "cell_tf.yaml",
)
"""Files :func:`run_fit` may write (``contacts_mesh.ply`` only for dense areas;
the surface meshes only if a surface was found)."""

Progress = Callable[[str, int, int], None]
"""``progress(step, index, n_steps)``, called when a step starts."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FitOptions:
    """Settings of :func:`run_fit` (all SI; defaults in ``docs/fit.md``).

    Attributes
    ----------
    cutoff_hz : float or None
        Wrench low-pass cut-off [Hz]; None: :data:`surfid.wrench.filtering.DEFAULT_CUTOFF_HZ`.
    remove_bias : bool
        Estimate and remove the sensor-bias drift in free air.
    estimator : {"auto", "tool", "force"}
        Normal estimator (:func:`surfid.contact.contact_geometry`).
    remove_friction : bool
        Remove the force component along the sliding direction before taking
        the force direction as the normal (switch off only to see the effect
        of friction left in the normals: the fit's consistency test of
        normals against points, ``docs/fitting.md``, then reports it).
    distance_threshold : float
        Inlier limit on the orthogonal distance [m].
    angle_threshold : float
        Inlier limit on the normal angle [rad].
    min_inliers : int
        Smallest surface accepted [points].
    max_surfaces : int
        Most surfaces extracted.
    max_points : int
        Contact points given to the fitter; more are thinned evenly (the
        report says so).
    enter_force, exit_force : float or None
        Contact hysteresis thresholds [N]; None: the segmentation defaults.
    flatness_tolerance : float or None
        Systematic floor of the model selection [m]: a cylinder or sphere is
        identified only when its sagitta over the probed chord clearly exceeds
        it. Stated without ``flatness_relative`` it is the floor whatever the
        chord; with it, ``min(flatness_tolerance, flatness_relative *
        chord)``. None: the robot description's ``accuracy`` (see
        :meth:`with_floor_from`).
    flatness_relative : float or None
        Relative floor (fraction of the chord); None: the robot description's
        ``accuracy.flatness_relative`` when ``flatness_tolerance`` is None
        too, else none.
    max_radius : float or None
        Largest radius [m] identified as a cylinder or sphere; None: the
        robot description's ``accuracy.max_radius_mm`` (default: no limit).
    write_mesh, write_html, write_mcap, write_cell : bool
        Which optional outputs to write.
    """

    cutoff_hz: float | None = None
    remove_bias: bool = True
    estimator: str = "auto"
    remove_friction: bool = True
    distance_threshold: float = 4e-3
    angle_threshold: float = math.radians(25.0)
    min_inliers: int = 50
    max_surfaces: int = 10
    max_points: int = 20000
    enter_force: float | None = None
    exit_force: float | None = None
    flatness_tolerance: float | None = None
    flatness_relative: float | None = None
    max_radius: float | None = None
    write_mesh: bool = True
    write_html: bool = True
    write_mcap: bool = True
    write_cell: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (SI)."""
        return {
            "cutoff_hz": self.cutoff_hz,
            "remove_bias": self.remove_bias,
            "estimator": self.estimator,
            "remove_friction": self.remove_friction,
            "distance_threshold_m": self.distance_threshold,
            "angle_threshold_rad": self.angle_threshold,
            "min_inliers": self.min_inliers,
            "max_surfaces": self.max_surfaces,
            "max_points": self.max_points,
            "enter_force_N": self.enter_force,
            "exit_force_N": self.exit_force,
            "flatness_tolerance_m": self.flatness_tolerance,
            "flatness_relative": self.flatness_relative,
            "max_radius_m": (self.max_radius if self.max_radius is None
                             or math.isfinite(self.max_radius) else None),
        }

    def with_floor_from(self, robot) -> FitOptions:
        """These options with the systematic floor's unset values taken from the
        robot description's ``accuracy`` table.

        With neither ``flatness_tolerance`` nor ``flatness_relative`` set, both
        come from ``accuracy`` (floor ``min(flatness_mm, flatness_relative *
        chord)``: a kinematic bow grows with the extent and is capped by the
        absolute accuracy). A ``flatness_tolerance`` set by the caller is the
        floor in absolute terms: the robot's relative term is not added to it
        (only a ``flatness_relative`` also set by the caller is). A
        ``flatness_relative`` set alone is combined with the robot's
        ``flatness_mm``.
        """
        import dataclasses

        acc = robot.accuracy
        explicit_tol = self.flatness_tolerance is not None
        if self.flatness_relative is not None:
            rel = float(self.flatness_relative)
        elif explicit_tol:
            rel = None  # the caller's tolerance is the floor
        else:
            rel = acc.flatness_relative
        return dataclasses.replace(
            self,
            flatness_tolerance=(float(self.flatness_tolerance) if explicit_tol
                                else acc.flatness),
            flatness_relative=rel,
            max_radius=acc.max_radius if self.max_radius is None else float(self.max_radius),
        )
