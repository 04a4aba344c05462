"""``tetra edge --config <robot.toml>``: the onboard edge service.

Start-up order (each part goes on an exit stack as it comes up; a failure takes down what is up, in reverse,
with rest pressures written):

1. load and validate the configuration (a bad key exits with status 2 and a message naming it);
2. build and connect the regulator driver, then write rest pressures at once (whatever the regulators
   held before, the robot starts relaxed);
   then the IMU, its reader thread and the closed-loop controllers if ``[imu]`` and ``[steering]`` configure them
   (an IMU that fails to open is not fatal: open-loop gaits, the reason in the state's errors);
3. open Zenoh: intent subscriber, console liveliness, state/disparity publishers, queryables, and the
   robot's liveliness token; then the parts the driver adds (``RegulatorDriver.edge_parts``: with the
   simulated robot the ground-truth pose publisher ``tetra/<id>/sim/pose``, DROP, at ``[sim] pose_rate``);
4. camera and vision worker if configured and available (else the edge runs without, and says so in
   state: ``devices.camera.status``);
5. the state publisher and the control thread.

Each part is built by an :class:`EdgeBuilder` (the seam: a test or another robot overrides one part). Sensed pose
(``state.pose``): from the driver's :class:`robot_edge.pose.PoseSource` (``RegulatorDriver.pose_source``), asked
on the state publisher's thread, never on the control thread (robot_edge/pose.py: the simulated robot's topple
monitor, its settling and the optional automatic remap).

Recording (``--record FILE.mcap``, docs/recording.md): the recorder is opened before the service starts
and handed to the transport, which feeds it every state, map and pose it puts and every intent and
liveliness change it receives, in-process (no second Zenoh subscription); it is closed after the
shutdown, so the file spans the whole run and ends with the robot at rest.

Shutdown (SIGINT, SIGTERM, a fatal error), the reverse of the start: the control thread stops and writes rest
pressures *first*; then the state publisher, the vision worker and camera, the driver's parts (the ground-truth
thread), the Zenoh session (the robot's token goes away), and the driver. If any of that hangs, a guard exits
the process after ``EXIT_GUARD`` seconds. ``--set path=json5`` (repeatable) applies a Zenoh configuration key
last (kit/zenoh.py).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from common.config import ConfigError
from common.protocol import (
    SCHEMA_VERSION,
    ConfigReply,
    DeviceStatus,
    InfoReply,
    PoseStatus,
    encode_config,
    encode_info,
)
from kit.process import BackgroundLoop, logging_to_stderr, stop_on_signals
from kit.zenoh import add_set_argument
from robot_edge.assist import AssistGuard, HazardHolder
from robot_edge.config import EdgeConfig
from robot_edge.control_loop import ControlLoop, Inbox
from robot_edge.imu.base import Imu, ImuError, ImuReader
from robot_edge.imu.factory import open_imu
from robot_edge.pacing import set_process_realtime
from robot_edge.pose import PoseSource
from robot_edge.regulators.base import EdgePart, RegulatorDriver, RegulatorError
from robot_edge.regulators.factory import open_regulator
from robot_edge.safety import RejectCounters, SequenceGate
from robot_edge.sim.config import SimCameraConfig
from robot_edge.steering import Steering
from robot_edge.transport import EdgeTransport, StatePublisher, zenoh_config
from robot_edge.vision.floor import ShapeHolder

if TYPE_CHECKING:  # imported lazily at run time: recording needs the `record` extra's packages
    from recording import Recorder

log = logging.getLogger("tetra.edge")

EXIT_GUARD = 5.0
"""s. After a stop request, the process exits within this time even if a device or Zenoh hangs."""

STATUS_SCALARS = (str, int, float, bool, type(None))


def software_version() -> str:
    """The installed tetra-teleop version."""
    try:
        from importlib.metadata import version

        return version("tetra-teleop")
    except Exception:
        return "unknown"


def _scalars(status: object, limit: int = 32) -> dict[str, str | int | float | bool | None]:
    """A device's status() reduced to what the protocol carries (scalars, finite, short)."""
    out: dict[str, str | int | float | bool | None] = {}
    if not isinstance(status, dict):
        return out
    items: list[tuple[object, object]] = []
    for key, value in status.items():
        if isinstance(value, dict):  # one level of nesting, e.g. the vision worker's stage_ms
            items.extend((f"{key}.{k}", v) for k, v in value.items())
        else:
            items.append((key, value))
    for key, value in items[:limit]:
        if not isinstance(key, str) or len(key) > 64:
            continue
        if isinstance(value, float) and not np.isfinite(value):
            value = None
        if isinstance(value, int) and not isinstance(value, bool) and not -(2**63) <= value < 2**64:
            value = None
        if isinstance(value, str):
            value = value[:300]
        elif not isinstance(value, STATUS_SCALARS):
            value = str(value)[:300]
        out[key] = value
    return out


