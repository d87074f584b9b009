"""Load and validate robot description files (TOML) into :class:`RobotModel`.

Keys carry their unit in the name (``a_mm``, ``alpha_deg``); values are
converted to SI here, once. ``load_robot("irb2000")`` loads a bundled cell,
``load_robot("path/to/cell.toml")`` a file. Errors name the file, the dotted
key and what was expected. The format is documented in ``docs/robot-files.md``.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from surfid.errors import RobotFileError
from surfid.robot.model import (
    Accuracy,
    DHTable,
    Drive,
    Dynamics,
    JointLimits,
    LinearLimit,
    Payload,
    RobotModel,
    SensorMount,
    Tool,
)
from surfid.units import DEG, MM, N_PER_MM, TORQUE_UNITS

SUPPORTED_FORMAT_VERSIONS = (1,)
NOISE_FORCE_N = 0.7
"""Default of ``sensor.noise_force_N`` [N]: the simulator's JR3 (thesis: ±0.7 N)."""
NOISE_TORQUE_NM = 0.02
"""Default of ``sensor.noise_torque_Nm`` [N·m]: the simulator's JR3."""
DRIFT_RATE_WALK_MN = 1.4
"""Default of ``sensor.drift_rate_walk_mN_per_s_sqrt_s`` [mN/s^1.5]."""


def _non_negative(r, key: str, default: float) -> float:
    v = r.number(key, default)
    if not (math.isfinite(v) and v >= 0):
        raise r.fail(key, "a non-negative finite number", v)
    return v


def bundled_robots() -> tuple[str, ...]:
    """Names of the robot descriptions shipped with surfid."""
    data = resources.files("surfid.robot") / "data"
    return tuple(sorted(p.name[:-5] for p in data.iterdir() if p.name.endswith(".toml")))


class _Reader:
    """Typed access to a parsed TOML table with error messages naming the key."""

    def __init__(self, doc: dict[str, Any], path: str) -> None:
        self.doc = doc
        self.path = path
        self.used: set[str] = set()

    def fail(self, key: str, expected: str, value: Any) -> RobotFileError:
        return RobotFileError(f"got {value!r}", path=self.path, key=key, expected=expected)

    def get(self, key: str, default: Any = ..., *, table: dict | None = None) -> Any:
        node: Any = self.doc if table is None else table
        parts = key.split(".")
        for i, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                if default is not ...:
                    return default
                raise RobotFileError(
                    "missing", path=self.path, key=".".join(parts[: i + 1]),
                    expected="a value",
                ) from None
            node = node[part]
        self.used.add(key)
        return node

    def number(self, key: str, default: Any = ..., *, positive: bool = False) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v):
            raise self.fail(key, "a number", v)
        if positive and not v > 0:
            raise self.fail(key, "a positive number", v)
        return float(v)

    def vector(self, key: str, n: int, default: Any = ..., *, finite: bool = True) -> list[float]:
        v = self.get(key, default)
        what = f"a list of {n} {'finite ' if finite else ''}numbers"
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(key, what, v)
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, int | float) or math.isnan(x):
                raise self.fail(key, what, v)
            if finite and not math.isfinite(x):
                raise self.fail(key, what, v)
            out.append(float(x))
        return out

    def matrix(self, key: str, n: int, default: Any = ...) -> list[list[float]]:
        v = self.get(key, default)
        what = f"a {n}x{n} matrix (list of {n} lists of {n} numbers)"
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(key, what, v)
        rows = []
        for row in v:
            if not isinstance(row, list) or len(row) != n or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in row
            ):
                raise self.fail(key, what, v)
            rows.append([float(x) for x in row])
        return rows

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.get(key, default)
        if not isinstance(v, str):
            raise self.fail(key, "a string", v)
        if choices is not None and v not in choices:
            raise self.fail(key, "one of " + ", ".join(repr(c) for c in choices), v)
        return v

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(key, "true or false", v)
        return v


