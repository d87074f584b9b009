"""Closed-loop simulation of force-controlled probing: the log and the truth.

:func:`simulate_probing` runs the thesis controller (:mod:`surfid.sim.controller`)
at the robot's sample time h (5 ms) against the joints (decoupled first-order
systems, thesis Figure 22), the pen-and-surface physics
(:mod:`surfid.sim.physics`) and the sensor model (:mod:`surfid.sim.sensor`),
which run at the sensor rate (1 kHz by default, the JR3 decimated from 8 kHz).
The controller reads the sensor sample taken at its own sample instant.

It returns a :class:`SimResult`: the :class:`~surfid.io.records.ProbeLog` a reader
would produce for the same session (SI, joint radians, right-handed S), the
1 kHz force signal for the Pålsjö writer, and the :class:`SimTruth` (true
contact points, normals, forces and compressions per log sample, contact
intervals, the scene, payload and noise). Everything is deterministic given
the seed. Between controller samples the joints follow the exact first-order
response to the held reference.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from surfid.io.records import Note, ProbeLog
from surfid.robot.model import Payload, RobotModel
from surfid.sim.controller import ControllerParams, ForceController, LimitEvent, ScalarArm
from surfid.sim.physics import ContactModel, PhysicsParams, resultant
from surfid.sim.resolution import LogResolution, _decimals, _quantize_log, quantize_wrench
from surfid.sim.resolution import quantize_joints as quantize_joints
from surfid.sim.scene import Scene
from surfid.sim.sensor import NoiseStream, SensorModel, SensorNoise
from surfid.sim.trajectory import Trajectory
from surfid.sim.truth import STARTED, ContactInterval, SimResult, SimTruth, write_json_atomic
from surfid.sim.truth import TRUTH_FORMAT as TRUTH_FORMAT
from surfid.sim.truth import TRUTH_VERSION as TRUTH_VERSION

_LAB_RESOLUTION = LogResolution()
"""The default of :func:`simulate_probing`: the lab logs' resolution."""


def _intervals(t: NDArray, flags: NDArray, surf: NDArray) -> tuple[ContactInterval, ...]:
    if not flags.any():
        return ()
    f = flags.astype(np.int8)
    starts = np.flatnonzero(np.diff(np.concatenate([[0], f])) == 1)
    stops = np.flatnonzero(np.diff(np.concatenate([f, [0]])) == -1)
    out = []
    for a, b in zip(starts, stops, strict=True):
        s = np.unique(surf[a:b + 1])
        out.append(ContactInterval(t_start=float(t[a]), t_stop=float(t[b]),
                                   surfaces=tuple(int(x) for x in s if x >= 0)))
    return tuple(out)


def _event_notes(events, h: float) -> tuple[Note, ...]:
    notes = []
    by_reason: dict[str, list[LimitEvent]] = {}
    for e in events:
        by_reason.setdefault(e.reason, []).append(e)
    text = {"position": "a joint limit", "speed": "the joint speed limit",
            "unreachable": "an unreachable pose", "timeout": "no contact found"}
    for reason, evs in by_reason.items():
        if reason == "timeout":
            msg = (f"simulator: waited in vain for contact {len(evs)} time(s) "
                   f"(first at t = {evs[0].t:.3f} s); the trajectory went on")
        else:
            msg = (f"simulator: references held at {len(evs)} controller sample(s) because of "
                   f"{text.get(reason, reason)} (limitedjoints), first at t = {evs[0].t:.3f} s: "
                   f"{evs[0].detail}")
        notes.append(Note(kind="warning", message=msg, step="simulate", count=len(evs)))
    return tuple(notes)


