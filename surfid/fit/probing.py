"""Fitting contact points that come from a probing session.

Contact points are not the independent samples :mod:`surfid.fit`'s fitters
assume: neighbouring samples along the path share the filtered force noise and
the controller's slow errors, and all samples of a run share the sensor
offset's error, which no residual shows. This module corrects for both, on
the surfaces :func:`surfid.fit.extract_surfaces` found:

- :func:`inflate_for_correlation`: the covariance times the residuals'
  integrated autocorrelation time in time order (:func:`autocorrelation_time`);
- :func:`add_offset_covariance`: the sensor offset's uncertainty
  (:func:`surfid.wrench.bias.offset_terms`) propagated to the parameters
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

import hashlib
import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from surfid.errors import FitError
from surfid.wrench.bias import BIAS_DRIFT_RATE

if TYPE_CHECKING:
    from surfid.contact.points import ContactPoints


class Thresholds(Protocol):
    """The fit settings the helpers below read (inlier tests [m], [rad], the
    smallest surface and the systematic floor)."""

    distance_threshold: float
    angle_threshold: float
    min_inliers: int


class NoteSink(Protocol):
    """Where the helpers below put their notes (``add(kind, step, message, count=...)``)."""

    def add(self, kind: str, step: str, message: str, *, count: int = 1) -> None: ...


@dataclass(frozen=True, slots=True)
class ProbingNote:
    """A note of :func:`reselect_models` or :func:`merge_patches` for the report.

    Attributes
    ----------
    kind : {"info", "warning"}
    message : str
    count : int
        Points concerned.
    """

    kind: str
    message: str
    count: int = 1


@dataclass(frozen=True, slots=True)
class _Limits:
    """The keyword arguments of the public functions, as the helpers read them."""

    distance_threshold: float
    angle_threshold: float
    min_inliers: int = 0
    flatness_tolerance: float | None = None
    flatness_relative: float | None = None
    max_radius: float | None = None


class _Notes:
    """Collects ``add(kind, step, message, count=...)`` calls as ProbingNotes."""

    __slots__ = ("out",)

    def __init__(self, out: list | None) -> None:
        self.out = out

    def add(self, kind: str, step: str, message: str, *, count: int = 1) -> None:
        if self.out is not None:
            self.out.append(ProbingNote(kind=kind, message=message, count=int(count)))


BIAS_BLOCKS = 6
"""Blocks of the random-walk drift in :func:`offset_covariance` (by age quantiles)."""


def offset_covariance(model, frame, sigma_d, sigma_n, x, n, w, f, rot, use_force, terms,
                     robot, opts: Thresholds) -> np.ndarray | None:
    """Covariance of a model's local parameters due to the sensor-offset uncertainty.

    The offset error of a sample is the knot error (common to all samples)
    plus the drift since the knot, a random walk in the age of the estimate:
    modelled as independent increments over :data:`BIAS_BLOCKS` age blocks,
    each shared by all samples older than the block's start. Along z_S it
    changes the spring compression (1 N is 2.9 mm along the tool axis: plane
    offset, radius); across it turns every force-direction normal by
    ``b / |F|``, and a drift between two raster lines turns them differently,
    which reads as curvature. The sensitivity of the local parameters to each
    (axis, block) perturbation comes from refitting perturbed points and
    normals (finite differences). None if it cannot be computed.
    """
    from surfid.fit import refine
    from surfid.fit.local import local_parameters

    if x.shape[0] < 10:
        return None
    if terms.shape[1] > 5:  # offset_factors: estimated with the surface
        joint = joint_offset_fit(model, frame, sigma_d, sigma_n, x, n, w, f, rot, use_force,
                                 terms, robot)
        return None if joint is None else joint[1]
    k = robot.tool.spring_constant
    tip = robot.tool.tip_radius
    q = float(np.average(terms[:, 4], weights=w)) if terms.shape[1] > 4 else BIAS_DRIFT_RATE**2
    frame = np.asarray(frame)

    def solve(xx, nn):
        g = refine(xx, nn, model, distance_threshold=opts.distance_threshold * 10,
                   angle_threshold=min(opts.angle_threshold * 3, math.radians(80)),
                   sigma_d=sigma_d, sigma_n=sigma_n, weights=w, reclassify=False)
        return local_parameters(g.model, frame)

    try:
        base = solve(x, n)
    except FitError:
        return None
    fnorm = np.maximum(np.linalg.norm(f, axis=1), 1e-6)
    age = terms[:, 3]
    sig_knot = np.sqrt(np.average(terms[:, :3] ** 2, axis=0, weights=w))
    edges = np.unique(np.concatenate([[0.0], np.quantile(age, np.linspace(0, 1, BIAS_BLOCKS + 1))]))
    # (selection of samples, variance) of each perturbation
    parts = [(np.ones(x.shape[0], bool), sig_knot)]
    for lo, hi in itertools.pairwise(edges):
        if hi > lo:
            parts.append((age > lo, np.full(3, q * (hi - lo)) ** 0.5))
    delta = 0.05  # [N]
    cov = np.zeros((base.size, base.size))
    for sel, sig in parts:
        for c in range(3):
            if sig[c] <= 0 or not sel.any():
                continue
            e = rot[:, :, c] * delta * sel[:, None]  # offset on axis c of S, base axes
            dn = (e - np.einsum("ij,ij->i", e, n)[:, None] * n) / fnorm[:, None]
            dn[~use_force] = 0.0
            # an offset +delta on Fz_S lowers the normal force -Fz by delta: less
            # compression, the ball centre further along +z_S (into the surface)
            # (the offset's component along z_S is delta on axis c = z only)
            push = rot[:, :, 2] if c == 2 else np.zeros_like(rot[:, :, 2])
            dp = (delta * sel / k)[:, None] * push - tip * dn
            try:
                th = solve(x + dp, n + dn)
            except FitError:
                continue
            jac = (th - base) / delta
            cov += sig[c] ** 2 * np.outer(jac, jac)
    return cov


OFFSET_Z_QUANTILE = 0.999
"""Quantile of chi-square (degrees of freedom: the offset factors) beyond which
the offset error the contacts ask for, ``|z|²``, is implausible under the
free-air knots' posterior: :func:`joint_offset_fit` then does not estimate it."""


