"""``tetra foxglove --robot <id>``: a live view of one robot in Foxglove, through the official SDK.

The bridge is a Zenoh subscriber like any console: it watches ``state``, ``disparity``, ``sim/pose``, the
consoles' intents (only to plot their sticks) and the robot's liveliness token, asks the robot for its
configuration once it appears, and never puts anything on the robot's keys (it holds no console token, so
the edge never counts it as an operator). It serves Foxglove's WebSocket protocol (the SDK's server,
subprotocol ``foxglove.sdk.v1``) on a local port, by default on 127.0.0.1 only.

Threads: Zenoh callbacks only copy the payload into a slot (the newest per stream; intents into a short
queue) and wake the worker; the worker decodes, computes the scene (viewer.scene) and logs the messages
(viewer.foxglove_messages). Nothing is computed for a channel no Foxglove client subscribes to.

Channels (docs/foxglove.md): ``/tetra/scene`` (SceneUpdate: limbs, body, support polygon, CoG),
``/tf`` (FrameTransforms: world -> robot, robot -> limb1_tip -> camera), ``/tetra/depth`` (RawImage 16UC1 mm),
``/tetra/depth/calibration`` (CameraCalibration), ``/tetra/nearest`` (SceneUpdate in the camera frame),
``/tetra/path`` (SceneUpdate, simulation only), ``/tetra/state``, ``/tetra/stick``, ``/tetra/sim_pose``,
``/tetra/depth/info``, ``/tetra/bridge`` (JSON with JSON Schemas, for plots), and ``/tetra/image``
(CompressedImage: the picture of each camera-image message, common/imagemsg.py, as it came).
"""

from __future__ import annotations

import argparse
import collections
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from common import keys
from common.config import ConfigError, RobotConfig
from common.protocol import ProtocolError, decode_config
from kit.zenoh import CONNECT_RETRY, ConsoleZenohSettings, zenoh_config
from viewer import scene
from viewer.publisher import BridgeStats, RobotPublisher, Sample

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
"""Foxglove's usual WebSocket port."""
INTENT_QUEUE = 256
"""Intents buffered between two worker passes (5 s of one console at 50 Hz)."""
CONFIG_RETRY = 2.0
"""s. Wait between two attempts to fetch the robot's configuration."""
JOIN_TIMEOUT = 5.0
"""s. Bound on waiting for the worker to finish on close."""


