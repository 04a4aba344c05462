"""The ``sim`` camera: the stereo pair on Limb1's tip, rendered offscreen from the simulated world.

Two MuJoCo cameras ``baseline`` (60 mm) apart across Limb1's tip look along the robot's +X (built into the
model by :mod:`robot_edge.sim.model`). They are rendered with MuJoCo's offscreen renderer (``MUJOCO_GL=egl``
on a machine without a display) and delivered like the paper's camera: one merged side-by-side BGR frame,
left eye in the left half, 640x240 by default. Being a perfect pinhole pair with parallel axes, its
calibration is exact and written in the vision pipeline's file format
(:meth:`robot_edge.vision.calibration.StereoCalibration.ideal`: focal length in pixels from the render's
vertical field of view, the 60 mm baseline), so the pipeline runs on it unchanged.

Frames are rendered on the camera's own thread (an OpenGL context belongs to the thread that made it) at
``fps`` frames per *simulated* second, each from a snapshot of the simulation's state, so the physics is
never blocked while a frame renders. :class:`StereoRenderer` is the same rendering for a caller's own thread,
with the ground-truth depth of every pixel, for tests.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.config import ConfigError, RobotConfig, section_fields
from robot_edge.camera.base import Camera, CameraError, Frame
from robot_edge.sim.config import SimCameraConfig, SimConfig, split_section
from robot_edge.sim.simulation import Simulation, shared_simulation

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
EYES = ("cam_left", "cam_right")


class StereoRenderer:
    """Renders both eyes of the simulated camera from a simulation snapshot, on the calling thread.

    Owns an OpenGL context (via ``mujoco.Renderer``), so use it only from the thread that created it, and
    :meth:`close` it there.
    """

    def __init__(self, sim: Simulation) -> None:
        import mujoco

        backend = str(getattr(mujoco.GLContext, "__module__", ""))
        if backend.endswith("glfw") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # GLFW without a display aborts the whole process instead of raising: refuse first.
            raise CameraError(
                "MuJoCo was imported with the GLFW backend and there is no display; set MUJOCO_GL=egl "
                "before MuJoCo is first imported (robot_edge.sim does this when it is imported first)"
            )
        self._mj = mujoco
        self.sim = sim
        cfg = sim.camera_config
        self.config = cfg
        self._data = mujoco.MjData(sim.model)
        self._renderer = mujoco.Renderer(sim.model, height=cfg.height, width=cfg.width)
        self._cams = [int(mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_CAMERA, n)) for n in EYES]
        if min(self._cams) < 0:
            raise CameraError("the simulation's model has no stereo cameras")

    def _pose(self, qpos: FloatArray | None) -> None:
        if qpos is None:
            _, qpos = self.sim.snapshot()
        self._data.qpos[:] = qpos
        self._mj.mj_forward(self.sim.model, self._data)

    def render(self, qpos: FloatArray | None = None) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
        """RGB images ``(height, width, 3)`` of the left and right eye at ``qpos`` (default: now)."""
        self._pose(qpos)
        out = []
        for cam in self._cams:
            self._renderer.update_scene(self._data, camera=cam)
            out.append(self._renderer.render().copy())
        return out[0], out[1]

    def render_depth(self, qpos: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Ground-truth depth (m, along each optical axis) of every pixel of the left and right eye."""
        self._pose(qpos)
        self._renderer.enable_depth_rendering()
        try:
            out = []
            for cam in self._cams:
                self._renderer.update_scene(self._data, camera=cam)
                out.append(np.asarray(self._renderer.render(), dtype=np.float64).copy())
        finally:
            self._renderer.disable_depth_rendering()
        return out[0], out[1]

    def ground_truth(self, qpos: FloatArray | None = None) -> dict[str, Any]:
        """What the left eye sees, exactly, for validating the vision (bench/vision_obstacles.py):

        ``geom`` (H, W) int: the geom id each pixel shows (-1: none, the sky); ``depth_m`` (H, W): depth along
        the optical axis; ``ground_m`` (H, W): horizontal distance of each pixel's point from the point below
        the camera (inf where nothing is seen); ``ids``: geom name -> id; ``camera``: the left camera's world
        position; ``heading``: rad, its optical axis projected on the floor; ``nearest_floor_m``: the smallest
        ``ground_m`` of the image (the nearest ground the camera sees)."""
        mj = self._mj
        self._pose(qpos)
        cam = self._cams[0]
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(self._data, camera=cam)
            seg = np.asarray(self._renderer.render()).copy()
        finally:
            self._renderer.disable_segmentation_rendering()
        self._renderer.enable_depth_rendering()
        try:
            self._renderer.update_scene(self._data, camera=cam)
            depth = np.asarray(self._renderer.render(), dtype=np.float64).copy()
        finally:
            self._renderer.disable_depth_rendering()
        geom = np.where(seg[:, :, 1] == int(mj.mjtObj.mjOBJ_GEOM), seg[:, :, 0], -1)
        cfg = self.config
        f = cfg.focal_px
        h, w = depth.shape
        v, u = np.mgrid[0:h, 0:w]
        local = np.stack([(u - (w - 1) / 2.0) / f * depth, -(v - (h - 1) / 2.0) / f * depth, -depth], axis=-1)
        rotation = self._data.cam_xmat[cam].reshape(3, 3)
        offset = local @ rotation.T  # world displacement from the camera
        ground = np.hypot(offset[..., 0], offset[..., 1])
        ground[geom < 0] = np.inf
        forward = -rotation[:, 2]
        ids = {}
        for g in range(self.sim.model.ngeom):
            name = mj.mj_id2name(self.sim.model, mj.mjtObj.mjOBJ_GEOM, g)
            if name:
                ids[name] = g
        return {
            "geom": geom, "depth_m": depth, "ground_m": ground, "ids": ids,
            "camera": self._data.cam_xpos[cam].copy(), "heading": float(np.arctan2(forward[1], forward[0])),
            "nearest_floor_m": float(ground.min()),
        }  # fmt: skip

    def merged_bgr(self, qpos: FloatArray | None = None) -> NDArray[np.uint8]:
        """The merged side-by-side BGR frame the real camera delivers, ``(height, 2 width, 3)``."""
        left, right = self.render(qpos)
        return np.ascontiguousarray(np.concatenate([left, right], axis=1)[:, :, ::-1])

    def close(self) -> None:
        """Free the OpenGL context."""
        self._renderer.close()


