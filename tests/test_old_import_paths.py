"""Import paths of before the stage-architecture move still work for one release (issue 14)."""

from __future__ import annotations

import importlib
import sys

import pytest


@pytest.mark.parametrize(("old", "new", "name"), [
    ("surfid.session", "surfid.io.records", "ProbeLog"),
    ("surfid.geometry", "surfid.fit.primitives", "Cylinder"),
    ("surfid.workcell", "surfid.cell.frames", "object_frame"),
])
def test_moved_module_warns_and_re_exports(old, new, name):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=new.replace(".", r"\.")):
        mod = importlib.import_module(old)
    assert getattr(mod, name) is getattr(importlib.import_module(new), name)


def test_wrench_package_keeps_the_old_module_api():
    import surfid.wrench as w
    from surfid.wrench import gravity

    for name in ("compensate_gravity", "gravity_wrench", "wrench_from_raw", "tip_compression"):
        assert getattr(w, name) is getattr(gravity, name)
