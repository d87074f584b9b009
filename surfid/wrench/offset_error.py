"""The sensor offset's remaining error after the drift is removed: its model at the contact samples.

The drift estimated on the free-air knots (:mod:`surfid.wrench.bias`) leaves
an error at every sample in contact. :func:`offset_terms` gives the
knot-noise and random-walk model of it, :func:`offset_factors` its low-rank
factors from the smooth drift's posterior; :mod:`surfid.fit.offset` carries
either into the surface's uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from surfid.io.records import ProbeLog
from surfid.wrench.bias import KNOT_NOISE_FACTOR, estimate_drift_rate, smooth_posterior

BIAS_DRIFT_RATE = 0.04
"""Prior random-walk density [N/sqrt(s)] of the sensor-offset drift between and
beyond the free-air knots (0.16 N after 16 s, 0.25 N after 40 s): a rough
JR3 temperature drift (0.5 N over a few minutes, as the simulator's default
process would give without its thermal lag). Each run's own knots refine it
(:func:`surfid.wrench.bias.estimate_drift_rate`; the prior weighs as
:data:`BIAS_PRIOR_KNOTS` interior knots). The offset in contact is not
observable, so its uncertainty enters the reported standard errors
(:func:`add_offset_covariance`)."""


BIAS_PRIOR_KNOTS = 2.0
"""Weight of :data:`BIAS_DRIFT_RATE` against a run's own knots, in knots."""


def offset_terms(log: ProbeLog, entry, t: np.ndarray) -> np.ndarray:
    """Knot noise [N] per force axis of S, the age [s] of the offset estimate at t
    and the squared drift rate [N²/s] of the run.

    Returns shape (n, 5): the standard uncertainty of the offset at the knots
    (:data:`~surfid.wrench.bias.KNOT_NOISE_FACTOR` sigma / sqrt(samples
    per knot), the noise of a trimmed mean); the drift "age": the time to the
    nearest knot (a Brownian-bridge equivalent ``d1 d2 / (d1 + d2)`` between
    two knots); and the random-walk rate squared, estimated from how well the
    run's knots predict each other with :data:`BIAS_DRIFT_RATE` as the prior
    (:func:`~surfid.wrench.bias.estimate_drift_rate`). Without an
    estimate, no knot noise, the age is the time since the start of the run
    (the sensor was zeroed at the reset pose before it) and the rate the prior.
    """
    t = np.asarray(t, float)
    bias, noise = entry if entry is not None else (None, None)
    out = np.zeros((t.size, 5))
    out[:, 4] = BIAS_DRIFT_RATE**2
    if bias is None:
        out[:, 3] = np.maximum(t - float(np.nanmin(log.t)), 0.0)
        return out
    kt = np.asarray(bias.knot_times, float)
    per_knot = max(bias.n_free / max(kt.size, 1), 1.0)
    noise = np.zeros(3) if noise is None else np.asarray(noise, float)
    knot_sigma = KNOT_NOISE_FACTOR * noise / math.sqrt(per_knot)
    out[:, :3] = knot_sigma
    rate = estimate_drift_rate(kt, np.asarray(bias.knots, float)[:, :3], knot_sigma,
                               prior=BIAS_DRIFT_RATE, prior_knots=BIAS_PRIOR_KNOTS)
    out[:, 4] = rate**2
    pos = np.searchsorted(kt, t)
    before = np.where(pos > 0, t - kt[np.maximum(pos - 1, 0)], np.inf)
    after = np.where(pos < kt.size, kt[np.minimum(pos, kt.size - 1)] - t, np.inf)
    inside = np.isfinite(before) & np.isfinite(after)
    with np.errstate(invalid="ignore", divide="ignore"):
        bridge = np.where(inside, before * after / np.maximum(before + after, 1e-12), 0.0)
    out[:, 3] = np.maximum(np.where(inside, bridge, np.minimum(before, after)), 0.0)
    return out


FACTOR_RANK = 8
"""Leading directions per force axis kept of the offset's posterior covariance
in :func:`offset_factors` (the smooth drift's posterior has few)."""

