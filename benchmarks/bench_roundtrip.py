"""Round trip simulate -> lab file -> ``identify``: errors of the identified surfaces vs truth.

    .venv/bin/python benchmarks/bench_roundtrip.py [--scenes plane,cylinder,...]
        [--formats exc,mat,plog] [--seed S] [--json OUT.json] [--points]

For each built-in scene (plane, cylinder, sphere, multi) and each lab format
(exc, mat, plog) a session is simulated (:func:`surfid.sim.simulate_probing`
with the scene's default probing pattern, :func:`surfid.sim.default_trajectory`;
fixed seeds, one seed per scene and format so the twelve cases are independent
realisations), written with the lab writer (the plog one with the 1 kHz force
signal), and identified with :func:`surfid.pipeline.identify` (truth as
nominal). Each identified surface is matched to the true surface its inliers
lie on (smallest median distance); unmatched or second matches count as
spurious. Printed per true surface:

- plane: normal tilt [deg] and offset error [mm] (along the true normal at the
  inliers' centroid);
- cylinder: axis tilt [deg], axis shift [mm] (perpendicular to the true axis,
  at the inliers' centroid), radius error [mm];
- sphere: centre shift [mm], radius error [mm];

each with ``z = error / reported stderr`` (the stderr of the report, i.e.
inflated for correlated residuals; RMS of the group for vector errors), the
targets of :mod:`surfid.sim.accuracy` it misses (if any) and, per case, the
mean distance of the contact points to the true scene and the kind check. ``--points`` also
prints the contact-point error statistics
(signed distance to the truth, normal angle to the true normal).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from surfid.fit.local import residuals  # noqa: E402
from surfid.io import write_log  # noqa: E402
from surfid.pipeline import FitOptions, identify  # noqa: E402
from surfid.robot import load_robot  # noqa: E402
from surfid.sim import default_trajectory, load_scene, simulate_probing  # noqa: E402
from surfid.sim.accuracy import STDERR_OF, target_failures  # noqa: E402

SCENES = ("plane", "cylinder", "sphere", "multi")
FORMATS = ("exc", "mat", "plog")
EXT = {"exc": "txt", "mat": "mat", "plog": "plog"}


def trajectory(robot, scene: str):
    """The scene's default probing pattern (the sample logs' and ``surfid simulate``'s)."""
    return default_trajectory(robot, scene)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def surface_errors(model, true, points):
    """Errors of ``model`` vs the true primitive ``true`` (same kind), SI."""
    c = points.mean(axis=0)
    if true.kind == "plane":
        n_t, n_f, o_f = _unit(true.normal), np.asarray(model.normal, float), float(model.offset)
        if n_t @ n_f < 0:
            n_f, o_f = -n_f, -o_f
        tilt = math.acos(min(1.0, float(n_t @ n_f)))
        # the true surface point below the centroid; how far the fitted plane lies
        # above it along its normal
        p_t = c - (c @ n_t - true.offset) * n_t
        d_f = p_t @ n_f - o_f
        return {"tilt": tilt, "offset": -float(d_f)}
    if true.kind == "cylinder":
        a_t, a_f = _unit(true.axis_direction), _unit(model.axis_direction)
        if a_t @ a_f < 0:
            a_f = -a_f
        ang = math.acos(min(1.0, float(a_t @ a_f)))
        # axis points nearest to the centroid
        p_t = true.axis_point + ((c - true.axis_point) @ a_t) * a_t
        p_f = model.axis_point + ((c - model.axis_point) @ a_f) * a_f
        d = p_f - p_t
        d -= (d @ a_t) * a_t
        return {"tilt": ang, "shift": float(np.linalg.norm(d)),
                "radius": float(model.radius - true.radius)}
    d = np.asarray(model.center) - np.asarray(true.center)
    return {"shift": float(np.linalg.norm(d)), "radius": float(model.radius - true.radius)}


