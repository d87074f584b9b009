"""Safe files: atomic writes, atomic folder replacement, and the guards that keep
inputs safe.

Every file surfid writes goes through :func:`atomic_writer` (or
:func:`atomic_write_bytes` / :func:`atomic_write_text`): the content goes to a
temporary file in the destination's folder, is flushed and synced, and is moved
over the destination with :func:`os.replace`, so a reader sees either the old
file or the whole new one, and an error or Ctrl-C leaves nothing behind. Folders
of outputs are built under a temporary name (:func:`make_temp_dir`) and swapped
in by :func:`replace_dir`.

Temporary names start with :data:`TMP_PREFIX` and keep at most
:data:`TMP_NAME_KEEP` characters of the final name, so they fit the file system
whenever the final name does.

**Permission rule** (one for every output): a file surfid writes gets the mode
a file created with :func:`open` gets, ``0o666`` minus the umask; a folder
``0o777`` minus the umask. The mode of a file that is replaced is not kept.

**Inputs are never modified.** :func:`guard_outputs` refuses an output that is
an input (same file after resolving symlinks and ``..``, or the same inode: a
hard link), that contains an input (an output folder that is an ancestor of an
input, which replacing it would delete), or that lies inside an input folder
(a ROS 2 bag folder is an input), whatever ``--overwrite`` says.
:func:`check_output_path` turns the usual reasons a path cannot be written (a
parent that is a regular file, a name too long for the file system) into one
line naming the path, before any work is done; :func:`output_error` does the
same for an :class:`OSError` raised while writing.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import hashlib
import os
import secrets
import shutil
import stat
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

from surfid.errors import InputOverwriteError, OutputPathError, SurfidError

TMP_PREFIX = ".tmp-"
"""Prefix of every temporary file and folder surfid creates beside an output."""

TRASH_PREFIX = ".trash-"
"""Prefix of a replaced folder set aside before it is removed."""

TMP_NAME_KEEP = 80
"""Characters of the final name kept in a temporary name."""

_NAME_MAX_DEFAULT = 255


class NotRegularFileError(SurfidError):
    """A path that must be a regular file is a FIFO, a device, a socket or a folder."""


# --------------------------------------------------------------------------- modes


@functools.cache
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """Mode of a new output file: ``0o666`` minus the umask (the permission rule)."""
    return 0o666 & ~_umask()


def dir_mode() -> int:
    """Mode of a new output folder: ``0o777`` minus the umask."""
    return 0o777 & ~_umask()


def temp_path(final: str | os.PathLike[str], tag: str = "") -> Path:
    """A fresh temporary name beside ``final`` (hidden, :data:`TMP_PREFIX`)."""
    final = Path(final)
    name = final.name[:TMP_NAME_KEEP]
    return final.with_name(f"{TMP_PREFIX}{name}{tag}.{secrets.token_hex(4)}")


# --------------------------------------------------------------------------- errors


_REASONS = {
    errno.ENAMETOOLONG: "the name is too long for the file system",
    errno.ENOTDIR: "a parent of it is a file, not a folder",
    errno.EACCES: "permission denied (the folder cannot be written)",
    errno.EPERM: "operation not permitted (an immutable or protected folder?)",
    errno.EROFS: "the file system is read-only",
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EISDIR: "it is a folder",
    errno.EEXIST: "it exists",
}


_WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO)
"""Errors of a write call that are about the output, not the caller's own reading."""


def output_error(err: OSError, path: str | os.PathLike[str], action: str = "cannot write"
                 ) -> OutputPathError:
    """A one-line :class:`OutputPathError` for an :class:`OSError` met writing ``path``."""
    reason = _REASONS.get(err.errno or 0) or err.strerror or type(err).__name__
    return OutputPathError(f"{action}: {reason}", path=path)


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return _NAME_MAX_DEFAULT


def _existing_ancestor(path: Path) -> tuple[Path, os.stat_result | None]:
    """The nearest ancestor of ``path`` that exists (as a folder or not), with its stat."""
    for anc in path.parents:
        try:
            return anc, os.stat(anc)
        except (FileNotFoundError, NotADirectoryError):
            continue
        except OSError:
            return anc, None
    return Path("/"), None


def _show(path: Path) -> str:
    """``path`` for a message, each name longer than 40 characters shortened."""
    return os.sep.join(x if len(x) <= 40 else x[:37] + "..." for x in str(path).split(os.sep))


def check_names(path: str | os.PathLike[str]) -> None:
    """Refuse a path with a name longer than the file system allows.

    Raises
    ------
    OutputPathError
        One name of ``path`` is too long (the message shortens it).
    """
    p = Path(os.path.abspath(path))
    anc, st = _existing_ancestor(p)
    limit = _name_max(anc) if st is not None and stat.S_ISDIR(st.st_mode) else _NAME_MAX_DEFAULT
    for part in p.parts[1:]:
        n = len(os.fsencode(part))
        if n > limit:
            short = part if len(part) <= 40 else part[:37] + "..."
            raise OutputPathError(f"the name {short!r} is {n} bytes long; the file system "
                                  f"allows {limit}", path=_show(p))


