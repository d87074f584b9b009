"""The notes and timings gathered along the pipeline, and its result record."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from surfid.io.records import Note

__all__ = ["Collector", "FitReport"]


@dataclass(slots=True)
class Collector:
    """Notes and timings gathered along the pipeline."""

    notes: list[dict[str, Any]] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)

    def add(self, kind: str, step: str, message: str, *, count: int = 1,
            run: int | None = None, line: int | None = None) -> None:
        d = {"kind": kind, "message": message, "step": step, "line": line, "count": int(count)}
        if run is not None:
            d["run"] = int(run)
        self.notes.append(d)

    def add_note(self, note: Note, run: int | None = None) -> None:
        d = note.to_dict()
        if run is not None:
            d["run"] = int(run)
        self.notes.append(d)

    @contextmanager
    def timed(self, step: str) -> Iterator[None]:
        """Add the wall time [s] of the ``with`` block to ``timing[step]``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timing[step] = self.timing.get(step, 0.0) + time.perf_counter() - t0


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FitReport:
    """What :func:`run_fit` produced.

    Attributes
    ----------
    report : dict
        The content of ``report.json`` (SI, JSON-ready).
    outdir : Path or None
        Where the outputs are (None from :func:`identify`).
    files : tuple of Path
        Files written (inside ``outdir``).
    fits : tuple of surfid.fit.SurfaceFit
        The fitted surfaces, in report order.
    data : surfid.report.FitData
        The arrays behind the report.
    frames : tuple of surfid.cell.frames.ObjectFrame
        The surfaces' object frames, in report order (built once).
    """

    report: dict[str, Any]
    outdir: Path | None
    files: tuple[Path, ...] = ()
    fits: tuple[Any, ...] = ()
    data: Any = None
    frames: tuple[Any, ...] = ()

    @property
    def surfaces(self) -> list[dict[str, Any]]:
        """The ``surfaces`` entries of the report."""
        return list(self.report.get("surfaces", []))

    @property
    def warnings(self) -> list[dict[str, Any]]:
        """The ``warnings`` entries of the report."""
        return list(self.report.get("warnings", []))
