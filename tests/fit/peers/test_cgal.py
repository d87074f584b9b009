"""CGAL's Efficient RANSAC shape-detection tests, re-created for surfid.

Source: CGAL/cgal, ``Shape_detection/test/Shape_detection/`` (files read:
``test_efficient_RANSAC_plane_parameters.cpp``,
``test_efficient_RANSAC_cylinder_parameters.cpp``,
``test_efficient_RANSAC_sphere_parameters.cpp``,
``test_efficient_RANSAC_{plane,cylinder,sphere}_connected_component.cpp`` and
the generators in ``include/test_efficient_RANSAC_generators.h``; see
``data/README.md`` for the commits). The generators are re-written here with
seeded numpy from their description; no CGAL code is used.

Common to CGAL's cases: points with exact normals (no noise), ``epsilon``
0.002 (distance), ``normal_threshold`` 0.9 (cosine: 25.8°), ``min_points``
and ``cluster_epsilon``; ``detect`` returns every shape it finds. A round
succeeds when exactly one shape (or the expected number) of the right type is
found and its parameters are within the tolerances; a test passes when at
least 8 of 10 rounds succeed. Here: :func:`surfid.fit.extract_surfaces` with
all three kinds (so model selection must also pick the right kind),
``distance_threshold = epsilon``, ``angle_threshold = arccos(0.9)``,
``min_inliers = min_points`` and, for the connected-component tests,
``connectivity_radius = cluster_epsilon``; every other setting is surfid's
default. CGAL runs 10 rounds (the second half with outliers, or with the
second cluster_epsilon) and needs 8 successes; here 4 rounds (2 + 2, to keep
the suite fast) and surfid must pass **every** one. CGAL runs each test in
float, double and exact kernels; here rounds alternate between float64 data
and data rounded to float32.
"""

from __future__ import annotations

import numpy as np
import pytest

from surfid.fit import extract_surfaces

EPSILON = 0.002  # CGAL parameters.epsilon [m]
ANGLE = float(np.arccos(0.9))  # CGAL parameters.normal_threshold = 0.9
ROUNDS = 4  # CGAL: 10 rounds, 8 must succeed; here 4, all must (time)
BOX = 10.0  # CGAL's Bbox_3(-10, -10, -10, 10, 10, 10)


def _random_unit(rng):
    """CGAL random_normal: uniform in [-1, 1]^3, rejected if |v|² < 0.001,
    normalised."""
    while True:
        v = rng.uniform(-1.0, 1.0, 3)
        if v @ v >= 0.001:
            return v / np.linalg.norm(v)


def _random_units(rng, n):
    out = np.array([_random_unit(rng) for _ in range(n)])
    return out


def _outliers(rng, n):
    """CGAL random_pwn_in(bbox): uniform positions in the box, random normals."""
    return rng.uniform(-BOX, BOX, (n, 3)), _random_units(rng, n)


def _parallelogram(rng, n):
    """sample_random_parallelogram_in_box: three random corners p0, p1, p2 in
    the box with |p1-p0|, |p2-p0| >= 2 and |a x b|² >= 0.2 for the unit edge
    directions; points p0 + s (p1 - p0) + t (p2 - p0), s, t ~ U(0, 1); plane
    normal a x b, CGAL distance d = -p0 . n."""
    while True:
        p = rng.uniform(-BOX, BOX, (3, 3))
        a, b = p[1] - p[0], p[2] - p[0]
        if a @ a < 4.0 or b @ b < 4.0:
            continue
        nrm = np.cross(a / np.linalg.norm(a), b / np.linalg.norm(b))
        if nrm @ nrm >= 0.2:
            break
    nrm /= np.linalg.norm(nrm)
    s, t = rng.uniform(0, 1, (n, 1)), rng.uniform(0, 1, (n, 1))
    return p[0] + s * a + t * b, np.tile(nrm, (n, 1)), nrm, -(p[0] @ nrm)


def _cylinder_points(rng, n, center, axis, radius, half_length):
    """sample_cylinder: normal = random vector minus its axial part (rejected
    below |.|² 1e-4), normalised; l ~ U(-length, length); p = c + l a + r n."""
    nrm = []
    while len(nrm) < n:
        w = rng.uniform(-1.0, 1.0, 3)
        w -= (w @ axis) * axis
        if w @ w < 1e-4:
            continue
        nrm.append(w / np.linalg.norm(w))
    nrm = np.array(nrm)
    ell = rng.uniform(-half_length, half_length, (n, 1))
    return center + ell * axis + radius * nrm, nrm


def _random_cylinder(rng, n):
    """sample_random_cylinder: axis random, radius U(0.5, 5), length U(0.2, 10),
    centre s u + t v in the plane through the origin normal to the axis,
    s, t ~ U(-5, 5)."""
    axis = _random_unit(rng)
    radius = rng.uniform(0.5, 5.0)
    length = rng.uniform(0.2, 10.0)
    u = _random_unit(rng)
    v = np.cross(u, axis)
    v /= np.linalg.norm(v)
    u = np.cross(v, axis)
    center = rng.uniform(-5, 5) * u + rng.uniform(-5, 5) * v
    x, nrm = _cylinder_points(rng, n, center, axis, radius, length)
    return x, nrm, center, axis, radius


