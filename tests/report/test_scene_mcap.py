"""scene.mcap: valid MCAP (mcapcheck), readable by rosbags, content matches the report."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest


def _messages(path):
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([Path(path)]) as reader:
        conns = {c.topic: c for c in reader.connections}
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return conns, out


@pytest.mark.parametrize("which", ["fitted", "fitted_sphere"])
def test_mcapcheck_accepts_the_scene(which, request, mcapcheck):
    result, _, _ = request.getfixturevalue(which)
    proc = subprocess.run([str(mcapcheck), str(result.outdir / "scene.mcap")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "RESULT: OK" in proc.stdout
    assert 'profile="ros2"' in proc.stdout


def test_rosbags_reads_topics_and_types(fitted):
    result, report, _ = fitted
    conns, msgs = _messages(result.outdir / "scene.mcap")
    assert {t: c.msgtype for t, c in conns.items()} == {
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/contacts": "sensor_msgs/msg/PointCloud2",
        "/surfaces": "visualization_msgs/msg/MarkerArray",
        "/contact_forces": "visualization_msgs/msg/MarkerArray",
    }
    # point cloud: x, y, z, normals and the surface label of every contact point
    cloud = msgs["/contacts"][0]
    names = [f.name for f in cloud.fields]
    assert names == ["x", "y", "z", "normal_x", "normal_y", "normal_z", "surface", "rgb"]
    dtype = np.dtype([(n, "<i4" if n == "surface" else "<u4" if n == "rgb" else "<f4")
                      for n in names])
    rec = np.frombuffer(bytes(cloud.data), dtype=dtype)
    assert cloud.width == report["contact"]["n_points"] == rec.size
    xyz = np.column_stack([rec["x"], rec["y"], rec["z"]])
    np.testing.assert_allclose(xyz, result.data.points_base, atol=1e-4)
    np.testing.assert_array_equal(rec["surface"], result.data.labels)
    assert cloud.header.frame_id == "base"
    # object frames on /tf_static match the report
    static = {t.child_frame_id: t for t in msgs["/tf_static"][0].transforms}
    for s in report["surfaces"]:
        tr = static[s["frame"]["name"]]
        q = tr.transform.rotation
        np.testing.assert_allclose([q.x, q.y, q.z, q.w], s["frame"]["quaternion_xyzw"], atol=1e-12)
        p = tr.transform.translation
        np.testing.assert_allclose([p.x, p.y, p.z], s["frame"]["position_m"], atol=1e-12)
    assert static["sensor"].header.frame_id == "flange"
    # dynamic arm frames
    first = msgs["/tf"][0].transforms
    assert [(t.header.frame_id, t.child_frame_id) for t in first] == [("base", "flange"),
                                                                     ("sensor", "tcp")]
    # markers: a triangle list per surface (+ the TCP path), arrows for the forces
    markers = msgs["/surfaces"][0].markers
    tri = [m for m in markers if m.type == 11]
    assert len(tri) == len(report["surfaces"])
    assert len(tri[0].points) % 3 == 0 and len(tri[0].points) > 0
    assert any(m.type == 4 and m.ns == "tcp_path" for m in markers)
    arrows = msgs["/contact_forces"][0].markers
    assert arrows and all(m.type == 0 and len(m.points) == 2 for m in arrows)
    # arrows point out of the material, along the contact force on the tool
    n = np.asarray(report["surfaces"][0]["normal"])
    d = np.array([[a.points[1].x - a.points[0].x, a.points[1].y - a.points[0].y,
                   a.points[1].z - a.points[0].z] for a in arrows])
    assert np.all(d @ n > 0.02)  # 4 N at 10 mm per N


def test_sphere_has_a_sphere_marker(fitted_sphere):
    result, report, _ = fitted_sphere
    _, msgs = _messages(result.outdir / "scene.mcap")
    spheres = [m for m in msgs["/surfaces"][0].markers if m.type == 2]
    assert len(spheres) == 1
    s = report["surfaces"][0]
    np.testing.assert_allclose(spheres[0].scale.x, 2 * s["radius_m"], rtol=1e-12)
    pos = spheres[0].pose.position
    np.testing.assert_allclose([pos.x, pos.y, pos.z], s["center_m"], atol=1e-12)


def test_schemas_match_ros2_humble_definitions():
    """Our hand-written ros2msg texts have the fields of ROS 2 Humble's messages."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from surfid.report.scene_mcap import SCHEMAS

    humble = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in SCHEMAS.items():
        parts = text.split("=" * 80 + "\n")
        ours = dict(get_types_from_msg(parts[0], name))
        for dep in parts[1:]:
            header, body = dep.split("\n", 1)
            dep_name = header.removeprefix("MSG: ")
            pkg, typ = dep_name.split("/")
            ours.update(get_types_from_msg(body, f"{pkg}/msg/{typ}"))
        for typename, (_, fields) in ours.items():
            want = humble.fielddefs[typename][1]
            assert [f[0] for f in fields] == [f[0] for f in want], typename


