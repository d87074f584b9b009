
"""Accuracy, robustness, calibration and speed of surface fitting (surfid.fit).

Run ``python benchmarks/bench_fit.py`` (full: 500 seeds for accuracy, 20 for
robustness at N = 2000 and 20000) or ``--quick`` (fewer seeds, smaller speed
runs). Everything is printed; nothing is asserted.

Cases (docs/fitting.md): full plane patch, plane seen along a circle, the
thesis strip, a half cylinder, a hemisphere, a 30° spherical cap, a sphere
seen along one planar ring. Noise: 0.3 mm per axis on positions; normals
rotated by a rotation vector N(0, (3°)² I₃) (the model of
:func:`surfid.fit.perturb_normals`, also used by the CRLB).

Anchors, timed in the same run on the same data: Open3D ``segment_plane``
(plane), pyransac3d (all kinds), engeom ``*.from_consensus`` (all kinds).
Install them with ``pip install pyransac3d engeom`` (open3d is a dependency).
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from surfid.errors import FitError
from surfid.fit import (
    PARAM_GROUPS,
    PARAM_NAMES,
    crlb,
    fit_cylinder,
    fit_plane,
    fit_sphere,
    fit_surface,
    local_parameters,
    perturb_normals,
)
from surfid.fit.primitives import Cylinder, Plane, Sphere

MM, DEG = 1e-3, math.pi / 180
SIGMA_D, SIGMA_N = 0.3 * MM, 3.0 * DEG
DIST_T, ANGLE_T = 4 * SIGMA_D, 4 * SIGMA_N
CASES = (
    "plane_patch",
    "plane_circle",
    "thesis_strip",
    "half_cylinder",
    "hemisphere",
    "cap30",
    "sphere_ring",
)
FITTERS = {"plane": fit_plane, "cylinder": fit_cylinder, "sphere": fit_sphere}


# ----------------------------------------------------------------------------- data


def _basis(z):
    z = np.asarray(z, float) / np.linalg.norm(z)
    e = np.eye(3)[np.argmin(np.abs(z))]
    x = e - (e @ z) * z
    x /= np.linalg.norm(x)
    return x, np.cross(z, x), z


def surface(name: str, n: int, rng: np.random.Generator):
    """True model, surface points (n, 3) and outward normals (n, 3)."""
    if name.startswith("plane"):
        nz = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
        ex, ey, _ = _basis(nz)
        p0 = np.array([0.8, 0.1, 0.3])
        if name == "plane_patch":
            uv = rng.uniform(-0.1, 0.1, (n, 2))
        else:
            t = rng.uniform(0, 2 * np.pi, n)
            uv = 0.1 * np.column_stack([np.cos(t), np.sin(t)])
        return (
            Plane.from_point_normal(p0, nz),
            p0 + uv[:, :1] * ex + uv[:, 1:] * ey,
            np.tile(nz, (n, 1)),
        )
    if name == "thesis_strip":
        r, c0 = 0.4, np.array([1.0, 0.0, 0.2])
        rho, t = rng.uniform(0.1475, 0.1525, n), rng.uniform(0, 2 * np.pi, n)
        along, across = rho * np.cos(t), rho * np.sin(t)
        up = np.sqrt(r * r - across**2)
        x = c0 + np.column_stack([across, along, up])
        return (
            Cylinder(axis_point=c0, axis_direction=[0, 1, 0], radius=r),
            x,
            np.column_stack([across, np.zeros(n), up]) / r,
        )
    if name == "half_cylinder":
        r, c0 = 0.1, np.array([0.5, 0.3, 0.2])
        a = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
        ex, ey, _ = _basis(a)
        t, s = rng.uniform(0, np.pi, n), rng.uniform(-0.1, 0.1, n)
        nrm = np.cos(t)[:, None] * ex + np.sin(t)[:, None] * ey
        return (
            Cylinder(axis_point=c0, axis_direction=a, radius=r),
            c0 + s[:, None] * a + r * nrm,
            nrm,
        )
    radius = {"hemisphere": 0.1, "cap30": 0.15, "sphere_ring": 0.15}[name]
    c0 = np.array([0.6, -0.2, 0.1])
    ex, ey, ez = _basis([0.1, 0.2, 1.0])
    phi = rng.uniform(0, 2 * np.pi, n)
    if name == "sphere_ring":
        theta = np.full(n, 60 * DEG)
    else:
        tmax = 90 * DEG if name == "hemisphere" else 30 * DEG
        theta = np.arccos(rng.uniform(np.cos(tmax), 1.0, n))
    st = np.sin(theta)
    nrm = (
        (st * np.cos(phi))[:, None] * ex
        + (st * np.sin(phi))[:, None] * ey
        + np.cos(theta)[:, None] * ez
    )
    return Sphere(center=c0, radius=radius), c0 + radius * nrm, nrm


@dataclass
class Data:
    truth: Plane | Cylinder | Sphere
    clean: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    is_inlier: np.ndarray


def make(name: str, n: int, seed: int, outliers: float = 0.0) -> Data:
    rng = np.random.default_rng(seed)
    k = int(round(outliers * n))
    truth, x, nrm = surface(name, n - k, rng)
    pts = x + rng.normal(0.0, SIGMA_D, x.shape)
    nob = perturb_normals(nrm, SIGMA_N, rng)
    is_in = np.ones(n - k, bool)
    if k:
        lo, hi = pts.min(0), pts.max(0)
        on = rng.normal(size=(k, 3))
        pts = np.vstack([pts, rng.uniform(lo, hi, (k, 3))])
        nob = np.vstack([nob, on / np.linalg.norm(on, axis=1, keepdims=True)])
        is_in = np.r_[is_in, np.zeros(k, bool)]
    return Data(truth, x, pts, nob, is_in)


# ----------------------------------------------------------------------------- metrics


def errors(model, truth, frame) -> np.ndarray:
    """Estimate minus truth in the local parameters of ``frame``."""
    return local_parameters(model, frame) - local_parameters(truth, frame)


def grouped(kind: str, values: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """|error of each physical group| / its RMS bound."""
    names = PARAM_NAMES[kind]
    out = []
    for members in PARAM_GROUPS[kind].values():
        idx = [names.index(m) for m in members]
        out.append(np.sqrt(np.sum(values[idx] ** 2) / np.sum(np.diag(cov)[idx])))
    return np.array(out)


def ideal_reference(kind, cov, draws=20000, seed=0):
    """Median / p90 of worst |z| (per parameter and per group) for an
    efficient, unbiased estimator with covariance = CRLB (Monte Carlo)."""
    rng = np.random.default_rng(seed)
    ok = np.all(np.isfinite(cov))
    if not ok:
        return (math.nan,) * 4
    e = rng.multivariate_normal(np.zeros(cov.shape[0]), cov, size=draws)
    z = np.abs(e) / np.sqrt(np.diag(cov))
    worst = z.max(axis=1)
    g = np.array([grouped(kind, row, cov).max() for row in e[:4000]])
    return (
        np.median(worst),
        np.percentile(worst, 90),
        np.median(g),
        np.percentile(g, 90),
    )


def fmt_row(cols, widths):
    return "  ".join(
        str(c).rjust(w) if i else str(c).ljust(w)
        for i, (c, w) in enumerate(zip(cols, widths, strict=True))
    )


# ----------------------------------------------------------------------------- sections


def accuracy(seeds: int, n: int) -> None:
    print(
        f"\n== Accuracy, outlier-free, N = {n}, {seeds} seeds (fit_<kind>, RANSAC + refine)"
    )
    print("   RMSE/CRLB target <= 1.1; calibration RMS(error/stderr) target 0.9-1.1;")
    print(
        f"   sampling scatter of either at {seeds} seeds ~ {1 / math.sqrt(2 * seeds):.3f}"
    )
    widths = (14, 10, 12, 11, 11, 9)
    print(fmt_row(("case", "param", "CRLB", "RMSE/CRLB", "calib", "flagged"), widths))
    summary = []
    for name in CASES:
        z_b, z_f, flags, times, cpu = [], [], [], [], []
        for seed in range(seeds):
            d = make(name, n, seed)
            bound = crlb(d.truth, d.clean, sigma_d=SIGMA_D, sigma_n=SIGMA_N)
            c0 = time.process_time()
            t0 = time.perf_counter()
            fit = FITTERS[d.truth.kind](
                d.points,
                d.normals,
                distance_threshold=DIST_T,
                angle_threshold=ANGLE_T,
                rng=seed,
            )
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            e = errors(fit.model, d.truth, bound.frame)
            z_b.append(e / np.sqrt(np.diag(bound.covariance)))
            z_f.append(e / np.array([fit.stderr[k] for k in fit.param_names]))
            flags.append(fit.poorly_determined)
        ratio = np.sqrt(np.mean(np.square(z_b), axis=0))
        calib = np.sqrt(np.mean(np.square(z_f), axis=0))
        names = PARAM_NAMES[d.truth.kind]
        for j, p in enumerate(names):
            se = bound.stderr[p]
            shown = (
                f"{se / DEG:.4f} deg" if p.startswith("tilt") else f"{se / MM:.4f} mm"
            )
            frac = np.mean([p in f for f in flags])
            print(
                fmt_row(
                    (
                        name if j == 0 else "",
                        p,
                        shown,
                        f"{ratio[j]:.3f}",
                        f"{calib[j]:.3f}",
                        f"{frac:.0%}",
                    ),
                    widths,
                )
            )
        gs = bound.grouped_stderr()
        print(
            fmt_row(
                (
                    "",
                    "groups",
                    ", ".join(
                        f"{g} {v / DEG:.4f} deg"
                        if g in ("axis", "normal")
                        else f"{g} {v / MM:.4f} mm"
                        for g, v in gs.items()
                    ),
                    "",
                    "",
                    "",
                ),
                (14, 10, 12, 0, 0, 0),
            )
        )
        print(
            fmt_row(
                (
                    "",
                    "time",
                    f"{np.median(times) * 1e3:.1f} ms",
                    f"cpu {np.median(cpu) * 1e3:.1f} ms",
                    f"p90 {np.percentile(times, 90) * 1e3:.1f} ms",
                    "",
                ),
                widths,
            )
        )
        summary.append(
            (
                name,
                ratio.max(),
                calib.min(),
                calib.max(),
                np.median(times),
                np.median(cpu),
            )
        )
    print(
        "   summary: worst RMSE/CRLB per case: "
        + ", ".join(f"{s[0]} {s[1]:.3f}" for s in summary)
    )
    print(
        "            calibration range per case: "
        + ", ".join(f"{s[0]} {s[2]:.3f}-{s[3]:.3f}" for s in summary)
    )
    print(
        "            median time per fit (wall / cpu ms, target <= 20 ms): "
        + ", ".join(f"{s[0]} {s[4] * 1e3:.1f}/{s[5] * 1e3:.1f}" for s in summary)
    )


def robust(seeds: int, sizes: tuple[int, ...]) -> None:
    print(
        f"\n== Robustness: 20 % uniform outliers (positions in the bounding box, random normals), "
        f"{seeds} seeds, fit_surface over all kinds"
    )
    print(
        "   worst |error|/CRLB per seed, over single parameters and over physical groups"
    )
    print(
        "   (normal/axis angle, axis position, centre, offset, radius); 'ideal' = an efficient"
    )
    print(
        "   unbiased estimator with covariance = CRLB (Monte Carlo); "
        "targets: median <= 1.3, p90 <= 2.5"
    )
    widths = (14, 6, 6, 6, 8, 18, 18, 18, 18, 8)
    print(
        fmt_row(
            (
                "case",
                "N",
                "kind",
                "gross",
                "recall",
                "param med/p90",
                "ideal",
                "group med/p90",
                "ideal",
                "time",
            ),
            widths,
        )
    )
    for n in sizes:
        pooled_p, pooled_g = [], []
        for name in CASES:
            wrong = gross = 0
            recall, worst_p, worst_g, times = [], [], [], []
            cov = None
            for seed in range(seeds):
                d = make(name, n, 10_000 + seed, outliers=0.2)
                bound = crlb(d.truth, d.clean, sigma_d=SIGMA_D, sigma_n=SIGMA_N)
                cov = bound.covariance
                t0 = time.perf_counter()
                try:
                    fit = fit_surface(
                        d.points,
                        d.normals,
                        distance_threshold=DIST_T,
                        angle_threshold=ANGLE_T,
                        rng=seed,
                    )
                except FitError:
                    wrong += 1
                    continue
                times.append(time.perf_counter() - t0)
                if fit.kind != d.truth.kind:
                    wrong += 1
                    continue
                recall.append(np.mean(fit.inliers[d.is_inlier]))
                e = errors(fit.model, d.truth, bound.frame)
                z = np.abs(e) / np.sqrt(np.diag(cov))
                gross += int(z.max() > 10)
                worst_p.append(z.max())
                worst_g.append(grouped(d.truth.kind, e, cov).max())
            pooled_p += worst_p
            pooled_g += worst_g
            ip50, ip90, ig50, ig90 = ideal_reference(d.truth.kind, cov)
            print(
                fmt_row(
                    (
                        name,
                        n,
                        f"{wrong}",
                        f"{gross}",
                        f"{min(recall):.4f}",
                        f"{np.median(worst_p):.2f}/{np.percentile(worst_p, 90):.2f}",
                        f"{ip50:.2f}/{ip90:.2f}",
                        f"{np.median(worst_g):.2f}/{np.percentile(worst_g, 90):.2f}",
                        f"{ig50:.2f}/{ig90:.2f}",
                        f"{np.median(times) * 1e3:.0f} ms",
                    ),
                    widths,
                )
            )
        print(
            fmt_row(
                (
                    "pooled",
                    n,
                    "",
                    "",
                    "",
                    f"{np.median(pooled_p):.2f}/{np.percentile(pooled_p, 90):.2f}",
                    "",
                    f"{np.median(pooled_g):.2f}/{np.percentile(pooled_g, 90):.2f}",
                    "",
                    "",
                ),
                widths,
            )
        )
    print("   'kind' counts wrong kinds or failures; 'gross' counts errors > 10 x CRLB")


# ----------------------------------------------------------------------------- speed


def _timed(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    if repeats > 1:
        fn()  # warm-up (skipped for single, slow runs)
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _orient(n, ref):
    n = np.asarray(n, float)
    return -n if n @ ref < 0 else n


def _anchor_models(kind, truth, d, n, quick, timed=True):
    """Yield (tool, seconds, model or None, note) for the anchors."""
    pts = d.points
    try:
        import engeom.geom3 as g3
    except ImportError:  # pragma: no cover - optional
        g3 = None
    try:
        import pyransac3d as pyrsc
    except ImportError:  # pragma: no cover - optional
        pyrsc = None
    reps = (1 if n > 50_000 else 3) if timed else 0

    def _timeit(fn, repeats):  # untimed single run when not `timed`
        if repeats and timed:
            return _timed(fn, repeats)
        return math.nan, fn()

    if kind == "plane":
        import open3d as o3d

        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        o3d.utility.random.seed(0)
        t, (m, _) = _timeit(lambda: cloud.segment_plane(DIST_T, 3, 1000), 3)
        nn = np.asarray(m[:3])
        off = -m[3] / np.linalg.norm(nn)
        nn = nn / np.linalg.norm(nn)
        if nn @ truth.normal < 0:
            nn, off = -nn, -off
        yield (
            "open3d segment_plane",
            t,
            Plane(normal=nn, offset=off),
            "3-pt RANSAC, 1000 it max",
        )
        if g3 is not None:
            t, pl = _timeit(lambda: g3.Plane3.from_consensus(pts, DIST_T, seed=0), reps)
            nn = np.array([pl.normal.x, pl.normal.y, pl.normal.z])
            off = pl.d
            if nn @ truth.normal < 0:
                nn, off = -nn, -off
            yield "engeom Plane3", t, Plane(normal=nn, offset=off), "MAGSAC++"
        if pyrsc is not None:
            random.seed(0)
            np.random.seed(0)  # noqa: NPY002 - pyransac3d uses the global RNG
            t, res = _timeit(
                lambda: pyrsc.Plane().fit(pts, thresh=DIST_T, maxIteration=1000), 1
            )
            eq = np.asarray(res.equation, float)
            nn, off = eq[:3], -eq[3]
            s = np.linalg.norm(nn)
            nn, off = nn / s, off / s
            if nn @ truth.normal < 0:
                nn, off = -nn, -off
            yield "pyransac3d Plane", t, Plane(normal=nn, offset=off), "1000 it"
        return
    if kind == "cylinder":
        if g3 is not None:
            t, cy = _timeit(
                lambda: g3.Cylinder3.from_consensus(pts, d.normals, DIST_T, seed=0),
                reps,
            )
            c = np.array([cy.center.x, cy.center.y, cy.center.z])
            a = np.array([cy.direction.x, cy.direction.y, cy.direction.z])
            yield (
                "engeom Cylinder3",
                t,
                Cylinder(axis_point=c, axis_direction=a, radius=cy.r),
                "MAGSAC++, normals for the axis",
            )
        if pyrsc is not None:
            iters = 1000 if n <= 50_000 else (100 if quick else 200)
            random.seed(0)
            np.random.seed(0)  # noqa: NPY002 - pyransac3d uses the global RNG
            t, res = _timeit(
                lambda: pyrsc.Cylinder().fit(pts, thresh=DIST_T, maxIteration=iters), 1
            )
            try:
                model = Cylinder(
                    axis_point=res.center, axis_direction=res.axis, radius=res.radius
                )
            except ValueError:
                model = None
            yield "pyransac3d Cylinder", t, model, f"{iters} it"
        return
    if g3 is not None:
        t, sp = _timeit(lambda: g3.Sphere3.from_consensus(pts, DIST_T, seed=0), reps)
        yield (
            "engeom Sphere3",
            t,
            Sphere(center=[sp.center.x, sp.center.y, sp.center.z], radius=sp.r),
            "MAGSAC++",
        )
    if pyrsc is not None:
        random.seed(0)
        np.random.seed(0)  # noqa: NPY002 - pyransac3d uses the global RNG
        t, res = _timeit(
            lambda: pyrsc.Sphere().fit(pts, thresh=DIST_T, maxIteration=1000), 1
        )
        yield (
            "pyransac3d Sphere",
            t,
            Sphere(center=res.center, radius=res.radius),
            "1000 it",
        )


def speed(sizes: tuple[int, ...], quick: bool) -> None:
    def n_seeds(n: int) -> int:
        if n > 50_000:
            return 1 if quick else 3
        return 3 if quick else 20

    print(
        "\n== Speed and accuracy against anchors (20 % outliers, same data, same run)"
    )
    print(
        "   time = best of repeats on the first data set [ms]; accuracy over "
        f"{n_seeds(2000)} data sets at N <= 20000, {n_seeds(10**6)} above:"
    )
    print(
        "   err/CRLB = RMS over data sets of the worst |group error| / group CRLB; errors = RMS"
    )
    print(
        "   group errors (normal/axis angle [deg]; offset, axis position, centre, radius [mm])"
    )
    widths = (9, 7, 21, 10, 8, 9, 50)
    print(
        fmt_row(("kind", "N", "tool", "time ms", "ratio", "err/CRLB", "errors"), widths)
    )
    cases = {
        "plane": "plane_patch",
        "cylinder": "half_cylinder",
        "sphere": "hemisphere",
    }
    for kind, name in cases.items():
        for n in sizes:
            results: dict[str, dict] = {}
            for k in range(n_seeds(n)):
                d = make(name, n, 77 + k, outliers=0.2)
                bound = crlb(d.truth, d.clean, sigma_d=SIGMA_D, sigma_n=SIGMA_N)
                reps = (2 if n > 50_000 else 5) if k == 0 else 0

                def ours(d=d, kind=kind):
                    return FITTERS[kind](
                        d.points,
                        d.normals,
                        distance_threshold=DIST_T,
                        angle_threshold=ANGLE_T,
                        rng=0,
                    )

                if reps:
                    t_ours, fit = _timed(ours, reps)
                else:
                    t_ours, fit = math.nan, ours()
                rows = [("surfid fit_" + kind, t_ours, fit.model, "")]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    rows += list(
                        _anchor_models(kind, d.truth, d, n, quick, timed=k == 0)
                    )
                for tool, t, model, note in rows:
                    r = results.setdefault(
                        tool, {"t": t, "note": note, "g": [], "e": [], "fail": 0}
                    )
                    if model is None:
                        r["fail"] += 1
                        continue
                    e = errors(model, d.truth, bound.frame)
                    r["g"].append(grouped(kind, e, bound.covariance).max())
                    names = PARAM_NAMES[kind]
                    r["e"].append(
                        [
                            float(
                                np.sqrt(np.sum(e[[names.index(m) for m in mem]] ** 2))
                            )
                            for mem in PARAM_GROUPS[kind].values()
                        ]
                    )
            t_ref = results["surfid fit_" + kind]["t"]
            for tool, r in results.items():
                if not r["g"]:
                    print(
                        fmt_row(
                            (
                                kind,
                                n,
                                tool,
                                f"{r['t'] * 1e3:.1f}",
                                "",
                                "failed",
                                r["note"],
                            ),
                            widths,
                        )
                    )
                    continue
                rms_e = np.sqrt(np.mean(np.square(r["e"]), axis=0))
                parts = [
                    f"{g} {v / DEG:.4f}"
                    if g in ("normal", "axis")
                    else f"{g} {v / MM:.4f}"
                    for g, v in zip(PARAM_GROUPS[kind], rms_e, strict=True)
                ]
                if tool.startswith("surfid"):
                    ratio = ""
                elif tool.startswith("open3d"):
                    ratio = f"{t_ref / r['t']:.2f}x"  # ours / open3d (target <= 2)
                else:
                    ratio = f"{r['t'] / t_ref:.1f}x"  # theirs / ours
                fail = f"  ({r['fail']} failed)" if r["fail"] else ""
                print(
                    fmt_row(
                        (
                            kind,
                            n,
                            tool,
                            f"{r['t'] * 1e3:.1f}",
                            ratio,
                            f"{np.sqrt(np.mean(np.square(r['g']))):.2f}",
                            "; ".join(parts)
                            + (f"  [{r['note']}]" if r["note"] else "")
                            + fail,
                        ),
                        widths,
                    )
                )
    print(
        "   ratio: for open3d, surfid time / open3d time (target <= 2); otherwise anchor time /"
    )
    print(
        "   surfid time (target >= 10 against engeom for cylinder and sphere at 200 000 points)"
    )


def thesis_strip_anchors() -> None:
    print(
        "\n== The thesis strip (N = 2000, 20 % outliers): axis error [deg] of each tool, 5 seeds"
    )
    import engeom.geom3 as g3
    import pyransac3d as pyrsc

    rows: dict[str, list[float]] = {"surfid": [], "engeom": [], "pyransac3d": []}
    crl = []
    for seed in range(5):
        d = make("thesis_strip", 2000, 500 + seed, outliers=0.2)
        bound = crlb(d.truth, d.clean, sigma_d=SIGMA_D, sigma_n=SIGMA_N)
        crl.append(bound.grouped_stderr()["axis"] / DEG)
        a0 = d.truth.axis_direction
        fit = fit_cylinder(
            d.points,
            d.normals,
            distance_threshold=DIST_T,
            angle_threshold=ANGLE_T,
            rng=seed,
        )
        rows["surfid"].append(
            math.degrees(math.acos(min(1.0, abs(fit.model.axis_direction @ a0))))
        )
        cy = g3.Cylinder3.from_consensus(d.points, d.normals, DIST_T, seed=seed)
        a = np.array([cy.direction.x, cy.direction.y, cy.direction.z])
        rows["engeom"].append(
            math.degrees(math.acos(min(1.0, abs(a @ a0) / np.linalg.norm(a))))
        )
        random.seed(seed)
        np.random.seed(seed)  # noqa: NPY002 - pyransac3d uses the global RNG
        res = pyrsc.Cylinder().fit(d.points, thresh=DIST_T, maxIteration=1000)
        a = np.asarray(res.axis, float)
        rows["pyransac3d"].append(
            math.degrees(math.acos(min(1.0, abs(a @ a0) / np.linalg.norm(a))))
        )
    print(f"   CRLB of the axis angle: {np.mean(crl):.4f} deg")
    for tool, vals in rows.items():
        print(f"   {tool:11s} " + "  ".join(f"{v:8.4f}" for v in vals))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--quick", action="store_true", help="fewer seeds and smaller speed runs"
    )
    parser.add_argument(
        "--sections",
        default="accuracy,robust,speed,strip",
        help="comma-separated subset of accuracy,robust,speed,strip",
    )
    args = parser.parse_args(argv)
    sections = set(args.sections.split(","))
    t0 = time.perf_counter()
    print(
        f"surfid fitting benchmark ({'quick' if args.quick else 'full'}); numpy {np.__version__}"
    )
    if "accuracy" in sections:
        accuracy(50 if args.quick else 500, 2000)
    if "robust" in sections:
        robust(10 if args.quick else 20, (2000,) if args.quick else (2000, 20000))
    if "speed" in sections:
        speed((2000, 20000) if args.quick else (2000, 200000), args.quick)
    if "strip" in sections:
        thesis_strip_anchors()
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