class FoxgloveBridge:
    """Serve one robot's streams to Foxglove. Use as a context manager (or ``start()`` / ``close()``)."""

    def __init__(
        self,
        robot_id: str,
        zenoh_settings: ConsoleZenohSettings,
        *,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        robot_config: RobotConfig | None = None,
        camera_tilt_deg: float = scene.CAMERA_TILT_DEG,
        camera_mount_height: float = scene.CAMERA_MOUNT_HEIGHT,
        wall_clock: Callable[[], int] = time.time_ns,
    ) -> None:
        self.robot_id = keys.check_robot_id(robot_id)
        self.zenoh_settings = zenoh_settings
        self.host, self._port = host, int(port)
        self._robot_config = robot_config
        self._camera_tilt, self._camera_height = float(camera_tilt_deg), float(camera_mount_height)
        self._wall = wall_clock
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._slots: dict[str, Sample] = {}
        self._intents: collections.deque[Sample] = collections.deque(maxlen=INTENT_QUEUE)
        self._alive: bool | None = None  # robot token, as the callback last saw it
        self._alive_seen: bool | None = None  # as the worker last acted on it
        self.pub: RobotPublisher | None = None
        self._session: Any = None
        self._server: Any = None
        self._worker: threading.Thread | None = None
        self._config_thread: threading.Thread | None = None
        self._zenoh_handles: list[Any] = []

    # --- lifecycle --------------------------------------------------------------------------------

    def __enter__(self) -> FoxgloveBridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        """The WebSocket server's port (the real one when started with port 0)."""
        return int(self._server.port) if self._server is not None else self._port

    def start(self) -> None:
        """Start the WebSocket server, open the Zenoh session and subscribe, start the worker."""
        import foxglove
        import zenoh

        self._ctx = foxglove.Context()
        self._server = foxglove.start_server(
            name=f"tetra {self.robot_id}", host=self.host, port=self._port, context=self._ctx
        )
        self.pub = RobotPublisher(
            self.robot_id,
            self._ctx,
            config=self._robot_config,
            camera_tilt_deg=self._camera_tilt,
            camera_mount_height=self._camera_height,
        )
        try:
            # retrying its endpoints for ever, as a console: the bridge starts without the robot and finds it
            session = zenoh.open(zenoh_config(self.zenoh_settings, extra=CONNECT_RETRY))
            self._session = session
            rid = self.robot_id
            subscriptions: list[tuple[str, str]] = [
                ("state", keys.state(rid)),
                ("map", keys.disparity(rid)),
                ("pose", keys.sim_pose(rid)),
                ("image", keys.image(rid)),
            ]
            for slot, key in subscriptions:
                self._zenoh_handles.append(session.declare_subscriber(key, self._slot_callback(slot)))
            self._zenoh_handles.append(session.declare_subscriber(keys.intent_all(rid), self._on_intent))
            self._zenoh_handles.append(
                session.liveliness().declare_subscriber(keys.robot_liveliness(rid), self._on_robot_token, history=True)
            )
            self._worker = threading.Thread(target=self._run, name=f"foxglove-{rid}", daemon=True)
            self._worker.start()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop the worker, close the Zenoh session and the server. Idempotent."""
        self._stop.set()
        self._wake.set()
        for thread in (self._worker, self._config_thread):
            if thread is not None and thread is not threading.current_thread():
                thread.join(JOIN_TIMEOUT)
        self._worker = self._config_thread = None
        self._zenoh_handles.clear()
        session, self._session = self._session, None
        if session is not None:
            session.close()
        server, self._server = self._server, None
        if server is not None:
            self._port = int(server.port)
            server.stop()

    def stats(self) -> BridgeStats:
        """A copy of the counters."""
        return self.pub.stats() if self.pub is not None else BridgeStats()

    # --- Zenoh callbacks: copy and wake, nothing else ------------------------------------------------

    def _sample(self, sample: Any) -> Sample:
        return Sample(sample.payload.to_bytes(), str(sample.encoding), time.monotonic_ns(), self._wall())

    def _slot_callback(self, slot: str) -> Callable[[Any], None]:
        def callback(sample: Any) -> None:
            try:
                item = self._sample(sample)
                with self._lock:
                    self._slots[slot] = item
                self._wake.set()
            except Exception:  # never raise into Zenoh
                log.exception("foxglove bridge: %s callback", slot)

        return callback

    def _on_intent(self, sample: Any) -> None:
        try:
            item = self._sample(sample)
            with self._lock:
                self._intents.append(item)
            self._wake.set()
        except Exception:
            log.exception("foxglove bridge: intent callback")

    def _on_robot_token(self, sample: Any) -> None:
        import zenoh

        with self._lock:
            self._alive = sample.kind == zenoh.SampleKind.PUT
        self._wake.set()

    def _run(self) -> None:
        last_status = 0.0
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            if self._stop.is_set():
                break
            with self._lock:
                slots, self._slots = self._slots, {}
                intents = list(self._intents)
                self._intents.clear()
                alive = self._alive
            pub = self.pub
            assert pub is not None
            try:
                if alive != self._alive_seen:
                    self._robot_changed(bool(alive))
                if "pose" in slots:
                    pub.pose(slots["pose"])
                if "state" in slots:
                    pub.state(slots["state"])
                if "map" in slots:
                    pub.map(slots["map"])
                if "image" in slots:
                    pub.image(slots["image"])
                for item in intents:
                    pub.intent(item)
                now = time.monotonic()
                if now - last_status >= 1.0:
                    last_status = now
                    pub.bridge_status()
            except Exception as exc:  # keep serving: one bad message must not end the view
                pub.error(f"{type(exc).__name__}: {exc}")
                log.exception("foxglove bridge worker")

    def _robot_changed(self, alive: bool) -> None:
        from foxglove import StatusLevel

        self._alive_seen = alive
        assert self.pub is not None
        self.pub.robot_alive(alive, self._wall())
        server = self._server
        if alive:
            if server is not None:
                server.publish_status(f"robot {self.robot_id} online", StatusLevel.Info, id="robot")
            self._fetch_config_soon()
        elif server is not None:
            server.publish_status(f"robot {self.robot_id} offline", StatusLevel.Warning, id="robot")

    def _fetch_config_soon(self) -> None:
        if self._config_thread is not None and self._config_thread.is_alive():
            return
        self._config_thread = threading.Thread(target=self._fetch_config, name="foxglove-config", daemon=True)
        self._config_thread.start()

    def _fetch_config(self) -> None:
        """Ask the robot's config queryable (in this helper thread: ``get`` waits) until it answers or leaves."""
        while not self._stop.is_set() and self._alive_seen:
            session, pub = self._session, self.pub
            if session is None or pub is None:
                return
            try:
                for reply in session.get(keys.config_query(self.robot_id), timeout=2.0):
                    if reply.ok is None:
                        continue
                    pub.set_config(RobotConfig.from_mapping(decode_config(reply.ok.payload.to_bytes()).robot))
                    return
            except (ProtocolError, ConfigError, TypeError) as exc:
                pub.error(f"robot configuration unusable: {exc}")
            except Exception as exc:  # session closing, timeout: try again
                pub.error(f"asking for the robot configuration: {exc}")
            self._stop.wait(CONFIG_RETRY)


