"""Tests of surfid.fit.primitives: distances, normals, projections, rays, frames,
meshes and serialisation, against hand-derived values."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.fit.primitives import KINDS, Cylinder, Plane, Sphere, primitive_from_dict

ATOL = 1e-12  # [m]


def random_points(rng, n=50, scale=1.0):
    return rng.uniform(-scale, scale, (n, 3))


# ---------------------------------------------------------------- plane


def test_plane_distance_normal_project():
    plane = Plane(normal=[0.0, 3.0, 4.0], offset=1.0)  # normal (0, .6, .8)
    pts = np.array([[0.0, 0.6, 0.8], [1.0, 0.0, 0.0], [2.0, 1.2, 1.6]])
    # hand values: n·x - 1
    assert_allclose(plane.signed_distance(pts), [0.0, -1.0, 1.0], atol=ATOL)
    assert_allclose(plane.normal_at(pts), np.tile([0.0, 0.6, 0.8], (3, 1)), atol=ATOL)
    proj = plane.project(pts)
    assert_allclose(
        proj, [[0.0, 0.6, 0.8], [1.0, 0.6, 0.8], [2.0, 0.6, 0.8]], atol=ATOL
    )


def test_plane_single_point_and_validation():
    plane = Plane(normal=[0, 0, 1], offset=0.0)
    assert plane.signed_distance([0.0, 0.0, 2.0]).shape == (1,)
    with pytest.raises(ValueError, match="normal: expected a non-zero vector"):
        Plane(normal=[0, 0, 0], offset=1.0)
    with pytest.raises(ValueError, match=r"normal: expected shape \(3,\)"):
        Plane(normal=[0, 1], offset=1.0)
    with pytest.raises(ValueError, match="offset: expected a finite value"):
        Plane(normal=[0, 0, 1], offset=np.nan)
    with pytest.raises(ValueError, match=r"points: expected shape \(\.\.\., 3\)"):
        plane.signed_distance(np.zeros((4, 2)))


def test_plane_ray():
    plane = Plane(normal=[0, 0, 1], offset=0.5)
    t = plane.intersect_ray(
        [[0, 0, 2.0], [0, 0, 2.0], [0, 0, 2.0]], [[0, 0, -2.0], [0, 0, 1.0], [1, 0, 0]]
    )
    assert_allclose(t[0], 1.5, atol=ATOL)  # directions are normalised
    assert np.isnan(t[1]) and np.isnan(t[2])  # away from, and parallel to, the plane


def test_plane_frame():
    plane = Plane(normal=[0, 0, 1], offset=0.2)
    f = plane.frame(np.array([[1.0, 2.0, 5.0], [3.0, 2.0, 5.0]]))
    assert_allclose(f[:3, 3], [2.0, 2.0, 0.2], atol=ATOL)  # projected centroid
    assert_allclose(f[:3, 2], [0, 0, 1], atol=ATOL)
    assert_allclose(f[:3, :3].T @ f[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(f[:3, :3]) > 0
    assert_allclose(plane.frame()[:3, 3], [0, 0, 0.2], atol=ATOL)


# ---------------------------------------------------------------- cylinder


def test_cylinder_canonical_and_equal():
    a = Cylinder(axis_point=[1.0, 0.0, 7.0], axis_direction=[0, 0, -3], radius=0.2)
    b = Cylinder(axis_point=[1.0, 0.0, -2.0], axis_direction=[0, 0, 1], radius=0.2)
    assert_allclose(a.axis_direction, [0, 0, 1], atol=ATOL)
    assert_allclose(a.axis_point, [1.0, 0.0, 0.0], atol=ATOL)  # closest to origin
    assert a == b
    assert hash(a) == hash(b)
    assert a != Cylinder(
        axis_point=[1.0, 0.0, 0.0], axis_direction=[0, 0, 1], radius=0.3
    )


def test_cylinder_distance_normal_project():
    cyl = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=1.0)
    pts = np.array([[2.0, 0.0, 5.0], [0.0, 0.5, -1.0], [3.0, 4.0, 0.0]])
    assert_allclose(cyl.signed_distance(pts), [1.0, -0.5, 4.0], atol=ATOL)
    assert_allclose(
        cyl.normal_at(pts), [[1, 0, 0], [0, 1, 0], [0.6, 0.8, 0]], atol=ATOL
    )
    assert_allclose(cyl.project(pts), [[1, 0, 5], [0, 1, -1], [0.6, 0.8, 0]], atol=ATOL)


def test_cylinder_oblique_against_cross_product():
    # distance to a line = |(x - p) × a|, an independent formula
    rng = np.random.default_rng(1)
    a = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    p = np.array([0.3, -0.1, 0.2])
    cyl = Cylinder(axis_point=p, axis_direction=a, radius=0.25)
    pts = random_points(rng)
    ref = np.linalg.norm(np.cross(pts - p, a), axis=1) - 0.25
    assert_allclose(cyl.signed_distance(pts), ref, atol=ATOL)
    assert_allclose(np.abs(cyl.signed_distance(cyl.project(pts))), 0.0, atol=1e-12)


def test_cylinder_ray():
    cyl = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=1.0)
    t = cyl.intersect_ray(
        [[5.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 2.0, 0.0], [5.0, 0.0, 0.0]],
        [[-1.0, 0.0, 3.0 / 4.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
    )
    # first: hits x = 1 after travelling 4 in x and 3 in z -> 5; second starts
    # inside -> exits at 1; third misses; fourth points away
    assert_allclose(t[:2], [5.0, 1.0], atol=1e-12)
    assert np.isnan(t[2]) and np.isnan(t[3])


def test_cylinder_frame_points_toward_data():
    cyl = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 1, 0], radius=0.4)
    pts = np.array([[0.0, 1.0, 0.4], [0.0, 3.0, 0.4]])
    f = cyl.frame(pts)
    assert_allclose(f[:3, 3], [0, 2, 0], atol=ATOL)
    assert_allclose(f[:3, 0], [0, 0, 1], atol=ATOL)
    assert_allclose(f[:3, 2], [0, 1, 0], atol=ATOL)


# ---------------------------------------------------------------- sphere


def test_sphere_distance_ray_frame():
    ball = Sphere(center=[1.0, 0.0, 0.0], radius=0.5)
    pts = np.array([[1.0, 0.0, 2.0], [1.2, 0.0, 0.0]])
    assert_allclose(ball.signed_distance(pts), [1.5, -0.3], atol=ATOL)
    assert_allclose(ball.normal_at(pts), [[0, 0, 1], [1, 0, 0]], atol=ATOL)
    assert_allclose(ball.project(pts), [[1, 0, 0.5], [1.5, 0, 0]], atol=ATOL)
    t = ball.intersect_ray(
        [[1.0, 0.0, 2.0], [1.0, 0.0, 0.0], [3.0, 3.0, 3.0]],
        [[0, 0, -1], [0, 1, 0], [0, 0, 1]],
    )
    assert_allclose(t[:2], [1.5, 0.5], atol=ATOL)
    assert np.isnan(t[2])
    f = ball.frame(np.array([[1.0, 0.0, 3.0]]))
    assert_allclose(f[:3, 3], [1, 0, 0], atol=ATOL)
    assert_allclose(f[:3, 2], [0, 0, 1], atol=ATOL)
    with pytest.raises(ValueError, match="radius: expected a finite value > 0"):
        Sphere(center=[0, 0, 0], radius=-1.0)


# ---------------------------------------------------------------- meshes


def _check_mesh(model, mesh, pts):
    assert len(mesh.faces) > 0
    # vertices lie on the surface
    assert_allclose(model.signed_distance(mesh.vertices), 0.0, atol=1e-9)
    # faces are oriented outwards
    centres = mesh.triangles_center
    dots = np.sum(mesh.face_normals * model.normal_at(model.project(centres)), axis=1)
    assert np.all(dots > 0.9)


def test_plane_mesh_covers_hull():
    plane = Plane(normal=[0, 0, 1], offset=0.0)
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(0, 0.2, 200), rng.uniform(0, 0.1, 200), np.zeros(200)]
    )
    mesh = plane.mesh(pts)
    _check_mesh(plane, mesh, pts)
    from scipy.spatial import ConvexHull

    assert_allclose(
        mesh.area, ConvexHull(pts[:, :2]).volume, rtol=1e-12
    )  # 2-D "volume" = area


def test_cylinder_mesh_spans_probed_angles():
    cyl = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=0.1)
    ang = np.linspace(np.radians(150), np.radians(250), 50)  # across the ±180° seam
    z = np.linspace(-0.05, 0.15, 50)
    pts = np.column_stack([0.1 * np.cos(ang), 0.1 * np.sin(ang), z])
    mesh = cyl.mesh(pts, segments=100)
    _check_mesh(cyl, mesh, pts)
    v_ang = np.degrees(
        np.mod(np.arctan2(mesh.vertices[:, 1], mesh.vertices[:, 0]), 2 * np.pi)
    )
    assert_allclose([v_ang.min(), v_ang.max()], [150.0, 250.0], atol=1e-9)
    assert_allclose(
        [mesh.vertices[:, 2].min(), mesh.vertices[:, 2].max()], [-0.05, 0.15], atol=ATOL
    )
    # area of the segment: r * angle * length (up to facet chords)
    assert_allclose(mesh.area, 0.1 * np.radians(100) * 0.2, rtol=1e-3)


def test_full_cylinder_mesh_is_welded():
    cyl = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=0.1)
    ang = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    pts = np.column_stack(
        [0.1 * np.cos(ang), 0.1 * np.sin(ang), np.linspace(0, 0.1, 400)]
    )
    mesh = cyl.mesh(pts, segments=32)
    _check_mesh(cyl, mesh, pts)
    assert_allclose(mesh.area, 2 * np.pi * 0.1 * 0.1, rtol=1e-2)


def test_sphere_cap_mesh():
    ball = Sphere(center=[0, 0, 0], radius=0.2)
    theta = np.radians(40.0)
    phi = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    pts = 0.2 * np.column_stack(
        [
            np.sin(theta) * np.cos(phi),
            np.sin(theta) * np.sin(phi),
            np.full(100, np.cos(theta)),
        ]
    )
    mesh = ball.mesh(pts, segments=128)
    _check_mesh(ball, mesh, pts)
    # cap area 2 pi R² (1 - cos theta)
    assert_allclose(mesh.area, 2 * np.pi * 0.04 * (1 - np.cos(theta)), rtol=5e-3)


# ---------------------------------------------------------------- dicts


@pytest.mark.parametrize(
    "model",
    [
        Plane(normal=[1, 2, 3], offset=-0.4),
        Cylinder(axis_point=[1, 2, 3], axis_direction=[0.3, -1, 0.2], radius=0.05),
        Sphere(center=[0.1, 0.2, 0.3], radius=0.7),
    ],
)
def test_dict_round_trip(model):
    data = json.loads(json.dumps(model.to_dict()))
    assert data["kind"] == model.kind and model.kind in KINDS
    back = primitive_from_dict(data)
    assert type(back) is type(model)
    assert back == model


def test_from_dict_unknown_kind():
    with pytest.raises(ValueError, match="kind: expected one of"):
        primitive_from_dict({"kind": "torus"})


def test_models_are_frozen():
    ball = Sphere(center=[0, 0, 0], radius=1.0)
    with pytest.raises(AttributeError):
        ball.radius = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        ball.center[0] = 1.0