def _z(kind, err, g):
    """error / stderr per quantity (grouped stderr: RMS of the group)."""
    out = {}
    for q, v in err.items():
        s = g.get(STDERR_OF[kind][q])
        out[q] = abs(v) / s if s and s > 0 else math.nan
    return out


def run_case(robot, scene_name: str, fmt: str, seed: int, work: Path, points: bool,
             options=None):
    scene = load_scene(scene_name, robot)
    t0 = time.perf_counter()
    res = simulate_probing(robot, scene, trajectory(robot, scene_name), rng=seed)
    t_sim = time.perf_counter() - t0
    path = work / f"{scene_name}_{seed}.{EXT[fmt]}"
    log = dataclasses.replace(res.log, q_ref=None, qd=None, tau=None) if fmt != "exc" else res.log
    kw = {"force_t": res.force_t, "force_raw": res.force_wrench} if fmt == "plog" else {}
    write_log(log, path, robot, format=fmt, **kw)
    truth = work / f"{scene_name}_{seed}.truth.json"
    res.write_truth(truth, every=1)
    t0 = time.perf_counter()
    rep = identify(path, robot=robot, nominal=truth, seed=0, options=options)
    t_fit = time.perf_counter() - t0
    prims = [s.primitive for s in res.truth.scene.surfaces]
    names = [s.name for s in res.truth.scene.surfaces]
    pts, nrm = rep.data.points_base, rep.data.normals_base
    # match each fit to a true surface
    matches = {}
    spurious = []
    for k, f in enumerate(rep.fits):
        inl = np.asarray(f.inliers, bool)
        x = pts[inl]
        meds = [float(np.median(np.abs(residuals(p, x, nrm[inl])[0]))) for p in prims]
        j = int(np.argmin(meds))
        if meds[j] > 3e-3:
            spurious.append((k, f.kind, int(inl.sum()), None))
            continue
        if j in matches and matches[j][1].n_inliers >= f.n_inliers:
            spurious.append((k, f.kind, int(inl.sum()), names[j]))
            continue
        if j in matches:
            old = matches[j]
            spurious.append((old[0], old[1].kind, old[1].n_inliers, names[j]))
        matches[j] = (k, f)
    rows = []
    for j, p in enumerate(prims):
        row = {"scene": scene_name, "format": fmt, "seed": seed, "surface": names[j],
               "true_kind": p.kind}
        if j not in matches:
            row.update(kind="-", found=False, fail=["not found"])
            rows.append(row)
            continue
        k, f = matches[j]
        inl = np.asarray(f.inliers, bool)
        row.update(found=True, kind=f.kind, n=int(inl.sum()))
        if f.kind == p.kind:
            err = surface_errors(f.model, p, pts[inl])
            row["err"] = err
            row["z"] = _z(p.kind, err, f.grouped_stderr())
            row["fail"] = target_failures(p.kind, err, f.grouped_stderr(),
                                          getattr(p, "radius", None))
        else:
            row["fail"] = [f"kind {f.kind}"]
        rows.append(row)
    # contact point errors vs the true scene (distance to the nearest true surface)
    d_all = np.min(np.stack([np.abs(residuals(p, pts, nrm)[0]) for p in prims]), axis=0)
    case = {"scene": scene_name, "format": fmt, "seed": seed, "rows": rows,
            "spurious": spurious, "n_points": int(pts.shape[0]),
            "point_dist_mean_mm": float(np.mean(d_all) * 1e3),
            "t_sim": t_sim, "t_fit": t_fit}
    if points:
        s_all = np.stack([residuals(p, pts, nrm)[0] for p in prims])
        ang_all = np.stack([np.degrees(np.arccos(np.clip(residuals(p, pts, nrm)[1], -1, 1)))
                            for p in prims])
        j = np.argmin(np.abs(s_all), axis=0)
        s = s_all[j, np.arange(pts.shape[0])]
        a = ang_all[j, np.arange(pts.shape[0])]
        case["point_signed_mean_mm"] = float(np.mean(s) * 1e3)
        case["point_signed_std_mm"] = float(np.std(s) * 1e3)
        case["normal_angle_median_deg"] = float(np.median(a))
        case["normal_angle_mean_deg"] = float(np.mean(a))
    return case


