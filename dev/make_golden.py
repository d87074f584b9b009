"""Store the report.json of every sample log (and of its ingested session) as a golden file.

The golden reports guard refactorings (issue 14): ``tests/test_golden_reports.py``
fits the same inputs and compares every value with these files (1e-9 relative).
They were made before the stage-architecture move; rerun this script only when a
change of results is intended, and say so in the commit message.

    .venv/bin/python dev/make_golden.py        # rewrites tests/data/golden/*.json
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden"
SAMPLES = ("thesis_cylinder.txt", "thesis_plane.mat", "sphere.txt", "multi.txt",
           "plane_touch.plog")
# values that depend on when, where or how fast the fit ran, not on what it found
VOLATILE = ("created_utc", "surfid_version", "timing_s")


def stable(report: dict, workdir: Path) -> dict:
    """The report without the keys that change from run to run, paths made neutral."""
    text = json.dumps(report).replace(str(workdir), "<work>").replace(str(ROOT), "<repo>")
    out = {k: v for k, v in json.loads(text).items() if k not in VOLATILE}
    inp = dict(out["input"])
    for key in ("path", "source"):
        if isinstance(inp.get(key), str):
            inp[key] = Path(inp[key]).name
    out["input"] = inp
    return out


def fit_report(path: Path, workdir: Path, *, session: bool) -> dict:
    """report.json of ``surfid fit`` on a sample log (or on its ingested session)."""
    from click.testing import CliRunner

    from surfid.cli import main

    runner = CliRunner()
    # inputs named relative to the repository, as a user in it would: the session
    # file records the source path as given, so it must not depend on the checkout
    with contextlib.chdir(ROOT):
        return _fit_report(runner, main, path.relative_to(ROOT), workdir, session=session)


def _fit_report(runner, main, path: Path, workdir: Path, *, session: bool) -> dict:
    target = path
    if session:
        target = workdir / (path.stem + ".mcap")
        res = runner.invoke(main, ["ingest", str(path), "-o", str(target), "-q"])
        if res.exit_code != 0:
            raise RuntimeError(f"ingest {path.name}: {res.output}")
    out = workdir / ("out_" + path.name + ("_session" if session else ""))
    res = runner.invoke(main, ["fit", str(target), "-o", str(out), "--no-progress"])
    if res.exit_code != 0:
        raise RuntimeError(f"fit {target.name}: {res.output}")
    return stable(json.loads((out / "report.json").read_text()), workdir)


def golden_name(sample: str, session: bool) -> str:
    return sample + (".session" if session else "") + ".report.json"


def main() -> int:
    GOLDEN.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for sample in SAMPLES:
            for session in (False, True):
                rep = fit_report(ROOT / "sample_logs" / sample, Path(tmp), session=session)
                dest = GOLDEN / golden_name(sample, session)
                dest.write_text(json.dumps(rep, indent=1, sort_keys=True) + "\n")
                print(f"wrote {dest.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
