"""Small caps: where the reported stderr comes from, and what the offset error really does.

    .venv/bin/python benchmarks/diag_smallcap_offset.py [--kind sphere] [--seeds 4] [--seed0 0]

For each session of ``benchmarks/bench_smallcap.py`` (same scenes, noise and
seeds) the pipeline is run with hooks on
:func:`surfid.fit.probing.inflate_for_correlation` and
:func:`surfid.fit.probing.add_offset_covariance`, and per parameter printed:

- ``fit``: the fitter's stderr (independent samples);
- ``tau``: after the autocorrelation inflation, with the integrated
  autocorrelation times of the distance residuals and of the two tangential
  components of the normal residuals (``tau_d``, ``tau_nx``, ``tau_ny``);
- ``offset``: the part :func:`add_offset_covariance` adds (final minus
  ``tau`` in quadrature);
- ``err``: the estimation error against the simulator's truth;
- ``by offset``: the error that the *realised* offset error of the session
  causes: the estimated offset (free-air knots) minus the simulator's true
  drift (``SimTruth.bias``) at each inlier's time, propagated to the local
  parameters by one Gauss-Newton step of the fit's weighted least squares
  (points moved by ``b_z / k`` along the spring, force normals turned by the
  part of ``R b`` across them over ``|F|``, as
  :func:`surfid.fit.probing.offset_covariance` models it), and split into the
  knots' errors interpolated between the knots and the rest (the drift's
  departure from the interpolation).

The realised offset error includes any constant the gravity compensation
leaves in free air and in contact alike (it is not an error of the fit), so
``by offset`` is an upper estimate of the offset's share across the cap axis.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import bench_smallcap as bench  # noqa: E402

import surfid.fit.probing as probing  # noqa: E402
from surfid.calibration import remove_bias_drift  # noqa: E402
from surfid.contact import SegmentParams  # noqa: E402
from surfid.fit.local import local_parameters, normal_equations, residuals  # noqa: E402
from surfid.io import read_log  # noqa: E402
from surfid.wrench.filtering import DEFAULT_CUTOFF_HZ  # noqa: E402
from surfid.wrench.free_air import free_air_samples  # noqa: E402


def propagate(fit, x, n, w, f, rot, use_force, b, robot):
    """Local-parameter change caused by an offset error b (m, 3) [N] in S at each sample."""
    frame = np.asarray(fit.frame)
    k, tip = robot.tool.spring_constant, robot.tool.tip_radius
    eq = normal_equations(fit.model, frame, x, n, w)
    h = eq.h_d / fit.sigma_d**2 + eq.h_n / fit.sigma_n**2

    def grad(xx, nn):
        e = normal_equations(fit.model, frame, xx, nn, w)
        return e.g_d / fit.sigma_d**2 + e.g_n / fit.sigma_n**2

    s = 1e-2  # finite-difference scale of the (linear) perturbation
    ev = np.einsum("nij,nj->ni", rot, b)
    dn = (ev - np.einsum("ij,ij->i", ev, n)[:, None] * n) / np.linalg.norm(f, axis=1)[:, None]
    dn[~use_force] = 0.0
    dp = rot[:, :, 2] * (b[:, 2] / k)[:, None] - tip * dn
    return -np.linalg.solve(h, grad(x + s * dp, n + s * dn) - grad(x, n)) / s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kind", default="sphere", choices=sorted(bench.SCENES))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--seed0", type=int, default=0)
    a = ap.parse_args(argv)
    robot = bench.load_robot("irb2000")
    scene = bench.scene_from_toml(bench.SCENES[a.kind], label=a.kind, robot=robot)
    true = scene.surfaces[0].primitive
    traj = bench.spiral_trajectory(robot)
    noise = bench.SensorNoise()
    cap: dict = {}
    inflate, add_offset = probing.inflate_for_correlation, probing.add_offset_covariance

    def hook_inflate(fit, *args, **kw):
        cap["fit"], cap["inflate_args"] = fit, args
        return inflate(fit, *args, **kw)

    def hook_offset(fit, *args, **kw):
        cap["tau_fit"], cap["offset_args"] = fit, args
        return add_offset(fit, *args, **kw)

    probing.inflate_for_correlation, probing.add_offset_covariance = hook_inflate, hook_offset
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for seed in range(a.seed0, a.seed0 + a.seeds):
            cap.clear()
            res = bench.simulate_probing(robot, scene, traj, rng=seed, noise=noise)
            path = Path(d) / f"{a.kind}_{seed}.txt"
            bench.write_log(res.log, path, robot, format="exc")
            rep = bench.identify(path, robot=robot, kinds=[a.kind], seed=seed)
            final = max((g for g in rep.fits if g.kind == a.kind), key=lambda g: g.n_inliers)
            fit, tau_fit = cap["fit"], cap["tau_fit"]
            points, normals, point_time, point_run, weights = cap["inflate_args"]
            contact = cap["offset_args"][0]  # the ContactPoints
            force_base, rot, use_force = contact.force, contact.rotations, contact.use_force
            frame = np.asarray(final.frame)
            err = local_parameters(final.model, frame) - local_parameters(true, frame)
            inl = np.asarray(fit.inliers, bool)
            order = np.lexsort((point_time[inl], point_run[inl]))
            x, nn = points[inl][order], normals[inl][order]
            dres, _ = residuals(fit.model, x, nn)
            dn = nn - fit.model.normal_at(x)
            fr = np.asarray(fit.frame)
            taus = [probing.autocorrelation_time(v) for v in (dres, dn @ fr[:3, 0], dn @ fr[:3, 1])]
            # the realised offset error at the inliers' times, and its knot part
            log = read_log(path, robot=robot)
            log = log[0] if isinstance(log, list) else log
            free = free_air_samples(robot, log, DEFAULT_CUTOFF_HZ, SegmentParams())
            corrected, bias = remove_bias_drift(robot, log, free_air=free)
            lt = np.asarray(log.t)
            off_err = (np.asarray(log.wrench)[:, :3] - np.asarray(corrected.wrench)[:, :3]
                       - np.asarray(res.truth.bias)[:, :3])
            ti = point_time[inl]
            e = np.column_stack([np.interp(ti, lt, off_err[:, j]) for j in range(3)])
            kt = np.asarray(bias.knot_times)
            ke = off_err[np.searchsorted(lt, kt).clip(0, lt.size - 1)]
            e_knots = np.column_stack([np.interp(np.clip(ti, kt[0], kt[-1]), kt, ke[:, j])
                                       for j in range(3)])
            # the reading carries truth - estimate = -off_err after the removal
            args = (points[inl], normals[inl], weights[inl], force_base[inl], rot[inl],
                    use_force[inl])
            by_knots = propagate(fit, *args, -e_knots, robot)
            by_rest = propagate(fit, *args, -(e - e_knots), robot)
            se = {lab: np.sqrt(np.diag(np.asarray(g.covariance)))
                  for lab, g in (("fit", fit), ("tau", tau_fit), ("final", final))}
            rows.append((err, se, by_knots, by_rest))
            print(f"seed {seed}: tau_d {taus[0]:.1f}, tau_nx {taus[1]:.1f}, tau_ny {taus[2]:.1f}; "
                  f"knot errors RMS {np.sqrt(np.mean(ke ** 2, axis=0)).round(3)} N, offset error "
                  f"about the knots' interpolation RMS "
                  f"{np.sqrt(np.mean((e - e_knots) ** 2, axis=0)).round(3)} N", flush=True)
    names = list(final.param_names)
    rms = lambda v: np.sqrt(np.mean(np.square(v), axis=0))  # noqa: E731
    err = rms([r[0] for r in rows])
    se = {lab: rms([r[1][lab] for r in rows]) for lab in ("fit", "tau", "final")}
    off = rms([np.sqrt(np.maximum(r[1]["final"] ** 2 - r[1]["tau"] ** 2, 0.0)) for r in rows])
    knots, rest = rms([r[2] for r in rows]), rms([r[3] for r in rows])
    print(f"\n{a.kind}, seeds {a.seed0}-{a.seed0 + a.seeds - 1}: RMS over the seeds")
    print(f"  {'parameter':10s} {'fit':>8s} {'tau':>8s} {'offset':>8s} {'final':>8s} {'err':>8s} "
          f"{'by knots':>9s} {'by rest':>8s}")
    for j, nm in enumerate(names):
        sc = 180 / math.pi if nm.startswith("tilt") else 1e3
        vals = (se["fit"][j], se["tau"][j], off[j], se["final"][j], err[j], knots[j], rest[j])
        print(f"  {nm:10s} " + " ".join(f"{v * sc:8.3f}" for v in vals)
              + ("°" if nm.startswith("tilt") else " mm"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
