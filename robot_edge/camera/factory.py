"""Build the camera driver a typed ``[camera]`` section names, importing its module lazily.

Only the chosen driver's module is imported, so an edge configured for the simulation never imports the
OpenCV capture code and vice versa (and the console never imports any of it). The sections are
robot_edge/camera/config.py's tagged union (docs/vision.md lists every option of every driver):

- ``driver = "opencv"``: :class:`robot_edge.camera.opencv_camera.OpenCVCamera`, built from the section's keys;
- ``driver = "replay"``: :class:`robot_edge.camera.replay.ReplayCamera`, likewise;
- ``driver = "sim"``: ``robot_edge.sim.camera.SimCamera(section, robot, shared)``, which takes the simulator
  it renders from out of ``shared`` (the edge service's dict of objects shared between its parts).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from common.config import ConfigError, RobotConfig, decode
from robot_edge.camera.base import Camera, CameraError
from robot_edge.camera.config import CameraConfig
from robot_edge.sim.config import SimCameraConfig


def camera_section(table: Mapping[str, Any]) -> CameraConfig:
    """A ``[camera]`` table read as its typed section (``driver`` defaults to "opencv"); CameraError names a bad
    key with the table's own message."""
    if not isinstance(table, Mapping):
        raise CameraError(f"[camera] must be a table, got {type(table).__name__}")
    try:
        return decode(CameraConfig, {"driver": "opencv", **table}, where="camera")  # type: ignore[arg-type]
    except ConfigError as exc:
        raise CameraError(str(exc)) from None


def open_camera(
    section: CameraConfig | Mapping[str, Any],
    robot: RobotConfig,
    shared: dict[str, Any],
    *,
    sim: Any = None,
) -> Camera:
    """Build (but do not connect) the camera ``section`` configures (a typed section, or a table to read).

    ``sim`` is the ``[sim]`` physics a ``"sim"`` camera builds the world with if no simulated robot exists yet.
    Raises :class:`CameraError` for a driver that is not installed, or bad options (the message is kept).
    """
    if isinstance(section, Mapping):
        section = camera_section(section)
    name = str(type(section).__struct_config__.tag)
    module_name, class_name = section.IMPLEMENTATION.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise CameraError(f"camera.driver = {name!r} is not available in this build ({exc})") from exc
    cls = getattr(module, class_name)
    options = {k: v for k, v in section.to_mapping().items() if k != "driver"}
    try:
        if isinstance(section, SimCameraConfig):
            physics = {} if sim is None else sim.to_mapping()
            camera: Camera = cls({**physics, **options, "driver": "sim"}, robot, shared)
        else:
            camera = cls(**options)
    except CameraError:
        raise
    except (TypeError, ValueError) as exc:
        raise CameraError(f"[camera] driver {name!r}: {exc}") from exc
    return camera
