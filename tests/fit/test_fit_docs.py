"""The Python examples of docs/fitting.md run as written."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "fitting.md"
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_doc_example_runs(index):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(BLOCKS[index], f"{DOC.name}[{index}]", "exec"), {})
    # every "# comment" after a print states what it prints
    for line in BLOCKS[index].splitlines():
        if line.startswith("print(") and "#" in line:
            expected = line.split("#", 1)[1].strip().split(",")[0].split(" ")[0]
            assert expected.split("/")[0] in out.getvalue()


def test_there_are_examples():
    assert len(BLOCKS) >= 4
