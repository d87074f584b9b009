"""Settings and notes of the probing corrections (:mod:`surfid.fit.probing`, :mod:`~.offset`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


class Thresholds(Protocol):
    """The fit settings the helpers below read (inlier tests [m], [rad], the
    smallest surface and the systematic floor)."""

    distance_threshold: float
    angle_threshold: float
    min_inliers: int


class NoteSink(Protocol):
    """Where the helpers below put their notes (``add(kind, step, message, count=...)``)."""

    def add(self, kind: str, step: str, message: str, *, count: int = 1) -> None: ...


@dataclass(frozen=True, slots=True)
class ProbingNote:
    """A note of :func:`reselect_models` or :func:`merge_patches` for the report.

    Attributes
    ----------
    kind : {"info", "warning"}
    message : str
    count : int
        Points concerned.
    """

    kind: str
    message: str
    count: int = 1


@dataclass(frozen=True, slots=True)
class _Limits:
    """The keyword arguments of the public functions, as the helpers read them."""

    distance_threshold: float
    angle_threshold: float
    min_inliers: int = 0
    flatness_tolerance: float | None = None
    flatness_relative: float | None = None
    max_radius: float | None = None


class _Notes:
    """Collects ``add(kind, step, message, count=...)`` calls as ProbingNotes."""

    __slots__ = ("out",)

    def __init__(self, out: list | None) -> None:
        self.out = out

    def add(self, kind: str, step: str, message: str, *, count: int = 1) -> None:
        if self.out is not None:
            self.out.append(ProbingNote(kind=kind, message=message, count=int(count)))
