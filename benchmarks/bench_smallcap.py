"""Small caps: a sphere and a cylinder probed over a few degrees, against the Cramér–Rao bound.

    .venv/bin/python benchmarks/bench_smallcap.py [--seeds 20] [--seed0 0]
        [--kinds sphere,cylinder] [--json OUT.json]

Sessions (simulated with the simulator's default sensor noise and drift,
:class:`surfid.sim.SensorNoise`: 0.7 N white per axis at 1 kHz, the log
holding every 5th sample; a 0.5 N drift through a 30 s thermal lag):

- **sphere**: R = 250 mm, its pole 30 mm in front of the tool at the thesis
  start pose, probed by an Archimedean spiral out to 40 mm
  (:func:`surfid.sim.spiral_trajectory`, 3 turns at 10 mm/s, a lift-off into
  free air every 10 s): a cap of half-angle 9.2°;
- **cylinder**: R = 400 mm, horizontal, the same spiral: an arc of 11.5° of
  its circumference.

Each is written as an Exc_handler text log and identified by
:func:`surfid.pipeline.identify` with only its own kind as candidate (the
question here is the accuracy of the parameters, not the selection). Errors
are the local parameters of the fitted model minus those of the true one in
the fit's frame (:mod:`surfid.fit.local`): for the sphere ``center_x``,
``center_y`` (across the cap axis), ``center_z`` (along it) and ``radius``;
for the cylinder the two axis tilts, the two axis shifts and the radius.
Printed per parameter over the seeds: RMS error, RMS reported stderr, RMS of
error / stderr (calibrated if within 0.7–1.4), the RMS Cramér–Rao bound and
RMSE / CRLB (target ≤ 1.3 for the radius and centre).

The bound (:func:`surfid.fit.crlb.probing_crlb`) is derived from the
simulator's measurement model, not from the fitter: per log sample in
contact the force noise ``e ~ N(0, 0.7² I₃)`` [N] in S moves the contact
point by ``e_z / k`` along the spring and turns the friction-free force
direction by the part of ``R e`` across the normal over ``|F|``; the
offset drift ``b(t)`` enters the same way; free-air samples read ``b + e``.
Nuisance parameters, estimated (the bound is the surface block of the
inverse of the joint Fisher information, a Schur complement): the drift,
piecewise linear through nodes every second, with the simulator's own drift
covariance as prior (:meth:`surfid.sim.SensorNoise.drift_covariance`; a
hybrid bound), and the Coulomb friction coefficient. It is evaluated at the
true contact points, normals, forces and sensor orientations of each
session (``SimTruth``); normals count where the probe slides (friction
force above half of ``mu Fn``). See ``docs/fitting.md``, "Cramér–Rao bound
of a probing session".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from surfid.fit.crlb import probing_crlb  # noqa: E402
from surfid.fit.local import local_parameters  # noqa: E402
from surfid.io import write_log  # noqa: E402
from surfid.pipeline import identify  # noqa: E402
from surfid.robot import forward_kinematics, load_robot  # noqa: E402
from surfid.robot.kinematics import tcp2sensor  # noqa: E402
from surfid.sim import (  # noqa: E402
    SensorNoise,
    load_scene,
    simulate_probing,
    spiral_trajectory,
)

SCENES = {"sphere": "smallcap_sphere", "cylinder": "smallcap_cylinder"}
"""The bundled scenes (``surfid/sim/data``) of each kind."""

DRIFT_NODE_SPACING = 1.0
"""[s] between the drift's nodes in the bound (the drift moves ~5 mN per second)."""


def session_bound(robot, result, true, frame, noise: SensorNoise):
    """The probing CRLB of one simulated session, from its truth (see the module docstring)."""
    tr = result.truth
    log = result.log
    contact = (np.asarray(tr.in_contact, bool) & (np.asarray(tr.normal_force) > 0.5)
               & (np.asarray(tr.surface) >= 0))
    rot = np.asarray(forward_kinematics(robot, log.q, "sensor"))[:, :3, :3]
    fric = np.asarray(tr.friction_force)
    fmag = np.linalg.norm(fric, axis=1)
    mu = 0.1
    sliding = contact & (fmag > 0.5 * mu * np.asarray(tr.normal_force))
    s_dir = -fric / np.maximum(fmag, 1e-12)[:, None]
    push = tcp2sensor(robot, 0.0)[:3, 3] - tcp2sensor(robot, 1.0)[:3, 3]
    t = np.asarray(log.t)
    nodes = np.arange(0.0, t[-1] + DRIFT_NODE_SPACING, DRIFT_NODE_SPACING)
    prior = noise.drift_covariance(nodes) + np.eye(nodes.size) * 1e-6  # (1 mN)² nugget
    free = ~np.asarray(tr.in_contact, bool)
    c = np.flatnonzero(contact)
    fvec = np.asarray(tr.normal_force)[c]
    return probing_crlb(true, tr.point[c], tr.normal[c], rot[c], fvec, t[c],
                        force_sigma=noise.force_sigma, spring_constant=robot.tool.spring_constant,
                        push=push, sliding=sliding[c], sliding_direction=s_dir[c],
                        free_times=t[free], drift_nodes=nodes, drift_prior=prior, frame=frame)


