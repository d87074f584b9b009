"""Synthetic probing data for the fitting tests.

The cases of the acceptance list, generated here with plain numpy (nothing
from ``surfid.fit``): true points and normals on a known surface, position
noise N(0, SIGMA_D² I), normals rotated by a rotation vector N(0, SIGMA_N² I)
(the documented model), and optional uniform outliers in the bounding box
with uniformly random normals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from surfid.fit.primitives import Cylinder, Plane, Sphere

MM = 1e-3
DEG = np.pi / 180.0
SIGMA_D = 0.3 * MM  # position noise per axis [m]
SIGMA_N = 3.0 * DEG  # normal noise per tangent axis [rad]
DIST_T = 4.0 * SIGMA_D  # inlier thresholds used throughout
ANGLE_T = 4.0 * SIGMA_N

CASES = (
    "plane_patch",
    "plane_circle",
    "thesis_strip",
    "half_cylinder",
    "hemisphere",
    "cap30",
    "sphere_ring",
)


@dataclass
class Case:
    truth: Plane | Cylinder | Sphere
    clean: np.ndarray  # (m, 3) true surface points of the inliers
    points: np.ndarray  # (n, 3) observed
    normals: np.ndarray  # (n, 3) observed
    is_inlier: np.ndarray  # (n,) bool, True for surface points


def basis(z):
    z = np.asarray(z, float) / np.linalg.norm(z)
    helper = np.eye(3)[np.argmin(np.abs(z))]
    x = helper - (helper @ z) * z
    x /= np.linalg.norm(x)
    return x, np.cross(z, x), z


def rotate_normals(normals, sigma, rng):
    """Rodrigues rotation of each normal by omega ~ N(0, sigma² I3)."""
    omega = rng.normal(0.0, sigma, normals.shape)
    theta = np.linalg.norm(omega, axis=1, keepdims=True)
    k = omega / np.where(theta > 0, theta, 1.0)
    out = (
        normals * np.cos(theta)
        + np.cross(k, normals) * np.sin(theta)
        + k * np.sum(k * normals, axis=1, keepdims=True) * (1 - np.cos(theta))
    )
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def surface_points(name, n, rng):
    """True model, points (n, 3) and outward normals (n, 3) of a case."""
    if name in ("plane_patch", "plane_circle"):
        nz = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
        ex, ey, _ = basis(nz)
        p0 = np.array([0.8, 0.1, 0.3])
        if name == "plane_patch":  # 200 mm square
            uv = rng.uniform(-0.1, 0.1, (n, 2))
        else:  # a circle of radius 100 mm only
            t = rng.uniform(0, 2 * np.pi, n)
            uv = 0.1 * np.column_stack([np.cos(t), np.sin(t)])
        x = p0 + uv[:, :1] * ex + uv[:, 1:] * ey
        return Plane(normal=nz, offset=nz @ p0), x, np.tile(nz, (n, 1))
    if name == "thesis_strip":
        # r = 400 mm horizontal cylinder (axis along y); the tool traces a
        # 150 mm circle, 5 mm wide, in the tangent plane at the top and
        # presses down (-z) onto the cylinder
        r, c0 = 0.4, np.array([1.0, 0.0, 0.2])
        rho = rng.uniform(0.1475, 0.1525, n)
        t = rng.uniform(0, 2 * np.pi, n)
        along, across = rho * np.cos(t), rho * np.sin(t)
        up = np.sqrt(r * r - across**2)
        x = c0 + np.column_stack([across, along, up])
        nrm = np.column_stack([across, np.zeros(n), up]) / r
        return Cylinder(axis_point=c0, axis_direction=[0, 1, 0], radius=r), x, nrm
    if name == "half_cylinder":
        r, c0 = 0.1, np.array([0.5, 0.3, 0.2])
        a = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
        ex, ey, _ = basis(a)
        t = rng.uniform(0, np.pi, n)
        s = rng.uniform(-0.1, 0.1, n)
        nrm = np.cos(t)[:, None] * ex + np.sin(t)[:, None] * ey
        x = c0 + s[:, None] * a + r * nrm
        return Cylinder(axis_point=c0, axis_direction=a, radius=r), x, nrm
    radius = {"hemisphere": 0.1, "cap30": 0.15, "sphere_ring": 0.15}[name]
    c0 = np.array([0.6, -0.2, 0.1])
    ex, ey, ez = basis([0.1, 0.2, 1.0])
    phi = rng.uniform(0, 2 * np.pi, n)
    if name == "sphere_ring":  # one planar ring at 60° from the pole
        theta = np.full(n, 60 * DEG)
    else:  # area-uniform cap of half-angle 90° or 30°
        tmax = 90 * DEG if name == "hemisphere" else 30 * DEG
        theta = np.arccos(rng.uniform(np.cos(tmax), 1.0, n))
    st = np.sin(theta)
    nrm = (st * np.cos(phi))[:, None] * ex + (st * np.sin(phi))[:, None] * ey
    nrm += np.cos(theta)[:, None] * ez
    return Sphere(center=c0, radius=radius), c0 + radius * nrm, nrm


def make_case(name, n, seed, outlier_fraction=0.0):
    rng = np.random.default_rng(seed)
    k = int(round(outlier_fraction * n))
    truth, x, nrm = surface_points(name, n - k, rng)
    pts = x + rng.normal(0.0, SIGMA_D, x.shape)
    nob = rotate_normals(nrm, SIGMA_N, rng)
    if k:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        out_p = rng.uniform(lo, hi, (k, 3))
        out_n = rng.normal(size=(k, 3))
        out_n /= np.linalg.norm(out_n, axis=1, keepdims=True)
        order = rng.permutation(n)
        pts = np.vstack([pts, out_p])[order]
        nob = np.vstack([nob, out_n])[order]
        is_in = np.r_[np.ones(n - k, bool), np.zeros(k, bool)][order]
        clean = np.vstack([x, np.full((k, 3), np.nan)])[order][is_in]
    else:
        is_in = np.ones(n, bool)
        clean = x
    return Case(truth, clean, pts, nob, is_in)


def local_errors(kind, estimate, truth, frame):
    """Estimate minus truth in the local parameters of ``frame`` (docs/fitting.md),
    computed here independently of surfid.fit.local."""
    r, o = frame[:3, :3], frame[:3, 3]
    if kind == "plane":
        n = r.T @ estimate.normal
        c_est = estimate.offset - estimate.normal @ o
        c_true = truth.offset - truth.normal @ o
        return np.array([n[0] / n[2], n[1] / n[2], c_est - c_true])
    if kind == "cylinder":
        a = r.T @ estimate.axis_direction
        a = a if a[2] > 0 else -a
        p = r.T @ (estimate.axis_point - o)
        q = p - p[2] / a[2] * a  # where the axis crosses the frame's xy plane
        return np.array(
            [a[0] / a[2], a[1] / a[2], q[0], q[1], estimate.radius - truth.radius]
        )
    c = r.T @ (estimate.center - truth.center)
    return np.array([c[0], c[1], c[2], estimate.radius - truth.radius])


class _Synth:
    """Namespace handed to tests by the ``synth`` fixture."""

    SIGMA_D = SIGMA_D
    SIGMA_N = SIGMA_N
    DIST_T = DIST_T
    ANGLE_T = ANGLE_T
    CASES = CASES
    make_case = staticmethod(make_case)
    local_errors = staticmethod(local_errors)
    surface_points = staticmethod(surface_points)
    rotate_normals = staticmethod(rotate_normals)


@pytest.fixture(scope="session")
def synth():
    return _Synth


def pytest_generate_tests(metafunc):
    if "case_name" in metafunc.fixturenames:
        metafunc.parametrize("case_name", CASES)
