"""``surfid._files``: atomic writes, folder replacement, output checks, input guards."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from surfid import _files
from surfid.errors import InputOverwriteError, OutputPathError, SurfidError


def _listing(folder):
    return sorted(p.name for p in folder.iterdir())


def test_atomic_write_mode_follows_the_umask(tmp_path):
    old = os.umask(0o027)
    _files._umask.cache_clear()
    try:
        _files.atomic_write_text(tmp_path / "a.txt", "x")
        (tmp_path / "b").write_text("x")  # what open() gives: the rule
        assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o640
        assert stat.S_IMODE((tmp_path / "b").stat().st_mode) == 0o640
    finally:
        os.umask(old)
        _files._umask.cache_clear()


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_atomic_writer_leaves_the_old_file_and_no_temporary_on_error(tmp_path, exc):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises(exc), _files.atomic_writer(target) as f:
        f.write(b"new, half")
        raise exc
    assert target.read_bytes() == b"old"
    assert _listing(tmp_path) == ["out.bin"]


def test_temporary_names_fit_when_the_final_name_does(tmp_path):
    name = "n" * 250 + ".txt"  # 254 bytes: a valid name; ".name.tmp" would not be
    _files.atomic_write_bytes(tmp_path / name, b"x")
    assert (tmp_path / name).read_bytes() == b"x"
    assert len(_files.temp_path(tmp_path / name).name) < 120


def test_check_output_path_below_a_file_and_too_long_names(tmp_path):
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(OutputPathError, match=r"file.txt/x.mcap: cannot create it: .*"
                       r"file.txt is a file, not a folder"):
        _files.check_output_path(tmp_path / "file.txt" / "x.mcap")
    with pytest.raises(OutputPathError, match="is 300 bytes long; the file system allows 255"):
        _files.check_output_path(tmp_path / ("x" * 300))
    with pytest.raises(OutputPathError, match="exists and is not a folder"):
        _files.check_output_path(tmp_path / "file.txt", folder=True)
    _files.check_output_path(tmp_path / "new" / "deeper" / "x.mcap")  # fine


def test_os_errors_become_one_line_output_errors(tmp_path, monkeypatch):
    # as root permission bits are ignored: make the OS call fail instead
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(_files.os, "open", refuse)
    with pytest.raises(OutputPathError, match=r"out.toml: cannot write: permission denied"):
        _files.atomic_write_text(tmp_path / "out.toml", "x")


def test_guard_refuses_the_input_itself_in_every_spelling(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    log = d / "x.mat"
    log.write_bytes(b"data")
    (tmp_path / "link.mat").symlink_to(log)
    os.link(log, tmp_path / "hard.mat")
    for out in (log, d / ".." / "d" / "x.mat", tmp_path / "link.mat", tmp_path / "hard.mat"):
        with pytest.raises(InputOverwriteError, match="is the input"):
            _files.guard_outputs([out], [log])
    _files.guard_outputs([d / "y.mat"], [log])  # a sibling is fine


def test_guard_refuses_a_folder_holding_an_input_and_outputs_inside_input_folders(tmp_path):
    d = tmp_path / "d"
    (d / "sub").mkdir(parents=True)
    log = d / "sub" / "x.txt"
    log.write_text("x")
    (tmp_path / "alias").symlink_to(d)
    for out in (d, d / "sub", tmp_path / "alias", d / "sub" / ".." / "sub"):
        with pytest.raises(InputOverwriteError, match="holds the input"):
            _files.guard_outputs([out], [log], folder=True)
    bag = tmp_path / "bag"
    bag.mkdir()
    with pytest.raises(InputOverwriteError, match="lies inside the input folder"):
        _files.guard_outputs([bag / "out.mcap"], [bag])
    _files.guard_outputs([bag / "out"], [bag], folder=True, inside_ok=True)  # batch
    with pytest.raises(InputOverwriteError, match="given twice as an output"):
        _files.guard_outputs([tmp_path / "a", tmp_path / "b" / ".." / "a"], [])


def test_replace_dir_swaps_and_restores(tmp_path):
    final = tmp_path / "out"
    final.mkdir()
    (final / "old").write_text("1")
    tmp = _files.make_temp_dir(final)
    (tmp / "new").write_text("2")
    _files.replace_dir(tmp, final)
    assert _listing(final) == ["new"] and _listing(tmp_path) == ["out"]


def test_make_parents_and_remove_created(tmp_path):
    target = tmp_path / "a" / "b" / "c" / "out"
    top = _files.make_parents(target)
    assert top == tmp_path / "a" and (tmp_path / "a" / "b" / "c").is_dir()
    _files.remove_created(top)
    assert _listing(tmp_path) == []
    assert _files.make_parents(tmp_path / "x") is None


def _finishes(fn, seconds=10.0):
    """Run ``fn`` in a thread; what it returned or raised, or fail if it blocks."""
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as err:
            box["error"] = err

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{fn} blocked for {seconds} s"
    return box


def test_file_sha256_refuses_a_fifo_without_blocking(tmp_path):
    fifo = tmp_path / "run.txt"
    os.mkfifo(fifo)
    box = _finishes(lambda: _files.file_sha256(fifo))
    err = box.get("error")
    assert isinstance(err, _files.NotRegularFileError) and isinstance(err, SurfidError)
    assert "run.txt: not a regular file (named pipe (FIFO))" in str(err)
    with pytest.raises(_files.NotRegularFileError, match="folder"):
        _files.regular_file_or_error(tmp_path)
    (tmp_path / "f").write_bytes(b"abc")
    assert _files.file_sha256(tmp_path / "f") == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")  # FIPS 180-2
