"""Work-cell files: ``cell.toml`` (written and read back), an ABB RAPID module, ROS 2 transforms.

The object frames of :mod:`surfid.cell.frames` in the formats controllers and
lab scripts load (``docs/fit.md``, "Work-cell calibration"):

- :func:`cell_toml` / :func:`read_cell`: surfid's own ``cell.toml``, every
  frame as a 4×4 transform and position + quaternion (REP-103, metres) with
  standard errors (``nan`` where the frame convention fixes the axis);
- :func:`rapid_module`: ``wobjdata`` declarations (mm, quaternion w, x, y, z)
  and the identified payload as ``loaddata``;
- :func:`ros2_static_yaml` and :func:`ros2_launch_py`: static transforms for
  ``tf2_ros``.

Names are made identifiers that RAPID and ROS accept (:func:`unique_names`).
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from surfid.cell.frames import CELL_SCHEMA_VERSION, ObjectFrame
from surfid.errors import SurfidError
from surfid.units import MM


def _identifier(name: str, used: set[str], max_len: int = 32) -> str:
    """A RAPID / ROS-safe identifier: letter first, [A-Za-z0-9_], unique."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name).strip("_") or "obj"
    if not s[0].isalpha():
        s = "o_" + s
    s = s[:max_len]
    base, i = s, 1
    while s.lower() in used:
        suffix = f"_{i}"
        s = base[: max_len - len(suffix)] + suffix
        i += 1
    used.add(s.lower())
    return s


def unique_names(frames: Sequence[ObjectFrame], max_len: int = 32) -> list[str]:
    """Sanitised unique names of ``frames`` (RAPID identifiers allow 32 chars)."""
    used: set[str] = set()
    return [_identifier(f.name, used, max_len) for f in frames]


