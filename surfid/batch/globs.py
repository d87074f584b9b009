"""Globs of pipeline files: ``/``-separated, ``**`` spans folders.

A glob without ``/`` matches the file name at any depth. Importable from
:mod:`surfid.batch.pipeline_file`.
"""

from __future__ import annotations

import functools
import re


@functools.lru_cache(maxsize=256)
def glob_regex(pattern: str, ignore_case: bool) -> re.Pattern[str]:
    """Regex of a ``/``-separated glob: ``**`` spans folders, ``*`` and ``?`` do not."""
    if "/" not in pattern and pattern != "**":
        pattern = "**/" + pattern
    parts = pattern.split("/")
    out = []
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if part == "**":
            out.append(".*" if last else "(?:[^/]+/)*")
            continue
        j = 0
        seg = []
        while j < len(part):
            c = part[j]
            if c == "*":
                seg.append("[^/]*")
            elif c == "?":
                seg.append("[^/]")
            elif c == "[" and part.find("]", j + 2) != -1:
                end = part.find("]", j + 2)
                body = part[j + 1 : end]
                if body.startswith("!"):
                    body = "^" + body[1:]
                seg.append("[" + body.replace("\\", "\\\\") + "]")
                j = end
            else:
                seg.append(re.escape(c))
            j += 1
        out.append("".join(seg) + ("" if last else "/"))
    return re.compile("".join(out) + r"\Z", re.IGNORECASE if ignore_case else 0)


def glob_match(pattern: str, relpath: str, ignore_case: bool = True) -> bool:
    return glob_regex(pattern, ignore_case).match(relpath) is not None
