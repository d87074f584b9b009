"""Stage 5, fit: surfaces from the contact points, their uncertainty and notes.

The library work is :func:`surfid.fit.extract_surfaces` and the probing
corrections of :mod:`surfid.fit.probing` (model reselection against the
systematic floor, patch merging, correlation and sensor-offset covariance)
and :mod:`surfid.fit.consistency`; this module chains them and adds the notes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from surfid.contact.points import ContactPoints
from surfid.errors import FitError
from surfid.pipeline.notes import Collector
from surfid.pipeline.options import FitOptions

__all__ = ["fit_notes", "fit_stage"]


def fit_stage(pts: ContactPoints, robot, *, kinds: Sequence[str], seed, opts: FitOptions,
              col: Collector) -> tuple[list, tuple[float, ...]]:
    """The fitted surfaces and their stderr inflation factors (correlation)."""
    from surfid.fit import extract_surfaces
    from surfid.fit.consistency import correlated_order
    from surfid.fit.probing import (
        add_offset_covariance,
        inflate_for_correlation,
        merge_patches,
        reselect_models,
    )
    from surfid.fit.select import with_flatness

    points, normals, weights = pts.points, pts.normals, pts.weights
    stops: list = []
    # contact points are a time series with correlated errors (in this order:
    # run by run, in time): the normals' consistency test uses their effective
    # sample size, as the covariance inflation below does
    with correlated_order():
        fits = extract_surfaces(points, normals, distance_threshold=opts.distance_threshold,
                                angle_threshold=opts.angle_threshold, kinds=list(kinds),
                                min_inliers=opts.min_inliers, max_surfaces=opts.max_surfaces,
                                rng=seed, weights=weights,
                                flatness_tolerance=opts.flatness_tolerance,
                                flatness_relative=opts.flatness_relative,
                                max_radius=opts.max_radius, notes=stops)
        for note in stops:
            col.add("warning" if note.reason == "refine_failed" else "info", "fit",
                    note.message, count=note.n_unassigned)
        limits = {"distance_threshold": opts.distance_threshold,
                  "angle_threshold": opts.angle_threshold}
        notes: list = []
        fits = reselect_models(list(fits), points, normals, weights, pts.time, pts.run,
                               kinds=kinds, min_inliers=opts.min_inliers,
                               flatness_tolerance=opts.flatness_tolerance,
                               flatness_relative=opts.flatness_relative,
                               max_radius=opts.max_radius, seed=seed, notes=notes,
                               offset=pts, robot=robot, **limits)
        fits = merge_patches(fits, points, normals, weights, notes=notes, **limits)
        for note in notes:
            col.add(note.kind, "fit", note.message, count=note.count)
    inflated = [inflate_for_correlation(f, points, normals, pts.time, pts.run, weights)
                for f in fits]
    fits = [f for f, _ in inflated]
    fits = [add_offset_covariance(f, pts, robot=robot, **limits) for f in fits]
    inflation = tuple(tau for _, tau in inflated)
    fits = [_recheck_normals(k, f, g, tau, points, normals, weights, opts, col)
            for k, (f, (g, tau)) in enumerate(zip(fits, inflated, strict=True))]
    fits = [with_flatness(f, points) for f in fits]  # over the final inliers
    return fits, inflation


def fit_notes(fits: Sequence, points: np.ndarray, *, kinds: Sequence[str], opts: FitOptions,
              col: Collector) -> int:
    """Notes on the fitted surfaces; returns the number of points no surface took."""
    from surfid.fit.probing import LINE_WIDTH, line_width

    assigned = np.zeros(points.shape[0], bool)
    for f in fits:
        assigned |= np.asarray(f.inliers, bool)
    n_left = int(np.count_nonzero(~assigned))
    if not fits:
        col.add("warning", "fit", f"no surface identified among {points.shape[0]} contact "
                f"points (kinds {', '.join(kinds)}, at least {opts.min_inliers} inliers within "
                f"{opts.distance_threshold * 1e3:g} mm and "
                f"{math.degrees(opts.angle_threshold):g}°)")
    elif n_left:
        col.add("info", "fit", f"{n_left} of {points.shape[0]} contact points belong to no "
                "identified surface (outliers, edges or too small patches)", count=n_left)
    for k, f in enumerate(fits):
        width = line_width(points[np.asarray(f.inliers, bool)])
        if f.kind == "plane" and width < LINE_WIDTH:
            col.add("warning", "fit", f"surface {k} (plane): its points lie along one line "
                    f"({width * 1e3:.1f} mm wide), so the curvature across the line is not "
                    "observed: a cylinder whose axis runs along the line (a post probed "
                    "along its axis) looks the same; probe across it to tell")
        if f.poorly_determined:
            col.add("warning", "fit", f"surface {k} ({f.kind}): the probed region fixes "
                    f"{', '.join(f.poorly_determined)} poorly (see stderr)")
        check = getattr(f, "normals_check", None)
        if check is not None and check.flagged:
            # the move in units of the stated stderr (after the inflation for
            # correlated residuals and the sensor offset) puts it in proportion
            moved = max((abs(v) / f.stderr[name] for name, v in check.shift.items()
                         if f.stderr.get(name, 0.0) > 0.0), default=0.0)
            col.add("warning", "fit",
                    f"surface {k} ({f.kind}): {check.describe()}; the largest move is "
                    f"{moved:.2g} of the stated stderr (friction left in the force normals, a "
                    "bending tool or a biased normal estimator; docs/fitting.md)",
                    count=f.n_inliers)
    return n_left


def _recheck_normals(k: int, fit, inflated, tau: float, points, normals, weights,
                     opts: FitOptions, col: Collector):
    """A fit whose normals failed the consistency test, tested again allowing for
    the sensor offset's modelled uncertainty (``fit.covariance - inflated.covariance``).

    The offset turns every force normal and moves the points together, which
    opens a gap between the points-only and the normals-only solutions that is
    no inconsistency (:func:`surfid.fit.consistency.recheck_with_systematic`).
    If the normals agree within it, the uncorrected fit is restored (its
    covariance inflated as the others' and the offset's added) and an info
    note says so; otherwise the corrected fit stays.
    """
    import dataclasses

    from surfid.fit import refine
    from surfid.fit.consistency import recheck_with_systematic

    check = getattr(fit, "normals_check", None)
    if check is None or not check.flagged:
        return fit
    cov_sys = np.asarray(fit.covariance) - np.asarray(inflated.covariance)
    if not np.all(np.isfinite(cov_sys)) or not np.any(cov_sys):
        return fit
    inl = np.flatnonzero(np.asarray(fit.inliers, bool))
    x, n, w = points[inl], normals[inl], weights[inl]
    try:
        plain = refine(x, n, fit.model, distance_threshold=opts.distance_threshold,
                       angle_threshold=opts.angle_threshold, weights=w, reclassify=False,
                       check_normals=False)
    except FitError:
        return fit
    again = recheck_with_systematic(plain.model, x, n, w, plain.sigma_d, plain.sigma_n,
                                    cov_sys, tau=check.tau, alpha=check.alpha)
    if again.flagged:
        return fit
    cov = np.asarray(plain.covariance) * tau + cov_sys
    stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
              for j, name in enumerate(plain.param_names)}
    col.add("info", "fit", f"surface {k} ({fit.kind}): the normals disagree with the points "
            f"at the noise level (χ² = {check.statistic:.1f} on {check.dof} dof) but agree "
            f"within the sensor offset's modelled uncertainty (χ² = {again.statistic:.1f}, "
            f"p = {again.p_value:.2g}): they are used at full weight", count=fit.n_inliers)
    return dataclasses.replace(plain, inliers=np.asarray(fit.inliers, bool),
                               n_inliers=fit.n_inliers, covariance=cov, stderr=stderr,
                               normals_check=again)
