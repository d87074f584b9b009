"""Fixtures for the reader tests: the sample logs and a reference parser.

The sample logs in ``tests/data/logs`` are made by ``make_logs.py`` there
(plain string formatting, not surfid's writers). Each broken file has one
defect, at a known line:

======================  =========================================================
file                    defect
======================  =========================================================
exc/crlf_blank.txt      CRLF endings, trailing blanks, blank lines (all accepted)
exc/truncated_last.txt  last data line (27) cut short, no final newline
exc/bad_fields.txt      line 17 has 29 fields instead of 31
exc/bad_number.txt      line 17 has ``1.2.3`` in field 6
exc/nan_inf.txt         NaN/Inf on lines 12, 15, 16 (samples 4, 7, 8)
exc/duplicate_time.txt  line 17 repeats the stamp of line 16
exc/non_monotonic.txt   line 17 goes back in time
exc/gaps.txt            samples 8-10 and 15 lost (gaps after lines 15 and 19)
exc/two_runs.txt        two logs concatenated; time restarts at line 25
plog/bad_fields.plog    line 56 is a force line with 3 values
plog/unknown_signal..   line 56 is an undeclared ``torque`` signal
plog/non_monotonic..    the joints line 66 goes back to 0.030 s
plog/truncated_last..   last line (247) cut short
======================  =========================================================
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

LOGS = Path(__file__).resolve().parents[1] / "data" / "logs"


@pytest.fixture(scope="session")
def logs_dir() -> Path:
    """``tests/data/logs``."""
    return LOGS


def reference_rows(path: Path) -> tuple[list[list[str]], list[int]]:
    """Independent parse of a text log: numbers of every data line, and the lines.

    Used only by the tests: skips ``%`` and ``#`` header lines and blank
    lines; for ``.plog`` files keeps the signal name as the first item.
    """
    rows: list[list[str]] = []
    lines: list[int] = []
    for i, raw in enumerate(
        path.read_text().replace("\r\n", "\n").split("\n"), start=1
    ):
        s = raw.strip()
        if not s or s[0] in "%#":
            continue
        rows.append(s.split())
        lines.append(i)
    return rows, lines


def reference_exc(path: Path) -> np.ndarray:
    """The data lines of an Exc_handler log as a float array (n, k)."""
    rows, _ = reference_rows(path)
    return np.array([[float(x) for x in r] for r in rows])


def reference_signal(path: Path, name: str) -> np.ndarray:
    """The lines of one Pålsjö signal as a float array (n, 1 + k): t, values."""
    rows, _ = reference_rows(path)
    return np.array([[float(x) for x in r[1:]] for r in rows if r[0] == name])


@pytest.fixture(scope="session")
def ref() -> SimpleNamespace:
    """The reference parsers above: ``ref.exc(path)``, ``ref.signal(path, name)``."""
    return SimpleNamespace(
        rows=reference_rows, exc=reference_exc, signal=reference_signal
    )
