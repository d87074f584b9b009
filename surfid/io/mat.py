"""Exc_handler logs saved from MATLAB: MAT-file version 5 (``.mat``).

Variables ``t`` ((N, 1)), ``qr``, ``q``, ``tau``, ``qd`` ((N, 6)), ``f``, ``m``
((N, 3)), optionally ``h`` (scalar) and ``robot`` (string), in the same units
and axes as the text log (motor radians, N and N·dm in the left-handed raw
sensor axes); see ``docs/formats/mat.md``. Reading converts them to SI once,
here, exactly as :mod:`surfid.io.exc` does. MAT-files are read whole with
:func:`scipy.io.loadmat` (they are compressed and not line-based); rows are
named by their 0-based sample index in messages.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from surfid._files import atomic_writer, file_sha256
from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.exc import apply_map
from surfid.io.records import Note, ProbeLog
from surfid.io.runs import Locator, build_logs, nominal_period
from surfid.io.text import shorten, snippet
from surfid.robot.coupling import motors_from_joints
from surfid.robot.model import RobotModel

NAME = "mat"
EXTENSIONS = (".mat",)

REQUIRED = ("t", "q", "f", "m")
"""Variables that must be present."""

OPTIONAL = ("qr", "tau", "qd")
"""Optional (N, 6) variables."""

HEADER_TEXT = b"MATLAB 5.0 MAT-file, written by surfid (surfid.io.mat)"
"""Fixed description written into the 116-byte MAT-file header (instead of
scipy's creation date, so that the output is byte-identical for the same
input)."""

_WIDTH = {"t": 1, "q": 6, "qr": 6, "tau": 6, "qd": 6, "f": 3, "m": 3}


def sniff(head: bytes, path: Path | None = None) -> bool:
    """Whether ``head`` starts like a MAT-file (level 5 or 7.3 text header).

    Examples
    --------
    >>> sniff(b"MATLAB 5.0 MAT-file, Platform: GLNXA64" + bytes(90))
    True
    >>> sniff(b"% Exc_handler log\\n")
    False
    """
    return head.startswith(b"MATLAB ") and b"MAT-file" in head[:116]


def _string(value: Any) -> str | None:
    """A MATLAB char array as text, or ``None`` if it is not one."""
    arr = np.asarray(value)
    if arr.dtype.kind != "U":
        return None
    return "\n".join(str(x) for x in arr.ravel())


def _scalar(value: Any) -> float | None:
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiub" or arr.size != 1:
        return None
    return float(arr.ravel()[0])


def _load(path: str) -> tuple[dict[str, Any], list[str]]:
    import scipy.io

    from surfid.io._matcheck import check_mat5

    with open(path, "rb") as f:  # scipy's compiled reader segfaults on bad elements
        check_mat5(f.read(), path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            data = scipy.io.loadmat(path, squeeze_me=False, chars_as_strings=True)
        except NotImplementedError as err:  # v7.3 = HDF5
            raise LogFormatError(
                "MAT-file version 7.3 (HDF5) is not supported: expected version 5; "
                "save it in MATLAB with save(..., '-v7') or '-v6'",
                path=path,
            ) from err
        except Exception as err:  # scipy raises many kinds on corrupt files
            raise LogFormatError(
                f"not a readable MAT-file version 5 ({type(err).__name__}: {err})",
                path=path,
            ) from err
    return data, [str(w.message) for w in caught]


def _matrix(
    data: dict[str, Any], name: str, n: int | None, path: str
) -> NDArray[np.float64]:
    arr = np.asarray(data[name])
    width = _WIDTH[name]
    if arr.dtype.kind not in "fiu":
        raise LogFormatError(
            f"variable {name!r}: expected a real numeric array, got {arr.dtype} "
            f"of shape {arr.shape}",
            path=path,
            column=name,
        )
    if name == "t" and arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1, 1)
    rows = n if n is not None else arr.shape[0] if arr.ndim == 2 else -1
    if arr.ndim != 2 or arr.shape != (rows, width):
        want = f"({'N' if n is None else n}, {width})"
        raise LogFormatError(
            f"variable {name!r}: expected shape {want}, got {arr.shape}",
            path=path,
            column=name,
        )
    return np.asarray(arr, dtype=np.float64)


def read(
    path: str | os.PathLike[str], robot: RobotModel, options: ReadOptions | None = None
) -> list[ProbeLog]:
    """Read an Exc_handler MAT-file; one :class:`ProbeLog` per run.

    Parameters
    ----------
    path : path-like
        The ``.mat`` file.
    robot : RobotModel
        Gear ratios, coupling and sensor axes for the conversion to SI.
    options : ReadOptions, optional
        Time-stamp defect handling (``skip_bad_lines`` has no meaning here).

    Returns
    -------
    logs : list of ProbeLog

    Raises
    ------
    LogFormatError
        Not a MAT-file v5, a required variable missing or of the wrong
        shape, or time stamp defects the options do not allow.
    """
    options = options or ReadOptions()
    name = str(path)
    try:
        sha = file_sha256(path)
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise LogFormatError(f"cannot read the file: {reason}", path=path) from err
    data, warned = _load(name)
    notes = [
        Note(kind="warning", message=f"{name}: scipy.io.loadmat: {w}") for w in warned
    ]
    for var in REQUIRED:
        if var not in data:
            have = sorted(k for k in data if not k.startswith("__"))
            raise LogFormatError(
                f"required variable {var!r} is missing: expected t, q, f, m (and "
                f"optionally qr, tau, qd, h, robot); found "
                f"{shorten(', '.join(have)) or 'none'}",
                path=name,
                column=var,
            )
    if np.size(data["t"]) == 0:
        raise LogFormatError(
            "variable 't' is empty: expected at least one sample", path=name, column="t"
        )
    t = _matrix(data, "t", None, name)[:, 0]
    n = t.shape[0]
    raw = {
        var: _matrix(data, var, n, name)
        for var in (*REQUIRED[1:], *OPTIONAL)
        if var in data
    }
    jfm = np.array(robot.drive.joint_from_motor)
    wrench = np.concatenate([raw["f"], raw["m"]], axis=1) * robot.sensor.raw_signs
    meta: dict[str, str] = {}
    period = None
    robot_name = robot.name
    ignored = []
    for key, value in data.items():
        if key.startswith("__") or key in _WIDTH:
            continue
        if key == "h":
            period = _scalar(value)
            if period is None:
                raise LogFormatError(
                    f"variable 'h': expected a scalar sample period [s], got shape "
                    f"{np.shape(value)}",
                    path=name,
                    column="h",
                )
            meta["h"] = repr(period)
        elif key == "robot":
            text = _string(value)
            if text is None:
                raise LogFormatError(
                    "variable 'robot': expected a string, got "
                    f"{np.asarray(value).dtype}",
                    path=name,
                    column="robot",
                )
            robot_name = text
            meta["robot"] = text
        elif key == "meta" and _meta_cells(value) is not None:
            meta.update(_meta_cells(value) or {})
        elif (s := _string(value)) is not None:
            meta[key] = s
        elif (x := _scalar(value)) is not None:
            meta[key] = repr(x)
        else:
            ignored.append(key)
    if ignored:
        notes.append(
            Note(
                kind="info",
                message=(
                    f"{name}: variable(s) ignored: "
                    f"{shorten(', '.join(sorted(ignored)))}"
                ),
                count=len(ignored),
            )
        )
    if robot_name != robot.name:
        notes.append(
            Note(
                kind="warning",
                message=(
                    f"{name}: the file says robot {snippet(robot_name)}, converted "
                    "with "
                    "the robot "
                    f"description {robot.name!r} ({robot.source})"
                ),
            )
        )
    return build_logs(
        t=t,
        q=apply_map(jfm, raw["q"]),
        wrench=wrench,
        q_ref=apply_map(jfm, raw["qr"]) if "qr" in raw else None,
        qd=apply_map(jfm, raw["qd"]) if "qd" in raw else None,
        tau=raw.get("tau"),
        loc=Locator(name, None),
        options=options,
        declared_period=period,
        provenance={
            "source": name,
            "source_sha256": sha,
            "format": NAME,
            "robot": robot_name,
        },
        meta=meta,
        notes=notes,
        robot=robot,
    )


def _meta_cells(value: Any) -> dict[str, str] | None:
    """The ``meta`` variable written by :func:`write`: k-by-2 cells of strings."""
    arr = np.asarray(value)
    if arr.dtype != object or arr.ndim != 2 or arr.shape[1] != 2:
        return None
    out = {}
    for key, val in arr:
        k, v = _string(key), _string(val)
        if k is None or v is None:
            return None
        out[k] = v
    return out


def write(log: ProbeLog, path: str | os.PathLike[str], robot: RobotModel) -> None:
    """Write ``log`` as an Exc_handler MAT-file, the exact inverse of :func:`read`.

    Joints in motor radians, forces [N] and moments [N·dm] in the raw
    left-handed axes, ``h`` and ``robot``, and the other metadata as a k-by-2
    cell array ``meta``. Uncompressed MAT-file v5 with a fixed header text,
    so the output is byte-identical for the same input; written atomically.

    Parameters
    ----------
    log : ProbeLog
        In SI.
    path : path-like
        Destination (replaced if it exists).
    robot : RobotModel
        For the motor and raw-sensor conversions.
    """
    import scipy.io

    raw = log.wrench / robot.sensor.raw_signs
    variables: dict[str, Any] = {"t": log.t.reshape(-1, 1)}
    if log.q_ref is not None:
        variables["qr"] = motors_from_joints(robot, log.q_ref)
    variables["q"] = motors_from_joints(robot, log.q)
    if log.tau is not None:
        variables["tau"] = np.array(log.tau)
    if log.qd is not None:
        variables["qd"] = motors_from_joints(robot, log.qd)
    variables["f"] = np.ascontiguousarray(raw[:, :3])
    variables["m"] = np.ascontiguousarray(raw[:, 3:])
    h = log.meta.get("h")
    try:
        period = float(h) if h is not None else nominal_period(log.t)
    except ValueError:
        period = nominal_period(log.t)
    if np.isfinite(period):
        variables["h"] = float(period)
    variables["robot"] = log.robot or robot.name
    extra = [(k, str(v)) for k, v in log.meta.items() if k not in ("h", "robot")]
    cells = np.empty((len(extra), 2), dtype=object)
    for i, (k, v) in enumerate(extra):
        cells[i, 0], cells[i, 1] = k, v
    variables["meta"] = cells
    buf = io.BytesIO()
    scipy.io.savemat(buf, variables, format="5", do_compression=False, oned_as="column")
    content = bytearray(buf.getvalue())
    content[:116] = HEADER_TEXT.ljust(116, b" ")

    def emit(f: BinaryIO) -> None:
        f.write(content)

    with atomic_writer(path) as f:
        emit(f)
