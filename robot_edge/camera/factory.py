"""Pick and build a camera driver from the configuration's ``[camera]`` table, importing it lazily.

Only the chosen driver's module is imported, so an edge configured for the simulation never imports the
OpenCV capture code and vice versa (and the console never imports any of it).

``[camera]`` keys (docs/vision.md lists every option of every driver):

- ``driver = "opencv"``: :class:`robot_edge.camera.opencv_camera.OpenCVCamera` (device, width, height, fps,
  fourcc, grey, reconnect_interval, read_failures_before_reconnect).
- ``driver = "replay"``: :class:`robot_edge.camera.replay.ReplayCamera` (path, realtime, loop, fps, grey).
- ``driver = "sim"``: ``robot_edge.sim.camera.SimCamera(section, robot, shared)``, which takes the simulator
  it renders from out of ``shared`` (the edge service's dict of objects shared between its parts).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from common.config import RobotConfig
from robot_edge.camera.base import Camera, CameraError

#: driver name -> "module:class". Each class has a ``from_section(section, robot, shared)`` constructor,
#: except the simulation's, which is constructed as ``SimCamera(section, robot, shared)``.
DRIVERS: dict[str, str] = {
    "opencv": "robot_edge.camera.opencv_camera:OpenCVCamera",
    "replay": "robot_edge.camera.replay:ReplayCamera",
    "sim": "robot_edge.sim.camera:SimCamera",
}


def open_camera(section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, Any]) -> Camera:
    """Build (but do not connect) the camera ``section["driver"]`` names.

    Raises :class:`CameraError` for an unknown driver, a driver that is not installed, or bad options
    (the driver's own validation message is kept).
    """
    if not isinstance(section, Mapping):
        raise CameraError(f"[camera] must be a table, got {type(section).__name__}")
    name = section.get("driver", "opencv")
    if name not in DRIVERS:
        raise CameraError(f"camera.driver = {name!r}: known drivers are {', '.join(sorted(DRIVERS))}")
    module_name, class_name = DRIVERS[name].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise CameraError(f"camera.driver = {name!r} is not available in this build ({exc})") from exc
    cls = getattr(module, class_name)
    try:
        if name == "sim":
            camera: Camera = cls(section, robot, shared)
        else:
            camera = cls.from_section(section)
    except CameraError:
        raise
    except (TypeError, ValueError) as exc:
        raise CameraError(f"[camera] driver {name!r}: {exc}") from exc
    return camera