FACTOR_COLUMNS = 7
"""Columns of :func:`offset_factors` before the factors."""

FACTOR_SPACING = 0.5
"""[s] between the nodes at which :func:`offset_factors` evaluates the
posterior covariance (interpolated linearly between them)."""


def offset_factors(log: ProbeLog, entry, t: np.ndarray, run: int = 0,
                   rank: int = FACTOR_RANK) -> np.ndarray:
    """The sensor offset's remaining error at times t, as a low-rank factor.

    Returns shape (n, 7 + 3 rank): the time, the run, the five columns of
    :func:`offset_terms` (the knot-noise and random-walk model, for fits
    whose normals disagree with their points, where the offset is not
    estimated) and per force axis of S (x, y, z) ``rank`` columns ``F`` such
    that the error of the offset
    removed at the samples is ``F z`` with ``z ~ N(0, I)``, independent
    between axes and runs: the leading eigen-directions of the posterior
    covariance of the drift given the run's free-air knots
    (:func:`smooth_posterior`) at nodes :data:`FACTOR_SPACING` apart,
    interpolated to t. Errors of nearby samples are thus correlated as the
    smooth drift makes them: a knot's noise reaches every contact through
    the smoothing, not as one offset shared by the whole run. A bias drift
    removed by PCHIP or linear interpolation is modelled as a random walk of
    :data:`BIAS_DRIFT_RATE` through its knots (knot noise from ``noise``);
    without an estimate, as that random walk since the start of the run.
    :func:`surfid.fit.probing.add_offset_covariance` estimates ``z`` with the
    surface.
    """
    t = np.asarray(t, float).reshape(-1)
    out = np.zeros((t.size, FACTOR_COLUMNS + 3 * rank))
    out[:, 0] = t
    out[:, 1] = run
    if t.size == 0:
        return out
    out[:, 2:7] = offset_terms(log, entry, t)
    bias, noise = entry if entry is not None else (None, None)
    lo, hi = float(np.min(t)), float(np.max(t))
    m = int(np.clip(math.ceil((hi - lo) / FACTOR_SPACING) + 1, 2, 400))
    nodes = np.linspace(lo, hi, m)
    if bias is None:
        t_start = float(np.nanmin(log.t))
        u = np.maximum(nodes - t_start, 0.0)
        p = BIAS_DRIFT_RATE**2 * np.minimum(u[:, None], u[None, :])
        covs = np.stack([p, p, p])
    else:
        if bias.method != "smooth" or bias.knot_sigma is None:
            kt = np.asarray(bias.knot_times, float)
            per_knot = max(bias.n_free / max(kt.size, 1), 1.0)
            nz = np.zeros(3) if noise is None else np.asarray(noise, float)
            bias = replace(bias, method="smooth", rate_walk=0.0, level_walk=BIAS_DRIFT_RATE,
                           process_scale=None, rate_sigma=0.0, knot_sigma=np.tile(
                               KNOT_NOISE_FACTOR * nz / math.sqrt(per_knot), (kt.size, 1)))
        _, covs = smooth_posterior(bias, nodes, cov=True)
    for c in range(3):
        lam, vec = np.linalg.eigh(covs[c])
        order = np.argsort(lam)[::-1][:rank]
        for j, k in enumerate(order):
            if lam[k] <= 0:
                continue
            col = vec[:, k] * math.sqrt(lam[k])
            out[:, FACTOR_COLUMNS + c * rank + j] = np.interp(t, nodes, col)
    return out


def offset_sigma(log: ProbeLog, entry, t: np.ndarray) -> np.ndarray:
    """Standard uncertainty [N] of the sensor offset (force axes of S) at times t:
    the knot noise and a random walk of the run's drift rate over the age
    (:func:`offset_terms`)."""
    terms = offset_terms(log, entry, t)
    return np.sqrt(terms[:, :3] ** 2 + terms[:, 4:5] * terms[:, 3:4])
