"""Fitting contact points that come from a probing session.

Contact points are not the independent samples :mod:`surfid.fit`'s fitters
assume: neighbouring samples along the path share the filtered force noise and
the controller's slow errors, and all samples of a run share the sensor
offset's error, which no residual shows. This module corrects for both, on
the surfaces :func:`surfid.fit.extract_surfaces` found:

- :func:`inflate_for_correlation`: the covariance times the residuals'
  integrated autocorrelation time in time order (:func:`autocorrelation_time`);
- :func:`add_offset_covariance`: the sensor offset's uncertainty
  (:func:`surfid.wrench.offset_error.offset_terms`) propagated to the parameters
  by refitting perturbed points and normals;
- :func:`reselect_models`: the model selection again with the effective
  sample size, so slow structured errors of a flat board do not make it a
  cylinder of huge radius, and a curved surface does not swallow two planes;
- :func:`merge_patches`: one object probed in separate patches made one
  surface again.

:func:`surfid.pipeline.analyse_logs` runs them in that order; see
``docs/fit.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from surfid.errors import FitError
from surfid.fit.correlation import (
    autocorrelation_time,
)
from surfid.fit.offset import (
    BIAS_BLOCKS,
    add_offset_covariance,
    offset_covariance,
)
from surfid.fit.probing_records import (  # noqa: F401 - re-exported
    NoteSink,
    ProbingNote,
    Thresholds,
    _Limits,
    _Notes,
)

if TYPE_CHECKING:
    from surfid.contact.points import ContactPoints


def time_ordered_tau(fit, x, n, t, r) -> float:
    """Autocorrelation time of a fit's residuals over points x, n in time order."""
    from surfid.fit.local import residuals

    order = np.lexsort((t, r))
    d, _ = residuals(fit.model, x[order], n[order])
    dn = n[order] - fit.model.normal_at(x[order])
    fr = np.asarray(fit.frame)
    return float(max(autocorrelation_time(d), autocorrelation_time(dn @ fr[:3, 0]),
                     autocorrelation_time(dn @ fr[:3, 1])))


def threshold_cost(sd: float, sn: float, td: float, ta: float) -> float:
    """Chi-square of a point exactly at both inlier thresholds (the cap of :func:`robust_cost`)."""
    return (td / sd) ** 2 + (2.0 - 2.0 * math.cos(ta)) / sn**2


def robust_cost(model, x, n, w, sd: float, sn: float, td: float, ta: float,
                claim=None) -> float:
    """Hard-truncated chi-square of points and normals (no parameter penalty).

    The counterpart of :func:`surfid.fit.robust_bic`'s softly capped cost, with
    a hard cut so that a point can be claimed by one part of a split: points
    outside either threshold, or not in ``claim``, cost :func:`threshold_cost`.
    """
    from surfid.fit.local import residuals

    d, cos = residuals(model, x, n)
    inl = (np.abs(d) <= td) & (cos >= math.cos(ta))
    if claim is not None:
        inl &= claim
    chi = d * d / sd**2 + np.maximum(2.0 - 2.0 * cos, 0.0) / sn**2
    return float(np.sum(w * np.where(inl, chi, threshold_cost(sd, sn, td, ta))))


LINE_WIDTH = 5e-3
"""Width [m] (4 standard deviations across the main direction, in the surface)
below which a plane's points are one probing line, whose curvature across the
line is unobserved (:func:`line_width`)."""


def line_width(x: np.ndarray) -> float:
    """Spread [m] of points across their main direction within their best plane
    (4 times the middle singular value of the centred points / sqrt(n))."""
    x = np.asarray(x, float)
    if x.shape[0] < 3:
        return 0.0
    sv = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    return float(4.0 * sv[1] / math.sqrt(x.shape[0]))


FIT_PARAMS = {"plane": 3, "sphere": 4, "cylinder": 5}
"""Parameter count of each kind (as ``Primitive.n_params``)."""


