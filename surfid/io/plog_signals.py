"""Palsjo log signals to SI: joint units, the force channel and its alignment.

The joint columns in any of the declared units to joint radians, the raw
force channel to the sensor frame S, and :func:`align_force`, which brings
the faster force samples onto the joint time base (zero-phase low-pass, then
interpolation). :mod:`surfid.io.plog` parses the file and applies the checks.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.exc import WRENCH_COLUMNS, apply_map
from surfid.io.records import Note
from surfid.io.runs import (
    GAP_FACTOR,
)
from surfid.robot.model import RobotModel

JOINT_UNITS = ("motor_rad", "joint_rad", "joint_deg")
"""Units of the joints signal; ``joint_*`` values are joint angles already."""

FORCE_UNITS = {"n,ndm": 0.1, "n,nm": 1.0}
"""Units of the force signal (force, moment) with the moment factor to N·m."""

FILTER_ORDER = 4
"""Order of the Butterworth anti-alias filter (applied forwards and backwards)."""

CUTOFF_FRACTION = 0.8
"""Cut-off of the anti-alias filter as a fraction of the joint Nyquist frequency."""

MAX_DECIMATION = 1000.0
"""Largest ratio of the joint period to the force period that can be aligned.

Beyond it the anti-alias filter's cut-off is below 1/1250 of the force
Nyquist frequency, where a Butterworth design is numerically unusable (at
1e-12 it is singular); such signals are refused instead."""


@dataclass
class _Signal:
    name: str
    line: int
    fields: tuple[str, ...]
    period: float | None
    unit: str
    declaration: str
    rows: list[float] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    parts: list[NDArray[np.float64]] = field(default_factory=list)
    line_parts: list[NDArray[np.int64]] = field(default_factory=list)

    @property
    def width(self) -> int:
        return 1 + len(self.fields)

    def flush(self) -> None:
        if self.lines:
            self.parts.append(
                np.array(self.rows, dtype=np.float64).reshape(-1, self.width)
            )
            self.line_parts.append(np.array(self.lines, dtype=np.int64))
            self.rows, self.lines = [], []

    def table(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        self.flush()
        if not self.parts:
            return np.empty((0, self.width)), np.empty(0, dtype=np.int64)
        return np.concatenate(self.parts), np.concatenate(self.line_parts)


def _joints(
    sig: _Signal, values: NDArray[np.float64], robot: RobotModel, path: str
) -> NDArray[np.float64]:
    if len(sig.fields) != 6:
        raise LogFormatError(
            f"signal joints: expected 6 fields, got {len(sig.fields)} "
            f"({','.join(sig.fields)})",
            path=path,
            line=sig.line,
        )
    unit = sig.unit or "motor_rad"
    if unit == "motor_rad":
        return apply_map(np.array(robot.drive.joint_from_motor), values)
    if unit == "joint_rad":
        return np.ascontiguousarray(values)
    if unit == "joint_deg":
        return np.radians(values)
    raise LogFormatError(
        f"signal joints: unit: expected one of {', '.join(JOINT_UNITS)}, got {unit!r}",
        path=path,
        line=sig.line,
    )


def _force(
    sig: _Signal, values: NDArray[np.float64], robot: RobotModel, path: str
) -> tuple[NDArray[np.float64], list[Note]]:
    notes = []
    unit_key = re.sub(r"[\s*·]", "", sig.unit or "N,Ndm").lower()
    if unit_key not in FORCE_UNITS:
        raise LogFormatError(
            f"signal force: unit: expected N,Ndm or N,Nm, got {sig.unit!r}",
            path=path,
            line=sig.line,
        )
    if len(sig.fields) != 6:
        raise LogFormatError(
            f"signal force: expected 6 fields (fx,fy,fz,mx,my,mz), got "
            f"{len(sig.fields)} ({','.join(sig.fields)})",
            path=path,
            line=sig.line,
        )
    names = [f.lower() for f in sig.fields]
    if sorted(names) == sorted(WRENCH_COLUMNS):
        values = values[:, [names.index(c) for c in WRENCH_COLUMNS]]
    else:
        notes.append(
            Note(
                kind="warning",
                message=(
                    f"{path}:{sig.line}: force fields {','.join(sig.fields)} "
                    "are not named "
                    "fx,fy,fz,mx,my,mz; taken in that order"
                ),
                line=sig.line,
            )
        )
    factor = np.sign(robot.sensor.raw_signs) * np.array(
        [1, 1, 1, *[FORCE_UNITS[unit_key]] * 3]
    )
    return values * factor, notes


def align_force(
    t_joints: NDArray[np.float64],
    t_force: NDArray[np.float64],
    wrench: NDArray[np.float64],
    period_joints: float,
    period_force: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], str]:
    """Put a force signal onto the joint time stamps.

    Parameters
    ----------
    t_joints : ndarray, shape (n,)
        Joint time stamps [s], strictly increasing.
    t_force : ndarray, shape (m,)
        Force time stamps [s], strictly increasing.
    wrench : ndarray, shape (m, 6)
        Wrench [N, N·m]; rows with NaN/Inf are not used.
    period_joints, period_force : float
        Nominal sample periods [s].

    Raises
    ------
    ValueError
        The joint period is more than :data:`MAX_DECIMATION` times the force
        period (the readers turn it into a ``LogFormatError``).

    Returns
    -------
    wrench_joints : ndarray, shape (n, 6)
        Wrench at the joint stamps; NaN where not covered.
    covered : ndarray of bool, shape (n,)
        Whether a valid force sample lies on both sides of the joint stamp
        within one contiguous force stretch (or exactly at it).
    method : str
        What was done, for the notes.

    Examples
    --------
    >>> tf = np.arange(0, 0.2, 0.001); tj = np.arange(0, 0.2, 0.005)
    >>> w = np.tile([0.0, 0, -4, 0, 0, 0], (tf.size, 1))
    >>> wj, ok, how = align_force(tj, tf, w, 0.005, 0.001)
    >>> bool(ok.all()), np.allclose(wj[:, 2], -4.0)
    (True, True)
    """
    from scipy import signal

    m = t_force.shape[0]
    n = t_joints.shape[0]
    ok_f = np.isfinite(wrench).all(axis=1)
    brk = np.zeros(m, dtype=bool)
    if m > 1 and np.isfinite(period_force):
        brk[1:] = np.diff(t_force) > GAP_FACTOR * period_force
    brk[1:] |= ~ok_f[1:] | ~ok_f[:-1]
    seg = np.cumsum(brk)
    filtered = np.where(ok_f[:, None], wrench, 0.0)
    decimate = (
        np.isfinite(period_force)
        and np.isfinite(period_joints)
        and period_force < 0.99 * period_joints
    )
    if decimate and period_joints > MAX_DECIMATION * period_force:
        raise ValueError(
            f"the joint period {period_joints:.6g} s is more than {MAX_DECIMATION:g} "
            f"times the force period {period_force:.6g} s: expected signals whose "
            "rates differ less (the force cannot be low-pass filtered that far)"
        )
    if decimate:
        cutoff = CUTOFF_FRACTION * 0.5 / period_joints
        sos = signal.butter(
            FILTER_ORDER, cutoff, btype="low", fs=1.0 / period_force, output="sos"
        )
        padlen = 3 * (2 * len(sos) + 1)
        edges = np.flatnonzero(
            np.diff(np.concatenate([[-1], seg, [seg[-1] + 1 if m else 0]]))
        )
        short = 0
        for a, b in itertools.pairwise(edges):
            if not ok_f[a]:
                continue
            if b - a > padlen:
                filtered[a:b] = signal.sosfiltfilt(sos, wrench[a:b], axis=0)
            else:
                short += b - a
        method = (
            f"force at {1 / period_force:.4g} Hz put on the "
            f"{1 / period_joints:.4g} Hz joint "
            f"stamps: zero-phase Butterworth low-pass (order {FILTER_ORDER}, cut-off "
            f"{cutoff:.4g} Hz = {CUTOFF_FRACTION} x joint Nyquist, "
            "scipy.signal.sosfiltfilt) "
            "on each contiguous force stretch, then linear interpolation"
        )
        if short:
            method += (
                f" ({short} force samples in stretches too short to filter "
                "used unfiltered)"
            )
    else:
        method = (
            "force no faster than the joints: linear interpolation at the joint stamps "
            "(exact where the stamps coincide)"
        )
    if m == 0 or n == 0:
        return np.full((n, 6), np.nan), np.zeros(n, dtype=bool), method
    k = np.searchsorted(t_force, t_joints, side="right") - 1
    k0 = np.clip(k, 0, m - 1)
    k1 = np.clip(k + 1, 0, m - 1)
    exact = (k >= 0) & (t_force[k0] == t_joints) & ok_f[k0]
    between = (k >= 0) & (k + 1 < m) & (seg[k0] == seg[k1]) & ok_f[k0] & ok_f[k1]
    covered = exact | between
    span = t_force[k1] - t_force[k0]
    frac = np.where(
        between & (span > 0),
        (t_joints - t_force[k0]) / np.where(span > 0, span, 1.0),
        0.0,
    )
    frac = np.where(exact, 0.0, frac)
    out = filtered[k0] + frac[:, None] * (filtered[k1] - filtered[k0])
    out[~covered] = np.nan
    return out, covered, method