def check_output_path(path: str | os.PathLike[str], *, folder: bool = False) -> None:
    """Refuse, before any work, an output path that cannot be written.

    Parameters
    ----------
    path : path-like
        The output file (or folder, with ``folder``).
    folder : bool
        The output is a folder.

    Raises
    ------
    OutputPathError
        A name of the path is longer than the file system allows, the nearest
        existing parent is a regular file, or the output exists with the wrong
        type (a folder where a file is wanted or the reverse).
    """
    p = Path(os.path.abspath(path))
    check_names(p)
    anc, st = _existing_ancestor(p)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"cannot create it: {anc} is a file, not a folder", path=path)
    try:
        own = os.stat(p)
    except OSError:
        return
    if folder and not stat.S_ISDIR(own.st_mode):
        raise OutputPathError("exists and is not a folder", path=path)
    if not folder and stat.S_ISDIR(own.st_mode):
        raise OutputPathError("is a folder; expected a file name", path=path)


# --------------------------------------------------------------------------- inputs


def _forms(path: str | os.PathLike[str]) -> tuple[Path, ...]:
    """The absolute path as given (``..`` collapsed) and the resolved real path."""
    given = Path(os.path.normpath(os.path.abspath(path)))
    real = Path(os.path.realpath(path))
    return (given, real) if given != real else (given,)


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """True if ``a`` and ``b`` are the same file: same resolved path or same inode."""
    if any(x == y for x in _forms(a) for y in _forms(b)):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def guard_outputs(
    outputs: Iterable[str | os.PathLike[str] | None],
    inputs: Iterable[str | os.PathLike[str] | None],
    *,
    folder: bool = False,
    inside_ok: bool = False,
) -> None:
    """Refuse outputs that would modify an input, whatever ``--overwrite`` says.

    Parameters
    ----------
    outputs : iterable of path-like or None
        Files (or, with ``folder``, folders replaced as a whole) to be written;
        None entries are ignored.
    inputs : iterable of path-like or None
        Every file or folder read (logs, bag folders, robot, nominal and scene
        files); None entries and names that are not paths are ignored.
    folder : bool
        The outputs are folders whose whole content is replaced.
    inside_ok : bool
        Allow an output inside an input folder (``surfid batch``, which skips
        its own output folder when it looks for inputs).

    Raises
    ------
    InputOverwriteError
        An output is an input (same real path or same inode), an output folder
        is an ancestor of an input, or an output lies inside an input folder.
        Two outputs that are the same file are refused too.
    """
    ins = [Path(i) for i in inputs if i is not None and os.path.lexists(i)]
    outs = [Path(o) for o in outputs if o is not None]
    for k, out in enumerate(outs):
        for other in outs[:k]:
            if same_file(out, other):
                raise InputOverwriteError(f"given twice as an output (also as {other})",
                                          path=out)
        for inp in ins:
            if same_file(out, inp):
                raise InputOverwriteError(
                    f"is the input {inp}; refusing to overwrite an input "
                    "(whatever --overwrite says)", path=out)
            in_dir = os.path.isdir(inp)
            for o in _forms(out):
                for i in _forms(inp):
                    if folder and _within(i, o):
                        raise InputOverwriteError(
                            f"holds the input {inp}; replacing this folder would delete "
                            "it (whatever --overwrite says): choose another output folder",
                            path=out)
                    if in_dir and not inside_ok and _within(o, i):
                        raise InputOverwriteError(
                            f"lies inside the input folder {inp}; surfid does not write "
                            "into its inputs: choose another output", path=out)


def input_paths(*items: str | os.PathLike[str] | None) -> list[str]:
    """The items that name existing files or folders (robot names are skipped)."""
    return [str(i) for i in items if i is not None and os.path.lexists(i)]


# --------------------------------------------------------------------------- reading


def regular_file_or_error(path: str | os.PathLike[str]) -> os.stat_result:
    """The stat of ``path`` if it is a regular file (symlinks followed), else an error.

    Never opens the file, so a FIFO cannot block.

    Raises
    ------
    NotRegularFileError
        The path is a FIFO, socket, device or folder.
    OSError
        The path cannot be stat'ed.
    """
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise NotRegularFileError(f"{path}: not a regular file ({file_type(st)}); "
                                  "expected a log file")
    return st