CURVATURE_SIGMA = 5.0
"""A cylinder or sphere is kept over a plane only if its sagitta over the probed
chord exceeds the systematic floor (:func:`surfid.fit.select.systematic_floor`,
from the robot description's ``[accuracy]``) by more than this many standard
errors of the sagitta (:func:`surfid.fit.select.curvature_beyond_floor`; with a
zero floor: R > 5 stderr(R)), the stderr corrected for correlated residuals and
the sensor offset; a sphere over a cylinder likewise along the axis. Five, not
three: what the uncertainty model leaves out (controller lag, filter edges, the
offset's interpolation between knots) bows a probed board by a few tenths of a
millimetre, and at 3 standard errors a 100 mm raster on a flat board came out
as a cylinder of radius 4.7 m (3.3 standard errors). Real curvature is far
above it: the drum's 400 mm radius is known to about 1 mm, the post's 150 mm to
about 4 mm."""


def reselect_models(fits, points, normals, weights, point_time, point_run, *, kinds,
                    distance_threshold: float, angle_threshold: float, min_inliers: int,
                    flatness_tolerance: float | None = None,
                    flatness_relative: float | None = None, max_radius: float | None = None,
                    seed=0, notes: list | None = None, offset: ContactPoints | None = None,
                    robot=None):
    """Re-run the model selection of each surface with the effective sample size.

    The robust BIC of :func:`surfid.fit.select_model` charges ``ln n`` per
    parameter for n independent points. Contact points are correlated along
    the path (``tau`` neighbouring points carry about one point's worth of
    information, :func:`autocorrelation_time`), so slow structured errors of a
    flat board let a cylinder or sphere of huge radius win by many ``ln n``,
    and a curved surface can swallow two planes meeting at an edge. Here every
    requested kind is fitted to the surface's inliers, and (for a curved
    surface, when planes are requested) so is a split into planes
    (:func:`surfid.fit.extract_surfaces`); each is scored as
    ``chi2 / tau + k ln(n / tau)`` with common noise levels and the lowest
    wins; a curved winner must also curve clearly beyond the systematic floor
    (:data:`CURVATURE_SIGMA`, ``flatness_tolerance``, ``flatness_relative``,
    ``max_radius``), else the simpler kind is kept (a plane with its flatness
    and the curvature it rejected).

    Parameters
    ----------
    fits : sequence of SurfaceFit
        Their ``inliers`` masks over the m points.
    points, normals : ndarray, shape (m, 3)
        Contact points [m] and outward normals, base frame.
    weights, point_time : ndarray, shape (m,)
        Weights and sample times [s].
    point_run : ndarray of int, shape (m,)
        Run of each point.
    kinds : sequence of str
        Candidate kinds.
    distance_threshold, angle_threshold : float
        Inlier limits [m], [rad].
    min_inliers : int
        Smallest surface [points].
    flatness_tolerance, flatness_relative, max_radius : float or None
        The systematic floor [m], its fraction of the chord and the largest
        radius [m] (:func:`surfid.fit.select.systematic_floor`).
    seed : int, Generator or None
        Random source of the refits.
    notes : list, optional
        Receives a :class:`ProbingNote` per change.
    offset : surfid.contact.points.ContactPoints, optional
        The same points with their forces, sensor rotations and offset terms:
        the curvature test then allows for the sensor offset (needs ``robot``).
    robot : RobotModel, optional

    Returns
    -------
    list of SurfaceFit
    """
    import dataclasses

    opts = _Limits(distance_threshold, angle_threshold, min_inliers, flatness_tolerance,
                   flatness_relative, max_radius)
    col = _Notes(notes)
    extras = None if offset is None else (offset.force, offset.rotations, offset.use_force,
                                          offset.offset_terms, robot)

    from surfid.fit import extract_surfaces, fit_cylinder, fit_plane, fit_sphere

    fitters = {"plane": fit_plane, "cylinder": fit_cylinder, "sphere": fit_sphere}
    td, ta = opts.distance_threshold, opts.angle_threshold
    gen = np.random.default_rng(seed)
    out = []
    for i, f in enumerate(fits):
        idx = np.flatnonzero(np.asarray(f.inliers, bool))
        x, n, w = points[idx], normals[idx], weights[idx]
        t, r = point_time[idx], point_run[idx]
        # a kind with more parameters than f lost already with tau = 1 and loses
        # more clearly with tau > 1; only simpler kinds (and f's own) compete
        cands = [[f]]
        simpler = [k for k in dict.fromkeys(kinds) if FIT_PARAMS[k] < FIT_PARAMS[f.kind]]
        if not simpler:
            out.append(f)
            continue
        for kind in simpler:
            try:
                cands.append([fitters[kind](x, n, distance_threshold=td, angle_threshold=ta,
                                            rng=gen.spawn(1)[0], weights=w,
                                            min_inliers=min(opts.min_inliers, idx.size))])
            except FitError:
                continue
        if f.kind != "plane" and "plane" in kinds:
            try:
                parts = extract_surfaces(x, n, distance_threshold=td, angle_threshold=ta,
                                         kinds=["plane"], min_inliers=opts.min_inliers,
                                         max_surfaces=4, rng=gen.spawn(1)[0], weights=w)
            except FitError:
                parts = []
            if len(parts) >= 2:
                cands.append(parts)
        if len(cands) < 2:
            out.append(f)
            continue
        tau = time_ordered_tau(f, x, n, t, r)
        sd = min(c.sigma_d for group in cands for c in group)
        sn = min(c.sigma_n for group in cands for c in group)
        sw = float(np.sum(w))
        scores = []
        for group in cands:
            if len(group) == 1:
                chi2 = robust_cost(group[0].model, x, n, w, sd, sn, td, ta)
            else:  # each point costs what the part claiming it says; unclaimed: the cap
                owner = np.full(idx.size, -1)
                for k, part in enumerate(group):
                    owner[np.asarray(part.inliers, bool) & (owner < 0)] = k
                chi2 = sum(robust_cost(part.model, x, n, w * (owner == k), sd, sn, td, ta,
                                        claim=owner == k) for k, part in enumerate(group))
                chi2 += float(np.sum(w[owner < 0])) * threshold_cost(sd, sn, td, ta)
            k_params = sum(c.model.n_params for c in group)
            scores.append(chi2 / tau + k_params * math.log(max(sw / tau, 1.0)))
        order = np.argsort(scores)
        best = cands[int(order[0])]
        reason = None
        if len(best) == 1 and best[0].kind != "plane":
            best, reason = _floor_test(best[0], f, cands, idx, x, n, w, tau, extras, opts,
                                       kinds)
        if len(best) == 1 and best[0].kind == f.kind and reason is None:
            out.append(f)
            continue
        if reason is None and len(best) == 1 and best[0].kind == "plane":
            best = [_plane_rejecting(best[0], f, x, opts)]
        for part in best:
            full = np.zeros(points.shape[0], bool)
            full[idx[np.asarray(part.inliers, bool)]] = True
            out.append(dataclasses.replace(part, inliers=full, n_inliers=int(full.sum())))
        if reason is not None:
            col.add("info", "fit", f"surface {i}: {reason}", count=idx.size)
            continue
        what = (f"a {best[0].kind}" if len(best) == 1
                else f"{len(best)} planes (meeting at edges)")
        col.add("info", "fit", f"surface {i}: {what} explain(s) its {idx.size} points better "
                f"than the {f.kind} chosen first, once their correlation along the path is "
                f"accounted for (effective sample size n / {tau:.0f}); kept instead",
                count=idx.size)
    return out


