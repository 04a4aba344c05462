"""The console's Zenoh side: one session, the intent stream, and the newest state and map.

Threads. Zenoh delivers samples on its own threads; the callbacks here only store the newest payload and
its receive time (one attribute assignment, atomic in CPython) and count, never decode or block. A
sender thread, started by :meth:`ZenohLink.start`, owns the session: it opens it (and opens it again
after a failure), and at a fixed rate (default 50 Hz, absolute deadlines, no drift) reads the stick,
decodes the newest state, and publishes the next intent with its sequence number and send time. It
keeps sending while the stick is still: the stream is the heartbeat the edge's watchdog needs. The UI
thread reads :meth:`ZenohLink.status` and :meth:`ZenohLink.take_map` on a timer; ``take_map`` decodes
only the newest map, so a burst of maps costs one decode and there is never a backlog.

Liveliness. The console declares its own token (``keys.console_liveliness``) so the edge can stop the
robot when the console dies, and watches the robot's token (``keys.robot_liveliness``, with history)
to say "online" or "offline". The Zenoh transport reconnects by itself (``connect/exit_on_failure``
false: the session opens even when the robot is not there yet, and keeps retrying its endpoints); an
edge that restarts is seen as its token going and coming back.

Robustness. A malformed or truncated state or map is dropped and counted, never raised. Exceptions in
Zenoh callbacks would only reach the ``zenoh.handlers`` logger, so the callbacks catch and count them.
"""

from __future__ import annotations

import logging
import math
import random
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from common import keys
from common.config import ConfigError, RobotConfig
from common.imagemsg import encode_feedback
from common.mapcodec import MapCodecError, MapHeader, decode_map, depth_m
from common.protocol import (
    EStopRequest,
    ProtocolError,
    RobotState,
    decode_config,
    decode_state,
    encode_estop,
    encode_intent,
)
from console.controls import ControlsView, OperatorControls
from console.image_link import ImageFrame, ImageReceiver
from console.input.base import StickInput, StickSample
from kit.zenoh import CONNECT_RETRY, ZenohSettings
from kit.zenoh import zenoh_config as kit_zenoh_config

log = logging.getLogger(__name__)

MSGPACK = keys.MSGPACK_ENCODING

REOPEN_INTERVAL = 1.0
"""s. Wait between attempts to open a Zenoh session that failed to open."""
RATE_WINDOW = 2.0
"""s. Window over which the map rate is measured."""
LATENCY_WINDOW = 50
"""States over which the command round trip and the clock offset are taken."""


@dataclass(frozen=True, slots=True)
class MapFrame:
    """One decoded map, as the UI draws it."""

    header: MapHeader
    depth: NDArray[np.float32]
    """m, NaN where invalid (Z = f B / d, common.mapcodec.depth_m)."""
    received: float
    """s, console monotonic clock."""

    @property
    def nearest(self) -> float | None:
        """m. Nearest obstacle in the forward window (None if the robot found none)."""
        n = self.header.nearest_m
        return n if math.isfinite(n) else None