# --- command line ---------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tetra foxglove", description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", required=True, help="robot id (its Zenoh namespace tetra/<id>/)")
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/192.168.1.20:7447 (repeatable)",
    )
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
    parser.add_argument("--mode", choices=("peer", "client"), default="peer", help="Zenoh mode (default peer)")
    parser.add_argument(
        "--zenoh-config",
        default="",
        metavar="FILE.json5",
        help="Zenoh configuration loaded first (deploy/zenoh/: TLS, user/password)",
    )
    parser.add_argument("--scout", action="store_true", help="find the robot by multicast scouting on the LAN")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address the WebSocket server binds to (default 127.0.0.1: this machine only)",
    )
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"WebSocket port (default {DEFAULT_PORT}; 0: any)"
    )
    parser.add_argument(
        "--camera-tilt",
        type=float,
        default=scene.CAMERA_TILT_DEG,
        metavar="DEG",
        help="downward pitch of the camera on Limb1's tip (default %(default)s)",
    )
    parser.add_argument(
        "--camera-height",
        type=float,
        default=scene.CAMERA_MOUNT_HEIGHT,
        metavar="M",
        help="height of the optical centres above Limb1's tip (default %(default)s)",
    )
    return parser


def main(argv: list[str]) -> int:
    """Run the bridge until SIGINT or SIGTERM."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        keys.check_robot_id(args.robot)
        settings = ConsoleZenohSettings(
            mode=args.mode,
            connect=tuple(args.connect),
            listen=tuple(args.listen),
            multicast_scouting=args.scout,
            config_file=args.zenoh_config,
        )
    except ValueError as exc:
        print(f"tetra foxglove: {exc}", file=sys.stderr)
        return 2
    if not 0 <= args.port <= 65535:
        print(f"tetra foxglove: --port {args.port}: expected 0..65535", file=sys.stderr)
        return 2
    try:
        import foxglove  # noqa: F401
    except ModuleNotFoundError:
        print("tetra foxglove: needs the foxglove-sdk package: pip install 'tetra-teleop[foxglove]'", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        bridge = FoxgloveBridge(
            args.robot,
            settings,
            host=args.host,
            port=args.port,
            camera_tilt_deg=args.camera_tilt,
            camera_mount_height=args.camera_height,
        )
        with bridge:
            print(
                f"tetra foxglove: robot {args.robot}: open ws://{args.host}:{bridge.port} in Foxglove "
                "(Open connection -> Foxglove WebSocket); layout deploy/foxglove/tetra.json",
                flush=True,
            )
            while not stop.wait(0.5):
                pass
    except (OSError, RuntimeError) as exc:  # port in use, bad Zenoh configuration
        print(f"tetra foxglove: {exc}", file=sys.stderr)
        return 1
    print("tetra foxglove: stopped", flush=True)
    return 0