def ideal_calibration(config: SimCameraConfig) -> Any:
    """The simulated camera's exact calibration as a :class:`robot_edge.vision.calibration.StereoCalibration`."""
    from robot_edge.vision.calibration import StereoCalibration

    return StereoCalibration.ideal(config.width, config.height, config.focal_px, config.baseline, source="sim")


class SimCamera(Camera):
    """Camera driver ``sim`` (see the module docstring). Built as ``SimCamera(section, robot, shared)``."""

    driver = "sim"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, Any]) -> None:
        super().__init__()
        try:
            self._sim_config, self.config = split_section(section)
        except ConfigError as exc:
            raise CameraError(str(exc)) from exc
        self._sim_keys = any(k in section for k in section_fields(SimConfig))
        self.robot = robot
        self.shared = shared
        self.simulation: Simulation | None = None
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._sequence = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._failed: str | None = None

    # -- Camera ---------------------------------------------------------------------------------------

    def _connect(self) -> None:
        try:
            sim = shared_simulation(self.shared, self.robot, self._sim_config if self._sim_keys else None, self.config)
        except (ValueError, RuntimeError, OSError) as exc:
            raise CameraError(f"sim camera: cannot build the simulated robot: {exc}") from exc
        self.simulation = sim.acquire()
        # The optics are those of the cameras built into the model; the frame rate and file are this driver's.
        own = self.config
        self.config = sim.camera_config.replace(fps=own.fps, calibration_file=own.calibration_file)
        try:
            self._write_calibration()
        except CameraError:
            self.simulation.release()
            self.simulation = None
            raise
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="tetra-sim-camera", daemon=True)
        self._thread.start()
        self._ready.wait(timeout=30.0)
        if self._failed is not None:
            self._close()
            raise CameraError(
                f"sim camera: offscreen rendering is not available ({self._failed}); "
                "set MUJOCO_GL=egl on a machine without a display"
            )

    def _read(self, timeout: float) -> Frame | None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._latest is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0 or self._stop.is_set():
                    return None
                self._cond.wait(remaining)
            frame, self._latest = self._latest, None
            return frame

    def _close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        if self.simulation is not None:
            self.simulation.release()
            self.simulation = None

    def _is_connected(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def status(self) -> dict[str, Any]:
        """The common camera status plus the render rate and size."""
        out = super().status()
        out.update({"fps": self.config.fps, "eye_size": f"{self.config.width}x{self.config.height}"})
        return out

    # -- the rest ---------------------------------------------------------------------------------------

    def calibration(self) -> Any:
        """This camera's exact calibration (:class:`robot_edge.vision.calibration.StereoCalibration`)."""
        return ideal_calibration(self.config)

    def _write_calibration(self) -> None:
        name = self.config.calibration_file
        if not name:
            return
        path = Path(name)
        if not path.is_absolute() and self.shared.get("config_dir") is not None:
            path = Path(str(self.shared["config_dir"])) / path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.calibration().save(path)
        except (OSError, ValueError) as exc:
            raise CameraError(f"sim camera: cannot write the calibration to {path}: {exc}") from exc
        log.info("simulated camera calibration written to %s", path)

    def _run(self) -> None:
        sim = self.simulation
        assert sim is not None
        try:
            renderer = StereoRenderer(sim)
        except Exception as exc:  # no OpenGL: reported by connect()
            self._failed = f"{type(exc).__name__}: {exc}"
            self._ready.set()
            return
        self._ready.set()
        period = 1.0 / self.config.fps
        next_time = sim.time
        try:
            while not self._stop.is_set():
                now = sim.time
                if now < next_time:
                    # Simulated time is paced by the simulation (real time on the edge, stepped in tests).
                    self._stop.wait(min(0.005, (next_time - now) / max(sim.config.realtime_factor, 1e-3)))
                    continue
                _, qpos = sim.snapshot()
                captured = time.monotonic()
                try:
                    image = renderer.merged_bgr(qpos)
                except Exception as exc:
                    self._record_error(f"render failed: {type(exc).__name__}: {exc}")
                    self._stop.wait(0.1)
                    continue
                with self._cond:
                    if self._latest is not None:
                        self._record_drops(1)
                    self._latest = Frame(image, captured, self._sequence, self.drops)
                    self._sequence += 1
                    self._cond.notify_all()
                # Next frame one period after this one; if rendering fell behind, do not try to catch up.
                next_time = max(next_time + period, sim.time)
        finally:
            renderer.close()
