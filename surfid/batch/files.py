"""Hashes and atomic file operations of the batch engine.

The primitives live in :mod:`surfid._files` (one module for every command);
this module re-exports them under the batch's names. Files are written to a
temporary name in their folder and renamed into place; folders are built
under a temporary name and swapped in (:func:`swap_dir`). :func:`clean_stale`
removes what an interrupted batch left behind. Temporary names start with
``.tmp-``, folders set aside for removal with ``.trash-``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

from surfid._files import (
    TMP_PREFIX,
    TRASH_PREFIX,
    NotRegularFileError,
    atomic_write_bytes,
    file_sha256,
    file_sha256_or_none,
    remove_tree,
    replace_dir,
)

__all__ = [
    "TMP_PREFIX",
    "TRASH_PREFIX",
    "NotRegularFileError",
    "atomic_write_bytes",
    "clean_stale",
    "file_sha256",
    "file_sha256_or_none",
    "json_bytes",
    "json_sha256",
    "remove_dir",
    "robot_sha256",
    "swap_dir",
]


def json_sha256(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def robot_sha256(robot: str) -> str:
    """SHA-256 of the robot file (bundled ones by their packaged TOML)."""
    if os.path.isabs(robot):
        return file_sha256(robot)
    from importlib import resources

    from surfid.robot import bundled_robots

    if robot not in bundled_robots():
        from surfid.errors import RobotFileError

        raise RobotFileError(
            "no such bundled robot",
            path=robot,
            expected="one of " + ", ".join(bundled_robots()),
        )
    data = (resources.files("surfid.robot") / "data" / f"{robot}.toml").read_bytes()
    return hashlib.sha256(data).hexdigest()


def json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode("utf-8")


def swap_dir(tmp: Path, final: Path) -> None:
    """Move the finished folder ``tmp`` to ``final``, replacing an old one
    (:func:`surfid._files.replace_dir`: the old one is renamed aside, ``.trash-*``,
    and removed; leftovers are removed on the next start)."""
    replace_dir(tmp, final)


def remove_dir(path: Path) -> None:
    """Remove a folder safely: renamed aside first, so no half-removed folder stays."""
    remove_tree(path)


def clean_stale(outdir: str | os.PathLike[str]) -> int:
    """Remove temporary and half-removed items an interrupted batch left in ``outdir``.

    Returns
    -------
    n : int
        Number of items removed.
    """
    n = 0
    out = Path(outdir)
    for folder in (out, out / "sessions", out / "logs", out / "workcell"):
        if not folder.is_dir():
            continue
        for p in folder.iterdir():
            # in sessions/ every hidden entry is temporary (also run_fit's own)
            if p.name.startswith((TMP_PREFIX, TRASH_PREFIX)) or (
                folder.name == "sessions" and p.name.startswith(".")
            ):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
                n += 1
    return n
