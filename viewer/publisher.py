"""The Foxglove channels of one robot and what feeds them: decoded samples in, well-known messages out.

:class:`RobotPublisher` owns the channels (in a ``foxglove.Context`` it is given) and turns each sample of the
robot's streams into messages on them. The live bridge (viewer/bridge.py) feeds it from Zenoh and serves the
context on a WebSocket; viewer/export.py (``export_messages``) feeds it from a recording and writes the
context to an MCAP file, so both show the same scene.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.config import RobotConfig
from common.mapcodec import MapCodecError, decode_codes, depth_image_mm
from common.protocol import ProtocolError, RobotState, decode_intent, decode_state
from common.sim_pose import SIM_POSE_SCHEMA, SimPose, SimPoseError, decode_sim_pose
from viewer import scene

SIM_POSE_FRESH = 1.0
"""s. A true pose older than this no longer places the robot: the commanded orientation's estimate does."""
PATH_POINTS = 600
"""True poses kept for the path (30 s at the simulation's 20 Hz)."""

BRIDGE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tetra.Bridge",
    "type": "object",
    "properties": {
        "robot_alive": {"type": "integer"},
        "states": {"type": "integer"},
        "maps": {"type": "integer"},
        "poses": {"type": "integer"},
        "intents": {"type": "integer"},
        "images": {"type": "integer"},
        "errors": {"type": "integer"},
        "config": {"type": "string", "enum": ["robot", "default"]},
    },
    "required": ["robot_alive", "states", "maps", "poses", "intents", "images", "errors", "config"],
    "additionalProperties": False,
}
DEPTH_INFO_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tetra.DepthInfo",
    "type": "object",
    "properties": {
        "sequence": {"type": "integer"},
        "nearest_m": {"type": ["number", "null"]},
        "valid_fraction": {"type": "number"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "downsample": {"type": "integer"},
        "bytes": {"type": "integer", "description": "compact map on the wire"},
        "age": {"type": "number", "description": "s from Zenoh receive to this message"},
    },
    "required": ["sequence", "nearest_m", "valid_fraction", "width", "height", "downsample", "bytes", "age"],
    "additionalProperties": False,
}


@dataclass
class BridgeStats:
    """Counters since start (read with :meth:`RobotPublisher.stats`): samples received per stream."""

    states: int = 0
    maps: int = 0
    poses: int = 0
    intents: int = 0
    images: int = 0
    errors: int = 0
    robot_alive: bool = False
    config_from_robot: bool = False
    last_error: str = ""


@dataclass(frozen=True)
class Sample:
    """One sample of a stream: its bytes, Zenoh encoding, and when it arrived (monotonic and wall clock, ns)."""

    payload: bytes
    encoding: str
    mono_ns: int
    wall_ns: int