# --------------------------------------------------------------------------
# our CDR encoders against mcap_ros2's dynamic encoder (an independent implementation)


def _reference_encoder(msgtype):
    from mcap_ros2._dynamic import serialize_dynamic

    from surfid.report.scene_mcap import SCHEMAS

    return serialize_dynamic(msgtype, SCHEMAS[msgtype])[msgtype]


def _as_reference(marker):
    """The marker with its points as mcap_ros2 takes them (dicts)."""
    m = dict(marker)
    m["points"] = [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
                   for p in np.asarray(marker["points"]).reshape(-1, 3)]
    return m


def test_cdr_encoders_agree_with_mcap_ros2(fitted):
    from surfid.report import scene_mcap as sm

    result, report, _ = fitted
    data = result.data
    ns = 1_234_567_890_123
    tf = {"transforms": [sm._transform(ns, "base", f"frame_{k}é", np.eye(4) + 0.1 * k)
                         for k in range(3)]}
    assert sm.encode_tf_message(tf) == _reference_encoder(sm.TF_MESSAGE)(tf)
    assert sm.encode_tf_message({"transforms": []}) == _reference_encoder(sm.TF_MESSAGE)(
        {"transforms": []})
    cloud = sm._point_cloud(ns, data)
    assert sm.encode_point_cloud2(cloud) == _reference_encoder(sm.POINT_CLOUD2)(cloud)
    markers = sm._surface_markers(ns, data, report) + sm._arrow_markers(ns, data)
    rgba = (0.1, 0.2, 0.3, 0.4)
    odd = sm._marker(ns, sm._LINE_STRIP, "odd", 7, rgba=rgba, points=np.zeros((0, 3)),
                     text="ünïcode")
    odd["colors"] = [sm._color(rgba[:3], 0.5)] * 2
    odd["uv_coordinates"] = [{"u": 0.25, "v": 0.75}]
    odd["texture"] = {"header": sm._header(ns, "x"), "format": "png", "data": b"\x01\x02\x03"}
    markers.append(odd)
    ours = sm.encode_marker_array({"markers": markers})
    ref = _reference_encoder(sm.MARKER_ARRAY)({"markers": [_as_reference(m) for m in markers]})
    assert ours == ref


@pytest.mark.parametrize("seed", [0, 1])
def test_arm_tf_fast_path_is_the_general_encoding(seed):
    from surfid.report import scene_mcap as sm

    rng = np.random.default_rng(seed)
    ns = int(rng.integers(0, 2**31 - 1)) * 10**9 + int(rng.integers(0, 10**9))
    p, q, z = rng.normal(size=3).tolist(), rng.normal(size=4).tolist(), float(rng.normal())
    stamp = {"sec": ns // 10**9, "nanosec": ns % 10**9}
    msg = {"transforms": [
        {"header": {"stamp": stamp, "frame_id": "base"}, "child_frame_id": "flange",
         "transform": {"translation": dict(zip("xyz", p, strict=True)),
                       "rotation": dict(zip("xyzw", q, strict=True))}},
        {"header": {"stamp": stamp, "frame_id": "sensor"}, "child_frame_id": "tcp",
         "transform": {"translation": {"x": 0.0, "y": 0.0, "z": z},
                       "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}},
    ]}
    assert sm.encode_arm_tf(ns, p, q, z) == _reference_encoder(sm.TF_MESSAGE)(msg)


def test_scene_is_deterministic(fitted, tmp_path):
    from surfid.report.scene_mcap import write_scene

    result, report, _ = fitted
    a = write_scene(tmp_path / "a.mcap", report, result.data).read_bytes()
    b = write_scene(tmp_path / "b.mcap", report, result.data).read_bytes()
    assert a == b == (result.outdir / "scene.mcap").read_bytes()