def _plane_rejecting(plane, curved, x, opts):
    """A plane (inliers over x) with its flatness and the curved fit it replaced."""
    from surfid.fit.select import (
        sagitta,
        systematic_floor,
        with_flatness,
    )

    s_c, chord = sagitta(curved)
    rel = getattr(opts, "flatness_relative", None)
    floor = systematic_floor(chord, getattr(opts, "flatness_tolerance", None),
                             None if rel is None else float(rel))
    return with_flatness(plane, x, rejected_kind=curved.kind,
                         rejected_radius=float(curved.model.radius), rejected_sagitta=s_c,
                         floor=floor)


def _floor_test(best, f, cands, idx, x, n, w, tau, extras, opts, kinds):
    """The curvature test of :func:`reselect_models` for a curved winner ``best``.

    A sphere must curve along the cylinder candidate's axis, and a cylinder or
    sphere across its probed chord, by more than the systematic floor plus
    :data:`CURVATURE_SIGMA` standard errors of the sagitta
    (:func:`surfid.fit.select.curvature_beyond_floor`, with the radius' stderr
    corrected for the correlation and the sensor offset), with ``R <=
    max_radius``; otherwise the simpler kind, refitted on the same points with
    the thresholds widened by the curvature given up, is kept, unless its
    inliers span far more than that floor from peak to valley
    (:func:`surfid.fit.select._replacement_fits`: a cut through a curved
    surface, not a bow absorbed), when the curved winner stands. Returns the
    group and a sentence for the report (None when the winner stands or won
    on the score alone).
    """
    import dataclasses

    from surfid.fit.select import (
        _axial_sagitta,
        _plane_through,
        _refit_as,
        _replacement_fits,
        curvature_beyond_floor,
        sagitta,
        systematic_floor,
        with_flatness,
    )

    td, ta = opts.distance_threshold, opts.angle_threshold
    tol = getattr(opts, "flatness_tolerance", None)
    rel = getattr(opts, "flatness_relative", None)
    rel = None if rel is None else float(rel)
    r_max = getattr(opts, "max_radius", None)
    r_max = math.inf if r_max is None else float(r_max)

    def on_x(g):  # the fit with its inlier mask over x (f's own mask is over all points)
        m = np.asarray(g.inliers, bool)
        if m.size != x.shape[0]:
            m = m[idx]
        return dataclasses.replace(g, inliers=m, n_inliers=int(m.sum()))

    se_known: dict = {}  # fit (hashed by identity) -> stderr: each costs an offset fit

    def se_radius(g):
        if g not in se_known:
            se = float(g.stderr.get("radius", math.inf)) * math.sqrt(tau)
            if extras is not None:  # and the sensor-offset uncertainty
                se = math.hypot(se, offset_radius_stderr(g, idx, x, n, w, extras, opts))
            se_known[g] = se
        return se_known[g]

    def single(kind):
        return next((g[0] for g in cands if len(g) == 1 and g[0].kind == kind), None)

    b = on_x(best)
    group, reason = [best], None
    cyl = single("cylinder")
    if b.kind == "sphere" and cyl is not None:
        s_ax, length = _axial_sagitta(b, cyl.model, x)
        radius = float(b.model.radius)
        floor = systematic_floor(length, tol, rel)
        if not (radius <= r_max and curvature_beyond_floor(s_ax, radius, se_radius(b), floor,
                                                           CURVATURE_SIGMA)):
            if cyl is f:  # the cylinder chosen first stands (if it passes the test below)
                b, group = on_x(f), [f]
            else:
                half = math.asin(min(0.5 * length / radius, 1.0))
                cand = _refit_as(b, cyl.model, x, n, w, td=td, ta=ta, widen_d=s_ax,
                                 widen_a=half)
                if cand is not None and _replacement_fits(
                        cand, x, td=td, floor=floor, sagitta_m=s_ax, radius=radius,
                        radius_stderr=se_radius(b), z=CURVATURE_SIGMA):
                    reason = (f"the sphere (R {radius * 1e3:.1f} mm) curves along the axis "
                              f"by {s_ax * 1e3:.2f} mm over {length * 1e3:.0f} mm, not "
                              f"clearly more than the systematic floor {floor * 1e3:.2f} mm: "
                              "a cylinder")
                    b, group = cand, [cand]
    if b.kind != "plane" and "plane" in kinds:
        s_c, chord = sagitta(b)
        radius = float(b.model.radius)
        floor = systematic_floor(chord, tol, rel)
        se = se_radius(b)
        if not (radius <= r_max and curvature_beyond_floor(s_c, radius, se, floor,
                                                           CURVATURE_SIGMA)):
            plane = single("plane")
            start = plane.model if plane is not None else _plane_through(b, x, n)
            half = math.asin(min(0.5 * chord / radius, 1.0))
            cand = _refit_as(b, start, x, n, w, td=td, ta=ta, widen_d=s_c, widen_a=half)
            if cand is None and plane is not None:
                cand = on_x(plane)
            if cand is not None and not _replacement_fits(
                    cand, x, td=td, floor=floor, sagitta_m=s_c, radius=radius,
                    radius_stderr=se, z=CURVATURE_SIGMA):
                cand = None  # no bow within the floor: a cut through the curve
            if cand is not None:
                cand = with_flatness(cand, x, rejected_kind=b.kind, rejected_radius=radius,
                                      rejected_sagitta=s_c, floor=floor)
                flat = cand.flatness
                reason = (f"the {b.kind}'s curvature (R {radius * 1e3:.0f} mm ± "
                          f"{se * 1e3:.0f} mm, sagitta {s_c * 1e3:.2f} mm over "
                          f"{chord * 1e3:.0f} mm) does not clearly exceed the systematic "
                          f"floor {floor * 1e3:.2f} mm (+ {CURVATURE_SIGMA:g} standard "
                          f"errors): a plane, flat to {flat.peak_to_valley * 1e3:.2f} mm "
                          f"(peak to valley; RMS {flat.rms * 1e3:.2f} mm)")
                b, group = cand, [cand]
    return group, reason


