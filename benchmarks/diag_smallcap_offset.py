"""Small caps: where the reported covariance comes from, stage by stage.

    .venv/bin/python benchmarks/diag_smallcap_offset.py [--kind cylinder] [--seeds 20]
        [--seed0 0] [--npz OUT.npz]

For each session of ``benchmarks/bench_smallcap.py`` (same scenes, noise,
seeds and bound) the pipeline is run with hooks on
:func:`surfid.fit.probing.inflate_for_correlation`,
:func:`surfid.fit.probing.joint_offset_fit` and
:func:`surfid.fit.probing.add_offset_covariance`, which record the
covariance of the local parameters at each stage:

- ``fit``: the fitter's (independent samples, the fit's noise levels);
- ``tau``: after the autocorrelation inflation (the residuals' integrated
  autocorrelation times, of the uncorrected fit);
- ``joint``: the surface block of :func:`joint_offset_fit`'s joint
  (surface + offset factors) covariance;
- ``data``: the same least squares with the offset fixed at its estimate
  (``joint`` minus the offset's part);
- ``final``: what the pipeline reports.

Printed per parameter over the seeds: the RMS stderr of each stage over the
RMS Cramér–Rao bound, and the RMS of error / stderr of each stage (errors
of the reported model against the simulator's truth; 0.7–1.4 is
calibrated), and per seed whether the normals were flagged. Replaces the
previous diagnostic of the knots-only offset model (the realised offset
error propagated by one Gauss-Newton step), which the offset estimated with
the surface superseded.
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

import surfid.fit.offset as offset  # noqa: E402
import surfid.fit.probing as probing  # noqa: E402
from surfid.fit.local import local_parameters  # noqa: E402

STAGES = ("fit", "tau", "joint", "data", "final")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kind", default="cylinder", choices=sorted(bench.SCENES))
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--npz", type=Path, help="save every seed's covariances here")
    a = ap.parse_args(argv)
    robot = bench.load_robot("irb2000")
    scene = bench.load_scene(bench.SCENES[a.kind], robot)
    true = scene.surfaces[0].primitive
    traj = bench.spiral_trajectory(robot)
    noise = bench.SensorNoise()
    cap: dict = {}
    inflate, add_offset, joint_fit = (probing.inflate_for_correlation,
                                      probing.add_offset_covariance, offset.joint_offset_fit)

    def hook_inflate(fit, *args, **kw):
        out = inflate(fit, *args, **kw)
        cap.setdefault("fit", fit)
        cap.setdefault("tau", out[0])
        return out

    def hook_joint(*args, **kw):
        out = joint_fit(*args, **kw)
        if cap.get("in_offset") and out is not None and out[3] is not None:
            cap.setdefault("joint", out[3])
            cap.setdefault("data", out[3] - out[1])
        return out

    def hook_offset(fit, *args, **kw):
        check = getattr(fit, "normals_check", None)
        cap.setdefault("flagged", bool(check is not None and check.flagged))
        cap["in_offset"] = True
        try:
            return add_offset(fit, *args, **kw)
        finally:
            cap["in_offset"] = False

    probing.inflate_for_correlation = hook_inflate
    probing.add_offset_covariance = hook_offset
    offset.joint_offset_fit = hook_joint  # called by offset.add_offset_covariance
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for seed in range(a.seed0, a.seed0 + a.seeds):
            cap.clear()
            res = bench.simulate_probing(robot, scene, traj, rng=seed, noise=noise)
            path = Path(d) / f"{a.kind}_{seed}.txt"
            bench.write_log(res.log, path, robot, format="exc")
            rep = bench.identify(path, robot=robot, kinds=[a.kind], seed=seed)
            fits = [g for g in rep.fits if g.kind == a.kind]
            if not fits:
                print(f"seed {seed}: no {a.kind} found", flush=True)
                continue
            final = max(fits, key=lambda g: g.n_inliers)
            frame = np.asarray(final.frame)
            err = local_parameters(final.model, frame) - local_parameters(true, frame)
            bound = bench.session_bound(robot, res, true, frame, noise)
            covs = {"fit": np.asarray(cap["fit"].covariance),
                    "tau": np.asarray(cap["tau"].covariance),
                    "final": np.asarray(final.covariance)}
            nk = err.size
            for s in ("joint", "data"):
                covs[s] = np.asarray(cap.get(s, np.full((nk, nk), np.nan)))
            rows.append({"seed": seed, "err": err, "flagged": cap.get("flagged", False),
                         "crlb": np.array([bound.stderr[nm] for nm in final.param_names]),
                         **{f"cov_{s}": covs[s] for s in STAGES}})
            se = {s: np.sqrt(np.diag(covs[s])) for s in STAGES}
            print(f"seed {seed}{' (normals flagged)' if rows[-1]['flagged'] else ''}: "
                  + ", ".join(f"{nm} z {err[j] / se['final'][j]:+.2f} "
                              f"se/crlb tau {se['tau'][j] / rows[-1]['crlb'][j]:.2f} "
                              f"joint {se['joint'][j] / rows[-1]['crlb'][j]:.2f} "
                              f"final {se['final'][j] / rows[-1]['crlb'][j]:.2f}"
                              for j, nm in enumerate(final.param_names)), flush=True)
    if not rows:
        return 1
    names = list(final.param_names)
    if a.npz:
        np.savez(a.npz, names=np.array(names), **{
            k: np.array([r[k] for r in rows]) for k in rows[0]})
    err = np.array([r["err"] for r in rows])
    crlb = np.sqrt(np.mean(np.array([r["crlb"] for r in rows]) ** 2, axis=0))
    print(f"\n{a.kind}, {len(rows)} sessions (seeds {a.seed0}-{a.seed0 + a.seeds - 1}); "
          f"normals flagged in {sum(r['flagged'] for r in rows)}")
    print("  RMSE / CRLB: " + ", ".join(
        f"{nm} {math.sqrt(np.mean(err[:, j] ** 2)) / crlb[j]:.2f}" for j, nm in enumerate(names)))
    print(f"  {'parameter':10s} " + " ".join(f"{s + ' se/cb':>13s} {s + ' z':>8s}" for s in STAGES))
    for j, nm in enumerate(names):
        cells = []
        for s in STAGES:
            se = np.sqrt(np.array([r[f"cov_{s}"][j, j] for r in rows]))
            ok = np.isfinite(se)
            rse = math.sqrt(np.mean(se[ok] ** 2)) / crlb[j] if ok.any() else math.nan
            rz = math.sqrt(np.mean((err[ok, j] / se[ok]) ** 2)) if ok.any() else math.nan
            cells.append(f"{rse:13.2f} {rz:8.2f}")
        print(f"  {nm:10s} " + " ".join(cells))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
