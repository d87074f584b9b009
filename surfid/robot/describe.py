"""Human-readable and JSON views of a :class:`RobotModel` (mm and degrees)."""

from __future__ import annotations

import numpy as np

from surfid.robot.model import RobotModel


def robot_to_dict(robot: RobotModel) -> dict:
    """JSON-ready description in SI units, with the placeholder keys listed."""
    def lst(a):
        return [float(x) for x in np.asarray(a).ravel()]

    return {
        "name": robot.name,
        "description": robot.description,
        "source": robot.source,
        "placeholders": list(robot.placeholders),
        "dh": {"a_m": lst(robot.dh.a), "alpha_rad": lst(robot.dh.alpha), "d_m": lst(robot.dh.d),
               "theta_offset_rad": lst(robot.dh.theta_offset),
               "theta_map": robot.dh.theta_map.tolist()},
        "drive": {"gear_ratios": lst(robot.drive.gear_ratios),
                  "coupling": robot.drive.coupling.tolist()},
        "limits": {
            "min_rad": [None if not np.isfinite(x) else float(x) for x in robot.limits.minimum],
            "max_rad": [None if not np.isfinite(x) else float(x) for x in robot.limits.maximum],
            "max_speed_rad_s": lst(robot.limits.max_speed),
            "linear": [{"name": x.name, "coefficients": lst(x.coefficients),
                        "min_rad": x.minimum, "max_rad": x.maximum} for x in robot.limits.linear],
        },
        "dynamics": {"sample_time_s": robot.dynamics.sample_time,
                     "time_constants_s": lst(robot.dynamics.time_constants)},
        "sensor": {"rotation_z_rad": robot.sensor.rotation_z, "offset_m": lst(robot.sensor.offset),
                   "raw_left_handed": robot.sensor.raw_left_handed,
                   "raw_torque_unit": robot.sensor.raw_torque_unit,
                   "range_N": robot.sensor.force_range,
                   "range_Nm": robot.sensor.torque_range,
                   "reset_joints_rad": lst(robot.sensor.reset_joints),
                   "noise_force_N": robot.sensor.noise_force,
                   "noise_torque_Nm": robot.sensor.noise_torque},
        "tool": {"free_length_m": robot.tool.free_length,
                 "spring_constant_N_per_m": robot.tool.spring_constant,
                 "tip_radius_m": robot.tool.tip_radius},
        "payload": {"mass_kg": robot.payload.mass, "cog_m": lst(robot.payload.cog),
                    "gravity_m_s2": robot.payload.gravity},
        "accuracy": {"flatness_m": robot.accuracy.flatness,
                     "flatness_relative": robot.accuracy.flatness_relative,
                     "max_radius_m": (robot.accuracy.max_radius
                                      if np.isfinite(robot.accuracy.max_radius) else None)},
        "joint_names": list(robot.joint_names),
    }


def describe_robot(robot: RobotModel) -> str:
    """Multi-line text in mm and degrees; placeholder values are marked."""
    ph = set(robot.placeholders)

    def mark(key: str) -> str:
        return "   <-- PLACEHOLDER: replace with your cell's calibration" if key in ph else ""

    def fmt(a, scale=1.0, prec=3):
        return "[" + ", ".join(
            ("inf" if x > 0 else "-inf") if not np.isfinite(x) else f"{x * scale:.{prec}f}"
            for x in np.asarray(a, dtype=float)
        ) + "]"

    d = np.degrees
    lines = [
        f"robot: {robot.name} ({robot.description})",
        f"source: {robot.source}",
        "units: lengths in mm, angles in degrees",
        "",
        "Denavit-Hartenberg (standard; theta = theta_map @ q + offset):",
        "  link     a [mm]  alpha [deg]     d [mm]  theta offset [deg]",
    ]
    for i in range(6):
        lines.append(
            f"  {i + 1:>4} {robot.dh.a[i] * 1e3:10.3f} {d(robot.dh.alpha[i]):12.3f} "
            f"{robot.dh.d[i] * 1e3:10.3f} {d(robot.dh.theta_offset[i]):19.3f}"
        )
    tm = robot.dh.theta_map
    if not np.allclose(tm, np.eye(6)):
        for i in range(6):
            row = tm[i]
            if not np.allclose(row, np.eye(6)[i]):
                terms = " ".join(f"{c:+g}*q{j + 1}" for j, c in enumerate(row) if c != 0)
                lines.append(f"  theta_{i + 1} = {terms}")
    lines += [
        "",
        f"gear ratios: {fmt(robot.drive.gear_ratios, prec=2)}{mark('drive.gear_ratios')}",
    ]
    cp = robot.drive.coupling
    for i in range(6):
        if not np.allclose(cp[i], np.eye(6)[i]):
            terms = " + ".join(f"{c:g}*m{j + 1}" if c != 1 else f"m{j + 1}"
                               for j, c in enumerate(cp[i]) if c != 0)
            lines.append(f"  coupling: q{i + 1} = ({terms}) / N{i + 1}")
    lim = robot.limits
    lines += [
        "",
        f"joint limits min [deg]: {fmt(d(lim.minimum), prec=1)}",
        f"joint limits max [deg]: {fmt(d(lim.maximum), prec=1)}",
    ]
    for x in lim.linear:
        lines.append(f"linear limit {x.name}: {d(x.minimum):.1f} < . < {d(x.maximum):.1f} deg")
    lines += [
        f"max joint speed [deg/s]: {fmt(d(lim.max_speed), prec=1)}",
        f"sample time: {robot.dynamics.sample_time * 1e3:.3f} ms; joint time constants [s]: "
        f"{fmt(robot.dynamics.time_constants, prec=4)}",
        "",
        f"sensor: rotation about z6 {d(robot.sensor.rotation_z):.3f} deg, offset "
        f"{fmt(robot.sensor.offset, 1e3)} mm{mark('sensor.offset_mm')}",
        f"  raw axes {'left' if robot.sensor.raw_left_handed else 'right'}-handed, raw torque "
        f"unit {robot.sensor.raw_torque_unit}, range {robot.sensor.force_range:.0f} N, "
        f"{robot.sensor.torque_range:.4g} N·m",
        f"  reset pose [deg]: {fmt(d(robot.sensor.reset_joints), prec=1)}",
        f"  stated noise (1 sigma per sample): {robot.sensor.noise_force:.4g} N, "
        f"{robot.sensor.noise_torque:.4g} N·m",
        f"tool: free length {robot.tool.free_length * 1e3:.3f} mm{mark('tool.free_length_mm')}",
        f"  spring constant {robot.tool.spring_constant * 1e-3:.4f} N/mm",
        f"  tip radius {robot.tool.tip_radius * 1e3:.3f} mm{mark('tool.tip_radius_mm')}",
        f"payload: mass {robot.payload.mass:.3f} kg{mark('payload.mass_kg')}, COG in S "
        f"{fmt(robot.payload.cog, 1e3)} mm{mark('payload.cog_mm')}, g = "
        f"{robot.payload.gravity:.5g} m/s^2",
        f"accuracy (systematic floor): flatness {robot.accuracy.flatness * 1e3:.3f} mm"
        f"{mark('accuracy.flatness_mm')}, or {robot.accuracy.flatness_relative * 100:.3g} % of "
        f"the probed chord{mark('accuracy.flatness_relative')}; max radius "
        + (f"{robot.accuracy.max_radius * 1e3:.0f} mm" if np.isfinite(robot.accuracy.max_radius)
           else "none"),
    ]
    if ph:
        lines += ["", "placeholders (replace with your cell's values): " + ", ".join(sorted(ph))]
    return "\n".join(lines)