def _chi2_quantile(p: float, dof: int) -> float:
    from scipy.stats import chi2

    return float(chi2.ppf(p, dof))


OFFSET_GN_STEPS = 3
"""Gauss-Newton steps of :func:`joint_offset_fit` (from the fit and zero offset error)."""


def _offset_perturbation(e_s, x, n, f, rot, use_force, robot):
    """Points and normals after an offset error e_s (m, 3) [N] in S per sample."""
    k = robot.tool.spring_constant
    tip = robot.tool.tip_radius
    fnorm = np.maximum(np.linalg.norm(f, axis=1), 1e-6)
    e = np.einsum("nij,nj->ni", rot, e_s)
    dn = (e - np.einsum("ij,ij->i", e, n)[:, None] * n) / fnorm[:, None]
    dn[~use_force] = 0.0
    dp = rot[:, :, 2] * (e_s[:, 2] / k)[:, None] - tip * dn
    nn = n + dn
    return x + dp, nn / np.linalg.norm(nn, axis=1)[:, None]


def _tau_by_type(model, frame, x, n, t, r):
    d, _ = __import__("surfid.fit.local", fromlist=["residuals"]).residuals(model, x, n)
    order = np.lexsort((t, r))
    dn = (n - model.normal_at(x))[order]
    fr = np.asarray(frame)
    return (autocorrelation_time(d[order]),
            max(autocorrelation_time(dn @ fr[:3, 0]), autocorrelation_time(dn @ fr[:3, 1])))


_JOINT_CACHE: dict[bytes, Any] = {}
_JOINT_CACHE_SIZE = 8


def _joint_key(model, frame, sigma_d, sigma_n, arrays, robot, steps) -> bytes:
    """Digest of a :func:`joint_offset_fit` call's inputs (equal inputs, equal digest)."""
    h = hashlib.blake2b(digest_size=20)
    h.update(repr((model.kind, float(sigma_d), float(sigma_n), int(steps),
                   float(robot.tool.spring_constant), float(robot.tool.tip_radius))).encode())
    from surfid.fit.local import local_parameters

    for a in (local_parameters(model, frame), frame, *arrays):
        a = np.ascontiguousarray(a)
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.digest()


