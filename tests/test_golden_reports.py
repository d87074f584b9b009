"""report.json is unchanged by refactorings: every value equals the stored golden report.

The golden files in ``tests/data/golden/`` were made by ``dev/make_golden.py``
before the stage-architecture move (issue 14), on every sample log and on the
session file ``surfid ingest`` makes of it. Numbers must agree to 1e-9
relative (1e-12 absolute for values near zero); strings, booleans, keys and
list lengths exactly. Only the run's time, version and timings are left out.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("make_golden", ROOT / "dev" / "make_golden.py")
make_golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make_golden)

RTOL = 1e-9
ATOL = 1e-12


def differences(a, b, where: str = "") -> list[str]:
    """Every place where ``a`` (golden) and ``b`` (new) differ, as readable lines."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{where}/{k}: missing in new" for k in a.keys() - b.keys()]
        out += [f"{where}/{k}: not in golden" for k in b.keys() - a.keys()]
        for k in sorted(a.keys() & b.keys()):
            out += differences(a[k], b[k], f"{where}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} items in golden, {len(b)} in new"]
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True))
                for d in differences(x, y, f"{where}[{i}]")]
    numbers = (int, float)
    if (isinstance(a, numbers) and isinstance(b, numbers)
            and not isinstance(a, bool) and not isinstance(b, bool)):
        if math.isclose(a, b, rel_tol=RTOL, abs_tol=ATOL):
            return []
        return [f"{where}: golden {a!r}, new {b!r}"]
    return [] if a == b else [f"{where}: golden {a!r}, new {b!r}"]


def test_differences_sees_a_small_change():
    gold = {"a": [1.0, {"b": "x"}], "c": 2}
    assert differences(gold, json.loads(json.dumps(gold))) == []
    assert differences(gold, {"a": [1.0 + 1e-6, {"b": "x"}], "c": 2})
    assert differences(gold, {"a": [1.0, {"b": "y"}], "c": 2})
    assert differences(gold, {"a": [1.0], "c": 2})


@pytest.mark.slow
@pytest.mark.parametrize("session", [False, True], ids=["log", "session"])
@pytest.mark.parametrize("sample", make_golden.SAMPLES)
def test_report_equals_the_golden_report(sample, session, tmp_path):
    golden = json.loads((ROOT / "tests" / "data" / "golden"
                         / make_golden.golden_name(sample, session)).read_text())
    new = make_golden.fit_report(ROOT / "sample_logs" / sample, tmp_path, session=session)
    diff = differences(golden, new)
    assert not diff, "\n".join(diff[:20])
