"""The thesis' payload identification sweep: q5 from -90° to +90° in 10° steps.

Thesis section 3.4: joints 1–4 and 6 at zero, joint 5 stepped from -90° to
+90° by 10°, a reading at each pose; then ``sqrt(fx² + fy²) = m g cos(q5)``
and ``fz + m g = m g sin(q5)`` give the mass, and the moments the lever
(139 mm). The robot moves in pure position control (no surface, no force
control) and dwells at each pose; the moves between poses are smooth and well
below the 50°/s limit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from surfid.robot.model import Payload, RobotModel
from surfid.sim.scene import Scene
from surfid.sim.sensor import SensorNoise
from surfid.sim.simulate import SimResult, simulate_probing
from surfid.sim.trajectory import Trajectory, joint_trajectory
from surfid.units import DEG


def sweep_angles(start_deg: float = -90.0, stop_deg: float = 90.0,
                 step_deg: float = 10.0) -> NDArray[np.float64]:
    """The q5 values of the sweep [rad] (thesis: -90° to +90° by 10°, 19 poses).

    Examples
    --------
    >>> a = sweep_angles()
    >>> a.size, round(float(np.degrees(a[0]))), round(float(np.degrees(a[-1])))
    (19, -90, 90)
    """
    n = int(round((stop_deg - start_deg) / step_deg)) + 1
    return np.linspace(start_deg, stop_deg, n) * DEG


def payload_sweep_trajectory(
    robot: RobotModel,
    *,
    dwell: float = 2.0,
    move_time: float = 1.0,
    angles: NDArray[np.float64] | None = None,
) -> Trajectory:
    """Joint trajectory of the sweep: dwell, move 10° (cosine profile), dwell, ...

    Parameters
    ----------
    dwell : float
        Time at each pose [s].
    move_time : float
        Time of each 10° move [s] (peak speed 15.7°/s at 1 s).
    angles : ndarray, optional
        q5 values [rad]; default :func:`sweep_angles`.
    """
    a = sweep_angles() if angles is None else np.asarray(angles, dtype=np.float64)
    if not (dwell > 0 and move_time > 0):
        raise ValueError("dwell, move_time: expected positive times [s]")
    step = float(np.max(np.abs(np.diff(a)))) if a.size > 1 else 0.0
    peak = 0.5 * np.pi * step / move_time  # cosine profile
    limit = float(robot.limits.max_speed[4])
    if peak > 0.9 * limit:
        raise ValueError(
            f"move_time: {move_time:g} s for {np.degrees(step):g} deg peaks at "
            f"{np.degrees(peak):.1f} deg/s, too close to the {np.degrees(limit):g} deg/s "
            f"limit; expected at least {0.5 * np.pi * step / (0.9 * limit):.2f} s")
    n_move = 20  # waypoints per move (cosine blend)
    blend = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n_move + 1) / n_move)
    t, q = [0.0], [float(a[0])]
    now = 0.0
    for i in range(a.size):
        now += dwell
        t.append(now)
        q.append(float(a[i]))
        if i + 1 < a.size:
            for j, s in enumerate(blend, 1):
                t.append(now + move_time * j / n_move)
                q.append(float(a[i] + s * (a[i + 1] - a[i])))
            now += move_time
    joints = np.zeros((len(t), 6))
    joints[:, 4] = q
    return joint_trajectory(robot, np.asarray(t), joints, force_control=False,
                            name="payload_sweep",
                            meta={"kind": "payload_sweep", "dwell": dwell, "move_time": move_time,
                                  "q5_deg": np.round(np.degrees(a), 6).tolist()})


def simulate_payload_sweep(
    robot: RobotModel,
    *,
    dwell: float = 2.0,
    move_time: float = 1.0,
    noise: SensorNoise | None = None,
    rng: np.random.Generator | int | None = None,
    payload: Payload | None = None,
) -> SimResult:
    """Simulate the sweep in free air (thesis 3.4).

    Parameters
    ----------
    dwell, move_time : float
        See :func:`payload_sweep_trajectory` [s].
    noise : SensorNoise, optional
    rng : Generator, int or None
    payload : Payload, optional
        The true payload (default: the robot file's, 7 kg at 139 mm).

    Returns
    -------
    SimResult
        ``truth.info["trajectory"]["q5_deg"]`` lists the poses.
    """
    traj = payload_sweep_trajectory(robot, dwell=dwell, move_time=move_time)
    return simulate_probing(robot, Scene(name="free_air"), traj, noise=noise, rng=rng,
                            payload=payload, tail=dwell / 2)


__all__ = ["payload_sweep_trajectory", "simulate_payload_sweep", "sweep_angles"]