def file_type(st: os.stat_result) -> str:
    """Human name of the file type of ``st`` (``"named pipe (FIFO)"``, ``"folder"``, ...)."""
    m = st.st_mode
    for test, name in ((stat.S_ISFIFO, "named pipe (FIFO)"), (stat.S_ISSOCK, "socket"),
                       (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISDIR, "folder"), (stat.S_ISREG, "regular file")):
        if test(m):
            return name
    return "special file"


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a regular file's bytes, read in 1 MiB blocks.

    The file is opened non-blocking and checked with :func:`os.fstat` before a
    byte is read, so a FIFO or device named like a log is refused at once
    instead of blocking.

    Raises
    ------
    NotRegularFileError
        ``path`` is not a regular file.
    """
    h = hashlib.sha256()
    _hash_into(h, path)
    return h.hexdigest()


def _hash_into(h: Any, path: str | os.PathLike[str]) -> None:
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise NotRegularFileError(f"{path}: not a regular file ({file_type(st)}); "
                                      "refusing to read it")
        while block := os.read(fd, 1 << 20):
            h.update(block)
    finally:
        os.close(fd)


def files_sha256(paths: list[str | os.PathLike[str]]) -> str:
    """SHA-256 (hex) of the bytes of several regular files, one after the other.

    One file gives :func:`file_sha256`; a ROS 2 bag folder is hashed as its
    ``metadata.yaml`` followed by its ``.mcap`` files. Each file is checked as
    :func:`file_sha256` checks it.
    """
    h = hashlib.sha256()
    for path in paths:
        _hash_into(h, path)
    return h.hexdigest()


def file_sha256_or_none(path: str | os.PathLike[str] | None) -> str | None:
    """:func:`file_sha256` of ``path``, or ``None`` when no path is given."""
    return None if path is None else file_sha256(path)


# --------------------------------------------------------------------------- writing


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike[str], *, buffering: int = -1
                  ) -> Iterator[BinaryIO]:
    """Write ``path`` atomically: yield a binary file; on success it replaces ``path``.

    The temporary file lies in the destination's folder; it is flushed, synced,
    given :func:`file_mode` and moved over ``path`` with :func:`os.replace`. On
    any error (KeyboardInterrupt included) it is removed and ``path`` is left as
    it was. ``buffering`` is passed to :func:`open`.

    Raises
    ------
    OutputPathError
        The file cannot be created or replaced (the message names ``path``).
    """
    dest = Path(path)
    tmp = temp_path(dest)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0),
                     0o600)
    except OSError as err:
        raise output_error(err, dest) from err
    in_body = False
    try:
        with os.fdopen(fd, "wb", buffering=buffering) as f:
            in_body = True
            yield f
            in_body = False
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, dest)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(err, OSError) and not isinstance(err, SurfidError) and (
                not in_body or err.errno in _WRITE_ERRNOS):
            raise output_error(err, dest) from err
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_writer`)."""
    with atomic_writer(path) as f:
        f.write(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_writer`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def make_parents(path: str | os.PathLike[str]) -> Path | None:
    """Create the missing parent folders of ``path``; return the topmost one created.

    Pass the result to :func:`remove_created` to undo it on failure.

    Raises
    ------
    OutputPathError
        A parent cannot be created.
    """
    parent = Path(os.path.abspath(path)).parent
    top = None
    p = parent
    while not p.exists():
        top = p
        p = p.parent
    if top is None:
        return None
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        remove_created(top)
        raise output_error(err, parent, "cannot create the folder") from err
    return top


def remove_created(top: Path | None) -> None:
    """Remove the folder ``top`` and the empty folders below it (what
    :func:`make_parents` created), keeping anything that holds files."""
    if top is None or not top.is_dir():
        return
    for d in sorted((p for p in [top, *top.rglob("*")] if p.is_dir() and not p.is_symlink()),
                    key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            d.rmdir()


def make_temp_dir(final: str | os.PathLike[str]) -> Path:
    """A new hidden folder beside ``final`` (:data:`TMP_PREFIX`), created empty.

    Raises
    ------
    OutputPathError
        The folder cannot be created.
    """
    final = Path(final)
    for _ in range(100):
        tmp = temp_path(final)
        try:
            os.mkdir(tmp)
            return tmp
        except FileExistsError:
            continue
        except OSError as err:
            raise output_error(err, final.parent if str(final.parent) else Path("."),
                               "cannot create a temporary folder") from err
    raise OutputPathError("cannot create a temporary folder", path=final.parent)


def replace_dir(tmp: str | os.PathLike[str], final: str | os.PathLike[str]) -> None:
    """Move the finished folder ``tmp`` to ``final`` (same parent), replacing an old one.

    :func:`os.rename` cannot replace a non-empty folder, so an old ``final`` is
    first renamed aside (:data:`TRASH_PREFIX`), then removed; if the last rename
    fails, the old folder is put back.
    """
    tmp, final = Path(tmp), Path(final)
    trash = None
    if final.exists() or final.is_symlink():
        trash = final.with_name(f"{TRASH_PREFIX}{final.name[:TMP_NAME_KEEP]}."
                                f"{secrets.token_hex(4)}")
        os.rename(final, trash)
    try:
        os.rename(tmp, final)
    except OSError:
        if trash is not None:
            os.rename(trash, final)
        raise
    if trash is not None:
        remove_tree(trash)


def remove_tree(path: str | os.PathLike[str]) -> None:
    """Remove a folder, renamed aside first so no half-removed folder keeps its name.

    A symlink is removed, never followed.
    """
    path = Path(path)
    if path.is_symlink():
        path.unlink()
        return
    if not path.exists():
        return
    if not path.name.startswith(TRASH_PREFIX):
        trash = path.with_name(f"{TRASH_PREFIX}{path.name[:TMP_NAME_KEEP]}."
                               f"{secrets.token_hex(4)}")
        try:
            os.rename(path, trash)
        except FileNotFoundError:
            return
        path = trash
    shutil.rmtree(path, ignore_errors=True)
