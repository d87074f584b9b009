"""The sensor offset's remaining error in a probing fit: its covariance and joint estimate.

The bias drift removed from a run (:mod:`surfid.wrench.bias`) leaves an
offset error that moves the contact points along the spring and turns the
force normals; it is invisible in the residuals. :func:`offset_covariance`
propagates it to the surface parameters (the knots-only model);
:func:`joint_offset_fit` estimates it with the surface from the contacts
themselves; :func:`add_offset_covariance` applies either to a fit.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from surfid.errors import FitError
from surfid.fit.correlation import (
    autocorrelation_time,
)
from surfid.fit.probing_records import (
    Thresholds,
    _Limits,
)
from surfid.wrench.offset_error import BIAS_DRIFT_RATE

if TYPE_CHECKING:
    from surfid.contact.points import ContactPoints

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

    ``terms`` are :func:`surfid.wrench.offset_error.offset_factors` rows: the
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
    :func:`surfid.fit.probing.inflate_for_correlation`), Gauss-Newton from the fit and ``z = 0``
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
    from surfid.wrench.offset_error import FACTOR_COLUMNS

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
    from surfid.fit.result import model_params

    return {"params": model_params(model),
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
