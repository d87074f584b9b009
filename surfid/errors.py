"""Error and warning hierarchy of surfid.

Every error a user can cause derives from :class:`SurfidError`; the command
line catches it once and prints its one-line message (exit status 1).
Messages name the file and position and say what was expected and what was
found, e.g. ``run_017.log:412: expected 31 numeric fields, got 11``.
"""

from __future__ import annotations

from os import PathLike


class SurfidError(Exception):
    """Root of all errors raised by surfid on bad input or impossible requests."""


class LogFormatError(SurfidError, ValueError):
    """A log file does not follow its format.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    path : path-like, optional
        The file.
    line : int, optional
        1-based line number (text formats) where the problem is.
    column : str or int, optional
        Column name or index, where relevant.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        line: int | None = None,
        column: str | int | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        self.detail = message
        where = ""
        if self.path is not None:
            where = self.path
            if line is not None:
                where += f":{line}"
            where += ": "
        super().__init__(where + message)


class UnknownFormatError(SurfidError, ValueError):
    """The format of a file could not be recognised, or an unknown name was given."""


class RobotFileError(SurfidError, ValueError):
    """A robot description file is invalid.

    Parameters
    ----------
    message : str
        What was found.
    path : str, optional
        The file (or bundled robot name).
    key : str, optional
        Dotted TOML key, e.g. ``sensor.rotation_z_deg``.
    expected : str, optional
        What the key should hold.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | PathLike[str] | None = None,
        key: str | None = None,
        expected: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.key = key
        self.expected = expected
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if key is not None:
            parts.append(key)
        prefix = ": ".join(parts)
        text = message if expected is None else f"expected {expected}, {message}"
        super().__init__(f"{prefix}: {text}" if prefix else text)


class UnreachablePoseError(SurfidError):
    """A pose cannot be reached by the robot (outside the workspace)."""


class JointLimitError(SurfidError):
    """Joint values violate the robot's limits."""


class FitError(SurfidError):
    """A surface could not be fitted (too few points or inliers); gives the counts."""


class CalibrationError(SurfidError):
    """A calibration cannot be computed from the data given (e.g. degenerate poses)."""


class PipelineError(SurfidError):
    """A pipeline file is invalid or a pipeline step failed."""


class SurfidWarning(UserWarning):
    """Warnings about doubtful data or results; raise with ``stacklevel=2``."""