def simulate_probing(
    robot: RobotModel,
    scene: Scene,
    trajectory: Trajectory,
    *,
    duration: float | None = None,
    noise: SensorNoise | None = None,
    rng: np.random.Generator | int | None = None,
    controller: ControllerParams | None = None,
    physics: PhysicsParams | None = None,
    payload: Payload | None = None,
    sensor_rate: float = 1000.0,
    tail: float = 0.0,
    max_duration: float = 3600.0,
    resolution: LogResolution | None = _LAB_RESOLUTION,
    meta: Mapping[str, str] | None = None,
) -> SimResult:
    """Simulate a force-controlled probing session.

    Parameters
    ----------
    robot : RobotModel
        Kinematics, limits, joint time constants, sensor, tool; its payload is
        what the controller compensates.
    scene : Scene
        The surfaces (may be empty).
    trajectory : Trajectory
        Feed-forward (:func:`~surfid.sim.trajectory.circle_trajectory`, ...).
    duration : float, optional
        Session length [s]. Default: until the trajectory has finished (it
        may wait for contact) plus ``tail``, at most ``max_duration``.
    noise : SensorNoise, optional
        Default :class:`SensorNoise()` (thesis-like); ``SensorNoise.none()``
        for a clean signal.
    rng : numpy.random.Generator or int or None
        Seed or generator of the noise (the only random step).
    controller : ControllerParams, optional
    physics : PhysicsParams, optional
    payload : Payload, optional
        The true payload (default: the robot file's).
    sensor_rate : float
        Sensor output rate [Hz]; a multiple of 1/h.
    tail : float
        Extra time after the trajectory ends [s] (when ``duration`` is None).
    max_duration : float
        Upper limit [s] when ``duration`` is None.
    resolution : LogResolution or None
        Round the logged values (log and 1 kHz force) to the lab files'
        resolution; None keeps full precision.
    meta : Mapping[str, str], optional
        Extra log metadata.

    Returns
    -------
    SimResult

    Examples
    --------
    Two seconds of searching for the thesis cylinder (no contact yet):

    >>> from surfid.robot import load_robot
    >>> from surfid.sim import load_scene, circle_trajectory
    >>> robot = load_robot("irb2000")
    >>> res = simulate_probing(robot, load_scene("cylinder", robot),
    ...                        circle_trajectory(robot), duration=2.0, rng=0)
    >>> res.log.n, res.force_t.size, bool(res.truth.in_contact.any())
    (401, 2001, False)
    """
    h = robot.dynamics.sample_time
    sub = int(round(h * sensor_rate))
    if sub < 1 or abs(sub / sensor_rate - h) > 1e-9:
        raise ValueError(f"sensor_rate: expected a multiple of {1 / h:g} Hz, got {sensor_rate!r}")
    dt = h / sub
    seed = rng if isinstance(rng, int) else None
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    noise = SensorNoise() if noise is None else noise
    params = controller or ControllerParams()
    phys = physics or PhysicsParams()
    true_payload = robot.payload if payload is None else payload
    if duration is not None:
        if not duration >= 0:
            raise ValueError(f"duration: expected a non-negative number [s], got {duration!r}")
        n_fixed = int(math.floor(duration / h + 1e-9)) + 1
    else:
        n_fixed = None
    n_cap = int(math.floor(max_duration / h + 1e-9)) + 1

    arm = ScalarArm(robot)
    ctrl = ForceController(robot, trajectory, params, arm)
    model = ContactModel(scene, robot.tool, phys)
    rx, ry, rz, _ = arm.sensor_pose([float(v) for v in robot.sensor.reset_joints])
    sensor = SensorModel(robot, true_payload, (rx[2], ry[2], rz[2]))
    stream = NoiseStream(noise, dt, gen)
    taus = [float(v) for v in robot.dynamics.time_constants]
    decay = [[math.exp(-j * dt / tc) for tc in taus] for j in range(sub + 1)]
    length = robot.tool.free_length

    q = [float(v) for v in trajectory.q_start]
    q_sent = list(q)
    xs, ys, zs, o = arm.sensor_pose(q)
    prev_o, prev_z = o, zs
    c = 0.0
    noise_buf: list = []
    noise_pos = 0

    # sensor-rate records
    f_out: list = []
    f_true: list = []
    f_contact: list = []
    # controller-rate records
    rec_q: list = []
    rec_qref: list = []
    rec_qd: list = []
    rec_truth: list = []
    rec_cw: list = []
    nan3 = (math.nan, math.nan, math.nan)
    k = 0
    tail_left = None
    while True:
        last = (n_fixed is not None and k == n_fixed - 1) or k == n_cap - 1
        for j in range(1 if last else sub):
            if j:
                dj = decay[j]
                qj = [q_sent[i] + (q[i] - q_sent[i]) * dj[i] for i in range(6)]
            else:
                qj = q
            xs, ys, zs, o = arm.sensor_pose(qj)
            lc = length - c
            vx = (o[0] + lc * zs[0] - prev_o[0] - lc * prev_z[0]) / dt
            vy = (o[1] + lc * zs[1] - prev_o[1] - lc * prev_z[1]) / dt
            vz = (o[2] + lc * zs[2] - prev_o[2] - lc * prev_z[2]) / dt
            prev_o, prev_z = o, zs
            c, contacts = model.solve(o, zs, (vx, vy, vz), c)
            if contacts:
                fb, mb = resultant(contacts, o)
                cw = (xs[0] * fb[0] + xs[1] * fb[1] + xs[2] * fb[2],
                      ys[0] * fb[0] + ys[1] * fb[1] + ys[2] * fb[2],
                      zs[0] * fb[0] + zs[1] * fb[1] + zs[2] * fb[2],
                      xs[0] * mb[0] + xs[1] * mb[1] + xs[2] * mb[2],
                      ys[0] * mb[0] + ys[1] * mb[1] + ys[2] * mb[2],
                      zs[0] * mb[0] + zs[1] * mb[1] + zs[2] * mb[2])
            else:
                cw = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            true = sensor.true_reading(cw, xs[2], ys[2], zs[2])
            if noise_pos >= len(noise_buf):
                noise_buf = stream.next_chunk()
                noise_pos = 0
            e = noise_buf[noise_pos]
            noise_pos += 1
            out = sensor.clip((true[0] + e[0], true[1] + e[1], true[2] + e[2],
                               true[3] + e[3], true[4] + e[4], true[5] + e[5]))
            f_out.append(out)
            f_true.append(true)
            f_contact.append(contacts[0].surface if len(contacts) == 1 else
                             (max(contacts, key=lambda x: x.normal_force).surface
                              if contacts else -1))
            if j == 0:
                rec_q.append(q)
                rec_qd.append(tuple((q_sent[i] - q[i]) / taus[i] for i in range(6)))
                tip = (o[0] + (length - c) * zs[0], o[1] + (length - c) * zs[1],
                       o[2] + (length - c) * zs[2])
                if contacts:
                    dom = max(contacts, key=lambda x: x.normal_force)
                    rec_truth.append((1.0, dom.surface, len(contacts), *dom.point, *dom.normal,
                                      dom.normal_force, *dom.friction, c, *tip))
                else:
                    rec_truth.append((0.0, -1, 0, *nan3, *nan3, 0.0, 0.0, 0.0, 0.0, c, *tip))
                rec_cw.append(cw)
                q_sent = list(ctrl.step(k * h, out, (xs[2], ys[2], zs[2])))
                rec_qref.append(tuple(q_sent))
        if last:
            break
        dj = decay[sub]
        q = [q_sent[i] + (q[i] - q_sent[i]) * dj[i] for i in range(6)]
        k += 1
        if n_fixed is None:
            if tail_left is None and ctrl.done:
                tail_left = int(round(tail / h))
            if tail_left is not None:
                if tail_left <= 0:
                    n_fixed = k + 1
                tail_left -= 1

    n = len(rec_q)
    m = len(f_out)
    t_log = np.arange(n) * h
    force_t = np.arange(m) * dt
    force_w = np.asarray(f_out, dtype=np.float64).reshape(m, 6)
    true_fast = np.asarray(f_true, dtype=np.float64).reshape(m, 6)
    surf_fast = np.asarray(f_contact, dtype=np.int64)
    rows = np.asarray(rec_truth, dtype=np.float64).reshape(n, 17)
    q_log = np.asarray(rec_q, dtype=np.float64).reshape(n, 6)
    wrench_log = force_w[::sub][:n]
    true_log = true_fast[::sub][:n]
    bias = stream.drift_history(m)[::sub][:n]
    contact_w = np.asarray(rec_cw, dtype=np.float64).reshape(n, 6)
    in_contact = rows[:, 0] > 0
    surface = rows[:, 1].astype(np.int64)
    info = {
        "robot": robot.name,
        "robot_source": robot.source,
        "h": h,
        "sensor_rate": sensor_rate,
        "controller": params.to_dict(),
        "physics": phys.to_dict(),
        "trajectory": dict(trajectory.meta) | {"name": trajectory.name,
                                                "overlay": trajectory.overlay},
        "tool": {"free_length": robot.tool.free_length,
                 "spring_constant": robot.tool.spring_constant,
                 "tip_radius": robot.tool.tip_radius},
        "trajectory_finished": bool(ctrl.done),
    }
    truth = SimTruth(
        t=t_log, in_contact=in_contact, surface=surface, point=rows[:, 3:6],
        normal=rows[:, 6:9], normal_force=rows[:, 9], friction_force=rows[:, 10:13],
        n_contacts=rows[:, 2].astype(np.int64), compression=rows[:, 13], tip=rows[:, 14:17],
        wrench_true=true_log, contact_wrench=contact_w, bias=bias,
        intervals=_intervals(force_t, surf_fast >= 0, surf_fast), events=tuple(ctrl.events),
        scene=scene, payload=true_payload, noise=noise, seed=seed, info=info,
    )
    log_meta = {
        "simulator": "surfid.sim",
        "robot": robot.name,
        "h": repr(h),
        "started": STARTED,
        "scene": scene.name,
        "trajectory": trajectory.name,
        "seed": "" if seed is None else str(seed),
    } | dict(meta or {})
    q_ref = np.asarray(rec_qref, dtype=np.float64).reshape(n, 6)
    qd = np.asarray(rec_qd, dtype=np.float64).reshape(n, 6)
    tau = motor_torques(robot, q_log, true_log + _reset(robot, true_payload))
    lt, lq = t_log, q_log
    if resolution is not None:
        lt, lq, q_ref, qd, tau, wrench_log = _quantize_log(
            robot, resolution, t_log, q_log, q_ref, qd, tau, wrench_log)
        force_w = quantize_wrench(robot, force_w, resolution.force, resolution.moment)
        force_t = np.round(force_t, _decimals(resolution.time))
        log_meta["resolution"] = " ".join(f"{k}={v:g}" for k, v in resolution.to_dict().items())
    log = ProbeLog(
        t=lt, q=lq, wrench=wrench_log, q_ref=q_ref, qd=qd, tau=tau,
        format="sim", robot=robot.name, meta=log_meta,
        notes=_event_notes(ctrl.events, h),
    )
    return SimResult(log=log, force_t=force_t, force_wrench=force_w, truth=truth)