@dataclass(frozen=True, slots=True)
class LinkStatus:
    """A consistent snapshot of the link, for display."""

    console_id: str
    session: str
    """"open", "opening", "closed", or "failed: <why>"."""
    robot_alive: bool
    """The robot's liveliness token is present."""
    robot_seen: bool
    """The robot was online at some point since start."""
    state: RobotState | None
    """The newest valid state (kept while the robot is offline, for the last known values)."""
    state_age: float | None
    """s since the newest state was received."""
    map_age: float | None
    """s since the newest map was received."""
    map_rate: float
    """Hz. Maps received per second over the last RATE_WINDOW."""
    round_trip: float | None
    """s. Median over recent states of (state received - send time of the intent it echoes): the command
    round trip including up to one state period of waiting."""
    map_latency: float | None
    """s. Map capture (edge clock) to receipt, with the clock offset estimated from states; None until known."""
    stick: StickSample
    """The stick sample sent with the last intent."""
    controls: ControlsView
    intents_sent: int
    counters: dict[str, int] = field(default_factory=dict)
    """state_malformed, map_malformed, state_foreign, callback_errors, send_errors, stick_errors,
    session_failures, robot_restarts, ticks_late."""
    last_error: str | None = None
    robots_online: tuple[str, ...] = ()
    """Ids of every robot whose liveliness token is on this Zenoh network (to spot a wrong --robot)."""
    endpoints: tuple[str, ...] = ()
    """The Zenoh endpoints this console connects to (or, with none, listens on)."""
    peers: int = 0
    """Zenoh peers and routers the session is connected to now (0: still connecting)."""
    pose: tuple[float, float, float, float] | None = None
    """(time s, x m, y m, heading rad): the newest true pose, from a simulated robot's ``sim/pose``."""

    @property
    def holds_control(self) -> bool:
        """This console holds the robot's control lease."""
        return self.state is not None and self.state.safety.lease_holder == self.console_id


class Link(Protocol):
    """What the console app needs from its transport (tests inject their own)."""

    controls: OperatorControls
    stick: StickInput

    def start(self) -> None: ...
    def close(self) -> None: ...
    def status(self) -> LinkStatus: ...
    def take_map(self) -> MapFrame | None: ...


def decode_pose(payload: bytes) -> tuple[float, float, float, float] | None:
    """(time, x, y, heading) from a ``sim/pose`` message (robot_edge/sim/ground_truth.py); None if malformed."""
    import msgpack

    try:
        pose = msgpack.unpackb(payload, raw=False)
        values = (float(pose["time"]), float(pose["position"][0]), float(pose["position"][1]), float(pose["heading"]))
    except (ValueError, TypeError, KeyError, IndexError, msgpack.ExtraData):
        return None
    return values if all(math.isfinite(v) for v in values) else None


def zenoh_config(settings: ZenohSettings) -> Any:
    """A ``zenoh.Config`` from the console's [zenoh] table (kit.zenoh), retrying its endpoints for ever: the
    console must start (and say "offline") without the robot, and find it when it comes."""
    return kit_zenoh_config(settings, extra=CONNECT_RETRY)