def _random_sphere(rng, n, radius=0.0):
    """sample_random_sphere_in_box: radius U(0.01, 5) when given 0, else
    U(radius/10, radius); centre uniform in the box; directions: uniform in
    [-1, 1]^3 normalised; p = c + r d, normal d."""
    if radius < 1e-5:
        radius = rng.uniform(0.01, 5.0)
    else:
        radius = rng.uniform(radius / 10, radius)
    center = rng.uniform(-BOX, BOX, 3)
    d = rng.uniform(-1.0, 1.0, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return center + radius * d, d, center, radius


def _precision(x, n, i):
    """Odd rounds: the data rounded to float32 (CGAL's float kernel)."""
    if i % 2:
        x = x.astype(np.float32).astype(np.float64)
        n = n.astype(np.float32).astype(np.float64)
    return x, n


def _detect(x, n, i, min_points, cluster_epsilon=None):
    return extract_surfaces(
        x,
        n,
        distance_threshold=EPSILON,
        angle_threshold=ANGLE,
        min_inliers=min_points,
        connectivity_radius=cluster_epsilon,
        rng=i,
    )


def test_plane_parameters():
    """CGAL test_plane_parameters: 1000 points on a random parallelogram,
    plus 500 outliers in the second half of the rounds; min_points 100,
    cluster_epsilon 1 (large: only the parameters are tested). Pass: one
    plane, |n . n_true| >= 0.98, |d - sign d_true| <= 0.02."""
    rng = np.random.default_rng(12001)
    failures = []
    for i in range(ROUNDS):
        x, n, n_true, d_true = _parallelogram(rng, 1000)
        if i >= ROUNDS // 2:
            xo, no = _outliers(rng, 500)
            x, n = np.vstack([x, xo]), np.vstack([n, no])
        x, n = _precision(x, n, i)
        fits = _detect(x, n, i, 100, 1.0)
        kinds = [f.kind for f in fits]
        if kinds != ["plane"]:
            failures.append((i, kinds))
            continue
        m = fits[0].model
        phi = float(m.normal @ n_true)
        d = -m.offset  # CGAL: n . x + d = 0; surfid: n . x = offset
        if abs(phi) < 0.98 or abs(d - np.sign(phi) * d_true) > 0.02:
            failures.append((i, phi, d, d_true))
    assert not failures


def test_cylinder_parameters():
    """CGAL test_cylinder_parameters: 1000 points on a random cylinder (radius
    0.5-5 m, half-length 0.2-10 m), 500 outliers in the second half of the
    rounds; min_points 100.
    Pass: one cylinder, |r - r_true| <= 0.02, ||a . a_true| - 1| <= 0.02 and
    the axis point projected onto the plane through the origin normal to the
    true axis within 0.02 of the true centre (squared length <= 0.0004)."""
    rng = np.random.default_rng(12002)
    failures = []
    for i in range(ROUNDS):
        x, n, c_true, a_true, r_true = _random_cylinder(rng, 1000)
        if i >= ROUNDS // 2:
            xo, no = _outliers(rng, 500)
            x, n = np.vstack([x, xo]), np.vstack([n, no])
        x, n = _precision(x, n, i)
        fits = _detect(x, n, i, 100, 1.0)
        kinds = [f.kind for f in fits]
        if kinds != ["cylinder"]:
            failures.append((i, kinds))
            continue
        m = fits[0].model
        pos = np.asarray(m.axis_point) - (np.asarray(m.axis_point) @ a_true) * a_true
        if (
            abs(r_true - m.radius) > 0.02
            or abs(abs(a_true @ m.axis_direction) - 1.0) > 0.02
            or np.sum((pos - c_true) ** 2) > 0.0004
        ):
            failures.append((i, m.radius, r_true))
    assert not failures


def test_sphere_parameters():
    """CGAL test_sphere_parameters: 1000 points on a random sphere (radius
    0.01-5 m, centre in the box), 500 outliers in the second half of the
    rounds; min_points 100.
    Pass: one sphere, |r - r_true| <= 0.02, centre within 0.02 (squared
    length <= 0.0004)."""
    rng = np.random.default_rng(12003)
    failures = []
    for i in range(ROUNDS):
        x, n, c_true, r_true = _random_sphere(rng, 1000)
        if i >= ROUNDS // 2:
            xo, no = _outliers(rng, 500)
            x, n = np.vstack([x, xo]), np.vstack([n, no])
        x, n = _precision(x, n, i)
        fits = _detect(x, n, i, 100, 1.0)
        kinds = [f.kind for f in fits]
        if kinds != ["sphere"]:
            failures.append((i, kinds))
            continue
        m = fits[0].model
        if abs(r_true - m.radius) > 0.02 or np.sum((m.center - c_true) ** 2) > 0.0004:
            failures.append((i, m.radius, r_true))
    assert not failures


def test_plane_connected_component():
    """CGAL test_plane_connected_component: four 21 x 21 grids (spacing 0.05,
    1 m squares, 0.2 m apart) at z = 1, normals +z; min_points 100. First half of
    the rounds: cluster_epsilon 0.201 -> exactly one shape;
    second half: 0.051 ->
    exactly four. Here each shape must also be a plane holding all its
    points (1764, or 441 each)."""
    g = np.arange(21) * 0.05
    gx, gy = np.meshgrid(g, g)
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.ones(gx.size)])
    offsets = np.array([[0, 0, 0], [1.2, 0, 0], [0, 1.2, 0], [1.2, 1.2, 0]])
    x = np.vstack([grid + o for o in offsets])
    n = np.tile([0.0, 0.0, 1.0], (x.shape[0], 1))
    for i in range(ROUNDS):
        eps = 0.201 if i < ROUNDS // 2 else 0.051
        perm = np.random.default_rng(i).permutation(x.shape[0])
        fits = _detect(x[perm], n[perm], i, 100, eps)
        expect = [("plane", 1764)] if eps > 0.1 else [("plane", 441)] * 4
        assert [(f.kind, f.n_inliers) for f in fits] == expect, i