def _fmt_row(r):
    if not r.get("found"):
        return f"{r['scene']:8s} {r['format']:4s} {r['surface']:12s} {r['true_kind']:8s} NOT FOUND"
    ok = "ok" if r["kind"] == r["true_kind"] else f"WRONG({r['kind']})"
    s = (f"{r['scene']:8s} {r['format']:4s} {r['surface']:12s} {r['true_kind']:8s} {ok:14s} "
         f"n={r['n']:5d}")
    e, z = r.get("err", {}), r.get("z", {})
    parts = []
    if "tilt" in e:
        parts.append(f"tilt {math.degrees(e['tilt']):5.2f}° (z {z['tilt']:4.1f})")
    if "offset" in e:
        parts.append(f"off {e['offset'] * 1e3:+7.2f} mm (z {z['offset']:5.1f})")
    if "shift" in e:
        parts.append(f"shift {e['shift'] * 1e3:7.2f} mm (z {z['shift']:5.1f})")
    if "radius" in e:
        parts.append(f"R {e['radius'] * 1e3:+7.2f} mm (z {z['radius']:5.1f})")
    verdict = "  MISSES " + "; ".join(r["fail"]) if r.get("fail") else ""
    return s + "  " + "  ".join(parts) + verdict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--formats", default=",".join(FORMATS))
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--points", action="store_true", help="contact-point error statistics")
    ap.add_argument("--no-bias", action="store_true",
                    help="identify without the bias-drift removal")
    args = ap.parse_args()
    robot = load_robot("irb2000")
    cases = []
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="surfid-roundtrip-") as tmp:
        for i, scene in enumerate(args.scenes.split(",")):
            for j, fmt in enumerate(args.formats.split(",")):
                seed = args.seed + 10 * i + j
                case = run_case(robot, scene, fmt, seed, Path(tmp), args.points,
                                FitOptions(remove_bias=not args.no_bias))
                cases.append(case)
                for r in case["rows"]:
                    print(_fmt_row(r))
                extra = ""
                if args.points:
                    extra = (f"  pts signed {case['point_signed_mean_mm']:+.2f}±"
                             f"{case['point_signed_std_mm']:.2f} mm, normal angle median "
                             f"{case['normal_angle_median_deg']:.2f}° mean "
                             f"{case['normal_angle_mean_deg']:.2f}°")
                spur = ", ".join(f"{k}:{n}pts" + (f"(dup {nm})" if nm else "")
                                 for _, k, n, nm in case["spurious"]) or "none"
                print(f"{'':8s} {fmt:4s} seed {seed}: {case['n_points']} pts, |d| mean "
                      f"{case['point_dist_mean_mm']:.2f} mm, spurious: {spur}  "
                      f"[sim {case['t_sim']:.1f} s, fit {case['t_fit']:.1f} s]{extra}",
                      flush=True)
    zs = [v for c in cases for r in c["rows"] for v in r.get("z", {}).values()
          if math.isfinite(v)]
    n_true = sum(len(c["rows"]) for c in cases)
    n_ok = sum(1 for c in cases for r in c["rows"] if r.get("kind") == r["true_kind"])
    n_spur = sum(len(c["spurious"]) for c in cases)
    n_met = sum(1 for c in cases for r in c["rows"] if not r.get("fail"))
    print(f"\nsummary: {n_met}/{n_true} surfaces within the accuracy targets "
          "(surfid.sim.accuracy), "
          f"{n_ok}/{n_true} found with the right kind, {n_spur} spurious; "
          f"|error|/stderr median {np.median(zs):.2f}, 90% {np.percentile(zs, 90):.2f}, "
          f"max {np.max(zs):.1f} (n={len(zs)}); total {time.perf_counter() - t_start:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(cases, indent=1, default=float))


if __name__ == "__main__":
    main()