def offset_radius_stderr(fit, idx, x, n, w, extras, opts: Thresholds) -> float:
    """Standard error of a curved fit's radius due to the sensor offset (0 if unknown)."""
    force_base, rot, use_force, terms, robot = extras
    if terms.shape[0] <= int(idx.max(initial=0)):
        return 0.0
    sub = np.asarray(fit.inliers, bool)
    if sub.size != x.shape[0]:  # the surface's own fit: a mask over all points
        sub = sub[idx]
    j = idx[sub]
    cov = offset_covariance(fit.model, fit.frame, fit.sigma_d, fit.sigma_n, x[sub], n[sub],
                           w[sub], force_base[j], rot[j], use_force[j], terms[j], robot, opts)
    if cov is None:
        return 0.0
    r = list(fit.param_names).index("radius")
    return float(math.sqrt(max(cov[r, r], 0.0)))


MERGE_FRACTION = 0.9
"""Fraction of a surface's inliers that must be inliers of an earlier surface of
the same kind for the two to be merged (the same object probed in patches)."""


def merge_patches(fits, points, normals, weights, *, distance_threshold: float,
                  angle_threshold: float, notes: list | None = None):
    """Merge later surfaces into earlier ones of the same kind that explain them.

    :func:`surfid.fit.extract_surfaces` keeps the largest spatially connected
    part of each model's inliers, so one object probed in separate patches
    (a contact lost and found again elsewhere) comes out as several surfaces
    with nearly the same parameters. A later surface is merged into an
    earlier one when at least :data:`MERGE_FRACTION` of its inliers pass the
    earlier model's inlier tests; the union is then refined.

    ``points``, ``normals`` (m, 3) [m] and ``weights`` (m,) are those the
    ``fits`` were fitted to; ``distance_threshold`` [m] and
    ``angle_threshold`` [rad] the inlier limits; ``notes`` receives a
    :class:`ProbingNote` per merge.
    """
    import dataclasses

    from surfid.fit import classify, refine

    opts = _Limits(distance_threshold, angle_threshold)
    col = _Notes(notes)

    out: list = []
    for f in fits:
        inl = np.asarray(f.inliers, bool)
        target = None
        for k, g in enumerate(out):
            if g.kind != f.kind:
                continue
            ok = classify(g.model, points[inl], normals[inl], opts.distance_threshold,
                          opts.angle_threshold)
            if ok.mean() >= MERGE_FRACTION:
                target = k
                break
        if target is None:
            out.append(f)
            continue
        g = out[target]
        union = np.asarray(g.inliers, bool) | inl
        idx = np.flatnonzero(union)
        try:
            merged = refine(points[idx], normals[idx], g.model,
                            distance_threshold=opts.distance_threshold,
                            angle_threshold=opts.angle_threshold, weights=weights[idx])
        except FitError as err:
            col.add("warning", "fit", f"a second {f.kind} matching surface {target} could not be "
                    f"merged into it ({err}); kept separately")
            out.append(f)
            continue
        full = np.zeros(points.shape[0], bool)
        full[idx[np.asarray(merged.inliers, bool)]] = True
        out[target] = dataclasses.replace(merged, inliers=full, n_inliers=int(full.sum()),
                                          flatness=g.flatness)
        col.add("info", "fit", f"{f.n_inliers} points of a second {f.kind} patch merged into "
                f"surface {target}: the same {f.kind} probed in separate patches",
                count=f.n_inliers)
    return out


