"""Sensor and encoder faults that look like data: stuck, clipped or frozen channels.

A frozen or unplugged force/torque sensor, a channel stuck at one value, a
channel clipped at the measuring range, or a joint encoder that stops while
the reference goes on moving all produce logs that read without a single
defect, and that the pipeline would otherwise turn into surfaces. Such runs
are detected here, per run and per channel, against what the robot file
states about the sensor (``[sensor] noise_force_N``, ``noise_torque_Nm``,
``range_N``; ``docs/robot-files.md``):

- **stuck**: over a stretch of at least ``min_duration`` seconds (and
  ``min_samples`` samples) the channel's sample-to-sample steps have an RMS
  below ``noise_ratio`` times what white noise of the stated level gives
  (``sigma * sqrt(2)``); a constant channel is the extreme case. Real
  sensors, quantised or not, always move by their noise;
- **clipped**: at least ``clip_samples`` consecutive samples within
  ``range_margin`` of the stated force range, or sitting exactly on the
  channel's largest (or smallest) value far from zero (a flat top);
- **frozen joint**: a joint whose measured angle does not change at all over
  a stretch of at least ``min_duration`` seconds while its reference (the
  Exc_handler ``qr`` columns, when the log has them) moves by at least
  ``ref_motion``.

:func:`detect_faults` lists them; :func:`check_faults` raises
:class:`~surfid.errors.SensorFaultError` (the fit pipeline and ``calibrate
payload`` call it before any work); :func:`fault_notes` turns them into
warning notes (``surfid info``). Described in ``docs/wrench.md``
("Sensor faults").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from surfid.errors import SensorFaultError
from surfid.io.records import Note, ProbeLog
from surfid.io.timebase import median
from surfid.robot.model import RobotModel

__all__ = ["Fault", "FaultLimits", "check_faults", "detect_faults", "fault_notes"]

WRENCH_CHANNELS = ("fx", "fy", "fz", "mx", "my", "mz")
"""Names of the wrench channels (frame S), in ``ProbeLog.wrench`` order."""

FaultKind = Literal["stuck", "clipped", "joint_frozen"]


@dataclass(frozen=True, slots=True, kw_only=True)
class FaultLimits:
    """Thresholds of :func:`detect_faults` (SI; the defaults are documented).

    Attributes
    ----------
    min_duration : float
        Shortest stuck stretch or frozen-joint stretch reported [s]; a joint
        frozen over a whole shorter run (of at least ``min_samples``) counts too.
    min_samples : int
        ... and at least this many samples.
    noise_ratio : float
        A stretch is stuck where the RMS of the channel's steps is below this
        fraction of ``sqrt(2)`` times the stated noise (default 0.01: a
        hundred times quieter than the sensor is said to be).
    range_margin : float
        Clipped: within this fraction of the stated force range.
    clip_samples : int
        Clipped: at least this many consecutive samples at the range or on
        a flat top.
    flat_top_noise : float
        A flat top (samples exactly equal to the channel's extreme value)
        counts only this many stated noise levels away from zero or more.
    ref_motion : float
        Frozen joint: the reference moves at least this much over the
        stretch [rad] (default 1°).
    joint_step : float
        Frozen joint: the measured angle changes by at most this much per
        sample [rad].
    """

    min_duration: float = 2.0
    min_samples: int = 50
    noise_ratio: float = 0.01
    range_margin: float = 0.02
    clip_samples: int = 3
    flat_top_noise: float = 50.0
    ref_motion: float = math.radians(1.0)
    joint_step: float = 1e-12


@dataclass(frozen=True, slots=True, kw_only=True)
class Fault:
    """One fault: a kind, the channels and the stretch of the run it concerns.

    Attributes
    ----------
    kind : {"stuck", "clipped", "joint_frozen"}
    channels : tuple of str
        Wrench channels (``fx`` .. ``mz``, frame S) or joint names.
    t_start, t_stop : float
        The stretch [s], on the log's time base.
    run : int
        The run of the source file.
    source : str
        The file.
    detail : str
        What was seen, for people (N, N·m, degrees).
    """

    kind: FaultKind
    channels: tuple[str, ...]
    t_start: float
    t_stop: float
    run: int
    source: str
    detail: str

    def describe(self) -> str:
        """One line: channels, what is wrong and the time range."""
        what = {"stuck": "sensor channel(s) stuck", "clipped": "sensor channel(s) clipped",
                "joint_frozen": "joint(s) not moving while the reference moves"}[self.kind]
        return (f"{what}: {', '.join(self.channels)} {self.detail} over "
                f"t = {self.t_start:.3f}..{self.t_stop:.3f} s (run {self.run})")

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {"kind": self.kind, "channels": list(self.channels),
                "t_start_s": self.t_start, "t_stop_s": self.t_stop, "run": self.run,
                "source": self.source, "detail": self.detail}


def _stretches(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Half-open index ranges [a, b) where ``mask`` is True."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.flatnonzero(np.diff(m))
    return [(int(a), int(b)) for a, b in zip(d[::2], d[1::2], strict=True)]


def _window(t: NDArray[np.float64], limits: FaultLimits) -> int:
    """Steps per window: ``min_samples``, or ``min_duration`` at the median period."""
    d = np.diff(t)
    period = median(d) if d.size else math.inf
    by_time = math.ceil(limits.min_duration / period) if period > 0 else limits.min_samples
    return max(int(limits.min_samples), min(by_time, 10**9))


def _quiet(x: NDArray[np.float64], step_floor: float, w: int) -> NDArray[np.bool_]:
    """Samples (n,) covered by a window of ``w`` steps whose step RMS is below the floor."""
    n = x.shape[0]
    out = np.zeros(n, bool)
    if n <= w:
        return out
    d2 = np.square(np.diff(x))
    c = np.concatenate([[0.0], np.cumsum(d2)])
    low = (c[w:] - c[:-w]) < w * step_floor * step_floor  # window k: steps k..k+w-1
    if not low.any():
        return out
    mark = np.zeros(n + 1, np.int64)  # window k covers samples k..k+w
    ks = np.flatnonzero(low)
    np.add.at(mark, ks, 1)
    np.add.at(mark, ks + w + 1, -1)
    return np.cumsum(mark[:n]) > 0


def _noise(robot: RobotModel) -> NDArray[np.float64]:
    s = robot.sensor
    return np.array([s.noise_force] * 3 + [s.noise_torque] * 3)


def _fmt(value: float, channel: int) -> str:
    return f"{value:.4g} {'N' if channel < 3 else 'N·m'}"


def detect_faults(
    log: ProbeLog, robot: RobotModel, *, limits: FaultLimits | None = None
) -> tuple[Fault, ...]:
    """The stuck, clipped and frozen channels of one run.

    Parameters
    ----------
    log : ProbeLog
        One run, in SI. Only valid samples (``log.valid``) are looked at.
    robot : RobotModel
        The sensor's stated noise (``robot.sensor.noise_force``,
        ``noise_torque``; 0 disables the stuck test for that kind of channel)
        and force range.
    limits : FaultLimits, optional

    Returns
    -------
    faults : tuple of Fault
        In the order stuck, clipped, frozen joints; wrench channels that
        share one stretch are reported together.

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> t = np.arange(1000) * 0.005
    >>> log = ProbeLog(t=t, q=np.zeros((1000, 6)), wrench=np.ones((1000, 6)), source="x.txt")
    >>> [f.describe() for f in detect_faults(log, load_robot("irb2000"))]
    ['sensor channel(s) stuck: fx, fy, fz, mx, my, mz constant over t = 0.000..4.995 s (run 0)']
    """
    lim = limits or FaultLimits()
    ok = np.asarray(log.valid, bool) & np.isfinite(log.t)
    idx = np.flatnonzero(ok)
    faults: list[Fault] = []
    if idx.size < 2:
        return ()
    t = np.asarray(log.t)[idx]
    w = _window(t, lim)
    noise = _noise(robot)

    def span(a: int, b: int) -> tuple[float, float]:
        return float(t[a]), float(t[b - 1])

    # stuck: quiet windows, per channel; channels with the same stretch together
    groups: dict[tuple[int, int, str], list[int]] = {}
    stuck = np.zeros((idx.size, 6), bool)  # samples of stuck stretches, per channel
    wrench = np.asarray(log.wrench)[idx]
    for c in range(6):
        if noise[c] <= 0:
            continue
        x = wrench[:, c]
        fin = np.isfinite(x)
        if not fin.all():
            x = np.where(fin, x, 0.0)
        quiet = _quiet(x, lim.noise_ratio * noise[c] * math.sqrt(2.0), w) & fin
        for a, b in _stretches(quiet):
            t0, t1 = span(a, b)
            if b - a < lim.min_samples or t1 - t0 < lim.min_duration:
                continue
            seg = x[a:b]
            if np.all(seg == seg[0]):
                detail = "constant"
            else:
                rms = float(np.sqrt(np.mean(np.square(np.diff(seg)))) / math.sqrt(2.0))
                detail = (f"with noise {_fmt(rms, c)}, below {lim.noise_ratio:.0%} of the "
                          f"stated {_fmt(noise[c], c)}")
            groups.setdefault((a, b, detail), []).append(c)
            stuck[a:b, c] = True
    for (a, b, detail), chans in groups.items():
        t0, t1 = span(a, b)
        faults.append(Fault(kind="stuck", channels=tuple(WRENCH_CHANNELS[c] for c in chans),
                            t_start=t0, t_stop=t1, run=log.run, source=log.source,
                            detail=detail))

    # clipped: at the stated force range, or flat on the channel's extreme value
    frange = float(robot.sensor.force_range)
    for c in range(6):
        x = wrench[:, c]
        fin = np.isfinite(x)
        if not fin.any():
            continue
        found: list[tuple[int, int, str]] = []
        if c < 3 and frange > 0:
            at = fin & (np.abs(x) >= (1.0 - lim.range_margin) * frange)
            for a, b in _stretches(at):
                if b - a >= lim.clip_samples:
                    found.append((a, b, f"at the stated range ±{frange:g} N"))
        if not found and noise[c] > 0:
            for extreme in (np.max(x[fin]), np.min(x[fin])):
                if abs(extreme) < lim.flat_top_noise * noise[c]:
                    continue
                for a, b in _stretches(fin & (x == extreme) & ~stuck[:, c]):
                    if b - a >= lim.clip_samples:
                        found.append((a, b, f"flat at {_fmt(float(extreme), c)}"))
        for a, b, detail in found:
            t0, t1 = span(a, b)
            faults.append(Fault(kind="clipped", channels=(WRENCH_CHANNELS[c],),
                                t_start=t0, t_stop=t1, run=log.run, source=log.source,
                                detail=f"{detail} ({b - a} samples)"))

    # frozen joints: no step at all while the reference moves
    if log.q_ref is not None:
        q = np.asarray(log.q)[idx]
        qr = np.asarray(log.q_ref)[idx]
        names = tuple(robot.joint_names)
        for j in range(6):
            fin = np.isfinite(q[:, j]) & np.isfinite(qr[:, j])
            still = np.zeros(q.shape[0], bool)
            steps = np.abs(np.diff(q[:, j])) <= lim.joint_step
            steps &= fin[1:] & fin[:-1]
            for a, b in _stretches(steps):  # steps a..b-1 join samples a..b
                still[a : b + 1] = True
            for a, b in _stretches(still):
                t0, t1 = span(a, b)
                whole_run = a == 0 and b == still.size  # a run shorter than min_duration
                if b - a < lim.min_samples or (t1 - t0 < lim.min_duration and not whole_run):
                    continue
                moved = float(np.max(qr[a:b, j]) - np.min(qr[a:b, j]))
                if moved < lim.ref_motion:
                    continue
                faults.append(Fault(
                    kind="joint_frozen", channels=(names[j],), t_start=t0, t_stop=t1,
                    run=log.run, source=log.source,
                    detail=(f"at {math.degrees(float(q[a, j])):.3f}° while the reference "
                            f"moves by {math.degrees(moved):.3f}°")))
    return tuple(faults)


def check_faults(
    logs: ProbeLog | Sequence[ProbeLog],
    robot: RobotModel,
    *,
    action: str = "fit",
    limits: FaultLimits | None = None,
) -> None:
    """Refuse runs with a stuck, clipped or frozen channel.

    Parameters
    ----------
    logs : ProbeLog or sequence of ProbeLog
    robot : RobotModel
    action : str
        What is refused, for the message (``"fit"``, ``"calibrate the payload"``).
    limits : FaultLimits, optional

    Raises
    ------
    SensorFaultError
        On the first run with a fault; the one-line message names the file,
        the channels, the time range and how many more faults there are.
    """
    runs = [logs] if isinstance(logs, ProbeLog) else list(logs)
    for log in runs:
        faults = detect_faults(log, robot, limits=limits)
        if not faults:
            continue
        first = faults[0]
        more = f" (and {len(faults) - 1} more fault(s))" if len(faults) > 1 else ""
        cause = {"stuck": "a frozen or unplugged sensor",
                 "clipped": "a saturated sensor",
                 "joint_frozen": "a stopped encoder or a blocked joint"}[first.kind]
        hint = ""
        if first.kind == "stuck":
            hint = ("; if the sensor really is this quiet, state its noise in the robot file "
                    "([sensor] noise_force_N, noise_torque_Nm)")
        raise SensorFaultError(
            f"{first.describe()}{more}: {cause}; refusing to {action}{hint}",
            path=log.source or None)


def fault_notes(
    log: ProbeLog, robot: RobotModel, *, limits: FaultLimits | None = None
) -> list[Note]:
    """The faults of one run as warning notes (step ``"faults"``), for ``surfid info``."""
    where = f"{log.source}: " if log.source else ""
    return [Note(kind="warning", step="faults", message=where + f.describe())
            for f in detect_faults(log, robot, limits=limits)]