def joint_offset_fit(model, frame, sigma_d, sigma_n, x, n, w, f, rot, use_force, terms, robot,
                     steps: int = OFFSET_GN_STEPS):
    """The surface and the sensor offset's remaining error, estimated together.

    A call with the same inputs as one of the last few returns that call's
    result (the floor test and the offset covariance ask for the same fit).

    ``terms`` are :func:`surfid.wrench.bias.offset_factors` rows: the
    error of the offset removed at sample i is ``F_i z`` per force axis of
    S, ``z ~ N(0, I)`` per run (the free-air knots' posterior). The error
    moves a contact point along the spring (``e_z / k``) and turns a
    force-direction normal by the part of ``R e`` across it over ``|F|``;
    in contact the surface ties points and normals together, so the
    contacts themselves tell part of ``z`` (on a small cap the points fix the
    cap's apex laterally far better than the knots fix the lateral offset,
    which the normals then see as a common tilt). Least squares over the
    local parameters and ``z`` with the prior ``|z|²``: the distance and
    normal residuals at the fit's noise levels, each widened by its
    integrated autocorrelation time in time order (as
    :func:`inflate_for_correlation`), Gauss-Newton from the fit and ``z = 0``
    with numerical Jacobians.

    The noise levels and correlation times are taken again from the
    residuals corrected for the estimated offset, and the estimate repeated
    (the offset's slow error made the normals' residuals look correlated
    over many samples, so their information was discounted twice).

    Returns ``(theta, cov_offset, z, cov)``: the local parameters in
    ``frame``, the covariance the offset adds to the parameters' (the joint
    covariance's surface block minus the points' and normals' alone at the
    same noise levels: positive semi-definite), the estimate of z and the
    joint covariance's surface block; None if it cannot be computed. When
    the estimate is implausible under the prior (``|z|²`` beyond the
    :data:`OFFSET_Z_QUANTILE` quantile of chi-square: friction left in the
    normals, a bending tool), the fit's own parameters, the prior's
    propagation to them (the offset not estimated), zero and None.
    """
    arrays = (x, n, w, f, rot, use_force, terms)
    key = _joint_key(model, frame, sigma_d, sigma_n, arrays, robot, steps)
    if key not in _JOINT_CACHE:
        if len(_JOINT_CACHE) >= _JOINT_CACHE_SIZE:
            _JOINT_CACHE.pop(next(iter(_JOINT_CACHE)))
        out = _joint_offset_fit(model, frame, sigma_d, sigma_n, *arrays, robot, steps)
        if out is not None:  # shared between callers: read-only
            for a in out:
                if isinstance(a, np.ndarray):
                    a.setflags(write=False)
        _JOINT_CACHE[key] = out
    return _JOINT_CACHE[key]