def resolve_robot_path(name_or_path: str | Path) -> tuple[str, str]:
    """Return ``(label, toml_text)`` for a bundled name or a file path."""
    text_name = str(name_or_path)
    if text_name in bundled_robots():
        res = resources.files("surfid.robot") / "data" / f"{text_name}.toml"
        return text_name, res.read_text(encoding="utf-8")
    path = Path(name_or_path)
    if not path.is_file():
        raise RobotFileError(
            f"no such file, and not a bundled robot (bundled: {', '.join(bundled_robots())})",
            path=text_name,
        )
    try:
        return str(path), path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise RobotFileError(f"cannot read: {err}", path=str(path)) from err


def load_robot(name_or_path: str | Path = "irb2000") -> RobotModel:
    """Load a robot description.

    Parameters
    ----------
    name_or_path : str or path-like
        A bundled robot name (see :func:`bundled_robots`) or a TOML file.

    Returns
    -------
    RobotModel
        The validated model, in SI units.

    Raises
    ------
    RobotFileError
        If the file is missing, not TOML, or a key is missing or invalid.

    Examples
    --------
    >>> robot = load_robot("irb2000")
    >>> round(float(robot.tool.spring_constant), 1)  # 0.35 N/mm in N/m
    350.0
    """
    label, text = resolve_robot_path(name_or_path)
    return robot_from_toml(text, label)