class EdgeBuilder:
    """Builds the parts of an edge from its configuration: the seam of :class:`EdgeService`.

    Each method builds one part, unconnected; :meth:`EdgeService.start` calls them in the start-up order and
    owns what they return. A test (or another robot) subclasses the builder and overrides one part, e.g.
    ``transport()`` to spy on what the edge sends, instead of reaching into the service's attributes.
    What a driver adds beyond pressures comes from the driver itself, typed: its
    :meth:`~robot_edge.regulators.base.RegulatorDriver.pose_source` and its
    :meth:`~robot_edge.regulators.base.RegulatorDriver.edge_parts` (the simulation's ground-truth publisher).
    """

    def __init__(
        self,
        config: EdgeConfig,
        *,
        recorder: Recorder | None = None,
        driver: RegulatorDriver | None = None,
        overrides: Sequence[str] = (),
    ) -> None:
        self.config = config
        self.overrides = tuple(overrides)
        """``--set path=json5`` items applied last to the Zenoh configuration."""
        self.recorder = recorder
        """Fed the edge's own traffic by the transport (``--record``); opened and closed by the caller."""
        self._driver = driver
        self.hazards = HazardHolder()
        """The newest map's obstacles and ledge, from the vision worker to the control loop's guards (``[assist]``)."""
        self.shapes = ShapeHolder(config.robot)
        """The limb shapes in force (the control loop's written pressures, lagged), which the vision worker reads
        for the camera's pose at each frame's capture time (robot_edge/vision/floor.py)."""

    def regulator(self, shared: dict[str, object]) -> RegulatorDriver:
        """The regulator driver (the one given to the builder, else the one ``[regulator]`` names)."""
        cfg = self.config
        if self._driver is not None:
            return self._driver
        sim_camera = cfg.camera if isinstance(cfg.camera, SimCameraConfig) else None
        return open_regulator(cfg.regulator, cfg.robot, shared, sim=cfg.sim, sim_camera=sim_camera)

    def inbox(self) -> Inbox:
        """Where intents from the link are checked and wait for the control loop."""
        cfg = self.config
        gate = SequenceGate(epoch_grace=cfg.edge.watchdog, max_delay=cfg.edge.max_intent_delay)
        return Inbox(RejectCounters(), gate, sigma_max=cfg.robot.joystick.sigma_max)

    def control_loop(self, driver: RegulatorDriver, inbox: Inbox) -> ControlLoop:
        """The control loop over ``driver``, feeding :attr:`shapes`."""
        loop = ControlLoop(self.config, driver, inbox)
        loop.shapes = self.shapes
        if self.config.assist.enabled:
            loop.assist = AssistGuard(self.config.assist, self.hazards, self.config.robot.joystick.dead_zone)
        return loop

    def imu(self, shared: dict[str, object]) -> Imu | None:
        """The IMU ``[imu]`` names (not connected), or None without one (robot_edge/imu/)."""
        return open_imu(self.config.imu, shared)

    def imu_reader(self, imu: Imu, clock: Callable[[], float]) -> ImuReader:
        """The thread that reads ``imu`` at ``[imu] rate`` and keeps the newest sample for the control loop, stamped
        on ``clock`` (the control loop's: the sample's age is measured on it)."""
        assert self.config.imu is not None
        return ImuReader(imu, self.config.imu.rate, clock=clock)

    def steering(self) -> Steering | None:
        """The closed-loop controllers ``[steering]`` switches on (robot_edge/steering.py), or None: open loop."""
        cfg = self.config
        if not cfg.steering.configured:
            return None
        robot = cfg.robot
        return Steering(cfg.steering, robot.joystick.dead_zone, robot.joystick.sigma_max, robot.gait.period)

    def transport(self, inbox: Inbox, *, info_reply: bytes, config_reply: bytes) -> EdgeTransport:
        """The Zenoh side of the edge (not yet open)."""
        return EdgeTransport(
            self.config,
            inbox,
            info_reply=info_reply,
            config_reply=config_reply,
            recorder=self.recorder,
            zenoh_overrides=self.overrides,
        )

    def camera(self, shared: dict[str, Any]) -> Any:
        """The camera ``[camera]`` names (not connected); ImportError if this build has no camera support."""
        cfg = self.config
        camera_module = importlib.import_module("robot_edge.camera")
        return camera_module.open_camera(cfg.camera, cfg.robot, shared, sim=cfg.sim)

    def vision(self, camera: Any, publish: Callable[[bytes], None], base_dir: Any) -> Any:
        """The vision worker over ``camera`` (not started); ImportError without the vision pipeline."""
        pipeline = importlib.import_module("robot_edge.vision.pipeline")
        return pipeline.VisionWorker(camera, self.config.vision, publish, base_dir=base_dir, robot=self.config.robot,
                                     shapes=self.shapes, hazards=self.hazards)  # fmt: skip


