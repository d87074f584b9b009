"""Contact segmentation: which samples of a probing log are usable contact.

Segmentation runs on the **filtered** contact wrench in S (gravity
compensated by :func:`surfid.wrench.gravity.compensate_gravity`, low-passed zero-phase
by :func:`surfid.wrench.filtering.lowpass_wrench`, so a touch-down found on it is not
delayed). The normal force is ``-Fz`` along the tool axis (a push back along
the tool reads as negative ``fz``, ``docs/conventions.md``).

1. Hysteresis: a sample enters contact when the normal force reaches
   ``enter_force`` and leaves when it falls to ``exit_force``; in between the
   previous state holds. Invalid samples (``valid=False`` or NaN) and time
   gaps always end a contact.
2. Contacts shorter than ``min_duration`` are rejected (spikes, bounces).
3. The impact transient after a touch-down (``settle_time``) and the lift-off
   ramp before an exit (``tail_time``) are dropped; then both ends are
   trimmed further until the force lies within ``settle_band`` of the
   segment's median force.

Defaults and their justification: ``docs/contact.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_wrench
from surfid.io.records import ProbeLog
from surfid.robot.model import Payload, RobotModel
from surfid.wrench.hysteresis import gap_breaks, hysteresis

DEFAULT_ENTER_FORCE = 2.0
"""Normal force [N] at which contact starts.

The thesis regulates ``F_ref = -4 N`` and reorients only while
``2 N < -Fz < 8 N`` (lab-setup.md, "Force control in the thesis"): below 2 N
the controller itself does not treat the tool as in contact. 2 N is half the
reference, so a controlled contact (4 N with the thesis' ±0.7 N filtered
noise) never drops back to it, while free-air noise (zero mean) stays below.
"""

DEFAULT_EXIT_FORCE = 1.0
"""Normal force [N] at which contact ends.