class RobotPublisher:
    """Turns one robot's samples into messages on Foxglove channels in ``context``.

    ``live``: the samples arrive now (the plots' ``age`` fields measure receive -> publish); False for a
    recording (ages 0). Not thread-safe except :meth:`stats` and :meth:`error`: one thread feeds it.
    """

    def __init__(
        self,
        robot_id: str,
        context: Any,
        *,
        config: RobotConfig | None = None,
        camera_tilt_deg: float = scene.CAMERA_TILT_DEG,
        camera_mount_height: float = scene.CAMERA_MOUNT_HEIGHT,
        live: bool = True,
    ) -> None:
        self.robot_id = robot_id
        self.context = context
        self.config = config or RobotConfig()
        self.live = live
        self._camera_tilt, self._camera_height = float(camera_tilt_deg), float(camera_mount_height)
        self._lock = threading.Lock()
        self._stats = BridgeStats()
        self._pose: SimPose | None = None
        self._pose_mono = 0
        self._path: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=PATH_POINTS)
        self._shape_key: tuple[Any, ...] | None = None
        self._shape: scene.RobotShape | None = None
        self._map_baseline = scene.CAMERA_BASELINE
        self._make_channels()

    def stats(self) -> BridgeStats:
        """A copy of the counters (any thread)."""
        with self._lock:
            return dataclasses.replace(self._stats)

    def set_config(self, config: RobotConfig, *, from_robot: bool = True) -> None:
        """Use the robot's own configuration for the kinematics from now on."""
        self.config, self._shape_key = config, None
        with self._lock:
            self._stats.config_from_robot = from_robot

    def robot_alive(self, alive: bool, ns: int) -> None:
        """The robot's token came or went; when it goes, delete the 3D entities (an old shape must not look live)."""
        from viewer.foxglove_messages import clear_scene

        with self._lock:
            self._stats.robot_alive = alive
        if not alive:
            self.scene_channel.log(clear_scene(ns), log_time=ns)
            self.nearest_channel.log(clear_scene(ns), log_time=ns)
            self._pose, self._shape_key = None, None

    def _age(self, item: Sample) -> float:
        return (time.monotonic_ns() - item.mono_ns) / 1e9 if self.live else 0.0

    def _make_channels(self) -> None:
        import foxglove
        from foxglove.channels import (
            CameraCalibrationChannel,
            CompressedImageChannel,
            FrameTransformsChannel,
            RawImageChannel,
            SceneUpdateChannel,
        )

        from viewer.foxglove_messages import STATE_SCHEMA, STICK_SCHEMA

        ctx = self.context
        self.scene_channel = SceneUpdateChannel("/tetra/scene", context=ctx)
        self.tf_channel = FrameTransformsChannel("/tf", context=ctx)
        self.depth_channel = RawImageChannel("/tetra/depth", context=ctx)
        self.calibration_channel = CameraCalibrationChannel("/tetra/depth/calibration", context=ctx)
        self.nearest_channel = SceneUpdateChannel("/tetra/nearest", context=ctx)
        self.path_channel = SceneUpdateChannel("/tetra/path", context=ctx)
        self.image_channel = CompressedImageChannel("/tetra/image", context=ctx)
        self.state_channel = foxglove.Channel("/tetra/state", schema=STATE_SCHEMA, context=ctx)
        self.stick_channel = foxglove.Channel("/tetra/stick", schema=STICK_SCHEMA, context=ctx)
        self.pose_channel = foxglove.Channel("/tetra/sim_pose", schema=SIM_POSE_SCHEMA, context=ctx)
        self.depth_info_channel = foxglove.Channel("/tetra/depth/info", schema=DEPTH_INFO_SCHEMA, context=ctx)
        self.bridge_channel = foxglove.Channel("/tetra/bridge", schema=BRIDGE_SCHEMA, context=ctx)

    # --- worker ---------------------------------------------------------------------------------------

    def error(self, text: str) -> None:
        with self._lock:
            self._stats.errors += 1
            self._stats.last_error = text[:300]

    def pose(self, item: Sample) -> None:
        from viewer.foxglove_messages import path_scene, world_transform

        try:
            pose = decode_sim_pose(item.payload)
        except SimPoseError as exc:
            self.error(str(exc))
            return
        with self._lock:
            self._stats.poses += 1
        self._pose, self._pose_mono = pose, item.mono_ns
        self._path.append(tuple(float(v) for v in pose.position))  # type: ignore[arg-type]
        ns = item.wall_ns
        self.tf_channel.log(world_transform(ns, pose.rotation, pose.position), log_time=ns)
        if self.pose_channel.has_sinks():
            self.pose_channel.log(pose.to_dict(), log_time=ns)
        if self.path_channel.has_sinks():
            self.path_channel.log(path_scene(np.array(self._path), ns), log_time=ns)

    def _rotation(self, state: RobotState, mono_ns: int) -> tuple[np.ndarray, bool]:
        """R_world_robot: the true pose when fresh, else the commanded orientation's (heading zero)."""
        pose = self._pose
        if pose is not None and (mono_ns - self._pose_mono) <= SIM_POSE_FRESH * 1e9:
            return pose.rotation, True
        return scene.orientation_rotation(state.gait.orientation), False

    def state(self, item: Sample) -> None:
        from viewer.foxglove_messages import body_transforms, robot_scene, state_plot, world_transform

        if not any(c.has_sinks() for c in (self.scene_channel, self.tf_channel, self.state_channel)):
            with self._lock:
                self._stats.states += 1
            return
        try:
            state = decode_state(item.payload)
        except ProtocolError as exc:
            self.error(f"state: {exc}")
            return
        if state.robot_id != self.robot_id:
            self.error(f"state from robot {state.robot_id!r} on {self.robot_id!r}'s key")
            return
        with self._lock:
            self._stats.states += 1
        ns = item.wall_ns
        rotation, true_pose = self._rotation(state, item.mono_ns)
        wants_scene = self.scene_channel.has_sinks() or self.tf_channel.has_sinks()
        shape = self._shape_for(state, rotation) if wants_scene or self.state_channel.has_sinks() else None
        if shape is not None and wants_scene:
            self.scene_channel.log(
                robot_scene(shape, ns, limb_diameter=self.config.module.diameter, roles=state.gait.roles), log_time=ns
            )
            mount = scene.camera_mount(self._camera_tilt, self._camera_height, self._map_baseline)
            self.tf_channel.log(body_transforms(ns, shape.limb1_tip, mount), log_time=ns)
            if not true_pose:  # stand the estimate on the ground plane z = 0 of the world
                self.tf_channel.log(world_transform(ns, rotation, (0.0, 0.0, -shape.ground_z)), log_time=ns)
        if self.state_channel.has_sinks():
            age = self._age(item)
            self.state_channel.log(state_plot(state, shape, age), log_time=ns)

    def _shape_for(self, state: RobotState, rotation: np.ndarray) -> scene.RobotShape | None:
        key = (state.pressures, rotation.tobytes(), id(self.config))
        if key != self._shape_key:  # a robot at rest sends the same pressures 20 times a second
            try:
                self._shape = scene.robot_shape(self.config, state.pressures, rotation)
            except ValueError as exc:
                self.error(f"shape: {exc}")
                return None
            self._shape_key = key
        return self._shape

    def map(self, item: Sample) -> None:
        from viewer.foxglove_messages import camera_calibration, depth_image, nearest_scene

        channels = (self.depth_channel, self.calibration_channel, self.nearest_channel, self.depth_info_channel)
        if not any(c.has_sinks() for c in channels):  # nobody looks: not even the decompression
            with self._lock:
                self._stats.maps += 1
            return
        try:
            header, codes = decode_codes(item.payload)
        except MapCodecError as exc:
            self.error(f"map: {exc}")
            return
        with self._lock:
            self._stats.maps += 1
        ns = item.wall_ns
        self._map_baseline = header.baseline_m if header.baseline_m > 0.0 else scene.CAMERA_BASELINE
        if self.depth_channel.has_sinks():
            self.depth_channel.log(depth_image(header, depth_image_mm(header, codes), ns), log_time=ns)
        if self.calibration_channel.has_sinks():
            self.calibration_channel.log(camera_calibration(header, ns), log_time=ns)
        if self.nearest_channel.has_sinks():
            self.nearest_channel.log(nearest_scene(scene.nearest_in_camera(header), ns), log_time=ns)
        if self.depth_info_channel.has_sinks():
            nearest = header.nearest_m if np.isfinite(header.nearest_m) else None
            self.depth_info_channel.log(
                {
                    "sequence": header.sequence,
                    "nearest_m": nearest,
                    "valid_fraction": float(header.valid_fraction),
                    "width": header.width,
                    "height": header.height,
                    "downsample": header.downsample,
                    "bytes": len(item.payload),
                    "age": self._age(item),
                },
                log_time=ns,
            )

    def image(self, item: Sample) -> None:
        """A camera-image message (common/imagemsg.py): its picture goes out as it came, as a CompressedImage in
        the format its header names; a malformed message is counted as an error."""
        from common.imagemsg import ImageMessageError, unpack_image
        from viewer.foxglove_messages import compressed_image

        with self._lock:
            self._stats.images += 1
        if not self.image_channel.has_sinks():
            return
        try:
            header, picture = unpack_image(item.payload)
        except ImageMessageError as exc:
            self.error(f"image: {exc}")
            return
        self.image_channel.log(compressed_image(picture, header.codec_name, item.wall_ns), log_time=item.wall_ns)

    def intent(self, item: Sample) -> None:
        try:
            intent = decode_intent(item.payload)
        except ProtocolError as exc:
            self.error(f"intent: {exc}")
            return
        with self._lock:
            self._stats.intents += 1
        if self.stick_channel.has_sinks():
            self.stick_channel.log(
                {
                    "console": intent.console_id,
                    "seq": intent.seq,
                    "sigma_x": float(intent.sigma_x),
                    "sigma_y": float(intent.sigma_y),
                    "estop": int(intent.estop),
                    "orientation": intent.orientation,
                },
                log_time=item.wall_ns,
            )

    def bridge_status(self) -> None:
        s = self.stats()
        if self.bridge_channel.has_sinks():
            self.bridge_channel.log(
                {
                    "robot_alive": int(s.robot_alive),
                    "states": s.states,
                    "maps": s.maps,
                    "poses": s.poses,
                    "intents": s.intents,
                    "images": s.images,
                    "errors": s.errors,
                    "config": "robot" if s.config_from_robot else "default",
                },
                log_time=time.time_ns(),
            )
