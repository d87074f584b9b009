"""pyRANSAC-3D's tests, re-created for surfid with pass criteria.

Source: leomariga/pyRANSAC-3D, ``tests/`` (``test_plane.py``,
``test_cuboid.py``, ``test_cylinder.py``, ``test_sphere.py``; see
``data/README.md`` for the commit). Its tests are visual scripts: they fit
and draw, with no assertion. The data generation and thresholds are taken
over; the pass criteria are derived here:

- cylinder: Open3D's ``create_cylinder(radius=1, height=10)`` (a 20-sided
  prism, 4 splits along the height, with its two caps), 2000 points sampled
  uniformly by area; ``thresh=0.05``;
- sphere: Open3D's ``create_sphere(radius=5)`` (a UV sphere of resolution
  20: 19 rings of 40 vertices and the poles), every vertex moved by logistic
  noise of scale 0.5 per coordinate, 2000 points sampled uniformly by area on
  the noisy mesh; ``thresh=0.4``;
- plane and cuboid: the real depth-camera scan of a box ``caixa.ply``
  (``thresh=0.01`` for the plane, 0.02 for the cuboid), here a 12 000-point
  subset (``data/caixa_subset.pcd``).

The meshes are re-built here with numpy from that description (no Open3D).
pyRANSAC-3D fits points only; surfid needs normals, so they are estimated
from the points (PCA of nearest neighbours, oriented away from the solid's
inside or towards the camera), as a user with only points would.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from peer_tools import estimate_normals, read_pcd

from surfid.fit import extract_surfaces, fit_surface

DATA = Path(__file__).parent / "data"
DEG = np.pi / 180.0


def _sample_mesh(vertices, faces, n, rng):
    """Points uniform by area on a triangle mesh (triangle by area, then
    uniform barycentric coordinates: sqrt trick)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    t = rng.choice(faces.shape[0], n, p=area / area.sum())
    r1 = np.sqrt(rng.uniform(0.0, 1.0, (n, 1)))
    r2 = rng.uniform(0.0, 1.0, (n, 1))
    return (1 - r1) * a[t] + r1 * (1 - r2) * b[t] + r1 * r2 * c[t]


def _ring_faces(first_a, first_b, m):
    """Quads (two triangles each) between two rings of m vertices."""
    j = np.arange(m)
    k = (j + 1) % m
    a, b, c, d = first_a + j, first_a + k, first_b + j, first_b + k
    return np.concatenate([np.column_stack([a, c, b]), np.column_stack([b, c, d])])


def _fan(center, first, m, flip=False):
    j = np.arange(m)
    k = (j + 1) % m
    tri = np.column_stack([np.full(m, center), first + j, first + k])
    return tri[:, [0, 2, 1]] if flip else tri


def _cylinder_mesh(radius=1.0, height=10.0, resolution=20, split=4):
    """Open3D-style cylinder: axis z, centred at the origin; rings of
    ``resolution`` vertices at ``split + 1`` heights; both caps as fans."""
    ang = 2 * np.pi * np.arange(resolution) / resolution
    rings = [
        np.column_stack([radius * np.cos(ang), radius * np.sin(ang),
                         np.full(resolution, height / 2 - height * i / split)])
        for i in range(split + 1)
    ]
    v = np.vstack([[[0, 0, height / 2], [0, 0, -height / 2]], *rings])
    faces = [_fan(0, 2, resolution), _fan(1, 2 + split * resolution, resolution, True)]
    faces += [_ring_faces(2 + i * resolution, 2 + (i + 1) * resolution, resolution)
              for i in range(split)]
    return v, np.concatenate(faces)


def _sphere_mesh(radius=5.0, resolution=20):
    """Open3D-style UV sphere: poles and ``resolution - 1`` rings of
    ``2 resolution`` vertices."""
    m = 2 * resolution
    th = np.pi * np.arange(1, resolution)[:, None] / resolution
    ph = 2 * np.pi * np.arange(m)[None, :] / m
    ring = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph),
                     np.cos(th) * np.ones_like(ph)], axis=-1).reshape(-1, 3)
    v = np.vstack([[[0, 0, radius], [0, 0, -radius]], radius * ring])
    faces = [_fan(0, 2, m), _fan(1, 2 + (resolution - 2) * m, m, True)]
    faces += [_ring_faces(2 + i * m, 2 + (i + 1) * m, m) for i in range(resolution - 2)]
    return v, np.concatenate(faces)