def _toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _toml_float(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if v is None:
        return "nan"
    if isinstance(v, np.ndarray):
        return _toml_value(v.tolist())
    if isinstance(v, Sequence):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_table(lines: list[str], header: str, d: Mapping[str, Any]) -> None:
    lines.append(header)
    subs = []
    for k, v in d.items():
        if isinstance(v, Mapping):
            subs.append((k, v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    lines.append("")
    inner = header.strip("[]")
    for k, v in subs:
        _toml_table(lines, f"[{inner}.{k}]", v)


def _payload_dict(payload: Any) -> dict[str, Any] | None:
    if payload is None:
        return None
    if isinstance(payload, Mapping):
        return dict(payload)
    return {"mass_kg": float(payload.mass), "cog_m": [float(x) for x in payload.cog],
            "gravity_m_s2": float(payload.gravity), "frame": "sensor"}


def cell_toml(
    frames: Sequence[ObjectFrame],
    *,
    robot: str = "",
    payload: Any = None,
    sources: Sequence[str] = (),
    comments: Sequence[str] = (),
) -> str:
    """Text of ``cell.toml``: every object frame in the base frame, SI units.

    Layout (``docs/fit.md``): top-level ``schema_version``,
    ``surfid_version``, ``robot``, ``base_frame``, ``sources``; an optional
    ``[payload]`` table (``mass_kg``, ``cog_m`` in S); one ``[[object]]`` per
    frame with ``name``, ``kind``, ``source``, ``position_m``,
    ``quaternion_xyzw``, ``matrix`` (4 rows), ``position_stderr_m`` and
    ``rotation_stderr_rad`` (in the object's own axes; ``nan`` = free),
    ``free_axes``, an ``[object.surface]`` table with the primitive's
    parameters and, with a nominal placement, ``[object.nominal]``.

    Parameters
    ----------
    frames : sequence of ObjectFrame
    robot : str, optional
        Robot name.
    payload : Payload or mapping, optional
        The payload used or identified.
    sources : sequence of str, optional
        Input files.
    comments : sequence of str, optional
        Extra comment lines written at the top (e.g. warnings).

    Returns
    -------
    str
    """
    from surfid import __version__

    names = unique_names(frames)
    lines = [
        "# surfid work-cell calibration: identified object frames in the robot base frame.",
        "# Units SI (m, rad, kg); quaternions x, y, z, w (ROS REP-103).",
        "# position_stderr_m / rotation_stderr_rad are along / about the object's own axes;",
        "# nan marks a degree of freedom fixed by convention (see free_axes, docs/fit.md).",
    ]
    lines += [f"# {c}" for c in comments]
    lines += [
        f"schema_version = {_toml_value(CELL_SCHEMA_VERSION)}",
        f"surfid_version = {_toml_value(__version__)}",
        f"robot = {_toml_value(robot)}",
        'base_frame = "base"',
        f"sources = {_toml_value(list(sources))}",
        "",
    ]
    pd = _payload_dict(payload)
    if pd is not None:
        _toml_table(lines, "[payload]", pd)
    for f, name in zip(frames, names, strict=True):
        lines.append("[[object]]")
        body = {
            "name": name,
            "kind": f.kind,
            "source": f.source,
            "position_m": f.position.tolist(),
            "quaternion_xyzw": f.quaternion_xyzw.tolist(),
            "matrix": f.object2base.tolist(),
            "position_stderr_m": f.position_stderr.tolist(),
            "rotation_stderr_rad": f.rotation_stderr.tolist(),
            "free_axes": list(f.free_axes),
        }
        for k, v in body.items():
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
        _toml_table(lines, "[object.surface]", dict(f.surface))
        if f.nominal:
            _toml_table(lines, "[object.nominal]", _flat_nominal(f.nominal))
    return "\n".join(lines).rstrip() + "\n"


def _flat_nominal(d: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out[k] = {kk: vv for kk, vv in v.items() if vv is not None}
        elif v is not None:
            out[k] = v
    return out


def read_cell(path: str | Path) -> dict[str, Any]:
    """Parse a ``cell.toml`` written by :func:`cell_toml`.

    Raises
    ------
    SurfidError
        If the file cannot be read, is not TOML or lacks ``[[object]]`` keys.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as err:
        raise SurfidError(f"{p}: cannot read the cell file: {err.strerror}") from err
    except tomllib.TOMLDecodeError as err:
        raise SurfidError(f"{p}: not valid TOML: {err}") from err
    for i, obj in enumerate(data.get("object", [])):
        for key in ("name", "kind", "position_m", "quaternion_xyzw", "matrix"):
            if key not in obj:
                raise SurfidError(f"{p}: object[{i}].{key}: missing")
    return data


def _rapid_num(x: float, digits: int = 3) -> str:
    s = f"{x:.{digits}f}"
    s = s.rstrip("0").rstrip(".") if "." in s else s
    return "0" if s in ("-0", "") else s


def rapid_module(
    frames: Sequence[ObjectFrame],
    *,
    payload: Any = None,
    module_name: str = "SurfidCell",
    sources: Sequence[str] = (),
) -> str:
    """An ABB RAPID module declaring one ``wobjdata`` per frame and the payload.

    Each work object is stationary (``robhold`` FALSE, ``ufprog`` TRUE, no
    ``ufmec``) with its user frame ``uframe`` at the identified frame:
    position in mm, orientation as the quaternion ``[q1, q2, q3, q4]`` =
    ``[w, x, y, z]`` (RAPID's order), and an identity object frame. RAPID
    defines ``uframe`` in the world frame; surfid's frames are in the robot
    base frame, which equals world unless the robot's base frame is moved.
    The payload is a ``loaddata`` with the mass [kg], the centre of gravity
    [mm] in the wrist (flange) frame, identity axes of moment and zero
    moments of inertia (not identified).

    Parameters
    ----------
    frames : sequence of ObjectFrame
    payload : Payload or mapping, optional
        ``mass_kg`` and ``cog_m`` in the sensor frame S, plus
        ``sensor2flange`` (4, 4) to express the COG in the flange frame (a
        :class:`surfid.robot.model.Payload` is taken as given in S with S at
        the flange origin unless ``sensor2flange`` is supplied in a mapping).
    module_name : str, optional
    sources : sequence of str, optional
        Written as comments.

    Returns
    -------
    str
        The module text (``MODULE ... ENDMODULE``).

    Examples
    --------
    >>> from surfid.fit.primitives import Sphere
    >>> from surfid.cell.frames import object_frame
    >>> f = object_frame(Sphere(center=[1, 0, 0.5], radius=0.1), [[1, 0, 0.6]], name="ball")
    >>> line = [ln.strip() for ln in rapid_module([f]).splitlines() if "wobjdata" in ln][0]
    >>> line.split(" := ")[0]
    'PERS wobjdata wobj_ball'
    >>> line.split(" := ")[1]
    '[FALSE, TRUE, "", [[1000, 0, 500], [1, 0, 0, 0]], [[0, 0, 0], [1, 0, 0, 0]]];'
    """
    from surfid import __version__

    used: set[str] = set()
    mod = _identifier(module_name, set(), 32)
    lines = [
        f"MODULE {mod}",
        f"  ! Work-cell calibration identified by surfid {__version__}.",
        "  ! Work objects: uframe = identified object frame in the robot base frame",
        "  ! (= world unless the base frame is moved); "
        "[x, y, z] mm, [q1, q2, q3, q4] = [w, x, y, z].",
    ]
    lines += [f"  ! source: {s}" for s in sources]
    for f in frames:
        name = _identifier("wobj_" + f.name, used, 32)
        pos = f.position / MM
        qx, qy, qz, qw = f.quaternion_xyzw
        se_p = ", ".join("free" if not math.isfinite(v) else f"{v / MM:.3f}"
                         for v in f.position_stderr)
        se_r = ", ".join("free" if not math.isfinite(v) else f"{math.degrees(v):.4f}"
                         for v in f.rotation_stderr)
        lines.append(f"  ! {f.kind} {f.name}: stderr position (object x, y, z) [mm]: {se_p}; "
                     f"rotation [deg]: {se_r}")
        pos_s = ", ".join(_rapid_num(v, 3) for v in pos)
        q_s = ", ".join(_rapid_num(v, 9) for v in (qw, qx, qy, qz))
        lines.append(f"  PERS wobjdata {name} := [FALSE, TRUE, \"\", [[{pos_s}], [{q_s}]], "
                     "[[0, 0, 0], [1, 0, 0, 0]]];")
    pd = _payload_dict(payload)
    if pd is not None:
        cog = np.asarray(pd.get("cog_m", [0.0, 0.0, 0.0]), dtype=np.float64)
        s2f = pd.get("sensor2flange")
        if s2f is not None:
            s2f = np.asarray(s2f, dtype=np.float64)
            cog = s2f[:3, :3] @ cog + s2f[:3, 3]
        cog_s = ", ".join(_rapid_num(v, 3) for v in cog / MM)
        lines += [
            "  ! Payload: mass [kg], centre of gravity [mm] in the wrist (flange) frame,",
            "  ! axes of moment [q1..q4]; moments of inertia not identified (0 kg*m^2).",
            f"  PERS loaddata load_surfid := [{_rapid_num(float(pd['mass_kg']), 3)}, "
            f"[{cog_s}], [1, 0, 0, 0], 0, 0, 0];",
        ]
    lines.append("ENDMODULE")
    return "\n".join(lines) + "\n"


def ros2_static_yaml(frames: Sequence[ObjectFrame], *, parent: str = "base") -> str:
    """Static transforms of the frames as YAML, with the matching commands.

    The document is ``{static_transforms: [{parent_frame, child_frame,
    translation: {x, y, z}, rotation: {x, y, z, w}}, ...]}`` (metres,
    REP-103); each entry is preceded by the equivalent
    ``ros2 run tf2_ros static_transform_publisher`` command as a comment.
    """
    names = unique_names(frames, 64)
    lines = [
        "# Object frames identified by surfid, as ROS 2 static transforms "
        "(m; quaternion x, y, z, w).",
        "# Publish one with the command above its entry, or load the list in a launch file",
        "# (see surfid.cell.files.ros2_launch_py / docs/fit.md).",
        "static_transforms:",
    ]
    for f, name in zip(frames, names, strict=True):
        x, y, z = (float(v) for v in f.position)
        qx, qy, qz, qw = (float(v) for v in f.quaternion_xyzw)
        lines += [
            f"  # ros2 run tf2_ros static_transform_publisher --x {x:.6f} --y {y:.6f} --z {z:.6f} "
            f"--qx {qx:.9f} --qy {qy:.9f} --qz {qz:.9f} --qw {qw:.9f} "
            f"--frame-id {parent} --child-frame-id {name}",
            f"  - parent_frame: {parent}",
            f"    child_frame: {name}",
            f"    kind: {f.kind}",
            f"    translation: {{x: {x!r}, y: {y!r}, z: {z!r}}}",
            f"    rotation: {{x: {qx!r}, y: {qy!r}, z: {qz!r}, w: {qw!r}}}",
        ]
    return "\n".join(lines) + "\n"


def ros2_launch_py(frames: Sequence[ObjectFrame], *, parent: str = "base") -> str:
    """A ROS 2 Python launch file starting one static_transform_publisher per frame."""
    names = unique_names(frames, 64)
    lines = [
        '"""Static transforms of the object frames identified by surfid (ros2 launch FILE)."""',
        "",
        "from launch import LaunchDescription",
        "from launch_ros.actions import Node",
        "",
        "",
        "def generate_launch_description():",
        "    return LaunchDescription([",
    ]
    for f, name in zip(frames, names, strict=True):
        x, y, z = f.position
        qx, qy, qz, qw = f.quaternion_xyzw
        args = ["--x", f"{x:.6f}", "--y", f"{y:.6f}", "--z", f"{z:.6f}",
                "--qx", f"{qx:.9f}", "--qy", f"{qy:.9f}", "--qz", f"{qz:.9f}",
                "--qw", f"{qw:.9f}", "--frame-id", parent, "--child-frame-id", name]
        lines += [
            "        Node(",
            '            package="tf2_ros",',
            '            executable="static_transform_publisher",',
            f'            name="surfid_{name}",',
            f"            arguments={args!r},",
            "        ),",
        ]
    lines += ["    ])", ""]
    return "\n".join(lines)


__all__ = [
    "cell_toml",
    "rapid_module",
    "read_cell",
    "ros2_launch_py",
    "ros2_static_yaml",
    "unique_names",
]