def _joint_offset_fit(model, frame, sigma_d, sigma_n, x, n, w, f, rot, use_force, terms, robot,
                      steps):
    from surfid.fit.local import local_parameters, model_from_local, residuals

    frame = np.asarray(frame)
    kind = model.kind
    from surfid.wrench.bias import FACTOR_COLUMNS

    rank = (terms.shape[1] - FACTOR_COLUMNS) // 3
    runs = np.unique(terms[:, 1])
    cols = []  # (run, axis, column) with a non-zero factor
    for r in runs:
        sel = terms[:, 1] == r
        for c in range(3):
            for j in range(rank):
                if np.any(terms[sel, FACTOR_COLUMNS + c * rank + j] != 0.0):
                    cols.append((r, c, j))
    w = np.asarray(w, float)
    sw = np.sqrt(w)
    # each offset column's factor at every sample (zero outside its run), once
    fac = np.zeros((len(cols), x.shape[0]))
    for b, (r, c, j) in enumerate(cols):
        sel = terms[:, 1] == r
        fac[b, sel] = terms[sel, FACTOR_COLUMNS + c * rank + j]
    axis_of = np.array([c for _, c, _ in cols], dtype=np.int64)

    def offset_error(z):
        e_s = np.zeros((x.shape[0], 3))
        for c in range(3):
            sel = (axis_of == c) & (z != 0.0)
            if np.any(sel):
                e_s[:, c] = np.einsum("b,bn->n", z[sel], fac[sel])
        return e_s

    def corrected(z):
        return _offset_perturbation(offset_error(z), x, n, f, rot, use_force, robot)

    def resid_at(theta, xx, nn, sd, sn):
        m = model_from_local(kind, theta, frame)
        d, _ = residuals(m, xx, nn)
        rn = nn - m.normal_at(xx)
        return np.concatenate([sw * d / sd, (sw[:, None] * rn / sn).ravel()])

    theta = local_parameters(model, frame)
    k_th, k_z = theta.size, len(cols)
    z = np.zeros(k_z)
    h_th = 1e-6
    prior = np.zeros(k_th + k_z)
    prior[k_th:] = 1.0
    # the weights are precision weights (a residual of weight w has the
    # variance s² / w): the noise level at unit weight is the mean of w r²
    # over the samples, not over the weights' sum (which would count a
    # sample of weight 0.75 as three quarters of a sample and widen every
    # variance by the mean weight's inverse)
    n_eff = float(w.size)
    w_mean = float(np.sum(w)) / max(n_eff, 1.0)
    try:
        for _outer in range(2):
            # noise levels and correlation times of the residuals corrected for
            # the offset estimated so far (first: the fit's own, whose noise
            # levels are means over the weights' sum)
            m = model_from_local(kind, theta, frame)
            xx, nn = corrected(z)
            if _outer == 0:
                s_d = float(sigma_d) * math.sqrt(w_mean)
                s_n = float(sigma_n) * math.sqrt(w_mean)
            else:
                d, _ = residuals(m, xx, nn)
                rn = nn - m.normal_at(xx)
                s_d = math.sqrt(float(np.sum(w * d * d)) / n_eff)
                s_n = math.sqrt(float(np.sum(w * np.sum(rn * rn, axis=1))) / (2.0 * n_eff))
            tau_d, tau_n = _tau_by_type(m, frame, xx, nn, terms[:, 0], terms[:, 1])
            sd, sn = s_d * math.sqrt(tau_d), s_n * math.sqrt(tau_n)
            if not (sd > 0 and sn > 0 and math.isfinite(sd) and math.isfinite(sn)):
                return None
            for _ in range(max(int(steps), 1)):
                e_s = offset_error(z)
                xx, nn = _offset_perturbation(e_s, x, n, f, rot, use_force, robot)
                r0 = resid_at(theta, xx, nn, sd, sn)
                jac = np.empty((r0.size, k_th + k_z))
                for a in range(k_th):
                    th = theta.copy()
                    th[a] += h_th
                    jac[:, a] = (resid_at(th, xx, nn, sd, sn) - r0) / h_th
                for b in range(k_z):
                    # z_b + 1: linear in z (up to the normals' renormalisation)
                    e_b = e_s.copy()
                    e_b[:, axis_of[b]] += fac[b]
                    xb, nb = _offset_perturbation(e_b, x, n, f, rot, use_force, robot)
                    jac[:, k_th + b] = resid_at(theta, xb, nb, sd, sn) - r0
                # sums in a fixed order (np.einsum, not BLAS): the same result
                # whatever the number of BLAS threads
                h = np.einsum("ia,ib->ab", jac, jac) + np.diag(prior)
                g = np.einsum("ia,i->a", jac, r0) + prior * np.concatenate([np.zeros(k_th), z])
                delta = -np.linalg.solve(h, g)
                theta, z = theta + delta[:k_th], z + delta[k_th:]
        cov_joint = np.linalg.inv(h)[:k_th, :k_th]
        cov_data = np.linalg.inv(np.einsum("ia,ib->ab", jac[:, :k_th], jac[:, :k_th]))
    except (np.linalg.LinAlgError, ValueError, FitError):
        return None
    cov_joint = 0.5 * (cov_joint + cov_joint.T)
    if k_z and float(z @ z) > _chi2_quantile(OFFSET_Z_QUANTILE, k_z):
        # the contacts ask for an offset the free-air knots rule out: something
        # else turns the normals (friction left in them, a bending tool); the
        # offset is not estimated from them, its prior only propagated
        jt = jac[:, :k_th]
        sens = -cov_data @ np.einsum("ia,ib->ab", jt, jac[:, k_th:])
        theta0 = local_parameters(model, frame)
        cov_off = sens @ sens.T
        return theta0, 0.5 * (cov_off + cov_off.T), np.zeros(k_z), None
    cov_off = cov_joint - cov_data
    cov_off = 0.5 * (cov_off + cov_off.T)
    lam, vec = np.linalg.eigh(cov_off)
    cov_off = (vec * np.maximum(lam, 0.0)) @ vec.T
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(cov_joint))):
        return None
    return theta, cov_off, z, cov_joint


def _residual_fields(model, points, normals, weights, inl) -> dict:
    """The fields of a SurfaceFit that depend on its model, for ``model`` on ``points[inl]``.

    ``params``, ``rms_m`` (weighted like :func:`surfid.fit.refine`) and
    ``normal_rms_rad`` of the points and normals as given: when the joint
    offset fit moves the model, the report describes the moved model against
    the contact points it writes.
    """
    from surfid.fit.local import residuals

    d, cos = residuals(model, points[inl], normals[inl])
    w = np.asarray(weights, np.float64)[inl]
    angles = np.arccos(np.clip(cos, -1.0, 1.0))
    params = {key: (tuple(v) if isinstance(v, list) else v)
              for key, v in model.to_dict().items() if key != "kind"}
    return {"params": params,
            "rms_m": float(np.sqrt(np.sum(w * d * d) / np.sum(w))),
            "normal_rms_rad": float(np.sqrt(np.mean(angles * angles)))}


