"""surfid: identify surfaces from force-controlled robot probing logs.

Turns logs of force-controlled probing sessions (a robot pressing a tool
against an object and sliding along it) into identified surfaces, meshes and
work-cell calibration. Import from the subpackages, e.g.
``from surfid.robot import load_robot, forward_kinematics``.

This module imports nothing heavy: the command line imports it at start-up.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("surfid")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