def inflate_for_correlation(fit, points, normals, point_time, point_run, weights=None):
    """Widen a fit's covariance for the autocorrelation of its residuals along the path.

    The fitter treats points as independent; contact points of a filtered,
    controlled contact are not (neighbouring samples share the filtered
    noise and the controller's slow errors). The residuals, in time order
    within each run, give an integrated autocorrelation time for the
    distances, ``tau_d``, and for the normals (the larger of the two
    tangential components), ``tau_n``: n correlated residuals carry the
    information of n / tau independent ones. Each residual type's
    information is inflated by its own time, in the sandwich

        C = A⁻¹ (tau_d A_d + tau_n A_n) A⁻¹,   A = A_d + A_n

    (``A_d``, ``A_n`` the Gauss-Newton information of the distances and of
    the normals at the fit's noise levels, ``A⁻¹`` the fit's covariance).
    With equal times this is ``tau`` times the covariance. One time for
    both (the larger), as before, widens what one residual type fixes by the
    other's correlation; on the small caps of ``benchmarks/bench_smallcap.py``
    (distances' tau about 25, normals' 25-150) the difference is small (the
    standard errors changed by 0-2 %).

    ``weights`` are the fit's weights (default 1). Returns the widened fit and
    the largest factor by which a parameter's variance grew (recorded in the
    report as ``stderr_inflation``).
    """
    import dataclasses

    from surfid.fit.local import normal_equations, residuals

    inl = np.asarray(fit.inliers, bool)
    order = np.lexsort((point_time[inl], point_run[inl]))
    x, n = points[inl][order], normals[inl][order]
    d, _ = residuals(fit.model, x, n)
    model_n = fit.model.normal_at(x)
    dn = n - model_n
    fr = np.asarray(fit.frame)
    tau_d = autocorrelation_time(d)
    tau_n = max(autocorrelation_time(dn @ fr[:3, 0]), autocorrelation_time(dn @ fr[:3, 1]))
    cov0 = np.asarray(fit.covariance)
    cov = cov0 * max(tau_d, tau_n)
    if np.all(np.isfinite(cov0)) and fit.sigma_d > 0 and fit.sigma_n > 0:
        wts = (np.ones(x.shape[0]) if weights is None
               else np.asarray(weights, float)[inl][order])
        eq = normal_equations(fit.model, fr, x, None, wts)
        mid = tau_d * eq.h_d / fit.sigma_d**2 + tau_n * eq.h_n / fit.sigma_n**2
        sand = cov0 @ mid @ cov0
        sand = 0.5 * (sand + sand.T)
        if np.all(np.isfinite(sand)) and np.all(np.diag(sand) > 0):
            cov = sand
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.diag(cov0) > 0, np.diag(cov) / np.diag(cov0), np.nan)
    factor = float(np.nanmax(ratio)) if np.any(np.isfinite(ratio)) else float(max(tau_d, tau_n))
    stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
              for j, name in enumerate(fit.param_names)}
    return dataclasses.replace(fit, covariance=cov, stderr=stderr), factor


__all__ = [
    "BIAS_BLOCKS",
    "CURVATURE_SIGMA",
    "FIT_PARAMS",
    "LINE_WIDTH",
    "MERGE_FRACTION",
    "NoteSink",
    "Thresholds",
    "add_offset_covariance",
    "autocorrelation_time",
    "inflate_for_correlation",
    "line_width",
    "merge_patches",
    "offset_covariance",
    "offset_radius_stderr",
    "reselect_models",
    "robust_cost",
    "threshold_cost",
    "time_ordered_tau",
]