class EdgeService:
    """The edge process's parts, started in a safe order and stopped in the reverse one. Tests run it in one
    process, with their own :class:`EdgeBuilder` where they need to see inside."""

    def __init__(
        self,
        config: EdgeConfig,
        *,
        driver: RegulatorDriver | None = None,
        stop_event: threading.Event | None = None,
        recorder: Recorder | None = None,
        builder: EdgeBuilder | None = None,
    ) -> None:
        self.config = config
        self.builder = builder if builder is not None else EdgeBuilder(config, recorder=recorder, driver=driver)
        self.recorder = self.builder.recorder
        """Fed the edge's own traffic by the transport (``--record``); opened and closed by the caller."""
        self.shared: dict[str, object] = {"robot_id": config.robot_id}
        """Objects the devices share among themselves (the simulated robot's one world); the edge reads none."""
        if config.base_dir is not None:
            self.shared["config_dir"] = config.base_dir
        self.driver: RegulatorDriver | None = None
        self.loop: ControlLoop | None = None
        self.transport: EdgeTransport | None = None
        self.publisher: StatePublisher | None = None
        self.camera: Any = None
        self.vision: Any = None
        self.imu: Imu | None = None
        self.imu_reader: ImuReader | None = None
        """Reads :attr:`imu` on its own thread for the closed-loop controllers (robot_edge/steering.py)."""
        self.pose_source: PoseSource | None = None
        """Where the state's ``pose`` comes from (the driver's, robot_edge/pose.py), or None."""
        self.parts: list[EdgePart] = []
        """What the driver added to the edge (the simulation's ground-truth publisher), while running."""
        self.image_feed: Any = None
        """The :class:`robot_edge.vision.image_feed.ImageFeed` while the camera feed runs."""
        self.camera_status: dict[str, str | int | float | bool | None] = {"status": "not configured"}
        self.stop_event = stop_event if stop_event is not None else threading.Event()
        """Set to stop the service (signal handlers set it, possibly before start)."""
        self.control: ControlThread | None = None
        self.started = False
        self._teardown = contextlib.ExitStack()
        self._rest_written = False

    # -----------------------------------------------------------------------------------------------

    def start(self) -> None:
        """Bring everything up (see the module docstring). Raises on failure, with rest pressures written.

        Every part is put on an exit stack as it comes up, so :meth:`stop` (and a failure half-way) takes
        down exactly what is up, in the reverse order: the control loop (it writes rest) first, the driver last.
        """
        cfg, build, down = self.config, self.builder, self._teardown
        try:
            self.driver = build.regulator(self.shared)
            down.callback(self._close_driver)
            self.driver.connect()
            inbox = build.inbox()
            self.loop = build.control_loop(self.driver, inbox)
            down.callback(self._rest_unless_written)  # a start-up that fails before the loop runs
            if not self.loop.write_rest():
                raise RegulatorError(f"writing rest pressures at start-up failed: {self.loop.errors.items[-1]}")
            self._start_imu()
            down.callback(self._stop_imu)
            self.transport = build.transport(inbox, info_reply=self._info(), config_reply=self._config_reply())
            if self.recorder is not None:  # the recorder's writer keeps off the GIL when a control tick is due
                self.recorder.step_aside_for(self.loop.pacer.next_deadline)
            down.callback(self._close_transport)
            self.transport.open()
            self.pose_source = self.driver.pose_source()
            for part in self.driver.edge_parts():
                part.start(self.transport)
                self.parts.append(part)
                down.callback(_quietly, part.stop, f"{type(part).__name__} stop")
            self._start_vision()
            down.callback(self._stop_vision)
            self.publisher = StatePublisher(
                self.transport.publish_state, self.loop.pacer, cfg.edge.control_rate, self._devices, self._pose
            )
            self.loop.publish_state = self.publisher.submit
            self.publisher.start()
            down.callback(self._stop_publisher)
            self.control = ControlThread(self.loop, self.stop_event, cfg.edge.switch_interval)
            self.control.start()
            down.callback(self._stop_control)
            native_id = self.control.thread.native_id if self.control.thread is not None else None
            if cfg.edge.process_priority > 0 and native_id is not None:
                for problem in set_process_realtime(cfg.edge.process_priority, {native_id}):
                    self.loop.errors.add(problem)
            self.started = True
            log.info(
                "edge %s running: %s regulators, %.0f Hz control, watchdog %.3f s, camera %s",
                cfg.robot_id,
                self.driver.name,
                cfg.edge.control_rate,
                cfg.edge.watchdog,
                self.camera_status.get("status"),
            )
        except BaseException:
            self.stop()
            raise

    def _start_imu(self) -> None:
        """The IMU, its reader thread and the closed-loop controllers, if configured. An IMU that fails to open is
        not fatal: the edge runs the open-loop gaits, says why in the state's errors, and ``gait.controllers``
        stays empty (the controllers never run without a fresh sample)."""
        assert self.loop is not None
        try:
            self.imu = self.builder.imu(self.shared)
            if self.imu is None:
                return
            self.imu.connect()
        except (ImuError, ImportError, OSError) as exc:
            self.loop.errors.add(f"imu failed, open loop: {exc}")
            log.error("running without the IMU (open-loop gaits): %s", exc)
            self._stop_imu()
            return
        self.imu_reader = self.builder.imu_reader(self.imu, self.loop.clock)
        self.imu_reader.start()
        self.loop.imu_reader = self.imu_reader
        self.loop.steering = self.builder.steering()
        log.info(
            "imu %s at %.0f Hz; closed-loop controllers: %s",
            self.imu.name,
            1.0 / self.imu_reader.interval,
            ", ".join(self.config.steering.configured) or "none",
        )

    def _stop_imu(self) -> None:
        reader, self.imu_reader = self.imu_reader, None
        imu, self.imu = self.imu, None
        if self.loop is not None:  # the control thread has stopped (it is torn down first): open loop again
            self.loop.imu_reader = None
        if reader is not None:
            _quietly(reader.stop, "imu reader stop")
        if imu is not None:
            _quietly(imu.close, "imu close")

    def _start_vision(self) -> None:
        """Camera and vision worker, if configured and installed; never fatal."""
        cfg = self.config
        if cfg.camera is None:
            return
        if not cfg.vision.enabled:
            self.camera_status = {"status": "vision disabled (vision.enabled = false)"}
            return
        name = str(cfg.camera_driver)
        self.camera_status = {"driver": name, "status": "starting"}
        try:
            self.camera = self.builder.camera(self.shared)
        except ImportError as exc:
            self.camera_status = {"driver": name, "status": f"unavailable in this build: {exc}"}
            log.warning("running without a camera: %s", exc)
            return
        except Exception as exc:
            self._camera_failed(name, exc)
            return
        try:
            self.camera.connect()
            assert self.transport is not None
            self.image_feed = self._open_image_feed()
            self.vision = self.builder.vision(
                self.camera, self.transport.publish_disparity, self.shared.get("config_dir")
            )
            self.vision.image_feed = self.image_feed
            self.vision.start()
            self.camera_status = {"driver": name, "status": "running"}
        except ImportError as exc:
            self.camera_status = {"driver": name, "status": f"unavailable in this build: {exc}"}
            log.warning("running without a camera: %s", exc)
            self._stop_vision()
        except Exception as exc:
            self._camera_failed(name, exc)

    def _camera_failed(self, name: str, exc: Exception) -> None:
        self.camera_status = {"driver": name, "status": f"failed: {type(exc).__name__}: {exc}"}
        log.error("running without a camera: %s", self.camera_status["status"])
        self._stop_vision()

    # teardown steps (each on the exit stack; each logs instead of raising, so the next one still runs) ------

    def _stop_control(self) -> None:
        control, self.control = self.control, None
        if control is not None:
            stuck = control.stop_within(2.0)
            self._rest_written = control.ran and not stuck  # a loop that returned wrote rest itself
        self._rest_unless_written()  # the loop never ran, or is stuck: write rest from here

    def _rest_unless_written(self) -> None:
        if self.loop is not None and not self._rest_written:
            self.loop.write_rest()
            self._rest_written = True

    def _stop_publisher(self) -> None:
        publisher, self.publisher = self.publisher, None
        if publisher is not None:
            _quietly(publisher.stop, "state publisher stop")

    def _open_image_feed(self) -> Any:
        """The camera feed on ``tetra/<id>/image`` (robot_edge/vision/image_feed.py), or None if ``[image]`` is off."""
        if not self.config.image.enabled:
            return None
        from robot_edge.vision.image_feed import ImageFeed  # OpenCV is loaded already: the vision worker needs it

        assert self.transport is not None
        feed = ImageFeed(self.config.image, self.transport.publish_image)
        self.transport.open_image(feed.on_feedback)
        return feed

    def _stop_vision(self) -> None:
        vision, self.vision = self.vision, None
        self.image_feed = None
        camera, self.camera = self.camera, None
        if vision is not None:
            _quietly(vision.stop, "vision worker stop")
        if camera is not None:
            _quietly(camera.close, "camera close")

    def _close_transport(self) -> None:
        transport, self.transport = self.transport, None
        self.parts = []
        if transport is not None:
            _quietly(transport.close, "transport close")

    def _close_driver(self) -> None:
        driver, self.driver = self.driver, None
        if driver is not None:
            _quietly(driver.close, "regulator close")

    # state helpers (called on the state publisher's thread) ---------------------------------------------

    def _devices(self) -> DeviceStatus:
        camera = dict(self.camera_status)
        if self.camera is not None:
            try:
                camera.update(_scalars(self.camera.status()))
                if self.image_feed is not None:
                    camera.update({f"image.{k}": v for k, v in self.image_feed.status().items()})
            except Exception as exc:
                camera["status"] = f"status failed: {exc}"
        vision: dict[str, str | int | float | bool | None] = {}
        if self.vision is not None:
            try:
                vision = _scalars(self.vision.status())
            except Exception as exc:
                vision = {"status": f"status failed: {exc}"}
        name = self.driver.name if self.driver is not None else ""
        return DeviceStatus(regulator=name, camera=_scalars(camera), vision=vision)

    def _pose(self) -> PoseStatus:
        """The sensed pose for the state, from the driver's pose source (robot_edge/pose.py). Never raises."""
        source = self.pose_source
        if source is None:
            return PoseStatus()
        try:
            return source.pose(self.loop)
        except Exception:
            return PoseStatus()

    def _info(self) -> bytes:
        cfg = self.config
        assert self.driver is not None
        return encode_info(
            InfoReply(
                robot_id=cfg.robot_id,
                software=software_version(),
                schema=SCHEMA_VERSION,
                regulator=self.driver.name,
                camera=cfg.camera_driver,
                control_rate=cfg.edge.control_rate,
                state_rate=cfg.edge.state_rate,
                watchdog=cfg.edge.watchdog,
                sigma_max=cfg.robot.joystick.sigma_max,
            )
        )

    def _config_reply(self) -> bytes:
        cfg = self.config
        return encode_config(ConfigReply(robot_id=cfg.robot_id, robot=cfg.robot.to_mapping(), edge=cfg.summary()))

    # -----------------------------------------------------------------------------------------------

    def stop(self) -> None:
        """Stop in the reverse order of start: control loop (writes rest), state publisher, vision, the driver's
        parts, Zenoh, driver. Idempotent."""
        self.stop_event.set()
        self._teardown.close()
        self._teardown = contextlib.ExitStack()
        self.started = False

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a stop is requested; True if it was."""
        return self.stop_event.wait(timeout)

    def __enter__(self) -> EdgeService:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class ControlThread(BackgroundLoop):
    """The control loop on its own thread until the service's stop event is set; a loop that dies sets it."""

    def __init__(self, loop: ControlLoop, stop_event: threading.Event, switch_interval: float) -> None:
        super().__init__("tetra-control", stop_event=stop_event)  # the service's event: a signal stops it at once
        self.loop = loop
        self.switch_interval = switch_interval
        self.ran = False

    def stop_within(self, timeout: float) -> bool:
        """Stop and join for at most ``timeout`` s; True if the thread is still running (stuck)."""
        thread = self.thread
        self.stop(timeout)
        return thread is not None and thread.is_alive()

    def _run(self) -> None:
        self.ran = True
        sys.setswitchinterval(self.switch_interval)
        try:
            self.loop.run(self._stop)
        except BaseException:  # run() already wrote rest; make the service stop
            log.exception("control loop died")
            self._stop.set()


