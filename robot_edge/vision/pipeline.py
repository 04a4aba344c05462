"""The vision worker: camera frames in, compressed disparity maps out, on its own thread (Sec. V-C, V-D).

Per frame: grab (``camera.read``) -> split (grey, left/right halves) -> rectify (precomputed maps) -> match
(StereoBM / StereoSGBM) -> floor (the floor from the camera's pose at the frame's capture time,
confirmed in the image; the objects standing above it and a ledge ahead: robot_edge/vision/floor.py) -> depth
(without a floor model: the nearest surface in the forward window, Z = f B / d) -> encode
(common/mapcodec.py) -> publish (the caller's callable; the edge service puts the bytes on Zenoh with
congestion control DROP, so a slow link drops maps instead of queueing old ones).

The worker runs outside the control loop's thread and never raises into its caller: every failure (camera
gone, corrupt or wrongly sized frame, bad calibration file, a publish that throws) is counted, kept as
``last_error`` in :meth:`VisionWorker.status`, and the worker carries on.

Degraded modes (docs/vision.md):

- No calibration file, or one that cannot be read: the paper's nominal camera (60 mm baseline, 2 mm lens,
  ideal pinhole, no rectification), with a warning in the status. Depth is then approximate.
- Frames whose eye size differs from the calibration's: the calibration is rescaled when the aspect ratio
  matches (a 640x480 calibration serves 320x240 eyes); otherwise the nominal camera for that size, with a
  warning.
- Corrupt frames (not a uint8 image, odd width, too small to match): dropped and counted (``bad_frames``).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from common.config import RobotConfig
from common.mapcodec import (
    FLAG_CALIBRATED,
    FLAG_FLOOR,
    FLAG_FLOOR_SEEN,
    FLAG_LEDGE,
    MapCodecError,
    Nearest,
    encode_map,
)
from kit.process import BackgroundLoop
from robot_edge.assist import HazardHolder
from robot_edge.camera.base import Camera, Frame, split_stereo
from robot_edge.vision.calibration import CalibrationError, StereoCalibration
from robot_edge.vision.config import VisionConfig
from robot_edge.vision.depth import ForwardWindow, nearest_obstacle
from robot_edge.vision.floor import (
    CameraMount,
    FloorPose,
    FloorResult,
    FloorSettings,
    LimbShape,
    ShapeHolder,
    camera_pose,
)
from robot_edge.vision.floor import analyse as analyse_floor
from robot_edge.vision.image_feed import ImageFeed
from robot_edge.vision.stereo import DisparityMatcher, Rectifier, to_grey

log = logging.getLogger(__name__)

STAGES = ("grab", "split", "rectify", "match", "floor", "depth", "encode", "publish")
"""Names of the timed stages, in order, as they appear in ``status()["stage_ms"]``."""

_HISTORY = 240
"""Frames of history behind the medians in the status (4 s at 60 fps)."""


_LOG_EVERY = 10.0
"""s. A repeated pipeline error is logged at most this often (it is always counted)."""

_MAX_SIZES = 4
"""Eye sizes whose rectification maps are kept at once."""


class FrameRejected(ValueError):
    """A frame the pipeline cannot use (corrupt, wrong type, too small). Counted, never fatal."""


class VisionWorker(BackgroundLoop):
    """Runs the stereo pipeline on ``camera`` in a thread and hands every encoded map to ``publish``.

    ``vision_section`` is the ``[vision]`` table (see :class:`robot_edge.vision.config.VisionConfig`); a bad
    table raises :class:`common.config.ConfigError` here, at construction, so a configuration mistake stops the
    edge at start-up with a clear message. From then on nothing the worker does raises into the caller.
    ``base_dir`` resolves a relative ``vision.calibration`` path (the directory of the robot's TOML file).
    ``robot`` is the robot's geometry (default: the paper's) and ``shapes`` the holder the control loop
    publishes its commanded limb shapes into (:class:`robot_edge.vision.floor.ShapeHolder`); without it the
    camera's pose is that of the robot standing at rest.
    """

    def __init__(
        self,
        camera: Camera,
        vision_section: Mapping[str, Any] | None,
        publish: Callable[[bytes], None],
        *,
        base_dir: str | Path | None = None,
        robot: RobotConfig | None = None,
        shapes: ShapeHolder | None = None,
        image_feed: ImageFeed | None = None,
        hazards: HazardHolder | None = None,
    ) -> None:
        self.config = VisionConfig.from_mapping(vision_section)
        self.hazards = hazards
        """Where each map's obstacles and ledge go for the control loop's guards (robot_edge/assist.py), or None."""
        self.image_feed = image_feed
        """The camera feed (robot_edge/vision/image_feed.py): offered every frame after its map is published."""
        c = self.config
        self.robot = robot if robot is not None else RobotConfig()
        self.shapes = shapes
        self._mount = CameraMount(math.radians(c.camera_tilt_deg), c.camera_mount_height_m, c.nominal_baseline_m)
        self._floor_settings = FloorSettings(
            min_height_m=c.obstacle_min_height_m, min_range_m=c.obstacle_min_range_m,
            max_range_m=c.obstacle_max_range_m,
            min_pixels=c.obstacle_min_pixels, corridor_half_width_m=c.corridor_half_width_m,
            ledge_drop_m=c.ledge_drop_m, ledge_lookahead_m=c.ledge_lookahead_m,
            max_correction_deg=c.floor_max_correction_deg, fit=c.floor_fit, max_obstacles=c.obstacles_published,
        )  # fmt: skip
        self._rest_shape = LimbShape(0.0, (0.0,) * 4, (0.0,) * 4)
        self._pose_cache: tuple[LimbShape | None, FloorPose | None] = (None, None)
        self._floor: FloorResult | None = None
        self.camera = camera
        self._publish = publish
        self._base_dir = Path(base_dir) if base_dir is not None else None
        self._matcher = DisparityMatcher(self.config)
        self._window = ForwardWindow(*c.window)
        self._lock = threading.Lock()
        BackgroundLoop.__init__(self, "vision-worker")
        # calibration: what the file says (or None), and the rectifier per eye size actually seen
        self._file_calibration: StereoCalibration | None = None
        self._calibration_source = "nominal"
        self._warnings: list[str] = []
        self._rectifiers: dict[tuple[int, int], tuple[Rectifier, str, bool]] = {}
        # statistics (guarded by _lock)
        self._stage_ms: dict[str, collections.deque[float]] = {s: collections.deque(maxlen=_HISTORY) for s in STAGES}
        self._total_ms: collections.deque[float] = collections.deque(maxlen=_HISTORY)
        self._cpu_ms: collections.deque[float] = collections.deque(maxlen=_HISTORY)
        self._latency_ms: collections.deque[float] = collections.deque(maxlen=_HISTORY)
        self._done_times: collections.deque[float] = collections.deque(maxlen=_HISTORY)
        self._bytes: collections.deque[int] = collections.deque(maxlen=_HISTORY)
        self._frames = 0
        self._published = 0
        self._bad_frames = 0
        self._errors = 0
        self._publish_errors = 0
        self._camera_errors = 0
        self._stalls = 0
        self._last_error: str | None = None
        self._nearest: Nearest | None = None
        self._nearest_seq: int | None = None
        self._valid_fraction: float | None = None
        self._last_sequence: int | None = None
        self._sequence_gaps = 0
        self._logged_text = ""
        self._logged_at = -math.inf
        self._load_calibration()

    # -- lifecycle -------------------------------------------------------------------------------------

    JOIN_TIMEOUT = 2.0
    """s. :meth:`stop` waits this long at most: the thread ends after one frame plus one camera read timeout.
    (``stop`` does not close the camera: its owner does.)"""

    def start(self) -> None:
        """Start the worker thread (idempotent). Sets OpenCV's thread count (``vision.num_threads``)."""
        if self.running:
            return
        try:
            import cv2

            cv2.setNumThreads(self.config.num_threads)
        except Exception as exc:  # never fatal: OpenCV then uses its default
            self._error(f"cv2.setNumThreads({self.config.num_threads}) failed: {exc}")
        BackgroundLoop.start(self)

    # -- status ------------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """A snapshot of the worker's health: fps, per-stage median times (ms), last error, calibration
        source and warnings, nearest obstacle, counters, and the camera's own status. Never raises."""
        with self._lock:
            stage_ms = {s: _median(v) for s, v in self._stage_ms.items()}
            done = list(self._done_times)
            fps = (len(done) - 1) / (done[-1] - done[0]) if len(done) >= 2 and done[-1] > done[0] else 0.0
            nearest = None
            if self._nearest is not None:
                nearest = {"distance_m": self._nearest.distance_m, "x": self._nearest.x, "y": self._nearest.y,
                           "sequence": self._nearest_seq}  # fmt: skip
            result: dict[str, Any] = {
                "running": self.running,
                "fps": fps,
                "stage_ms": stage_ms,
                "pipeline_ms": _median(self._total_ms),
                "pipeline_p95_ms": _percentile(self._total_ms, 95),
                "pipeline_cpu_ms": _median(self._cpu_ms),
                "latency_ms": _median(self._latency_ms),
                "bytes_per_map": _median(self._bytes),
                "frames": self._frames,
                "published": self._published,
                "bad_frames": self._bad_frames,
                "errors": self._errors,
                "publish_errors": self._publish_errors,
                "camera_errors": self._camera_errors,
                "stalls": self._stalls,
                "sequence_gaps": self._sequence_gaps,
                "last_error": self._last_error,
                "calibration": self._calibration_source,
                "warnings": list(self._warnings),
                "nearest": nearest,
                "obstacles": None if self._floor is None else len(self._floor.obstacles),
                "ledge_m": None if self._floor is None or math.isnan(self._floor.ledge_m) else self._floor.ledge_m,
                "valid_fraction": self._valid_fraction,
                "matcher": self.config.matcher,
            }
        try:
            result["camera"] = self.camera.status()
        except Exception as exc:  # a driver bug must not break the status path
            result["camera"] = {"error": str(exc)}
        return result

    # -- the pipeline ----------------------------------------------------------------------------------

    def process(self, frame: Frame, grab_ms: float = 0.0) -> bytes | None:
        """Run one frame through split ... publish; return the encoded message (also when publishing it failed,
        which is counted), or None if the frame was rejected or a stage failed (counted, see :meth:`status`).
        ``grab_ms`` is how long the caller waited for the frame. Used by the thread; tests and benchmarks call
        it directly. Never raises."""
        t0 = time.perf_counter()
        cpu0 = time.thread_time()
        seconds = {"grab": grab_ms / 1e3}
        try:
            left, right = self._split(frame)
            t1 = time.perf_counter()
            rectifier, flags = self._rectifier_for(left.shape[1], left.shape[0])
            if self._matcher.fuses_rectification:
                # banded StereoBM: each band thread remaps its own rows, so the "rectify" stage is inside "match"
                t2 = time.perf_counter()
                disparity = self._matcher.compute_rectified(rectifier, left, right)
            else:
                left, right = rectifier.rectify(left, right)
                t2 = time.perf_counter()
                disparity = self._matcher.compute(np.ascontiguousarray(left), np.ascontiguousarray(right))
            t3 = time.perf_counter()
            cal = rectifier.calibration
            c = self.config
            floor = self._analyse_floor(disparity, cal, frame.capture_time) if c.floor_removal else None
            t3b = time.perf_counter()
            extra: dict[str, Any] = {}
            if floor is not None:
                flags |= FLAG_FLOOR | (FLAG_FLOOR_SEEN if floor.seen else 0)
                if not math.isnan(floor.ledge_m):
                    flags |= FLAG_LEDGE
                first = floor.obstacles[0] if floor.obstacles else None
                nearest = None if first is None else Nearest(
                    first.distance_m, (first.x0 + first.x1) / 2.0, (first.y0 + first.y1) / 2.0
                )  # fmt: skip
                extra = {"obstacles": floor.obstacles, "ahead_index": floor.ahead_index, "ledge_m": floor.ledge_m,
                         "camera_height_m": floor.pose.height_m}  # fmt: skip
            else:
                nearest = nearest_obstacle(
                    disparity, cal.focal_px, cal.baseline_m, self._window, c.nearest_min_pixels, c.min_disparity
                )
            t4 = time.perf_counter()
            message = encode_map(
                disparity, sequence=frame.sequence, capture_time=frame.capture_time, focal_px=cal.focal_px,
                baseline_m=cal.baseline_m, min_disparity=c.min_disparity, num_disparities=c.num_disparities,
                nearest=nearest, codec=c.codec_id, scale=c.map_scale, downsample=c.downsample, flags=flags,
                level=c.zstd_level, **extra,
            )  # fmt: skip
            t5 = time.perf_counter()
            if self.hazards is not None:  # the guards see the map's hazards before the map goes out
                self.hazards.publish(frame.capture_time, floor if c.floor_removal else None,
                                     bool(flags & FLAG_CALIBRATED))  # fmt: skip
        except (FrameRejected, MapCodecError) as exc:  # MapCodecError: the frame's metadata (sequence, time)
            with self._lock:
                self._bad_frames += 1
                self._last_error = f"frame {getattr(frame, 'sequence', '?')} rejected: {exc}"
            return None
        except Exception as exc:
            text = f"pipeline: {type(exc).__name__}: {exc}"
            if self._should_log(text):  # at 60 fps a persistent failure must not flood the log
                log.exception("vision pipeline failed on a frame (repeats are logged every %.0f s)", _LOG_EVERY)
            self._error(text)
            return None
        try:
            self._publish(message)
            published = True
        except Exception as exc:
            published = False
            with self._lock:
                self._publish_errors += 1
                self._last_error = f"publish: {type(exc).__name__}: {exc}"
        t6 = time.perf_counter()
        seconds.update(split=t1 - t0, rectify=t2 - t1, match=t3 - t2, floor=t3b - t3, depth=t4 - t3b, encode=t5 - t4,
                       publish=t6 - t5)  # fmt: skip
        cpu_ms = (time.thread_time() - cpu0) * 1e3
        valid_fraction = float(np.count_nonzero(disparity >= 16 * c.min_disparity)) / disparity.size
        now = time.monotonic()
        with self._lock:
            for stage, value in seconds.items():
                self._stage_ms[stage].append(value * 1e3)
            self._total_ms.append((t6 - t0) * 1e3)
            self._cpu_ms.append(cpu_ms)
            self._latency_ms.append((now - frame.capture_time) * 1e3)
            self._done_times.append(now)
            self._bytes.append(len(message))
            self._frames += 1
            self._published += int(published)
            self._nearest = nearest
            self._nearest_seq = frame.sequence
            self._floor = floor
            self._valid_fraction = valid_fraction
            if self._last_sequence is not None and frame.sequence > self._last_sequence + 1:
                self._sequence_gaps += frame.sequence - self._last_sequence - 1
            self._last_sequence = frame.sequence
        if self.image_feed is not None:  # after the map's publish and timing: the map never waits for an image
            self.image_feed.offer(frame, rectifier)
        return message

    def _run(self) -> None:
        try:
            self._loop()
        finally:
            self._matcher.close()  # its band threads end with the worker (a restart starts them again)

    def _loop(self) -> None:
        backoff = 0.0
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                frame = self.camera.read(self.config.read_timeout)
            except Exception as exc:  # a driver bug or a closed camera: count it, back off, keep going
                with self._lock:
                    self._camera_errors += 1
                    self._last_error = f"camera.read: {type(exc).__name__}: {exc}"
                backoff = min(1.0, backoff * 2 or 0.05)
                self._stop.wait(backoff)
                continue
            backoff = 0.0
            if frame is None:
                with self._lock:
                    self._stalls += 1
                continue
            self.process(frame, grab_ms=(time.perf_counter() - t0) * 1e3)

    # -- helpers ---------------------------------------------------------------------------------------

    def _split(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(frame, Frame):
            raise FrameRejected(f"expected a Frame, got {type(frame).__name__}")
        image = frame.image
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            kind = f"dtype {image.dtype}" if isinstance(image, np.ndarray) else type(image).__name__
            raise FrameRejected(f"image must be a uint8 array, got {kind}")
        try:
            grey = to_grey(image) if image.ndim == 3 and image.shape[2] in (1, 3) else image
            left, right = split_stereo(grey)
        except ValueError as exc:
            raise FrameRejected(str(exc)) from None
        if left.ndim != 2:
            raise FrameRejected(f"image of shape {image.shape} is not grey or BGR")
        c = self.config
        need = c.num_disparities + max(c.block_size, c.sgbm_block_size)
        if left.shape[1] <= need or left.shape[0] < max(c.block_size, c.sgbm_block_size):
            raise FrameRejected(
                f"eye image {left.shape[1]}x{left.shape[0]} is too small for {c.num_disparities} disparities "
                f"and block size {c.block_size}"
            )
        return left, right

    def _load_calibration(self) -> None:
        path_text = self.config.calibration
        if not path_text:
            own = self._camera_calibration()
            if own is not None:  # the simulated camera knows its exact calibration
                self._file_calibration = own
                self._calibration_source = f"camera:{getattr(self.camera, 'driver', '?')}"
                return
            self._warn("no calibration file (vision.calibration is not set): using the paper's nominal camera "
                       "(60 mm baseline, 2 mm lens, no rectification); depth is approximate")  # fmt: skip
            return
        path = Path(path_text).expanduser()
        if not path.is_absolute() and self._base_dir is not None:
            path = self._base_dir / path
        try:
            self._file_calibration = StereoCalibration.load(path)
        except CalibrationError as exc:
            self._warn(f"calibration not loaded ({exc}): using the paper's nominal camera; depth is approximate")
            self._error(str(exc))
            return
        except Exception as exc:  # OpenCV can throw on a malformed file in ways load() does not foresee
            self._warn(f"calibration not loaded ({type(exc).__name__}: {exc}): using the nominal camera")
            self._error(str(exc))
            return
        self._calibration_source = f"file:{path}"

    def _camera_calibration(self) -> StereoCalibration | None:
        """The camera driver's own calibration (:meth:`Camera.calibration`), or None; never raises."""
        try:
            calibration = self.camera.calibration()
        except Exception as exc:  # a driver bug must not stop the vision: fall back to the nominal camera
            self._error(f"camera calibration: {type(exc).__name__}: {exc}")
            return None
        return calibration if isinstance(calibration, StereoCalibration) else None

    def _rectifier_for(self, width: int, height: int) -> tuple[Rectifier, int]:
        """The rectifier for eyes of this size (built once per size) and the header flags that go with it."""
        key = (width, height)
        entry = self._rectifiers.get(key)
        if entry is None:
            entry = self._build_rectifier(width, height)
            if len(self._rectifiers) >= _MAX_SIZES:  # a camera that changes size every frame must not grow this
                self._rectifiers.pop(next(iter(self._rectifiers)))
            self._rectifiers[key] = entry
            with self._lock:
                self._calibration_source = entry[1]
        rectifier, _source, calibrated = entry
        flags = FLAG_CALIBRATED if calibrated else 0
        return rectifier, flags

    def _build_rectifier(self, width: int, height: int) -> tuple[Rectifier, str, bool]:
        c = self.config
        cal = self._file_calibration
        if cal is not None:
            try:
                scaled = cal.scaled(width, height)
                source = self._calibration_source if scaled is cal else f"{self._calibration_source} (scaled)"
                if scaled is not cal:
                    self._warn(f"calibration is for {cal.image_width}x{cal.image_height} eyes, frames have "
                               f"{width}x{height}: using it rescaled")  # fmt: skip
                return Rectifier(scaled), source, True
            except CalibrationError as exc:
                self._warn(f"{exc}: using the nominal camera for {width}x{height} eyes; depth is approximate")
        nominal = StereoCalibration.nominal(
            width, height, baseline_m=c.nominal_baseline_m, focal_mm=c.nominal_focal_mm,
            sensor_width_mm=c.nominal_sensor_width_mm,
        )  # fmt: skip
        return Rectifier(nominal), "nominal", False

    def _analyse_floor(self, disparity: np.ndarray, cal: StereoCalibration, capture_time: float) -> FloorResult | None:
        """The floor, obstacles and ledge of this map, from the limb shape commanded at ``capture_time`` (the
        rest shape without a holder or before the first tick); None when the camera's pose is unknown (its limb
        is not the top one), with a warning."""
        shape = self.shapes.at(capture_time) if self.shapes is not None else None
        shape = shape if shape is not None else self._rest_shape
        cached_shape, prior = self._pose_cache
        if shape is not cached_shape:
            prior = camera_pose(self.robot, shape, self._mount)
            self._pose_cache = (shape, prior)
            if prior is None:
                self._warn("the camera's limb is not on top (remapped orientation): obstacles are the nearest "
                           "surfaces in the window, floor included")  # fmt: skip
        if prior is None:
            return None
        return analyse_floor(disparity, cal.focal_px, cal.baseline_m, float(cal.P1[0, 2]), float(cal.P1[1, 2]),
                             prior, self._floor_settings, self.config.min_disparity)  # fmt: skip

    def _should_log(self, text: str) -> bool:
        now = time.monotonic()
        if text != self._logged_text or now - self._logged_at >= _LOG_EVERY:
            self._logged_text, self._logged_at = text, now
            return True
        return False

    def _warn(self, message: str) -> None:
        log.warning("vision: %s", message)
        with self._lock:
            if message not in self._warnings:
                self._warnings.append(message)

    def _error(self, message: str) -> None:
        with self._lock:
            self._errors += 1
            self._last_error = message


def _median(values: collections.deque[float] | collections.deque[int]) -> float | None:
    return float(np.median(np.fromiter(values, float))) if values else None


def _percentile(values: collections.deque[float], q: float) -> float | None:
    return float(np.percentile(np.fromiter(values, float), q)) if values else None


def nearest_as_text(nearest: Nearest | None) -> str:
    """A one-line description of a nearest obstacle, for logs."""
    if nearest is None or math.isnan(nearest.distance_m):
        return "no obstacle in the forward window"
    return f"nearest obstacle {nearest.distance_m:.2f} m at ({nearest.x:.0f}, {nearest.y:.0f}) px"
