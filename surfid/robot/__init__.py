"""Robot description, motor/joint conversion, forward and inverse kinematics.

See ``docs/conventions.md`` for frames and units and ``docs/robot-files.md``
for the file format.
"""

from surfid.robot.coupling import joints_from_motors, motors_from_joints
from surfid.robot.files import bundled_robots, load_robot, robot_from_toml
from surfid.robot.ik import (
    CONFIGS,
    Config,
    IKResult,
    check_ik_structure,
    inverse_kinematics,
    solve_ik,
)
from surfid.robot.kinematics import (
    FRAMES,
    dh_transforms,
    forward_kinematics,
    frame2flange,
    link_transforms,
    tcp2sensor,
)
from surfid.robot.model import RobotModel

__all__ = [
    "CONFIGS",
    "FRAMES",
    "Config",
    "IKResult",
    "RobotModel",
    "bundled_robots",
    "check_ik_structure",
    "dh_transforms",
    "forward_kinematics",
    "frame2flange",
    "inverse_kinematics",
    "joints_from_motors",
    "link_transforms",
    "load_robot",
    "motors_from_joints",
    "robot_from_toml",
    "solve_ik",
    "tcp2sensor",
]

from surfid.robot.jacobian import (
    force_jacobian,
    geometric_jacobian,
    skew,
    transform_wrench,
    wrench_transform_matrix,
)

__all__ += [
    "force_jacobian",
    "geometric_jacobian",
    "skew",
    "transform_wrench",
    "wrench_transform_matrix",
]