def _quietly(step: Callable[[], object], what: str) -> None:
    """One teardown step; a failure is logged and the next step still runs."""
    try:
        step()
    except Exception as exc:
        log.warning("%s failed: %s", what, exc)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tetra edge", description="Run the onboard edge service.")
    parser.add_argument("--config", required=True, help="the robot TOML file (see deploy/robot.example.toml)")
    parser.add_argument("--check", action="store_true", help="validate the configuration and exit")
    parser.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    add_set_argument(parser)
    from recording import add_record_argument  # light: mcap is imported only when recording

    add_record_argument(parser)
    return parser


def _exit_now() -> None:
    """Last resort: exit even if a driver or Zenoh hangs after the stop request (rest is already written)."""
    log.critical("shutdown took longer than %.0f s; exiting", EXIT_GUARD)
    os._exit(3)


def main(argv: list[str]) -> int:
    """Entry point of ``tetra edge``. Exit status 0 on a clean stop, 1 on a runtime failure, 2 on bad config."""
    args = _parser().parse_args(argv)
    # Log through a queue (a log call from the control thread never waits for stderr or the journal); the
    # signal handlers come first, so a signal that arrives while the configuration loads or the devices open
    # still stops us. Both are undone on return (in-process callers, tests, get theirs back).
    with logging_to_stderr(args.log_level, queued=True), stop_on_signals() as stop:
        return serve(args, stop)


