"""PCL's sample-consensus tests, re-created for surfid, and PCL's real scans.

Source: PointCloudLibrary/pcl, ``test/sample_consensus/``
(``test_sample_consensus_plane_models.cpp``,
``test_sample_consensus_quadric_models.cpp``, ``test_sample_consensus.cpp``)
with the real scan ``test/sac_plane_test.pcd``, and the stereo scan
``test/table_scene_mug_stereo_textured.pcd`` (cropped: ``data/README.md``).
The hand-made clouds of PCL's tests are typed in here as data (coordinates,
not code); the random generators are re-written from their description.

surfid always fits points *and* normals. Where PCL's case has normals they
are used; where its points lie on a stated analytic surface the normals are
derived from it (with seeded noise, so that they do not hand the answer to
the fit); the real scans use the normals in the file or normals estimated
from the points (PCA of nearest neighbours, ``peer_tools``).

Each test says PCL's criterion and how it maps onto surfid's. Settings are
surfid's defaults except the two inlier thresholds, chosen from the data's
noise, and where a test says otherwise. Model selection is always run
(``fit_surface`` with all kinds) unless the case is about one kind's fitter.

The real-data tests at the end are issue 12's items 1, 2 and 4; they fail
on the code before that issue's fixes (see each docstring).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from peer_tools import cylinder_ls_points_only, estimate_normals, read_pcd

from surfid.errors import FitError
from surfid.fit import (
    extract_surfaces,
    fit_cylinder,
    fit_plane,
    fit_sphere,
    fit_surface,
    perturb_normals,
)
from surfid.fit.primitives import Cylinder, Sphere

DATA = Path(__file__).parent / "data"
DEG = np.pi / 180.0


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------
# sac_plane_test.pcd: PCL's real plane scan


@pytest.fixture(scope="module")
def sac_plane():
    """Points and the file's normals; the 15 points whose normal is NaN in the
    file are dropped (PCL's normal-plane test would not use them either)."""
    f = read_pcd(DATA / "sac_plane_test.pcd")
    x = np.column_stack([f["x"], f["y"], f["z"]]).astype(np.float64)
    n = np.column_stack([f["normal_x"], f["normal_y"], f["normal_z"]])
    n = n.astype(np.float64)
    assert x.shape == (3283, 3)
    ok = np.all(np.isfinite(n), axis=1)
    assert int(np.count_nonzero(~ok)) == 15
    return x[ok], n[ok], x


# PCL: plane_coeffs_ = coeff[0:3] / coeff[3] for a x + b y + c z + d = 0;
# surfid's plane is n . x = offset, so n / offset = -plane_coeffs_
PCL_PLANE = -np.array([-0.8964, -0.5868, -1.208])
# PCL: projections of inliers 20, 30 and 50 onto the refined plane (inliers
# 0-54 are the file's first points, here and in PCL)
PCL_PROJ = np.array(
    [[1.1266, 0.0152, -0.0156], [1.1843, -0.0635, -0.0201], [1.0749, -0.0586, 0.0587]]
)
# thresholds: PCL's 0.03 m; the file's normals scatter by about 6° (median
# angle to the plane), so 30° (~ 5 sigma) on normals
PLANE_DIST = 0.03
PLANE_ANGLE = 30.0 * DEG


@pytest.mark.parametrize("normals", ["file", "pca"])
def test_sac_plane_ransac_criteria(sac_plane, normals):
    """PCL SampleConsensusModelPlane / NormalPlane, RANSAC (and MSAC, LMedS,
    ... with the same criteria): threshold 0.03; more than 2000 inliers; the
    model's a/d, b/d, c/d within 0.1 of (-0.8964, -0.5868, -1.208) before and
    after refinement; inliers 20, 30, 50 projected within 1e-3 of PCL's
    values.

    Mapping: ``fit_plane`` (one kind, as PCL's model) with the file's normals
    (NormalPlane) or PCA normals of 12 neighbours (Plane: no normals); > 2000
    inliers; coefficients within 0.1. Projections: PCL's 1e-3 holds for its
    points-only least squares; surfid also weighs the normals, and on this
    bowed scan (several mm over 1 m) the two planes differ by up to 1.5 mm
    at these points, so 2 mm here (below the scan's 3 mm RMS).
    """
    x, n, x_all = sac_plane
    if normals == "pca":
        x = x_all
        n = estimate_normals(x, 12, viewpoint=np.zeros(3))
    fit = fit_plane(
        x, n, distance_threshold=PLANE_DIST, angle_threshold=PLANE_ANGLE, rng=0
    )
    assert fit.n_inliers > 2000
    coeff = fit.model.normal / fit.model.offset
    assert np.all(np.abs(coeff - PCL_PLANE) < 0.1), coeff
    inl = np.flatnonzero(fit.inliers)
    assert np.array_equal(inl[:51], np.arange(51))
    proj = fit.model.project(x[inl[[20, 30, 50]]])
    assert np.abs(proj - PCL_PROJ).max() < 2e-3


def test_sac_plane_is_a_plane_flat_to_its_bow(sac_plane):
    """Issue 12 item 2 on PCL's real plane scan: ``fit_surface`` with all
    kinds and default settings must say "plane", with its flatness.

    Before the fix it chose a cylinder of R ≈ 20 m (a 7 mm sagitta over the
    1.08 m scan beat the BIC penalty). Checked here, independently of surfid:
    the flatness record's peak-to-valley and RMS equal those of the inliers'
    orthogonal residuals from the reported plane, and the rejected curvature
    is the scan's bow: its sagitta matches the one computed here from a
    quadric height field fitted to the inliers by linear least squares
    (within a factor 2: the two describe the same few-mm bow differently).
    """
    x, n, _ = sac_plane
    fit = fit_surface(x, n, distance_threshold=0.01, angle_threshold=20 * DEG, rng=0)
    assert fit.kind == "plane", (fit.kind, dict(fit.params))
    assert fit.n_inliers > 2000
    xi = x[fit.inliers]
    d = xi @ fit.model.normal - fit.model.offset
    flat = fit.flatness
    assert flat is not None
    assert flat.peak_to_valley == pytest.approx(np.ptp(d), abs=1e-9)
    assert flat.rms == pytest.approx(np.sqrt(np.mean(d * d)), abs=1e-9)
    assert flat.rms < 0.005 and flat.peak_to_valley < 0.03
    # the bow, independently: h(u, v) quadric in the plane's frame
    frame = fit.frame
    u = (xi - frame[:3, 3]) @ frame[:3, :3]
    a = np.column_stack(
        [u[:, 0] ** 2, u[:, 0] * u[:, 1], u[:, 1] ** 2, u[:, 0], u[:, 1],
         np.ones(len(u))]
    )
    c = np.linalg.lstsq(a, u[:, 2], rcond=None)[0]
    w, v = np.linalg.eigh(np.array([[c[0], c[1] / 2], [c[1] / 2, c[2]]]))
    j = int(np.argmax(np.abs(w)))
    chord = np.ptp(u[:, :2] @ v[:, j])
    bow = 2 * abs(w[j]) * chord**2 / 8  # curvature 2|w|, sagitta k L² / 8
    assert 0.002 < bow < 0.015  # the issue: 7.3 mm over 1.08 m
    assert flat.rejected_kind in ("cylinder", "sphere")
    assert 0.5 * bow < flat.rejected_sagitta < 2.0 * bow
    assert flat.rejected_radius > 5.0


# ---------------------------------------------------------------------------
# hand-made clouds of PCL's tests


def test_normal_parallel_plane_ten_points():
    """PCL SampleConsensusModelNormalParallelPlane: 10 points with integer
    x, y in [-100, 100), z = 0, normals +z; with the axis constraint
    (0, 0, 1) +- 0.01 rad all 10 are inliers. surfid has no axis
    constraint; mapping: ``fit_surface`` finds the plane z = 0 with all 10
    inliers and its normal within 0.01 rad of +z (to rounding, in fact)."""
    rng = np.random.default_rng(5)
    x = np.column_stack([rng.integers(-100, 100, (10, 2)).astype(float), np.zeros(10)])
    n = np.tile([0.0, 0.0, 1.0], (10, 1))
    fit = fit_surface(x, n, distance_threshold=0.03, angle_threshold=1 * DEG, rng=0)
    assert fit.kind == "plane" and fit.n_inliers == 10
    assert np.degrees(np.arccos(abs(fit.model.normal[2]))) < 1e-6
    assert abs(fit.model.offset) < 1e-9


def test_plane_far_from_origin():
    """PCL SampleConsensusModelPlane.OptimizeFarFromOrigin: a 100 x 100 grid
    (step 0.01 m) on a plane through (7380.86, -8350.60, 4324.23) m; the
    optimised normal within 6e-6 per component, the distance within 5e-2.
    Normals: the plane's (exact). surfid in float64: 1e-9 and 1e-5 m."""
    ex = np.array([-0.435197968, 0.598251061, -0.672828654])
    ey = np.array([-0.547340139, 0.417556627, 0.725303548])
    ez = np.array([0.714857680, 0.683916759, 0.145727023])
    center = np.array([7380.86467, -8350.60056617, 4324.22814107])
    g = np.arange(100) * 0.01 - 0.5
    gi, gj = np.meshgrid(g, g)
    x = center + gi.reshape(-1, 1) * ex + gj.reshape(-1, 1) * ey
    n = np.tile(ez, (x.shape[0], 1))
    fit = fit_surface(x, n, distance_threshold=1e-3, angle_threshold=1 * DEG, rng=0)
    assert fit.kind == "plane" and fit.n_inliers == 10000
    s = np.sign(fit.model.normal @ ez)
    assert np.abs(s * fit.model.normal - ez).max() < 6e-6
    assert abs(s * fit.model.offset - ez @ center) < 5e-2
    assert np.abs(s * fit.model.normal - ez).max() < 1e-9
    assert abs(s * fit.model.offset - ez @ center) < 1e-5


SPHERE10 = np.array(
    [
        [1.7068, 1.0684, 2.2147],
        [2.4708, 2.3081, 1.1736],
        [2.7609, 1.9095, 1.3574],
        [2.8016, 1.6704, 1.5009],
        [1.8517, 2.0276, 1.0112],
        [1.8726, 1.3539, 2.7523],
        [2.5179, 2.3218, 1.2074],
        [2.4026, 2.5114, 2.7588],
        [2.6999, 2.5606, 1.5571],
        [0.0000, 0.0000, 0.0000],
    ]
)


def test_sphere_ten_points():
    """PCL SampleConsensusModelSphere.RANSAC: 9 points on the unit sphere about
    (2, 2, 2) (4 decimals) and one at the origin; threshold 0.03; 9 inliers,
    centre within 1e-2 before and after refinement. No normals in PCL's case:
    here the stated sphere's normals, (x - c)/|x - c|, rotated by 3° seeded
    noise (so they do not carry the exact centre). surfid's default minimum of
    max(2k, 10) = 10 inliers cannot be met by 9: ``min_inliers=8`` is the one
    setting changed."""
    n = perturb_normals(_unit(SPHERE10 - 2.0), 3 * DEG, np.random.default_rng(7))
    fit = fit_surface(
        SPHERE10, n, distance_threshold=0.03, angle_threshold=12 * DEG, rng=0,
        min_inliers=8,
    )
    assert fit.kind == "sphere"
    assert fit.inliers.tolist() == [True] * 9 + [False]
    assert np.abs(np.asarray(fit.model.center) - 2.0).max() < 1e-2
    assert abs(fit.model.radius - 1.0) < 1e-2


NSPHERE_X = np.array(
    [
        [-0.014695, 0.009549, 0.954775], [0.014695, 0.009549, 0.954775],
        [-0.014695, 0.040451, 0.954775], [0.014695, 0.040451, 0.954775],
        [-0.009082, -0.015451, 0.972049], [0.009082, -0.015451, 0.972049],
        [-0.038471, 0.009549, 0.972049], [0.038471, 0.009549, 0.972049],
        [-0.038471, 0.040451, 0.972049], [0.038471, 0.040451, 0.972049],
        [-0.009082, 0.065451, 0.972049], [0.009082, 0.065451, 0.972049],
        [-0.023776, -0.015451, 0.982725], [0.023776, -0.015451, 0.982725],
        [-0.023776, 0.065451, 0.982725], [0.023776, 0.065451, 0.982725],
        [-0.000000, -0.025000, 1.000000], [0.000000, -0.025000, 1.000000],
        [-0.029389, -0.015451, 1.000000], [0.029389, -0.015451, 1.000000],
        [-0.047553, 0.009549, 1.000000], [0.047553, 0.009549, 1.000000],
        [-0.047553, 0.040451, 1.000000], [0.047553, 0.040451, 1.000000],
        [-0.029389, 0.065451, 1.000000], [0.029389, 0.065451, 1.000000],
        [0.000000, 0.075000, 1.000000],
    ]
)
NSPHERE_N = np.array(
    [
        [-0.293893, -0.309017, -0.904509], [0.293893, -0.309017, -0.904508],
        [-0.293893, 0.309017, -0.904509], [0.293893, 0.309017, -0.904508],
        [-0.181636, -0.809017, -0.559017], [0.181636, -0.809017, -0.559017],
        [-0.769421, -0.309017, -0.559017], [0.769421, -0.309017, -0.559017],
        [-0.769421, 0.309017, -0.559017], [0.769421, 0.309017, -0.559017],
        [-0.181636, 0.809017, -0.559017], [0.181636, 0.809017, -0.559017],
        [-0.475528, -0.809017, -0.345491], [0.475528, -0.809017, -0.345491],
        [-0.475528, 0.809017, -0.345491], [0.475528, 0.809017, -0.345491],
        [-0.000000, -1.000000, 0.000000], [0.000000, -1.000000, 0.000000],
        [-0.587785, -0.809017, 0.000000], [0.587785, -0.809017, 0.000000],
        [-0.951057, -0.309017, 0.000000], [0.951057, -0.309017, 0.000000],
        [-0.951057, 0.309017, 0.000000], [0.951057, 0.309017, 0.000000],
        [-0.587785, 0.809017, 0.000000], [0.587785, 0.809017, 0.000000],
        [0.000000, 1.000000, 0.000000],
    ]
)


def test_normal_sphere_27_points():
    """PCL SampleConsensusModelNormalSphere.RANSAC: 27 points and outward
    normals on the lower half of the sphere c = (0, 0.025, 1), r = 0.05 (six
    decimals); threshold 0.03; all 27 inliers; centre and radius within 1e-2.
    Here the data are exact to 1e-6, so thresholds 1 mm and 1°; surfid must
    also get the parameters to 1e-5."""
    fit = fit_surface(
        NSPHERE_X, NSPHERE_N, distance_threshold=1e-3, angle_threshold=1 * DEG, rng=0
    )
    assert fit.kind == "sphere" and fit.n_inliers == 27
    c = np.asarray(fit.model.center)
    err_c = np.abs(c - [0.0, 0.025, 1.0]).max()
    err_r = abs(fit.model.radius - 0.05)
    assert err_c < 1e-2 and err_r < 1e-2
    assert err_c < 1e-5 and err_r < 1e-5


CYL20_X = np.array(
    [
        [-0.499902, 2.199701, 0.000008], [-0.875397, 2.030177, 0.050104],
        [-0.995875, 1.635973, 0.099846], [-0.779523, 1.285527, 0.149961],
        [-0.373285, 1.216488, 0.199959], [-0.052893, 1.475973, 0.250101],
        [-0.036558, 1.887591, 0.299839], [-0.335048, 2.171994, 0.350001],
        [-0.745456, 2.135528, 0.400072], [-0.989282, 1.803311, 0.449983],
        [-0.900651, 1.400701, 0.500126], [-0.539658, 1.201468, 0.550079],
        [-0.151875, 1.340951, 0.599983], [-0.000724, 1.724373, 0.649882],
        [-0.188573, 2.090983, 0.699854], [-0.587925, 2.192257, 0.749956],
        [-0.927724, 1.958846, 0.800008], [-0.976888, 1.549655, 0.849970],
        [-0.702003, 1.242707, 0.899954], [-0.289916, 1.246296, 0.950075],
    ]
)
CYL20_N = np.array(
    [
        [0.000098, 1.000098, 0.200008], [-0.750891, 0.660413, 0.000104],
        [-0.991765, -0.127949, -0.000154], [-0.558918, -0.829439, -0.000039],
        [0.253627, -0.967447, -0.000041], [0.894105, -0.447965, 0.000101],
        [0.926852, 0.375543, -0.000161], [0.329948, 0.943941, 0.000001],
        [-0.490966, 0.871203, 0.000072], [-0.978507, 0.206425, -0.000017],
        [-0.801227, -0.598534, 0.000126], [-0.079447, -0.996697, 0.000079],
        [0.696154, -0.717889, -0.000017], [0.998685, 0.048502, -0.000118],
        [0.622933, 0.782133, -0.000146], [-0.175948, 0.984480, -0.000044],
        [-0.855476, 0.517824, 0.000008], [-0.953769, -0.300571, -0.000030],
        [-0.404035, -0.914700, -0.000046], [0.420154, -0.907445, 0.000075],
    ]
)


@pytest.mark.parametrize(("angle_deg", "n_in"), [(13.0, 20), (10.0, 19)])
def test_cylinder_20_points(angle_deg, n_in):
    """PCL SampleConsensusModelCylinder.RANSAC: 20 points of a helix on the
    cylinder through (-0.5, 1.7, z) along z, r = 0.5; point 0's normal is
    tilted 11.3° (its weighted normal distance is 0.020). Threshold 0.03:
    20 inliers; axis point and radius within 1e-3 before and after
    refinement; distances 0.020 (point 0) and < 1e-3 (the others); 20 points
    within 0.021 and 19 within 0.019.

    Mapping: distance threshold 0.03 (PCL's), and the angle threshold on
    either side of point 0's 11.3° (13°: 20 inliers, 10°: 19, point 0 out);
    axis and radius within 1e-3; every point but 0 within 1e-3 of the surface.
    """
    fit = fit_surface(
        CYL20_X, CYL20_N, distance_threshold=0.03, angle_threshold=angle_deg * DEG,
        rng=0,
    )
    assert fit.kind == "cylinder" and fit.n_inliers == n_in
    assert bool(fit.inliers[0]) is (n_in == 20)
    m = fit.model
    a = np.asarray(m.axis_direction)
    assert abs(abs(a[2]) - 1.0) < 1e-6
    # where the axis crosses z = 0
    p = np.asarray(m.axis_point) - m.axis_point[2] / a[2] * a
    assert np.abs(p[:2] - [-0.5, 1.7]).max() < 1e-3
    assert abs(m.radius - 0.5) < 1e-3
    assert np.abs(m.signed_distance(CYL20_X[1:])).max() < 1e-3


def test_cylinder_20_points_order_invariant():
    """PCL SampleConsensusModelCylinder.SampleModelsSymmetric (a two-point
    sample gives the same cylinder in either order). surfid's minimal samples
    are private; mapping: the refined cylinder does not depend on the order
    of the points (reversed order, another seed): axis, axis position and
    radius agree to 1e-7."""
    kw = {"distance_threshold": 0.03, "angle_threshold": 10 * DEG}
    a = fit_cylinder(CYL20_X, CYL20_N, rng=0, **kw)
    b = fit_cylinder(CYL20_X[::-1], CYL20_N[::-1], rng=9, **kw)
    assert np.array_equal(a.inliers, b.inliers[::-1])
    assert abs(a.model.radius - b.model.radius) < 1e-7
    assert abs(abs(np.dot(a.model.axis_direction, b.model.axis_direction)) - 1) < 1e-12
    assert np.abs(b.model.signed_distance(a.model.project(CYL20_X[1:]))).max() < 1e-7


def _radius_accuracy_cloud(rng, n=1000, std=0.05):
    """PCL RadiusAccuracy generator: z ~ U(0, 1), angle ~ U(0, 2 pi); radial
    noise and the three normal-noise components ~ N(0, std) clipped to
    +-3 std; x = (-0.5, 1.7, 0) + (0.5 + e_r) (cos, sin, 0) + (0, 0, z);
    normal = normalise((cos, sin, 0) + e_n)."""
    z = rng.uniform(0.0, 1.0, n)
    t = rng.uniform(0.0, 2 * np.pi, n)
    e = np.clip(rng.normal(0.0, std, (n, 4)), -3 * std, 3 * std)
    radial = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    x = np.array([-0.5, 1.7, 0.0]) + (0.5 + e[:, :1]) * radial
    x[:, 2] += z
    return x, _unit(radial + e[:, 1:])


def test_cylinder_radius_accuracy():
    """PCL SampleConsensusModelCylinder.RadiusAccuracy: 100 clouds of 1000
    points, r = 0.5, noise std 0.05 (clipped at 3 std) on the radius and on
    each normal component; threshold 3.5 std; every point an inlier; radius
    RMSE over the runs <= 1.3 std / sqrt(1000).

    Mapping: distance threshold 3.5 std (PCL's); angle 15°, the largest
    angle the clipped normal noise can make (atan(0.15 sqrt 2 / 0.85) = 14°).
    The 100 runs use ``fit_cylinder``; model selection is checked on 3 of
    them (``fit_surface`` must say cylinder, with every point)."""
    std, npts = 0.05, 1000
    rng = np.random.default_rng(1663)
    kw = {"distance_threshold": 3.5 * std, "angle_threshold": 15 * DEG}
    errors = []
    for i in range(100):
        x, n = _radius_accuracy_cloud(rng, npts, std)
        if i < 3:
            fit = fit_surface(x, n, rng=i, **kw)
            assert fit.kind == "cylinder"
        else:
            fit = fit_cylinder(x, n, rng=i, **kw)
        assert fit.n_inliers == npts
        errors.append(fit.model.radius - 0.5)
    rmse = float(np.sqrt(np.mean(np.square(errors))))
    assert rmse <= 1.3 * std / np.sqrt(npts), rmse / (std / np.sqrt(npts))


def test_degenerate_line_finishes():
    """PCL SacTest.InfiniteLoop: 100 collinear points (x = 0..99, y = z = 0),
    sphere model, every estimator must return within 2 s. Here the points
    carry the normals of the plane they were probed on (+z): ``fit_sphere``
    fails cleanly (all samples degenerate) and ``fit_surface`` returns the
    plane (its tilt about the line known only through the normals, and
    flagged so), each within 2 s."""
    x = np.column_stack([np.arange(100.0), np.zeros(100), np.zeros(100)])
    n = np.tile([0.0, 0.0, 1.0], (100, 1))
    t0 = time.perf_counter()
    with pytest.raises(FitError, match="degenerate"):
        fit_sphere(x, n, distance_threshold=0.03, angle_threshold=5 * DEG, rng=0)
    assert time.perf_counter() - t0 < 2.0
    t0 = time.perf_counter()
    fit = fit_surface(x, n, distance_threshold=0.03, angle_threshold=5 * DEG, rng=0)
    assert time.perf_counter() - t0 < 2.0
    assert fit.kind == "plane" and fit.n_inliers == 100
    assert any(name.startswith("tilt") for name in fit.poorly_determined)


def test_project_points_sphere_and_cylinder():
    """PCL SampleConsensusModelSphere/Cylinder.projectPoints: five inliers
    projected onto a given sphere (c = (-0.32, -0.89, 0.37), r = 0.12) and
    cylinder (point (-0.59, 0.85, -0.80), direction (0.22, -0.70, 0.68),
    r = 0.18) within 1e-5 of PCL's values (``Sphere.project``,
    ``Cylinder.project``)."""
    s = Sphere(center=[-0.32, -0.89, 0.37], radius=0.12)
    x = [[-0.259754, -0.950873, 0.318377], [-0.221871, -0.973718, 0.353817],
         [-0.332269, -0.848851, 0.437499], [-0.327668, -0.800009, 0.290988],
         [-0.173948, -0.883831, 0.403625]]
    want = [[-0.247705, -0.963048, 0.308053], [-0.229419, -0.967278, 0.355062],
            [-0.338404, -0.828276, 0.471249], [-0.327668, -0.800009, 0.290988],
            [-0.203158, -0.885065, 0.396900]]
    assert np.abs(s.project(np.array(x)) - want).max() < 1e-5
    c = Cylinder(axis_point=[-0.59, 0.85, -0.80], axis_direction=[0.22, -0.70, 0.68],
                 radius=0.18)
    x = [[-0.616358, 0.713315, -0.885120], [-0.952749, 1.450040, -1.305640],
         [-0.644947, 1.421240, -1.421170], [-0.502111, 0.694671, -0.878344],
         [-0.664129, 0.557583, -0.750060]]
    want = [[-0.620532, 0.699027, -0.898478], [-0.943418, 1.449510, -1.309200],
            [-0.608243, 1.417710, -1.436680], [-0.502111, 0.694671, -0.878344],
            [-0.646557, 0.577140, -0.735612]]
    assert np.abs(c.project(np.array(x)) - want).max() < 1e-5


# ---------------------------------------------------------------------------
# the table and the mug: PCL's stereo scan (cropped, normals from the points)

# PCL's cylinder-segmentation tutorial on this scan: the mug has radius
# 0.0388 m ("about 4 cm"); issue 12 quotes ~7 221 inliers
MUG_RADIUS = 0.04
MUG_INLIERS = 7221
# thresholds: the table's residuals are 0.7 mm RMS but the stereo surfaces
# carry mm-level systematic errors, and PCA normals (k = 50) scatter by
# sigma_n ~ 6-7°: 10 mm and 20° (PCL's tutorial: 30 mm and 50 mm, with a
# normal weight of 0.1)
MUG_DIST = 0.01
MUG_ANGLE = 20 * DEG


@pytest.fixture(scope="module")
def mug_scene():
    f = read_pcd(DATA / "table_mug_crop.pcd")
    x = np.column_stack([f["x"], f["y"], f["z"]]).astype(np.float64)
    n = np.column_stack([f["normal_x"], f["normal_y"], f["normal_z"]])
    n = n.astype(np.float64)
    assert x.shape == (53309, 3)
    return x, n


@pytest.fixture(scope="module")
def mug_after_table(mug_scene):
    """The scan without the table: ``fit_plane`` (as the tutorial segments a
    plane first), its inliers removed."""
    x, n = mug_scene
    table = fit_plane(
        x, n, distance_threshold=MUG_DIST, angle_threshold=MUG_ANGLE, rng=0
    )
    assert table.n_inliers > 30000
    keep = ~table.inliers
    return x[keep], n[keep], table


def _is_mug(fit):
    return (
        fit.kind == "cylinder"
        and abs(fit.model.radius - MUG_RADIUS) < 0.005
        and 0.8 * MUG_INLIERS < fit.n_inliers < 1.2 * MUG_INLIERS
    )


def test_mug_found_with_min_inliers(mug_after_table):
    """Issue 12 item 1: the mug is a cylinder holding about a third of the
    points left after removing the table; ``fit_cylinder(min_inliers=2000)``
    must find it (radius 0.04 +- 0.005 m, 7221 +- 20 % inliers, axis within 5°
    of the table's normal: the mug stands on the table), and so must
    ``fit_surface`` with all kinds. Before the fix it
    failed with "1581 inliers of 4096 scored points, need at least 2000"
    (RANSAC compared min_inliers with the count on its 4096-point sample).
    """
    x, n, table = mug_after_table
    fit = fit_cylinder(
        x, n, distance_threshold=MUG_DIST, angle_threshold=MUG_ANGLE, rng=0,
        min_inliers=2000,
    )
    assert _is_mug(fit), (fit.n_inliers, fit.model.radius)
    cos_tilt = abs(np.dot(fit.model.axis_direction, table.model.normal))
    tilt = np.degrees(np.arccos(cos_tilt))
    assert tilt < 5.0
    # and model selection on the same points calls it a cylinder
    best = fit_surface(
        x, n, distance_threshold=MUG_DIST, angle_threshold=MUG_ANGLE, rng=0,
        min_inliers=2000,
    )
    assert _is_mug(best), (best.kind, best.n_inliers)


def test_mug_found_by_extract_surfaces(mug_scene):
    """Issue 12 item 1, extraction: ``extract_surfaces`` on the whole crop with
    ``min_inliers=2000`` must return the table and the mug among its
    surfaces, and the stop that ends the extraction with points left must be
    recorded (``notes``: one ``ExtractionNote`` with the unassigned count).
    Before the fix it returned only the table (as a 24 m cylinder) and
    stopped silently on the mug (and had no ``notes``)."""
    x, n = mug_scene
    notes = []
    fits = extract_surfaces(
        x, n, distance_threshold=MUG_DIST, angle_threshold=MUG_ANGLE,
        min_inliers=2000, rng=0, notes=notes,
    )
    assert any(_is_mug(f) for f in fits), [(f.kind, f.n_inliers) for f in fits]
    assert fits[0].n_inliers > 30000  # the table first
    # every early stop says what was left: one note, with the unassigned count
    unassigned = x.shape[0] - sum(f.n_inliers for f in fits)
    if unassigned:
        assert len(notes) == 1 and notes[0].n_unassigned == unassigned
        assert notes[0].message


def test_table_is_a_plane(mug_scene):
    """Issue 12 item 2 on a real table: ``fit_surface`` with default settings
    must call the table (≈ 34 000 of the 53 309 points; 1.4-2 mm bow over
    0.6 m) a plane with its flatness record; before the fix: a cylinder of
    R ≈ 24 m."""
    x, n = mug_scene
    fit = fit_surface(
        x, n, distance_threshold=MUG_DIST, angle_threshold=MUG_ANGLE, rng=0
    )
    assert fit.kind == "plane", (fit.kind, dict(fit.params))
    assert fit.n_inliers > 30000
    d = x[fit.inliers] @ fit.model.normal - fit.model.offset
    assert fit.flatness is not None
    assert fit.flatness.rms == pytest.approx(np.sqrt(np.mean(d * d)), abs=1e-9)
    assert fit.flatness.peak_to_valley == pytest.approx(np.ptp(d), abs=1e-9)


def test_mug_radius_agrees_with_points_only(mug_after_table):
    """Issue 12 item 4: with normals estimated from the points (PCA, k = 50),
    the mug's radius from points + normals must agree with a points-only
    least-squares cylinder on the same inliers (computed here with scipy
    ``least_squares`` on orthogonal distances, ``peer_tools``) within twice its
    reported standard error, and the consistency test of normals against
    points must be on record (``fit.normals_check``). Either way of being
    honest passes: down-weighting the biased normals (the test flagged), or a
    stderr that covers the disagreement. Before the fix the radius was
    0.84 mm off at 12 times its stderr, with no check recorded."""
    x, n, _ = mug_after_table
    fit = fit_cylinder(
        x, n, distance_threshold=MUG_DIST, angle_threshold=MUG_ANGLE, rng=0
    )
    assert _is_mug(fit)
    xi = x[fit.inliers]
    _, _, r_points = cylinder_ls_points_only(
        xi, fit.model.axis_direction, fit.model.axis_point, fit.model.radius
    )
    assert abs(r_points - MUG_RADIUS) < 0.005
    gap = abs(fit.model.radius - r_points)
    assert gap <= 2.0 * fit.stderr["radius"], (gap, fit.stderr["radius"])
    assert getattr(fit, "normals_check", None) is not None