def run(kind: str, seeds, tmp: Path, robot):
    scene = load_scene(SCENES[kind], robot)
    true = scene.surfaces[0].primitive
    traj = spiral_trajectory(robot)
    noise = SensorNoise()
    rows = []
    for seed in seeds:
        t0 = time.perf_counter()
        res = simulate_probing(robot, scene, traj, rng=seed, noise=noise)
        path = tmp / f"{kind}_{seed}.txt"
        write_log(res.log, path, robot, format="exc")
        rep = identify(path, robot=robot, kinds=[kind], seed=seed)
        fits = [f for f in rep.fits if f.kind == kind]
        if not fits:
            rows.append({"seed": seed, "found": False})
            continue
        f = max(fits, key=lambda g: g.n_inliers)
        frame = np.asarray(f.frame)
        err = local_parameters(f.model, frame) - local_parameters(true, frame)
        se = np.sqrt(np.diag(np.asarray(f.covariance)))
        bound = session_bound(robot, res, true, frame, noise)
        rows.append({"seed": seed, "found": True, "names": list(f.param_names),
                     "err": err.tolist(), "stderr": se.tolist(),
                     "crlb": [bound.stderr[n] for n in f.param_names],
                     "time_s": time.perf_counter() - t0})
        print(f"  {kind} seed {seed}: " + ", ".join(
            f"{n} {e * 1e3:+.2f}±{s * 1e3:.2f} (crlb {bound.stderr[n] * 1e3:.2f})"
            for n, e, s in zip(f.param_names, err, se, strict=True)
            if n not in ("tilt_x", "tilt_y")), flush=True)
    return rows


def summarise(kind: str, rows) -> dict:
    ok = [r for r in rows if r.get("found")]
    out = {"kind": kind, "n": len(rows), "found": len(ok), "params": {}}
    if not ok:
        return out
    names = ok[0]["names"]
    err = np.array([r["err"] for r in ok])
    se = np.array([r["stderr"] for r in ok])
    cb = np.array([r["crlb"] for r in ok])
    print(f"\n{kind}: {len(ok)} of {len(rows)} sessions identified")
    print(f"  {'parameter':10s} {'RMSE':>9s} {'RMS se':>9s} {'RMS z':>7s} {'CRLB':>9s} "
          f"{'RMSE/CRLB':>9s}")
    for j, n in enumerate(names):
        scale, unit = (180 / math.pi, "°") if n.startswith("tilt") else (1e3, "mm")
        rmse = float(np.sqrt(np.mean(err[:, j] ** 2)))
        rse = float(np.sqrt(np.mean(se[:, j] ** 2)))
        rz = float(np.sqrt(np.mean((err[:, j] / se[:, j]) ** 2)))
        rc = float(np.sqrt(np.mean(cb[:, j] ** 2)))
        out["params"][n] = {"rmse": rmse, "rms_stderr": rse, "rms_z": rz, "crlb": rc,
                            "ratio": rmse / rc}
        print(f"  {n:10s} {rmse * scale:8.3f}{unit:1s} {rse * scale:8.3f}{unit:1s} {rz:7.2f} "
              f"{rc * scale:8.3f}{unit:1s} {rmse / rc:9.2f}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--kinds", default="sphere,cylinder")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    robot = load_robot("irb2000")
    seeds = range(a.seed0, a.seed0 + a.seeds)
    summary = []
    with tempfile.TemporaryDirectory() as d:
        for kind in a.kinds.split(","):
            summary.append(summarise(kind, run(kind, seeds, Path(d), robot)))
    if a.json:
        a.json.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
