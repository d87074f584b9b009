"""Hashes and atomic file operations of the batch engine.

Files are written to a temporary name in their folder and renamed into
place; folders are built under a temporary name and swapped in
(:func:`swap_dir`). :func:`clean_stale` removes what an interrupted batch
left behind. Temporary names start with ``.tmp-``, folders set aside for
removal with ``.trash-``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
from pathlib import Path
from typing import Any

TMP_PREFIX = ".tmp-"
TRASH_PREFIX = ".trash-"


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def file_sha256_or_none(path: str | None) -> str | None:
    return None if path is None else file_sha256(path)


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


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder."""
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{secrets.token_hex(4)}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode("utf-8")


def swap_dir(tmp: Path, final: Path) -> None:
    """Move the finished folder ``tmp`` to ``final``, replacing an old one.

    ``rename`` cannot replace a non-empty folder, so the old one is first
    renamed aside (``.trash-*``, removed afterwards and on the next start).
    """
    for _ in range(5):
        try:
            os.rename(tmp, final)
            return
        except OSError:
            if not final.exists():
                raise
            trash = final.with_name(
                f"{TRASH_PREFIX}{final.name}.{secrets.token_hex(4)}"
            )
            with contextlib.suppress(FileNotFoundError):
                os.rename(final, trash)
            shutil.rmtree(trash, ignore_errors=True)
    os.rename(tmp, final)


def remove_dir(path: Path) -> None:
    """Remove a folder safely: renamed aside first, so no half-removed folder stays."""
    if not path.exists():
        return
    trash = path.with_name(f"{TRASH_PREFIX}{path.name}.{secrets.token_hex(4)}")
    with contextlib.suppress(FileNotFoundError):
        os.rename(path, trash)
    shutil.rmtree(trash, ignore_errors=True)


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