def robot_from_toml(text: str, label: str = "<string>") -> RobotModel:
    """Build a :class:`RobotModel` from TOML text; ``label`` names it in errors."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise RobotFileError(f"not valid TOML: {err}", path=label) from err
    r = _Reader(doc, label)
    version = r.get("format_version", 1)
    if version not in SUPPORTED_FORMAT_VERSIONS:
        raise r.fail("format_version", f"one of {SUPPORTED_FORMAT_VERSIONS}", version)
    placeholders = r.get("placeholders", [])
    if not isinstance(placeholders, list) or not all(isinstance(p, str) for p in placeholders):
        raise r.fail("placeholders", "a list of dotted key names", placeholders)

    try:
        dh = DHTable(
            a=[x * MM for x in r.vector("kinematics.a_mm", 6)],
            alpha=[x * DEG for x in r.vector("kinematics.alpha_deg", 6)],
            d=[x * MM for x in r.vector("kinematics.d_mm", 6)],
            theta_offset=[x * DEG for x in r.vector("kinematics.theta_offset_deg", 6)],
            theta_map=r.matrix("kinematics.theta_map", 6, default=_identity()),
        )
    except ValueError as err:
        raise RobotFileError(str(err), path=label, key="kinematics") from err
    convention = r.string("kinematics.convention", "standard", choices=("standard",))
    del convention
    names = r.get("kinematics.joint_names", [f"joint_{i}" for i in range(1, 7)])
    if not (isinstance(names, list) and len(names) == 6 and all(isinstance(n, str) for n in names)):
        raise r.fail("kinematics.joint_names", "a list of 6 strings", names)

    try:
        drive = Drive(
            gear_ratios=r.vector("drive.gear_ratios", 6),
            coupling=r.matrix("drive.coupling", 6, default=_identity()),
        )
    except ValueError as err:
        raise RobotFileError(str(err), path=label, key="drive") from err

    linear = []
    lin_tables = r.get("limits.linear", [])
    if not isinstance(lin_tables, list):
        raise r.fail("limits.linear", "an array of tables [[limits.linear]]", lin_tables)
    for i, tab in enumerate(lin_tables):
        key = f"limits.linear[{i}]"
        sub = _Reader(tab if isinstance(tab, dict) else {}, label)
        try:
            lname = sub.string("name")
            coeffs = sub.vector("coefficients", 6)
            lo = sub.number("min_deg") * DEG
            hi = sub.number("max_deg") * DEG
        except RobotFileError as err:
            raise RobotFileError(
                f"got {tab!r}", path=label, key=f"{key}.{err.key}", expected=err.expected
            ) from err
        linear.append(LinearLimit(name=lname, coefficients=coeffs, minimum=lo, maximum=hi))
    try:
        limits = JointLimits(
            minimum=[x * DEG for x in r.vector("limits.position_min_deg", 6, finite=False)],
            maximum=[x * DEG for x in r.vector("limits.position_max_deg", 6, finite=False)],
            max_speed=[x * DEG for x in r.vector("limits.max_speed_deg_s", 6)],
            linear=tuple(linear),
        )
    except ValueError as err:
        raise RobotFileError(str(err), path=label, key="limits") from err

    tcs = r.vector("dynamics.time_constants_s", 6)
    if any(t <= 0 for t in tcs):
        raise r.fail("dynamics.time_constants_s", "six positive numbers", tcs)
    dynamics = Dynamics(
        sample_time=r.number("dynamics.sample_time_s", positive=True), time_constants=tcs
    )

    unit = r.string("sensor.raw_torque_unit", choices=tuple(TORQUE_UNITS))
    sensor = SensorMount(
        rotation_z=r.number("sensor.rotation_z_deg") * DEG,
        offset=[x * MM for x in r.vector("sensor.offset_mm", 3)],
        raw_left_handed=r.boolean("sensor.raw_left_handed"),
        raw_torque_scale=TORQUE_UNITS[unit],
        raw_torque_unit=unit,
        force_range=(force_range := r.number("sensor.range_N", 400.0, positive=True)),
        torque_range=r.number("sensor.range_Nm", 0.1 * force_range, positive=True),
        reset_joints=[x * DEG for x in r.vector("sensor.reset_joints_deg", 6)],
        noise_force=_non_negative(r, "sensor.noise_force_N", NOISE_FORCE_N),
        noise_torque=_non_negative(r, "sensor.noise_torque_Nm", NOISE_TORQUE_NM),
        drift_rate_walk=_non_negative(r, "sensor.drift_rate_walk_mN_per_s_sqrt_s",
                                      DRIFT_RATE_WALK_MN) * 1e-3,
        drift_walk=_non_negative(r, "sensor.drift_walk_mN_per_sqrt_s", 0.0) * 1e-3,
        drift_rate_sigma=_non_negative(r, "sensor.drift_rate_sigma_mN_per_s", 10.0) * 1e-3,
    )
    tool = Tool(
        free_length=r.number("tool.free_length_mm") * MM,
        spring_constant=r.number("tool.spring_constant_N_per_mm", positive=True) * N_PER_MM,
        tip_radius=r.number("tool.tip_radius_mm") * MM,
    )
    if tool.tip_radius < 0:
        raise r.fail("tool.tip_radius_mm", "a non-negative number", tool.tip_radius / MM)
    mass = r.number("payload.mass_kg")
    if mass < 0:
        raise r.fail("payload.mass_kg", "a non-negative number", mass)
    payload = Payload(
        mass=mass,
        cog=[x * MM for x in r.vector("payload.cog_mm", 3)],
        gravity=r.number("payload.gravity_m_s2", 9.81, positive=True),
    )
    flat = r.number("accuracy.flatness_mm", 1.0)
    if not (math.isfinite(flat) and flat >= 0):
        raise r.fail("accuracy.flatness_mm", "a finite number >= 0", flat)
    rel = r.number("accuracy.flatness_relative", 0.002)
    if not (math.isfinite(rel) and 0 <= rel < 1):
        raise r.fail("accuracy.flatness_relative", "a number in [0, 1)", rel)
    r_max = r.number("accuracy.max_radius_mm", math.inf, positive=True)
    accuracy = Accuracy(flatness=flat * MM, flatness_relative=rel, max_radius=r_max * MM)
    for p in placeholders:
        if r.get(p, None) is None:
            raise r.fail("placeholders", "dotted names of keys present in the file", p)
    return RobotModel(
        name=r.string("name"),
        description=r.string("description", ""),
        source=label,
        dh=dh,
        drive=drive,
        limits=limits,
        dynamics=dynamics,
        sensor=sensor,
        tool=tool,
        payload=payload,
        joint_names=tuple(names),
        placeholders=tuple(placeholders),
        toml_text=text,
        accuracy=accuracy,
    )


def _identity() -> list[list[float]]:
    return [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