class ZenohLink:
    """The console's transport over Zenoh; see the module docstring."""

    def __init__(
        self,
        robot_id: str,
        console_id: str,
        settings: ZenohSettings,
        stick: StickInput,
        *,
        rate_hz: float = 50.0,
        controls: OperatorControls | None = None,
        clock: Callable[[], float] = time.monotonic,
        recorder: Any = None,
    ) -> None:
        self.robot_id = keys.check_robot_id(robot_id)
        # An opened recording.writer.Recorder (--record): moved onto every session this link opens.
        self.recorder = recorder
        self.console_id = keys.check_robot_id(console_id)
        self.settings = settings
        self.stick = stick
        self.controls = controls or OperatorControls()
        self.period = 1.0 / rate_hz
        self.clock = clock
        self.epoch = random.SystemRandom().randrange(2**32)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session: Any = None
        self._session_state = "closed"
        self._last_error: str | None = None
        # newest raw samples, written by Zenoh callbacks: (payload, receive time)
        self._state_raw: tuple[bytes, float] | None = None
        self._map_raw: tuple[bytes, float] | None = None
        self._map_times: deque[float] = deque(maxlen=512)
        self._rx_lock = threading.Lock()  # held for microseconds by callbacks: guards _map_times and _robots
        self._robot_alive = False
        self._robot_seen = False
        self._robots: set[str] = set()
        self._peers = 0
        self._pose_raw: bytes | None = None
        # decoded, owned by the sender thread (read under the lock)
        self._state: RobotState | None = None
        self._state_received: float | None = None
        self._map_received: float | None = None
        self._round_trips: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._offsets: deque[float] = deque(maxlen=LATENCY_WINDOW)  # console clock - edge clock + latency
        self._map_latency: float | None = None
        self._stick_sample = StickSample()
        self.images = ImageReceiver(self.console_id, clock)
        """The camera feed: newest image, counters, the loss report (console/image_link.py)."""
        self._image_feedback: Any = None
        self.robot_config: RobotConfig | None = None
        """The robot's configuration from its config queryable, once fetched (None until then)."""
        self._config_thread: threading.Thread | None = None
        self._seq = 0
        self._estop_sent = False
        self._counters = dict.fromkeys(
            ("state_malformed", "map_malformed", "state_foreign", "callback_errors", "send_errors", "stick_errors",
             "session_failures", "robot_restarts", "ticks_late", "states", "maps"), 0,
        )  # fmt: skip

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the stick and start the sender thread (which opens the session)."""
        if self._thread is not None:
            return
        self.stick.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="console-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop sending, close the session (its liveliness token goes with it) and the stick. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._close_session()
        self.stick.close()

    # -- Zenoh callbacks: store and count, nothing else --------------------------------------------
    def _on_state(self, sample: Any) -> None:
        try:
            self._state_raw = (sample.payload.to_bytes(), self.clock())
            self._counters["states"] += 1
        except Exception:  # a callback must never raise (Zenoh would swallow it)
            self._counters["callback_errors"] += 1

    def _on_map(self, sample: Any) -> None:
        try:
            now = self.clock()
            self._map_raw = (sample.payload.to_bytes(), now)
            with self._rx_lock:
                self._map_times.append(now)
            self._counters["maps"] += 1
        except Exception:
            self._counters["callback_errors"] += 1

    def _on_pose(self, sample: Any) -> None:
        try:
            self._pose_raw = sample.payload.to_bytes()
        except Exception:
            self._counters["callback_errors"] += 1

    def _on_robot_token(self, sample: Any) -> None:
        try:
            import zenoh

            alive = sample.kind == zenoh.SampleKind.PUT
            if alive and self._robot_seen and not self._robot_alive:
                self._counters["robot_restarts"] += 1
            self._robot_alive = alive
            self._robot_seen = self._robot_seen or alive
        except Exception:
            self._counters["callback_errors"] += 1

    def _on_any_robot_token(self, sample: Any) -> None:
        try:
            import zenoh

            robot = keys.robot_id_from_key(str(sample.key_expr))
            if robot is not None:
                with self._rx_lock:
                    if sample.kind == zenoh.SampleKind.PUT:
                        self._robots.add(robot)
                    else:
                        self._robots.discard(robot)
        except Exception:
            self._counters["callback_errors"] += 1

    # -- session ---------------------------------------------------------------------------------
    def _open_session(self) -> None:
        import zenoh

        self._session_state = "opening"
        session = zenoh.open(zenoh_config(self.settings))
        try:
            self._publisher = session.declare_publisher(
                keys.intent(self.robot_id, self.console_id),  # our own key: the router binds it to who we are
                encoding=MSGPACK,
                congestion_control=zenoh.CongestionControl.DROP,  # a late intent is worse than a lost one
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
            # An e-stop press also goes to the e-stop key, which a watcher that may not command can put too;
            # BLOCK: a stop is worth waiting for, and it is one small message per press.
            self._estop_publisher = session.declare_publisher(
                keys.estop(self.robot_id, self.console_id),
                encoding=MSGPACK,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
            self._subscribers = [
                session.declare_subscriber(keys.state(self.robot_id), self._on_state),
                session.declare_subscriber(keys.disparity(self.robot_id), self._on_map),
                session.declare_subscriber(keys.sim_pose(self.robot_id), self._on_pose),
                session.declare_subscriber(keys.image(self.robot_id), self.images.on_sample),
                session.liveliness().declare_subscriber(
                    keys.robot_liveliness(self.robot_id), self._on_robot_token, history=True
                ),
                session.liveliness().declare_subscriber(
                    keys.all_robots_liveliness(), self._on_any_robot_token, history=True
                ),
            ]
            self._token = session.liveliness().declare_token(keys.console_liveliness(self.robot_id, self.console_id))
            self._image_feedback = session.declare_publisher(
                keys.image_feedback(self.robot_id), encoding=MSGPACK, congestion_control=zenoh.CongestionControl.DROP
            )
        except Exception:
            session.close()
            raise
        self._session = session
        self._session_state = "open"
        if self.recorder is not None:
            try:
                self.recorder.start(session)  # declares two subscribers; never blocks
            except Exception as exc:  # recording must not stop the console (docs/recording.md)
                log.error("not recording: %s", exc)
                self.recorder = None

    def _close_session(self) -> None:
        session, self._session = self._session, None
        if session is not None:
            try:
                session.close()
            except Exception as exc:  # closing must not stop the console
                log.warning("closing the Zenoh session: %s", exc)
        self._robot_alive = False
        with self._rx_lock:
            self._robots.clear()
        self._session_state = "closed"

    # -- the sender thread -----------------------------------------------------------------------
    def _run(self) -> None:
        next_open = next_peers = 0.0
        deadline = self.clock()
        while not self._stop.is_set():
            now = self.clock()
            if self._session is None and now >= next_open:
                try:
                    self._open_session()
                except Exception as exc:  # bad endpoint, permission: report and retry
                    self._counters["session_failures"] += 1
                    self._session_state = f"failed: {exc}"
                    self._last_error = f"cannot open Zenoh session: {exc}"
                    next_open = now + REOPEN_INTERVAL
            self.tick(now)
            self._maybe_fetch_config()
            if now >= next_peers:
                self._peers = self._count_peers()
                next_peers = now + 0.5
            deadline += self.period
            delay = deadline - self.clock()
            if delay < -self.period:
                # fell behind by more than a period (machine stalled): restart the schedule, don't burst
                self._counters["ticks_late"] += 1
                deadline = self.clock()
                delay = 0.0
            if delay > 0:
                self._stop.wait(delay)

    def _count_peers(self) -> int:
        """Zenoh peers and routers the session is connected to (0 without a session)."""
        session = self._session
        if session is None:
            return 0
        try:
            return len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))
        except Exception:  # the session closed under us
            return 0

    def _maybe_fetch_config(self) -> None:
        """Ask the robot for its configuration once it is online (in a helper thread: ``get`` waits)."""
        if self.robot_config is not None or not self._robot_alive or self._session is None:
            return
        if self._config_thread is not None and self._config_thread.is_alive():
            return
        self._config_thread = threading.Thread(target=self._fetch_config, name="console-config", daemon=True)
        self._config_thread.start()

    def _fetch_config(self) -> None:
        session = self._session
        if session is None:
            return
        try:
            for reply in session.get(keys.config_query(self.robot_id), timeout=2.0):
                if reply.ok is None:
                    continue
                config = RobotConfig.from_mapping(decode_config(reply.ok.payload.to_bytes()).robot)
                self.controls.sigma_limit = config.joystick.sigma_max
                self.robot_config = config
                return
        except (ProtocolError, ConfigError, TypeError) as exc:
            self._last_error = f"robot configuration unusable: {exc}"
        except Exception as exc:  # session closed under us, timeout: try again later
            self._last_error = f"asking for the robot configuration: {exc}"
        self._stop.wait(REOPEN_INTERVAL)

    def tick(self, now: float) -> None:
        """One sender step: stick, newest state, one intent. Public so tests can step it by hand."""
        try:
            sample = self.stick.read(now)
        except Exception as exc:  # a broken driver must not kill the heartbeat
            self._counters["stick_errors"] += 1
            sample = StickSample(enabled=False, ok=False, status=f"stick error: {exc}")
        self._absorb_state()
        self._report_images(now)
        with self._lock:
            self._stick_sample = sample
            state = self._state
        if self._session is None:
            return
        pressed = self.controls.view().estop
        if pressed and not self._estop_sent:
            try:  # first, and whether or not intents may be sent yet (a watcher's stop counts too)
                self._estop_publisher.put(encode_estop(EStopRequest(console_id=self.console_id, sent=now)))
                self._estop_sent = True
            except Exception as exc:
                self._counters["send_errors"] += 1
                self._last_error = f"sending an e-stop: {exc}"
        elif not pressed:
            self._estop_sent = False
        if not self.controls.ready(state):
            return
        intent = self.controls.build(
            seq=self._seq, sent=now, console_id=self.console_id, epoch=self.epoch, stick=sample, state=state
        )
        try:
            payload = encode_intent(intent)
            self._publisher.put(payload)
            self._seq += 1
        except Exception as exc:  # count, report, keep the loop alive
            self._counters["send_errors"] += 1
            self._last_error = f"sending an intent: {exc}"

    def _report_images(self, now: float) -> None:
        """Tell the edge what arrived of its camera feed (about once a second, only while images come)."""
        report = self.images.feedback(now)
        if report is None or self._session is None or self._image_feedback is None:
            return
        try:
            self._image_feedback.put(encode_feedback(report))
        except Exception as exc:
            self._counters["send_errors"] += 1
            self._last_error = f"sending the image report: {exc}"

    def _absorb_state(self) -> None:
        raw = self._state_raw
        if raw is None:
            return
        self._state_raw = None
        payload, received = raw
        try:
            state = decode_state(payload)
        except ProtocolError as exc:
            self._counters["state_malformed"] += 1
            self._last_error = f"malformed state dropped: {exc}"
            return
        if state.robot_id != self.robot_id:
            self._counters["state_foreign"] += 1
            return
        echo = state.intent
        with self._lock:
            self._state = state
            self._state_received = received
            self._offsets.append(received - state.time)
            if echo is not None and echo.console_id == self.console_id and echo.epoch == self.epoch:
                self._round_trips.append(received - echo.sent)

    # -- the UI's view ---------------------------------------------------------------------------
    def take_map(self) -> MapFrame | None:
        """The newest map if one arrived since the last call (decoded now), else None.

        Malformed maps are counted and dropped.
        """
        raw = self._map_raw
        if raw is None:
            return None
        self._map_raw = None
        payload, received = raw
        try:
            header, disparity = decode_map(payload)
            depth = depth_m(header, disparity)
        except (MapCodecError, ValueError) as exc:
            self._counters["map_malformed"] += 1
            self._last_error = f"malformed map dropped: {exc}"
            return None
        with self._lock:
            self._map_received = received
            if self._offsets:
                offset = min(self._offsets)  # the fastest state bounds the clock offset best
                self._map_latency = max(0.0, received - header.capture_time - offset)
        return MapFrame(header, depth, received)

    def take_image(self) -> ImageFrame | None:
        """The newest camera image if one arrived since the last call (decoded now), else None."""
        with self._lock:
            offset = min(self._offsets) if self._offsets else None
        return self.images.take(offset)

    def status(self) -> LinkStatus:
        """A snapshot for display."""
        now = self.clock()
        cutoff = now - RATE_WINDOW
        with self._rx_lock:
            times = [t for t in self._map_times if t >= cutoff]
            robots = tuple(sorted(self._robots))
        with self._lock:
            rtt = statistics.median(self._round_trips) if self._round_trips else None
            pose = decode_pose(self._pose_raw) if self._pose_raw is not None else None
            return LinkStatus(
                console_id=self.console_id,
                session=self._session_state,
                robot_alive=self._robot_alive,
                robot_seen=self._robot_seen,
                state=self._state,
                state_age=None if self._state_received is None else now - self._state_received,
                map_age=None if self._map_received is None else now - self._map_received,
                map_rate=len(times) / RATE_WINDOW,
                round_trip=rtt,
                map_latency=self._map_latency,
                stick=self._stick_sample,
                controls=self.controls.view(),
                intents_sent=self._seq,
                counters=dict(self._counters),
                last_error=self._last_error,
                robots_online=robots,
                endpoints=self.settings.connect or self.settings.listen,
                peers=0 if self._session is None else self._peers,
                pose=pose,
            )