def _gap(x, n, point, normal, half_width):
    """CGAL filter_by_distance: drop the points within ``half_width`` of a plane."""
    keep = np.abs((x - point) @ normal) >= half_width
    return x[keep], n[keep]


def test_cylinder_connected_component():
    """CGAL test_cylinder_connected_component: 4000 points on a cylinder of
    radius 1, half-length 0.5, random axis and centre; the points within 0.5
    of a plane through the centre containing the axis are removed (two
    120° strips remain); min_points = n/5. First half of the rounds:
    cluster_epsilon 1.1 -> exactly one shape; second half: 0.35 -> exactly
    two. Here: cylinders of radius
    1 (within 0.02, CGAL's parameter tolerance)."""
    rng = np.random.default_rng(12004)
    for i in range(ROUNDS):
        axis = _random_unit(rng)
        center = rng.uniform(-BOX, BOX, 3)
        x, n = _cylinder_points(rng, 4000, center, axis, 1.0, 0.5)
        cut = np.cross(axis, _random_unit(rng))
        cut /= np.linalg.norm(cut)
        x, n = _gap(x, n, center, cut, 0.5)
        x, n = _precision(x, n, i)
        eps = 1.1 if i < ROUNDS // 2 else 0.35
        fits = _detect(x, n, i, x.shape[0] // 5, eps)
        assert [f.kind for f in fits] == ["cylinder"] * (1 if eps > 1 else 2), i
        for f in fits:
            assert abs(f.model.radius - 1.0) <= 0.02, i


def test_sphere_connected_component():
    """CGAL test_sphere_connected_component: 4000 points on a sphere of radius
    U(0.1, 1) (the generator given radius 1), spacing = r/4; the points within
    spacing/2 of a random plane through the centre are removed (two caps);
    min_points = n/5. First half of the rounds: cluster_epsilon 1.1
    spacing -> one shape; second half: 0.35 spacing -> two. Here: spheres of
    the true radius (within
    0.02)."""
    rng = np.random.default_rng(12005)
    for i in range(ROUNDS):
        x, n, center, radius = _random_sphere(rng, 4000, radius=1.0)
        spacing = radius / 4
        x, n = _gap(x, n, center, _random_unit(rng), spacing / 2)
        x, n = _precision(x, n, i)
        eps = spacing * (1.1 if i < ROUNDS // 2 else 0.35)
        fits = _detect(x, n, i, x.shape[0] // 5, eps)
        assert [f.kind for f in fits] == ["sphere"] * (1 if i < ROUNDS // 2 else 2), i
        for f in fits:
            assert abs(f.model.radius - radius) <= 0.02, i


@pytest.mark.parametrize("kind", ["plane", "cylinder", "sphere"])
def test_parameters_exact_data_to_rounding(kind):
    """Stricter than CGAL (0.02 m): on CGAL's noise-free float64 data the
    parameters must come out to 1e-6 m (float rounding only)."""
    rng = np.random.default_rng(12006)
    if kind == "plane":
        x, n, n_true, d_true = _parallelogram(rng, 1000)
    elif kind == "cylinder":
        x, n, c_true, a_true, r_true = _random_cylinder(rng, 1000)
    else:
        x, n, c_true, r_true = _random_sphere(rng, 1000)
    (fit,) = _detect(x, n, 0, 100, 1.0)
    assert fit.kind == kind
    m = fit.model
    if kind == "plane":
        s = np.sign(m.normal @ n_true)
        assert np.allclose(s * m.normal, n_true, atol=1e-9)
        assert abs(-m.offset - s * d_true) < 1e-6
    elif kind == "cylinder":
        assert abs(m.radius - r_true) < 1e-6
        assert abs(abs(m.axis_direction @ a_true) - 1) < 1e-9
        pos = np.asarray(m.axis_point) - (np.asarray(m.axis_point) @ a_true) * a_true
        assert np.linalg.norm(pos - c_true) < 1e-6
    else:
        assert abs(m.radius - r_true) < 1e-6
        assert np.linalg.norm(m.center - c_true) < 1e-6