The 1 N hysteresis is wider than the ±0.7 N filtered noise, so a force
ramping slowly through the thresholds does not chatter; a contact at 4 N has
a 3 N margin (more than four times the noise) before it is declared lost. At
1 N the spring is still compressed by 2.9 mm: the tip has not left the
surface.
"""

DEFAULT_MIN_DURATION = 0.2
"""Shortest accepted contact [s]: 40 controller samples (5 ms); about twice the
joints' time constants (0.07-0.11 s), the least a position-controlled joint
needs to respond, so anything shorter is a spike or a bounce, not a
controlled contact."""

DEFAULT_SETTLE_TIME = 0.3
"""Time [s] dropped after a touch-down: about three of the largest joint time
constants (0.1125 s), by which a first-order joint response has settled to
about 5 % of the impact step."""

DEFAULT_TAIL_TIME = 0.1
"""Time [s] dropped before a lift-off: about one joint time constant, where the
tool is already retracting and the force ramps down through the band."""

DEFAULT_SETTLE_BAND = 1.5
"""Half-width [N] of the band around a segment's median force that its first
and last used samples must lie in: about twice the thesis' ±0.7 N filtered
noise, so noise alone does not trim, while an overshoot or a lift-off ramp
lasting longer than ``settle_time`` or ``tail_time`` still is."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SegmentParams:
    """Thresholds of :func:`segment_contacts`.

    Attributes
    ----------
    enter_force : float
        Normal force [N] at which contact starts.
    exit_force : float
        Normal force [N] at which contact ends; below ``enter_force``.
    min_duration : float
        Shortest accepted contact [s].
    settle_time : float
        Time [s] dropped after a touch-down.
    tail_time : float
        Time [s] dropped before a lift-off.
    settle_band : float or None
        Half-width [N] of the band around the median force that the used ends
        must lie in; None switches the band trimming off.
    max_gap : float or None
        A time step above this [s] ends a contact; None means 2.5 times the
        median time step.
    """

    enter_force: float = DEFAULT_ENTER_FORCE
    exit_force: float = DEFAULT_EXIT_FORCE
    min_duration: float = DEFAULT_MIN_DURATION
    settle_time: float = DEFAULT_SETTLE_TIME
    tail_time: float = DEFAULT_TAIL_TIME
    settle_band: float | None = DEFAULT_SETTLE_BAND
    max_gap: float | None = None

    def __post_init__(self) -> None:
        for name in ("enter_force", "exit_force", "min_duration", "settle_time", "tail_time"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}: expected a finite value >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        if not self.exit_force < self.enter_force:
            raise ValueError(
                f"exit_force: expected below enter_force ({self.enter_force:g} N), "
                f"got {self.exit_force:g} N"
            )
        for name in ("settle_band", "max_gap"):
            value = getattr(self, name)
            if value is not None:
                value = float(value)
                if not math.isfinite(value) or value <= 0:
                    raise ValueError(
                        f"{name}: expected a finite value > 0 or None, got {value!r}"
                    )
                object.__setattr__(self, name, value)

    def to_dict(self) -> dict[str, float | None]:
        """JSON-ready dict in SI (N, s)."""
        return {
            "enter_force_N": self.enter_force,
            "exit_force_N": self.exit_force,
            "min_duration_s": self.min_duration,
            "settle_time_s": self.settle_time,
            "tail_time_s": self.tail_time,
            "settle_band_N": self.settle_band,
            "max_gap_s": self.max_gap,
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class ContactSegment:
    """One contact: samples ``start .. stop - 1`` are in contact.

    Attributes
    ----------
    start, stop : int
        Half-open sample range of the contact (hysteresis state).
    t_start, t_stop : float
        Times [s] of the first and the last sample in contact.
    used_start, used_stop : int
        Half-open range of the samples kept for geometry, inside
        ``[start, stop)`` and non-empty.
    median_force : float
        Median normal force [N] over the used samples.
    touchdown : bool
        The contact began with a force crossing (the sample before it is valid
        and out of contact); False when it began at the start of the log,
        after invalid samples or after a time gap. Only touch-downs get
        ``settle_time`` dropped.
    liftoff : bool
        The contact ended with a force crossing; only lift-offs get
        ``tail_time`` dropped.
    """

    start: int
    stop: int
    t_start: float
    t_stop: float
    used_start: int
    used_stop: int
    median_force: float
    touchdown: bool = True
    liftoff: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.start < self.stop:
            raise ValueError(
                f"start, stop: expected 0 <= start < stop, got {self.start}, {self.stop}"
            )
        if not self.start <= self.used_start < self.used_stop <= self.stop:
            raise ValueError(
                "used_start, used_stop: expected a non-empty range inside "
                f"[{self.start}, {self.stop}), got [{self.used_start}, {self.used_stop})"
            )

    @property
    def duration(self) -> float:
        """``t_stop - t_start`` [s]."""
        return self.t_stop - self.t_start

    @property
    def n_samples(self) -> int:
        """Samples in contact."""
        return self.stop - self.start

    @property
    def n_used(self) -> int:
        """Samples kept for geometry."""
        return self.used_stop - self.used_start

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (indices, times [s], force [N])."""
        return {
            "start": self.start,
            "stop": self.stop,
            "t_start_s": self.t_start,
            "t_stop_s": self.t_stop,
            "used_start": self.used_start,
            "used_stop": self.used_stop,
            "n_used": self.n_used,
            "median_force_N": self.median_force,
            "touchdown": self.touchdown,
            "liftoff": self.liftoff,
        }


_TIME_TOL = 1e-9
"""Tolerance [s] on time comparisons (time stamps are sums of float steps)."""


def _readonly(x: NDArray) -> NDArray:
    x = np.array(x)
    x.setflags(write=False)
    return x


@dataclass(frozen=True, slots=True, kw_only=True)
class ContactSegmentation:
    """Result of :func:`segment_contacts`.

    Attributes
    ----------
    segments : tuple of ContactSegment
        Accepted contacts, in time order, disjoint.
    used : ndarray of bool, shape (n,)
        Samples kept for geometry (union of the segments' used ranges).
    in_contact : ndarray of bool, shape (n,)
        Hysteresis state before rejection and trimming.
    normal_force : ndarray, shape (n,)
        ``-Fz`` of the wrench given [N]; NaN where invalid.
    params : SegmentParams
        Thresholds used (``max_gap`` resolved to seconds).
    n_rejected_short : int
        Contacts shorter than ``min_duration``.
    n_rejected_empty : int
        Contacts left with no sample after trimming.
    """

    segments: tuple[ContactSegment, ...]
    used: NDArray[np.bool_]
    in_contact: NDArray[np.bool_]
    normal_force: NDArray[np.float64]
    params: SegmentParams
    n_rejected_short: int = 0
    n_rejected_empty: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "segments", tuple(self.segments))
        object.__setattr__(self, "used", _readonly(np.asarray(self.used, bool)))
        object.__setattr__(self, "in_contact", _readonly(np.asarray(self.in_contact, bool)))
        force = _readonly(np.asarray(self.normal_force, float))
        object.__setattr__(self, "normal_force", force)

    @property
    def n_used(self) -> int:
        """Samples kept for geometry."""
        return int(np.count_nonzero(self.used))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for the report (SI)."""
        n = int(self.used.shape[0])
        return {
            "params": self.params.to_dict(),
            "n_samples": n,
            "n_in_contact": int(np.count_nonzero(self.in_contact)),
            "n_used": self.n_used,
            "used_fraction": self.n_used / n if n else 0.0,
            "n_segments": len(self.segments),
            "n_rejected_short": self.n_rejected_short,
            "n_rejected_empty": self.n_rejected_empty,
            "segments": [s.to_dict() for s in self.segments],
        }


def _runs(
    state: NDArray[np.bool_], breaks: NDArray[np.bool_]
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Half-open ``[start, stop)`` of the true runs of ``state``, split at ``breaks``."""
    if not state.size:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    prev = np.concatenate([[False], state[:-1]])
    nxt = np.concatenate([state[1:], [False]])
    next_break = np.concatenate([breaks[1:], [True]])
    starts = np.flatnonzero(state & (~prev | breaks))
    stops = np.flatnonzero(state & (~nxt | next_break)) + 1
    return starts, stops


def segment_contacts(
    t: ArrayLike,
    wrench: ArrayLike,
    *,
    valid: ArrayLike | None = None,
    enter_force: float = DEFAULT_ENTER_FORCE,
    exit_force: float = DEFAULT_EXIT_FORCE,
    min_duration: float = DEFAULT_MIN_DURATION,
    settle_time: float = DEFAULT_SETTLE_TIME,
    tail_time: float = DEFAULT_TAIL_TIME,
    settle_band: float | None = DEFAULT_SETTLE_BAND,
    max_gap: float | None = None,
) -> ContactSegmentation:
    """Find the contacts of a probing run and the samples usable for geometry.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    wrench : array-like, shape (n, 6)
        **Filtered** contact wrench [N, N·m] in S (see
        :func:`filtered_contact_wrench`); only ``-Fz`` is used.
    valid : array-like of bool, shape (n,), optional
        False for samples that must not be in contact (``ProbeLog.valid``).
        NaN forces count as invalid.
    enter_force, exit_force : float
        Hysteresis thresholds on ``-Fz`` [N].
    min_duration : float
        Shortest accepted contact [s].
    settle_time, tail_time : float
        Time [s] dropped after a touch-down and before a lift-off.
    settle_band : float or None
        Half-width [N] of the band around the median force that the first and
        last used samples must lie in; None: no band trimming.
    max_gap : float, optional
        A time step larger than this [s] ends a contact (default 2.5 times the
        median step).

    Returns
    -------
    ContactSegmentation

    Raises
    ------
    ValueError
        On bad shapes or thresholds (``exit_force`` not below ``enter_force``,
        negative times).

    See Also
    --------
    filtered_contact_wrench : gravity compensation plus zero-phase filtering.
    surfid.contact.contact_geometry : points and normals of the used samples.

    Examples
    --------
    A 4 N contact from 0.5 s to 1.5 s, sampled at 200 Hz:

    >>> t = np.arange(400) * 0.005
    >>> w = np.zeros((400, 6)); w[100:300, 2] = -4.0
    >>> seg = segment_contacts(t, w)
    >>> [(s.start, s.stop, s.used_start, s.used_stop) for s in seg.segments]
    [(100, 300, 160, 280)]
    """
    params = SegmentParams(
        enter_force=enter_force, exit_force=exit_force, min_duration=min_duration,
        settle_time=settle_time, tail_time=tail_time, settle_band=settle_band,
        max_gap=max_gap,
    )
    t = np.ascontiguousarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (n,), got {t.shape}")
    n = t.shape[0]
    w = as_wrench(wrench)
    if w.shape != (n, 6):
        raise ValueError(f"wrench: expected shape ({n}, 6), got {w.shape}")
    ok = np.isfinite(t) & np.isfinite(w[:, 2])
    if valid is not None:
        v = np.asarray(valid, bool)
        if v.shape != (n,):
            raise ValueError(f"valid: expected shape ({n},), got {v.shape}")
        ok &= v
    force = np.where(ok, -w[:, 2], np.nan)
    breaks, gap = gap_breaks(t, params.max_gap)
    state = hysteresis(force, params.enter_force, params.exit_force, ok=ok, breaks=breaks)
    starts, stops = _runs(state, breaks)

    segments: list[ContactSegment] = []
    used = np.zeros(n, bool)
    n_short = n_empty = 0
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        if t[b - 1] - t[a] < params.min_duration:
            n_short += 1
            continue
        touchdown = a > 0 and not breaks[a] and bool(ok[a - 1])
        liftoff = b < n and not breaks[b] and bool(ok[b])
        lo, hi = a, b
        if touchdown and params.settle_time > 0:
            first = t[a] + params.settle_time - _TIME_TOL
            lo = max(lo, int(np.searchsorted(t, first, "left")))
        if liftoff and params.tail_time > 0:
            last = t[b - 1] - params.tail_time + _TIME_TOL
            hi = min(hi, int(np.searchsorted(t, last, "right")))
        if hi > lo and params.settle_band is not None:
            f = force[lo:hi]
            inside = np.abs(f - np.median(f)) <= params.settle_band
            if inside.any():
                lo, hi = lo + int(np.argmax(inside)), hi - int(np.argmax(inside[::-1]))
            else:
                hi = lo
        if hi <= lo:
            n_empty += 1
            continue
        used[lo:hi] = True
        segments.append(ContactSegment(
            start=a, stop=b, t_start=float(t[a]), t_stop=float(t[b - 1]),
            used_start=lo, used_stop=hi, median_force=float(np.median(force[lo:hi])),
            touchdown=touchdown, liftoff=liftoff,
        ))
    return ContactSegmentation(
        segments=tuple(segments), used=used, in_contact=state, normal_force=force,
        params=replace(params, max_gap=gap if math.isfinite(gap) else None),
        n_rejected_short=n_short, n_rejected_empty=n_empty,
    )


def filtered_contact_wrench(
    robot: RobotModel,
    log: ProbeLog,
    *,
    cutoff: float | None = None,
    payload: Payload | None = None,
    offset: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Gravity-compensated, zero-phase filtered contact wrench of a log.

    Parameters
    ----------
    robot : RobotModel
    log : ProbeLog
        Raw wrench in S, zeroed at the reset pose.
    cutoff : float, optional
        Low-pass cut-off [Hz]; default :data:`surfid.wrench.filtering.DEFAULT_CUTOFF_HZ`.
    payload, offset :
        As in :func:`surfid.wrench.gravity.compensate_gravity`.

    Returns
    -------
    contact_sensor : ndarray, shape (n, 6)
        [N, N·m] in S; NaN in invalid rows (they are not fed to the filter).
    """
    from surfid.wrench.filtering import DEFAULT_CUTOFF_HZ, lowpass_wrench
    from surfid.wrench.gravity import compensate_gravity

    valid = np.asarray(log.valid, bool)
    q = np.where(valid[:, None], log.q, 0.0)
    contact = compensate_gravity(robot, q, log.wrench, payload=payload, offset=offset)
    contact[~valid] = np.nan
    fc = DEFAULT_CUTOFF_HZ if cutoff is None else cutoff
    return lowpass_wrench(log.t, contact, cutoff=fc, valid=valid)


__all__ = [
    "DEFAULT_ENTER_FORCE",
    "DEFAULT_EXIT_FORCE",
    "DEFAULT_MIN_DURATION",
    "DEFAULT_SETTLE_BAND",
    "DEFAULT_SETTLE_TIME",
    "DEFAULT_TAIL_TIME",
    "ContactSegment",
    "ContactSegmentation",
    "SegmentParams",
    "filtered_contact_wrench",
    "hysteresis",
    "segment_contacts",
]
