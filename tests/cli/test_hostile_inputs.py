"""Hostile inputs through every command (issue 13): each finishes in time with one line.

A named pipe must be refused before it is opened, time stamps no output can
store must be refused by the readers (so ``fit`` fails before doing any work),
degenerate time splits must be refused, and every error names the input.
"""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from surfid.cli import main

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes")

COMMANDS = {
    "info": lambda p, out: ["info", str(p)],
    "info-session": lambda p, out: ["info", "--format", "session", str(p)],
    "ingest": lambda p, out: ["ingest", str(p), "-o", str(out / "x.mcap")],
    "fit": lambda p, out: ["fit", str(p), "-o", str(out / "fit")],
    "fit-exc": lambda p, out: ["fit", "--format", "exc", str(p), "-o", str(out / "fit")],
    "calibrate": lambda p, out: ["calibrate", "payload", str(p)],
}


def invoke_with_deadline(args: list[str], seconds: float, unblock=None):
    """Run the CLI in a thread; fail (instead of hanging) if it is still running.

    ``unblock()`` is called on a timeout so that the stuck thread can end.
    """
    from click.testing import CliRunner

    box = {}

    def run():
        box["result"] = CliRunner().invoke(main, args)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(seconds)
    if th.is_alive():
        if unblock is not None:
            unblock()
        th.join(5)
        pytest.fail(f"surfid {' '.join(args)} still running after {seconds} s")
    return box["result"]


def one_line_error(res, *needles: str) -> str:
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    assert "Traceback" not in res.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "run.txt"  # named like a log
    os.mkfifo(path)
    return path


def _unblocker(path):
    def unblock():  # give a blocked reader an end of file
        try:
            fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
        except OSError:
            return
        os.close(fd)

    return unblock


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_named_pipe_is_refused_before_it_is_opened(command, fifo, tmp_path):
    res = invoke_with_deadline(COMMANDS[command](fifo, tmp_path), 20, _unblocker(fifo))
    one_line_error(res, str(fifo), "named pipe (FIFO)", "not a regular file")
    assert not (tmp_path / "x.mcap").exists()


def call_with_deadline(fn, seconds: float, unblock=None):
    """``fn()`` in a thread; its exception (or None); fails instead of hanging."""
    box = {"err": None}

    def run():
        try:
            fn()
        except Exception as err:
            box["err"] = err

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(seconds)
    if th.is_alive():
        if unblock is not None:
            unblock()
        th.join(5)
        pytest.fail(f"still running after {seconds} s")
    return box["err"]


def test_read_log_refuses_a_named_pipe_even_with_a_format(fifo):
    from surfid.errors import UnknownFormatError
    from surfid.io import read_log

    err = call_with_deadline(lambda: read_log(fifo, "irb2000", format="exc"), 10,
                             _unblocker(fifo))
    assert isinstance(err, UnknownFormatError)
    assert str(err).startswith(f"{fifo}: is a named pipe")


def test_bag_folder_whose_metadata_is_a_pipe(tmp_path):
    from surfid.errors import LogFormatError
    from surfid.io import read_log

    bag = tmp_path / "bag"
    bag.mkdir()
    os.mkfifo(bag / "metadata.yaml")
    err = call_with_deadline(lambda: read_log(bag, "irb2000", format="mcap"), 10,
                             _unblocker(bag / "metadata.yaml"))
    assert isinstance(err, LogFormatError), err
    assert "metadata.yaml is not a regular file" in str(err)


# ---------------------------------------------------------------------------
# time stamps: one validity rule in the readers, seen by every command


def _exc(path, t, *, header="% h: 0.005\n"):
    """A small Exc_handler log with time stamps ``t`` (13 columns, free air)."""
    n = len(t)
    m = np.tile([0.0, 0.0, 0.0, 141.3717, 125.6637, -125.6637], (n, 1))
    m[:, 0] += np.linspace(0, 0.3, n)
    f = np.tile([0.1, 0.2, -4.0, 0.01, 0.02, 0.0], (n, 1))
    rows = np.column_stack([np.asarray(t, float), m, f])
    text = "% columns: t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz\n" + header
    text += "".join(" ".join(repr(float(v)) for v in r) + "\n" for r in rows)
    path.write_text(text)
    return path


@pytest.mark.parametrize("command", ["info", "calibrate", "ingest", "fit"])
def test_time_stamp_of_1e308_is_refused_naming_the_line(command, tmp_path):
    t = list(np.arange(40) * 0.005)
    t[-1] = 1.7e308  # finite: the gap it made overflowed (OverflowError in gap_note)
    log = _exc(tmp_path / "big.txt", t)
    argv = {
        "info": ["info", str(log)],
        "calibrate": ["calibrate", "payload", str(log)],
        "ingest": ["ingest", str(log), "-o", str(tmp_path / "x.mcap")],
        "fit": ["fit", str(log), "-o", str(tmp_path / "fit")],
    }[command]
    res = invoke_with_deadline(argv, 60)
    line = one_line_error(res, f"{log}:42", "1.7e+308 s", "outside")
    assert "time stamp" in line


