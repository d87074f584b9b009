"""The in-memory probing session every reader returns and every step consumes.

A :class:`ProbeLog` holds one run of one log in SI units: joint angles (not
motor radians), the raw wrench converted to the right-handed sensor frame S
(still zeroed at the reset pose, not gravity-compensated), per-sample validity
and the provenance: where the data came from and every repair, skip or doubt
met on the way (:class:`Note`). See ``docs/conventions.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Literal

import numpy as np
from numpy.typing import NDArray

NoteKind = Literal["repair", "skip", "gap", "invalid", "split", "warning", "info"]


@dataclass(frozen=True, slots=True, kw_only=True)
class Note:
    """One provenance entry: a repair, skip, gap or doubt, for the report.

    Attributes
    ----------
    kind : str
        ``"repair"``, ``"skip"``, ``"gap"``, ``"invalid"``, ``"split"``,
        ``"warning"`` or ``"info"``.
    message : str
        Human-readable, naming the file and line where relevant.
    step : str
        Which step produced it (``"ingest"``, ``"wrench"``, ``"fit"`` ...).
    line : int or None
        1-based line in the source file.
    count : int
        How many samples or lines it concerns.
    """

    kind: NoteKind
    message: str
    step: str = "ingest"
    line: int | None = None
    count: int = 1

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "kind": self.kind,
            "message": self.message,
            "step": self.step,
            "line": self.line,
            "count": self.count,
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Note:
        """Inverse of :meth:`to_dict`."""
        return cls(
            kind=d["kind"],
            message=d["message"],
            step=d.get("step", "ingest"),
            line=d.get("line"),
            count=int(d.get("count", 1)),
        )


def _frozen(x, name: str, shape: tuple[int | None, ...], dtype=np.float64):
    # A read-only view, not a copy, when the input already has the right dtype
    # and layout: sessions are large and are built once from fresh arrays.
    arr = np.asarray(x, dtype=dtype)
    if not arr.flags.c_contiguous:
        arr = np.ascontiguousarray(arr)
    arr = arr.view()
    if arr.ndim != len(shape) or any(
        s is not None and a != s for a, s in zip(arr.shape, shape, strict=True)
    ):
        want = ", ".join("n" if s is None else str(s) for s in shape)
        raise ValueError(f"{name}: expected shape ({want}), got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True)
class ProbeLog:
    """One probing run, in SI units.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time [s], strictly increasing.
    q : ndarray, shape (n, 6)
        Measured joint angles [rad].
    wrench : ndarray, shape (n, 6)
        Raw wrench [N, N·m] in the right-handed sensor frame S, moments about
        the origin of S, zeroed at the reset pose.
    valid : ndarray of bool, shape (n,)
        False where any value of the sample was NaN/Inf in the source; such
        samples must not reach kinematics or fitting.
    q_ref : ndarray, shape (n, 6) or None
        Reference joint angles [rad].
    qd : ndarray, shape (n, 6) or None
        Measured joint velocities [rad/s].
    tau : ndarray, shape (n, 6) or None
        Motor torques [N·m at the motor].
    source : str
        Path of the source file.
    source_sha256 : str
        SHA-256 of the source file ("" if not from a file).
    format : str
        Reader name (``"exc"``, ``"mat"``, ``"plog"``, ``"mcap"``, ``"session"``).
    robot : str
        Robot name from the file header or the robot description.
    meta : Mapping[str, str]
        Free-form header metadata.
    notes : tuple of Note
        Provenance: every repair, skip and doubt.
    run : int
        0-based index of this run within the source file.

    Arrays are stored as read-only views of the arrays given (no copy when
    they are already float64 and C-contiguous): do not modify the inputs
    after building a ProbeLog.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    wrench: NDArray[np.float64]
    valid: NDArray[np.bool_] | None = None
    q_ref: NDArray[np.float64] | None = None
    qd: NDArray[np.float64] | None = None
    tau: NDArray[np.float64] | None = None
    source: str = ""
    source_sha256: str = ""
    format: str = ""
    robot: str = ""
    meta: Mapping[str, str] = field(default_factory=dict)
    notes: tuple[Note, ...] = ()
    run: int = 0

    def __post_init__(self) -> None:
        t = _frozen(self.t, "t", (None,))
        n = t.shape[0]
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", _frozen(self.q, "q", (n, 6)))
        object.__setattr__(self, "wrench", _frozen(self.wrench, "wrench", (n, 6)))
        for name in ("q_ref", "qd", "tau"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _frozen(v, name, (n, 6)))
        if self.valid is None:
            ok = np.isfinite(t) & np.isfinite(self.q).all(1) & np.isfinite(self.wrench).all(1)
            object.__setattr__(self, "valid", _frozen(ok, "valid", (n,), bool))
        else:
            object.__setattr__(self, "valid", _frozen(self.valid, "valid", (n,), bool))
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))
        object.__setattr__(self, "notes", tuple(self.notes))
        if n > 1 and np.any(np.diff(t) <= 0):
            raise ValueError("t: expected strictly increasing time stamps")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Last minus first time stamp [s]."""
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    def with_notes(self, *notes: Note) -> ProbeLog:
        """A copy with ``notes`` appended to the provenance."""
        return replace(self, notes=self.notes + tuple(notes))

    def select(self, mask: NDArray[np.bool_]) -> ProbeLog:
        """A copy holding only the samples where ``mask`` (n,) is true."""
        opt = {
            name: (None if getattr(self, name) is None else getattr(self, name)[mask])
            for name in ("q_ref", "qd", "tau")
        }
        return replace(
            self, t=self.t[mask], q=self.q[mask], wrench=self.wrench[mask],
            valid=self.valid[mask], **opt,
        )
