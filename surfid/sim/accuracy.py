"""Accuracy targets for a simulated session identified end to end.

A session simulated with :func:`surfid.sim.simulate_probing`, written in a lab
format, ingested and fitted should give back its scene: every true surface
found once with the right kind, nothing spurious, and each identified
parameter within the targets below. The targets have two parts:

- **consistent**: every error is within :data:`Z_MAX` reported standard errors
  (the report's ``stderr``, already inflated for correlated residuals and
  the sensor-offset uncertainty) — the uncertainty a lab reads is honest;
- **accurate**: the error is small in absolute terms, at the level the
  thesis' cell reaches with its "very big" sensor noise (0.7 N white at
  1 kHz) when the session determines the surface (``docs/simulator.md``,
  "Designing a session"): a plane to 1.5° and 0.5 mm, a cylinder's axis to 2°,
  and radii and axis or centre positions to 2.5 % of the radius (10 mm on the
  600 mm sphere, 3.75 mm on the 150 mm post, 10 mm on the 400 mm drum).

The errors themselves are computed by the caller (the round-trip benchmark
and the tests compute them from the truth, independently of
:mod:`surfid.cell.frames`); this module only holds the numbers and applies them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

PLANE_TILT_MAX = math.radians(1.5)
"""Largest angle [rad] between the fitted and the true plane normal."""

PLANE_OFFSET_MAX = 0.5e-3
"""Largest distance [m] between the fitted and the true plane, at the probed points."""

AXIS_TILT_MAX = math.radians(2.0)
"""Largest angle [rad] between the fitted and the true cylinder axis."""

RELATIVE_MAX = 0.025
"""Largest radius error and axis (cylinder) or centre (sphere) shift, as a
fraction of the true radius."""

Z_MAX = 3.0
"""Largest error in reported standard errors."""

#: which grouped standard error (:meth:`surfid.fit.SurfaceFit.grouped_stderr`)
#: belongs to which error
STDERR_OF = {
    "plane": {"tilt": "normal", "offset": "offset"},
    "cylinder": {"tilt": "axis", "shift": "axis_position", "radius": "radius"},
    "sphere": {"shift": "center", "radius": "radius"},
}


def limits(kind: str, radius: float | None = None) -> dict[str, float]:
    """The absolute limit of each error of a ``kind`` surface [rad or m].

    Parameters
    ----------
    kind : {"plane", "cylinder", "sphere"}
    radius : float, optional
        True radius [m] (cylinder and sphere).

    Examples
    --------
    >>> {k: round(v * 1e3, 2) for k, v in limits("cylinder", 0.4).items()}
    {'tilt': 34.91, 'shift': 10.0, 'radius': 10.0}
    """
    if kind == "plane":
        return {"tilt": PLANE_TILT_MAX, "offset": PLANE_OFFSET_MAX}
    if kind not in ("cylinder", "sphere"):
        raise ValueError(f"kind: expected plane, cylinder or sphere, got {kind!r}")
    if radius is None or not radius > 0:
        raise ValueError(f"radius: expected the true radius [m] of the {kind}, got {radius!r}")
    rel = RELATIVE_MAX * radius
    if kind == "cylinder":
        return {"tilt": AXIS_TILT_MAX, "shift": rel, "radius": rel}
    return {"shift": rel, "radius": rel}


def target_failures(kind: str, errors: Mapping[str, float], stderr: Mapping[str, float],
                    radius: float | None = None) -> list[str]:
    """Which targets an identified surface misses (empty: all met).

    Parameters
    ----------
    kind : {"plane", "cylinder", "sphere"}
        The true kind (the identified one must be the same).
    errors : mapping
        Absolute errors, SI: plane ``tilt`` [rad] and ``offset`` [m];
        cylinder ``tilt``, ``shift`` (axis, perpendicular to it) and
        ``radius``; sphere ``shift`` (centre) and ``radius``.
    stderr : mapping
        The fit's grouped standard errors (:data:`STDERR_OF` names them).
    radius : float, optional
        True radius [m].

    Returns
    -------
    list of str
        One line per missed target.

    Examples
    --------
    >>> target_failures("plane", {"tilt": 0.01, "offset": 1e-4},
    ...                 {"normal": 0.005, "offset": 1e-4})
    []
    >>> target_failures("plane", {"tilt": 0.01, "offset": 1e-3},
    ...                 {"normal": 0.001, "offset": 1e-3})
    ['tilt: 10.0 stderr (limit 3)', 'offset: 1 mm (limit 0.5 mm)']
    """
    out = []
    lim = limits(kind, radius)
    for name, limit in lim.items():
        if name not in errors:
            out.append(f"{name}: missing")
            continue
        err = abs(float(errors[name]))
        se = float(stderr.get(STDERR_OF[kind][name], math.nan))
        if not (se > 0 and math.isfinite(se)):
            out.append(f"{name}: no finite standard error")
        elif err > Z_MAX * se:
            out.append(f"{name}: {err / se:.1f} stderr (limit {Z_MAX:g})")
        if not err <= limit:
            unit, scale = ("°", 180.0 / math.pi) if name == "tilt" else (" mm", 1e3)
            out.append(f"{name}: {err * scale:.3g}{unit} (limit {limit * scale:.3g}{unit})")
    return out


__all__ = ["AXIS_TILT_MAX", "PLANE_OFFSET_MAX", "PLANE_TILT_MAX", "RELATIVE_MAX", "STDERR_OF",
           "Z_MAX", "limits", "target_failures"]