def test_fit_refuses_stamps_offset_by_1e12_before_any_work(tmp_path):
    # was: struct.error (int32) in scene_mcap.write_scene, after the whole fit
    log = _exc(tmp_path / "off.txt", 1e12 + np.arange(40) * 0.005)
    res = invoke_with_deadline(["fit", str(log), "-o", str(tmp_path / "o")], 60)
    one_line_error(res, f"{log}:3", "1e+12 s", "outside")
    assert not (tmp_path / "o").exists()


def test_fit_with_repair_drops_a_1e300_stamp_with_a_note(tmp_path):
    # was: OverflowError in scene_mcap._ns; now the repair drops the absurd stamp
    from surfid.io import read_log
    from surfid.io.base import ReadOptions

    t = list(np.arange(40) * 0.005)
    t[10] = 1e300
    log = _exc(tmp_path / "one.txt", t)
    res = invoke_with_deadline(["fit", str(log), "-o", str(tmp_path / "o")], 60)
    one_line_error(res, f"{log}:13", "1e+300 s", "--time-repair repair")
    [run] = read_log(log, "irb2000", options=ReadOptions(time_repair="repair"))
    assert run.n == 39 and np.all(np.diff(run.t) > 0)
    [note] = [n for n in run.notes if n.kind == "repair"]
    assert note.line == 13 and "outside" in note.message


def test_scene_refuses_runs_that_do_not_fit_ros_time(tmp_path):
    # two runs of 40 years each: each stamp is fine, one after the other they are not
    from types import SimpleNamespace

    from surfid.errors import SurfidError
    from surfid.report.scene_mcap import write_scene

    year = 3.15e7
    data = SimpleNamespace(t=np.array([0.0, 40 * year, 0.0, 40 * year]),
                           run=np.array([0, 0, 1, 1]))
    out = tmp_path / "scene.mcap"
    with pytest.raises(SurfidError, match=r"scene\.mcap: time stamps span"):
        write_scene(out, {}, data)
    assert not out.exists()  # refused before the file is opened


# ---------------------------------------------------------------------------
# splitting time into runs


def test_reverse_time_with_split_is_refused_quickly(tmp_path):
    # was: one run per sample, and ingest spun in write_session for minutes
    log = _exc(tmp_path / "rev.txt", (np.arange(3000) * 0.005)[::-1])
    res = invoke_with_deadline(
        ["ingest", str(log), "-o", str(tmp_path / "s.mcap"), "--time-repair", "split"], 30
    )
    one_line_error(res, str(log), "fewer than 3 samples", "line(s) 3, 5, 7")
    assert not list(tmp_path.glob("s*.mcap"))


# ---------------------------------------------------------------------------
# every error names the input


def test_fit_errors_name_the_input(tmp_path):
    log = _exc(tmp_path / "free.txt", np.arange(200) * 0.005)
    res = invoke_with_deadline(["fit", str(log), "-o", str(tmp_path / "o")], 120)
    one_line_error(res, f"{log}: no contact found in 200 samples")
    two = _exc(tmp_path / "two.txt", np.arange(2) * 0.005)
    res = invoke_with_deadline(["fit", str(two), "-o", str(tmp_path / "o2")], 60)
    one_line_error(res, f"{two}: no run with enough samples")


def test_calibrate_payload_errors_name_the_input(tmp_path):
    log = _exc(tmp_path / "few.txt", np.arange(10) * 0.005)
    res = invoke_with_deadline(["calibrate", "payload", str(log)], 60)
    line = one_line_error(res, f"{log}: ")
    assert line.count(str(log)) == 1  # never doubled


def test_fit_of_a_log_whose_samples_are_all_invalid_says_so(tmp_path):
    log = tmp_path / "sat.txt"
    _exc(log, np.arange(100) * 0.005)
    text = log.read_text().replace(" -4.0 ", " -1e+308 ")  # every fz absurd
    log.write_text(text)
    res = invoke_with_deadline(["fit", str(log), "-o", str(tmp_path / "o")], 60)
    one_line_error(res, f"{log}: no valid sample among 100 samples", "sensor range")


def test_info_reads_a_latin1_header_and_says_how(tmp_path):
    # was: "not a recognised log" although --format exc read it
    log = _exc(tmp_path / "op.txt", np.arange(20) * 0.005,
               header="% operator: Pålsjö\n% h: 0.005\n")
    log.write_bytes(log.read_text().encode("latin-1"))
    res = invoke_with_deadline(["info", str(log)], 60)
    assert res.exit_code == 0, res.output
    assert "not valid UTF-8, decoded as latin-1" in res.output
