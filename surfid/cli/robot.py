"""``surfid robot``: show the robot model, forward and inverse kinematics."""

from __future__ import annotations

import json

import click

from surfid.cli.options import json_opt, parse_floats, robot_opt

FRAME_CHOICE = click.Choice(["flange", "sensor", "tcp"])


@click.group()
def robot() -> None:
    """Show the robot model; forward and inverse kinematics.

    Example: surfid robot fk --joints 0,0,0,90,90,0 --deg --frame sensor
    """


def _pose_dict(t, frame: str, q) -> dict:
    from surfid.transforms import quaternion_from_matrix

    qx, qy, qz, qw = quaternion_from_matrix(t[:3, :3])
    return {
        "frame": frame,
        "joints_rad": [float(x) for x in q],
        "position_m": [float(x) for x in t[:3, 3]],
        "rotation": [[float(x) for x in row] for row in t[:3, :3]],
        "quaternion_xyzw": [float(qx), float(qy), float(qz), float(qw)],
    }


def _echo_pose(d: dict) -> None:
    import numpy as np

    p = np.array(d["position_m"]) * 1000
    click.echo(f"frame: {d['frame']}")
    click.echo("joints [deg]: " + ", ".join(f"{x:.4f}" for x in np.degrees(d["joints_rad"])))
    click.echo("position [mm]: " + ", ".join(f"{x:.3f}" for x in p))
    click.echo("rotation (columns: x, y, z axes in base):")
    for row in d["rotation"]:
        click.echo("  " + "  ".join(f"{x:+.6f}" for x in row))
    click.echo("quaternion (x, y, z, w): " + ", ".join(f"{x:+.6f}" for x in d["quaternion_xyzw"]))


@robot.command("show")
@robot_opt
@json_opt
def show(robot_name: str, as_json: bool) -> None:
    """Print the robot model (mm and degrees); flag placeholder values.

    Example: surfid robot show --robot irb2000
    """
    from surfid.robot import load_robot
    from surfid.robot.describe import describe_robot, robot_to_dict

    model = load_robot(robot_name)
    if as_json:
        click.echo(json.dumps(robot_to_dict(model), indent=2))
    else:
        click.echo(describe_robot(model))


@robot.command("fk")
@robot_opt
@click.option("--joints", required=True, metavar="Q1,...,Q6", help="Six joint values.")
@click.option("--deg", is_flag=True, help="Joint values in degrees (default radians).")
@click.option("--motor", is_flag=True,
              help="Joint values are motor angles (motor rad, or deg with --deg).")
@click.option("--frame", type=FRAME_CHOICE, default="flange", show_default=True)
@click.option("--compression", type=float, default=0.0, show_default=True,
              help="Spring compression [mm] for --frame tcp.")
@json_opt
def fk(robot_name, joints, deg, motor, frame, compression, as_json) -> None:
    """Forward kinematics: pose of a frame for given joint values.

    Human output in mm; --json gives metres.

    Example: surfid robot fk --joints 0,0,0,90,90,0 --deg --frame sensor --json
    """
    import numpy as np

    from surfid.robot import forward_kinematics, joints_from_motors, load_robot

    model = load_robot(robot_name)
    vals = np.array(parse_floats(joints, 6, "--joints"))
    if deg:
        vals = np.radians(vals)
    q = joints_from_motors(model, vals) if motor else vals
    t = forward_kinematics(model, q, frame, compression * 1e-3)
    d = _pose_dict(t, frame, q)
    if as_json:
        click.echo(json.dumps(d, indent=2))
    else:
        _echo_pose(d)


@robot.command("ik")
@robot_opt
@click.option("--position", required=True, metavar="X,Y,Z",
              help="Target position [mm] (metres with --si).")
@click.option("--rotation", metavar="R11,...,R33",
              help="Target rotation matrix, row by row (9 numbers).")
