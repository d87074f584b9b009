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


class SensorFaultError(SurfidError):
    """A log's sensor or encoder data show a fault (stuck, clipped, frozen channel).

    Parameters
    ----------
    message : str
        The channels, what is wrong and the time range.
    path : path-like, optional
        The file.
    """

    def __init__(self, message: str, *, path: str | PathLike[str] | None = None) -> None:
        self.path = None if path is None else str(path)
        self.detail = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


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


def name_input(err: SurfidError, path: str | PathLike[str]) -> SurfidError:
    """``err`` with its message naming the input ``path`` (added once, in front).

    Errors raised deep inside a step (``no contact found in 800 samples``)
    often do not know which file they are about; the caller that does knows
    the path and calls this before re-raising. A message that already holds
    the path is left as it is, so the prefix is never doubled. The exception
    itself is updated (same class and attributes) and returned.

    Parameters
    ----------
    err : SurfidError
    path : path-like
        The user's input.

    Returns
    -------
    err : SurfidError

    Examples
    --------
    >>> str(name_input(FitError("no contact found"), "run.txt"))
    'run.txt: no contact found'
    >>> str(name_input(FitError("run.txt: no contact found"), "run.txt"))
    'run.txt: no contact found'
    """
    name = str(path)
    text = str(err)
    if name and name not in text:
        err.args = (f"{name}: {text}", *err.args[1:])
        if getattr(err, "path", None) is None:
            err.path = name  # type: ignore[attr-defined]
    return err


class OutputPathError(SurfidError):
    """An output cannot be written where it was asked for.

    The message names the path and the problem (a parent that is a file, a name
    too long for the file system, a folder that cannot be written, ...).

    Parameters
    ----------
    message : str
        What is wrong.
    path : path-like
        The output path.
    """

    def __init__(self, message: str, *, path: str | PathLike[str]) -> None:
        self.path = str(path)
        self.detail = message
        super().__init__(f"{self.path}: {message}")


class InputOverwriteError(OutputPathError):
    """An output is, contains, lies inside or would replace one of the inputs.

    Refused whatever ``--overwrite`` says: surfid never modifies its inputs.
    """


class NoSurfaceError(FitError):
    """The fit ran and wrote its diagnostic report, but identified no surface.

    The command line exits with :attr:`exit_code` (3), not 1: the outputs are
    there to look at (``report.html``: the force plot and the warnings).
    """

    exit_code = 3