def add_offset_covariance(fit, contact: ContactPoints, *, robot, distance_threshold: float,
                          angle_threshold: float):
    """Add the sensor-offset uncertainty (:func:`offset_covariance`) to a fit.

    An offset error is invisible in the residuals, so neither the fitter's
    covariance nor the autocorrelation inflation sees it.

    Parameters
    ----------
    fit : SurfaceFit
        Fitted to ``contact.points`` (its ``inliers`` a mask over them).
    contact : surfid.contact.points.ContactPoints
        The contact points with their forces, sensor rotations and offset terms.
    robot : RobotModel
    distance_threshold, angle_threshold : float
        Inlier limits [m], [rad] of the perturbed refits.
    """
    import dataclasses

    points, normals, weights = contact.points, contact.normals, contact.weights
    force_base, rot, use_force = contact.force, contact.rotations, contact.use_force
    terms = contact.offset_terms
    opts = _Limits(distance_threshold, angle_threshold)

    inl = np.flatnonzero(np.asarray(fit.inliers, bool))
    if inl.size < 10 or terms.shape[0] != points.shape[0]:
        return fit
    check = getattr(fit, "normals_check", None)
    if terms.shape[1] > 5 and check is not None and check.flagged:
        # the normals disagree with the points (friction, a leaning tool): an
        # offset estimated from them would absorb that; the knots' model only
        terms = terms[:, 2:7]
    if terms.shape[1] > 5:  # offset_factors: the offset error estimated with the surface
        from surfid.fit.local import model_from_local

        joint = joint_offset_fit(fit.model, fit.frame, fit.sigma_d, fit.sigma_n, points[inl],
                                 normals[inl], weights[inl], force_base[inl], rot[inl],
                                 use_force[inl], terms[inl], robot)
        if joint is None:
            return fit
        theta, cov_sys, _, cov = joint
        if cov is None:  # not estimated: its prior propagated, as the covariance's part
            cov = np.asarray(fit.covariance) + cov_sys
            stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
                      for j, name in enumerate(fit.param_names)}
            return dataclasses.replace(fit, covariance=cov, stderr=stderr)
        try:
            model = model_from_local(fit.kind, theta, np.asarray(fit.frame))
        except ValueError:
            return fit
        # the joint covariance's surface block: the points' and normals' noise at
        # the levels and correlation times of the residuals corrected for the
        # estimated offset, and the offset's remaining error. fit.covariance +
        # cov_sys would count the offset twice (its slow error, left in the
        # fit's residuals, lengthened their correlation times and raised the
        # normals' noise level there) and take the weights as frequencies
        cov = np.asarray(cov)
        stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
                  for j, name in enumerate(fit.param_names)}
        return dataclasses.replace(fit, model=model, covariance=cov, stderr=stderr,
                                   **_residual_fields(model, points, normals, weights, inl))
    cov_sys = offset_covariance(fit.model, fit.frame, fit.sigma_d, fit.sigma_n, points[inl],
                               normals[inl], weights[inl], force_base[inl], rot[inl],
                               use_force[inl], terms[inl], robot, opts)
    if cov_sys is None or not np.all(np.isfinite(cov_sys)):
        return fit
    cov = np.asarray(fit.covariance) + cov_sys
    stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
              for j, name in enumerate(fit.param_names)}
    return dataclasses.replace(fit, covariance=cov, stderr=stderr)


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


def autocorrelation_time(r: np.ndarray, max_lag: int | None = None) -> float:
    """Integrated autocorrelation time ``1 + 2 Σ ρ_k`` of a series (>= 1).

    The sum runs over lags ``k >= 1`` until the first non-positive
    autocorrelation (Geyer's initial positive sequence, simplified) or
    ``max_lag`` (default n / 10). The variance of a mean of n correlated
    values is that of n / tau independent ones.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> round(autocorrelation_time(rng.normal(size=20000)), 1)
    1.0
    >>> x = np.repeat(rng.normal(size=2000), 10)  # blocks of 10 equal values
    >>> 8 < autocorrelation_time(x) < 12
    True
    """
    x = np.asarray(r, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n < 8:
        return 1.0
    x = x - x.mean()
    var = float(x @ x)
    if var <= 0.0:
        return 1.0
    m = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n] / var
    k_max = max(1, n // 10) if max_lag is None else int(max_lag)
    tau = 1.0
    for k in range(1, min(k_max, n - 1) + 1):
        if acf[k] <= 0.0:
            break
        tau += 2.0 * float(acf[k])
    return max(tau, 1.0)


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