def _reset(robot: RobotModel, payload: Payload) -> NDArray[np.float64]:
    from surfid.wrench.gravity import reset_wrench

    return reset_wrench(robot, payload)


def motor_torques(robot: RobotModel, q: NDArray[np.float64],
                  wrench_sensor: NDArray[np.float64]) -> NDArray[np.float64]:
    """Static motor torques [N·m at the motor] holding the load beyond the sensor.

    ``tau_joint = -J^T w`` with ``w`` the wrench the payload and the contact
    exert on the sensor (in base axes, about S's origin) and J the geometric
    Jacobian of S; ``tau_motor = A^T tau_joint`` with ``q = A m`` the
    motor-to-joint map (gear ratios and coupling). The arm's own weight,
    inertia and friction are not modelled.

    Parameters
    ----------
    q : ndarray, shape (n, 6)
        Joint angles [rad].
    wrench_sensor : ndarray, shape (n, 6)
        Wrench on the sensor in S [N, N·m] (not zeroed).

    Returns
    -------
    ndarray, shape (n, 6)
    """
    from surfid.robot import forward_kinematics
    from surfid.robot.jacobian import geometric_jacobian

    s2b = forward_kinematics(robot, q, "sensor")
    rot = s2b[..., :3, :3]
    w_base = np.concatenate([np.einsum("...ij,...j->...i", rot, wrench_sensor[..., :3]),
                             np.einsum("...ij,...j->...i", rot, wrench_sensor[..., 3:])], axis=-1)
    jac = geometric_jacobian(robot, q, "sensor")
    tau_j = -np.einsum("...ji,...j->...i", jac, w_base)
    return tau_j @ robot.drive.joint_from_motor


__all__ = [
    "STARTED",
    "ContactInterval",
    "LogResolution",
    "SimResult",
    "SimTruth",
    "motor_torques",
    "simulate_probing",
    "write_json_atomic",
]