def serve(args: argparse.Namespace, stop: threading.Event, builder: type[EdgeBuilder] = EdgeBuilder) -> int:
    """Run the edge the parsed arguments describe until ``stop`` is set; the exit status of :func:`main`.
    ``builder`` builds its parts (tests pass their own subclass)."""
    try:
        config = EdgeConfig.load(args.config)
        if args.zenoh_set:
            zenoh_config(config, args.zenoh_set)  # a bad --set is a configuration error, found before anything opens
    except (ConfigError, OSError) as exc:  # OSError: the file is missing or unreadable by this user
        print(f"tetra edge: {exc}", file=sys.stderr)
        return 2
    if args.check:
        from robot_edge.transport import check_authentication, check_files

        errors, warnings = check_files(config)
        try:
            if not errors:
                auth = check_authentication(config, zenoh_config(config))
                if auth is not None:
                    warnings.append(auth)
        except (ConfigError, ValueError) as exc:
            errors.append(str(exc))
        for warning in warnings:
            print(f"tetra edge: warning: {warning}", file=sys.stderr)
        if errors:
            for error in errors:
                print(f"tetra edge: {error}", file=sys.stderr)
            return 2
        print(f"tetra edge: {args.config} is valid (robot {config.robot_id}, {config.regulator_driver} regulators)")
        return 0
    if stop.is_set():
        return 0  # stopped before anything was opened
    recorder = None
    if args.record:  # docs/recording.md: fed in-process by the transport from the start; never stops the edge
        from recording import open_recording

        recorder = open_recording(
            args.record, config.robot_id, {"command": f"tetra edge --config {args.config} --record {args.record}"}
        )
    service = EdgeService(config, stop_event=stop, builder=builder(config, recorder=recorder, overrides=args.zenoh_set))
    status = 0
    try:
        service.start()
        while not service.wait(0.5):
            pass
    except (ConfigError, RegulatorError) as exc:
        print(f"tetra edge: {exc}", file=sys.stderr)
        status = 2 if isinstance(exc, ConfigError) else 1
    except Exception as exc:
        log.exception("edge failed")
        print(f"tetra edge: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    finally:
        guard = threading.Timer(EXIT_GUARD, _exit_now)
        guard.daemon = True
        guard.start()
        try:
            service.stop()
        finally:
            guard.cancel()
        if recorder is not None:  # after the robot is at rest: the file ends with the shutdown
            recorder.close(timeout=3.0)
    if service.loop is not None and service.loop.errors.items and status == 0:
        log.info("last errors: %s", list(service.loop.errors.items))
    return status
