"""Stage 1, read: the runs of the input (any lab log or a session file) and the nominal."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from surfid.errors import PipelineError
from surfid.io.records import ProbeLog

__all__ = ["load_nominals", "read_runs"]


def read_runs(input_path: Path, robot, *, format: str | None = None, read_options=None,
              logs: Sequence[ProbeLog] | None = None) -> tuple[list[ProbeLog], str]:
    """The runs of ``input_path`` (one ProbeLog each) and the reader's name.

    ``logs`` already read are taken as they are (the input still names them).
    """
    if logs is not None:
        logs = list(logs)
        if not logs:
            raise PipelineError(f"{input_path}: no run given")
        return logs, format or logs[0].format
    from surfid.io import detect_format, read_log

    name = format or detect_format(input_path)
    logs = read_log(input_path, robot, format=name, options=read_options)
    if not logs:
        raise PipelineError(f"{input_path}: the reader returned no run")
    return list(logs), name


def load_nominals(nominal: str | os.PathLike[str] | None, robot):
    """The nominal surfaces of ``nominal`` (None if not given)."""
    if nominal is None:
        return None
    from surfid.cell.frames import load_nominal
    from surfid.io import check_input

    check_input(nominal)  # a named pipe would block
    return load_nominal(nominal, robot=robot)