def test_cylinder_prism():
    """pyRANSAC-3D test_cylinder: 2000 points on Open3D's 20-sided cylinder
    mesh (radius 1, height 10, caps included), ``Cylinder().fit(thresh=0.05)``;
    it prints centre, axis and radius.

    Criteria derived here: ``fit_surface`` (all kinds, distance threshold
    0.05 as pyRANSAC-3D, 15° on PCA normals of 10 neighbours: the facets
    turn by 18°) must say cylinder, with axis within 0.1° of z through the
    origin (within 5 mm), no cap point among its inliers and at least 95 % of
    the side points; the radius must be the least-squares radius of a point
    spread uniformly over the facets of a 20-gon of circumradius 1 (points
    at sqrt(h² + s²) from the axis, h = cos(pi/20), s uniform on
    [-sin(pi/20), sin(pi/20)]): ``r = mean sqrt(h² + s²)``, computed here in
    closed form, to 1 mm."""
    rng = np.random.default_rng(2000)
    v, f = _cylinder_mesh()
    x = _sample_mesh(v, f, 2000, rng)
    side = np.abs(np.abs(x[:, 2]) - 5.0) > 1e-9
    n = estimate_normals(x, 10, away_from=np.zeros(3))
    fit = fit_surface(x, n, distance_threshold=0.05, angle_threshold=15 * DEG, rng=0)
    assert fit.kind == "cylinder"
    m = fit.model
    a = np.asarray(m.axis_direction)
    assert np.degrees(np.arccos(abs(a[2]))) < 0.1
    p0 = np.asarray(m.axis_point) - m.axis_point[2] / a[2] * a
    assert np.linalg.norm(p0[:2]) < 0.005
    assert not np.any(fit.inliers & ~side)
    assert np.count_nonzero(fit.inliers & side) >= 0.95 * np.count_nonzero(side)
    h, w = np.cos(np.pi / 20), np.sin(np.pi / 20)
    # (1 / 2w) ∫_{-w}^{w} sqrt(h² + s²) ds
    r_ls = (w * np.hypot(h, w) + h * h * np.arcsinh(w / h)) / (2 * w)
    assert abs(m.radius - r_ls) < 1e-3, (m.radius, r_ls)
    assert np.cos(np.pi / 20) < m.radius < 1.0


def test_sphere_noisy_mesh():
    """pyRANSAC-3D test_sphere: Open3D's sphere mesh of radius 5 with logistic
    noise (scale 0.5, i.e. 0.9 m standard deviation) on every vertex, 2000
    points sampled on it, ``Sphere().fit(thresh=0.4)``; it prints the centre
    and radius.

    Criteria derived here: ``fit_surface`` (all kinds, distance 0.4 as
    pyRANSAC-3D; PCA normals of 30 neighbours scatter by ~25° median, so
    60°) must say sphere, centre within 0.5 m of the origin and radius within
    0.25 m of 5 (10 % and 5 %: the vertex noise is 18 % of the radius), and
    agree with an independent points-only geometric least-squares sphere on
    all the points (scipy) within 0.25 m."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(2001)
    v, f = _sphere_mesh()
    assert v.shape == (762, 3) and f.shape == (1520, 3)
    v = v + rng.logistic(0.0, 0.5, v.shape)
    x = _sample_mesh(v, f, 2000, rng)
    n = estimate_normals(x, 30, away_from=x.mean(axis=0))
    fit = fit_surface(x, n, distance_threshold=0.4, angle_threshold=60 * DEG, rng=0)
    assert fit.kind == "sphere"
    c = np.asarray(fit.model.center)
    assert np.linalg.norm(c) < 0.5 and abs(fit.model.radius - 5.0) < 0.25
    ref = least_squares(lambda t: np.linalg.norm(x - t[:3], axis=1) - t[3],
                        np.r_[x.mean(axis=0), 5.0]).x
    assert np.linalg.norm(c - ref[:3]) < 0.25 and abs(fit.model.radius - ref[3]) < 0.25


def _caixa():
    f = read_pcd(DATA / "caixa_subset.pcd")
    x = np.column_stack([f["x"], f["y"], f["z"]]).astype(np.float64)
    assert x.shape == (12000, 3)
    # the camera is at the origin, looking down -z
    return x, estimate_normals(x, 20, viewpoint=np.zeros(3))


# a depth camera at 1.4-2.1 m: about 1 % of range, 20 mm, stated by the user
CAIXA_ACCURACY = 0.02


def test_box_scan_faces_are_planes_of_a_cuboid():
    """pyRANSAC-3D test_plane and test_cuboid on the real box scan:
    ``Plane().fit(points, 0.01)`` (the largest plane) and
    ``Cuboid().fit(points, 0.02)`` (three mutually perpendicular planes);
    drawn, not checked.

    Criteria derived here: the scan's faces are 0.45-0.8 m wide, with 5-7 mm
    RMS residuals (depth quantised in 4 mm steps) and 5-13 mm of bow (a
    quadric fitted to each face), within the ~20 mm accuracy of such a
    camera at 2 m. ``extract_surfaces`` (all kinds, 0.02 m as the cuboid,
    25° on PCA normals of 20 neighbours, ``min_inliers=500``,
    ``flatness_tolerance`` = 20 mm) must return three planes first, each of
    at least 2500 of the 12 000 points, mutually perpendicular within 8°
    (the box's faces measure 83-87° apart when fitted as planes only), and
    ``fit_surface`` on the whole scan must give a plane (the largest face).
    Issue 12 item 2: before the fix the faces came out as cylinders of
    R 3-13 m (and ``flatness_tolerance`` did not exist)."""
    x, n = _caixa()
    kw = {"distance_threshold": 0.02, "angle_threshold": 25 * DEG,
          "flatness_tolerance": CAIXA_ACCURACY}
    best = fit_surface(x, n, rng=0, **kw)
    assert best.kind == "plane", (best.kind, dict(best.params))
    fits = extract_surfaces(x, n, rng=0, min_inliers=500, **kw)
    first = fits[:3]
    found = [(f.kind, f.n_inliers) for f in fits]
    assert [f.kind for f in first] == ["plane"] * 3, found
    assert all(f.n_inliers >= 2500 for f in first)
    for i in range(3):
        for j in range(i + 1, 3):
            cosang = abs(first[i].model.normal @ first[j].model.normal)
            assert abs(np.degrees(np.arccos(cosang)) - 90.0) < 8.0