@click.option("--quaternion", metavar="X,Y,Z,W", help="Target orientation as a quaternion.")
@click.option("--frame", type=FRAME_CHOICE, default="flange", show_default=True)
@click.option("--compression", type=float, default=0.0, show_default=True,
              help="Spring compression [mm] for --frame tcp.")
@click.option("--config", "config_text", metavar="SHOULDER/ELBOW/WRIST",
              help="e.g. front/up/noflip; default: nearest to --seed.")
@click.option("--seed", "seed_text", metavar="Q1,...,Q6", help="Seed joints [deg] (default 0).")
@click.option("--all", "show_all", is_flag=True, help="List all eight configurations.")
@click.option("--si", is_flag=True, help="--position in metres.")
@json_opt
def ik(robot_name, position, rotation, quaternion, frame, compression, config_text,
       seed_text, show_all, si, as_json) -> None:
    """Inverse kinematics: joint angles for a pose of a frame.

    Prints degrees; --json gives radians. Exits non-zero if the pose is
    unreachable or violates a joint limit (the message names the joint).

    Example:

    \b
      surfid robot ik --position 850,100,1585 --quaternion 0,0.92388,0.382683,0 --frame sensor
    """
    import numpy as np

    from surfid.robot import Config, inverse_kinematics, load_robot, solve_ik
    from surfid.transforms import matrix_from_quaternion

    model = load_robot(robot_name)
    p = np.array(parse_floats(position, 3, "--position")) * (1.0 if si else 1e-3)
    if (rotation is None) == (quaternion is None):
        raise click.BadParameter("give exactly one of --rotation and --quaternion",
                                 param_hint="--rotation/--quaternion")
    if rotation is not None:
        rmat = np.array(parse_floats(rotation, 9, "--rotation")).reshape(3, 3)
        if not np.allclose(rmat @ rmat.T, np.eye(3), atol=1e-5) or np.linalg.det(rmat) < 0:
            raise click.BadParameter("expected a rotation matrix (orthonormal, det +1)",
                                     param_hint="--rotation")
    else:
        quat = np.array(parse_floats(quaternion, 4, "--quaternion"))
        if not np.isclose(np.linalg.norm(quat), 1.0, atol=1e-3):
            raise click.BadParameter("expected a unit quaternion", param_hint="--quaternion")
        rmat = matrix_from_quaternion(quat)
    target = np.eye(4)
    target[:3, :3], target[:3, 3] = rmat, p
    seed = np.radians(parse_floats(seed_text, 6, "--seed")) if seed_text else np.zeros(6)
    try:
        config = Config.parse(config_text) if config_text else None
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--config") from err
    if show_all:
        res = inverse_kinematics(model, target, frame, compression * 1e-3, seed=seed)
        rows = []
        for cfg, qq, ok, lim in zip(res.configs, res.q, res.reachable, res.within_limits,
                                    strict=True):
            rows.append({"config": cfg.label(), "reachable": bool(ok), "within_limits": bool(lim),
                         "joints_rad": None if not ok else [float(x) for x in qq]})
        if as_json:
            click.echo(json.dumps(rows, indent=2))
        else:
            for r in rows:
                status = ("ok" if r["within_limits"]
                          else "LIMIT" if r["reachable"] else "unreachable")
                qs = "" if r["joints_rad"] is None else ", ".join(
                    f"{x:9.4f}" for x in np.degrees(r["joints_rad"]))
                click.echo(f"{r['config']:<18} {status:<12} {qs}")
        if not res.within_limits.any():
            raise click.ClickException("no configuration reaches the pose within the limits")
        return
    q = solve_ik(model, target, frame, compression=compression * 1e-3, seed=seed, config=config)
    if as_json:
        click.echo(json.dumps({"frame": frame, "joints_rad": [float(x) for x in q]}, indent=2))
    else:
        click.echo("joints [deg]: " + ", ".join(f"{x:.4f}" for x in np.degrees(q)))
