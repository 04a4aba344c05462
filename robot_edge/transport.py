"""The edge's Zenoh side: one session, its subscribers, publishers, queryables and liveliness.

Keys come only from :mod:`common.keys`. What the edge declares:

- subscriber ``tetra/<id>/cmd/intent/*``: callback -> :meth:`robot_edge.control_loop.Inbox.offer` with the
  console id taken from the key (note an e-stop, decode, validate, check the id, order, store the newest
  per console; microseconds, no Zenoh call, no blocking). A sample whose encoding is set to anything but
  ``application/msgpack`` is rejected (``encoding``), its e-stop still noted;
- subscriber ``tetra/<id>/cmd/estop/*``: any put latches the e-stop (:meth:`Inbox.offer_estop`);
- subscriber ``tetra/<id>/cmd/intent`` (protocol 1's key): only to count and tell an old client to update;
- liveliness token ``tetra/<id>/alive/robot`` while the edge runs;
- liveliness subscriber ``tetra/<id>/alive/console/*`` (with history): a console's token going away
  takes the lease from it at once;
- publisher ``tetra/<id>/state`` (express, DROP: a late state is worthless), fed by
  :class:`StatePublisher`'s own thread so that encoding never runs on the control thread;
- publisher ``tetra/<id>/disparity`` (DROP, low priority: a congested link drops maps, never queues them);
- publisher ``tetra/<id>/image`` (DROP, background priority: under congestion maps go first) and subscriber
  ``tetra/<id>/image/feedback``, only with the camera feed: :meth:`EdgeTransport.open_image` declares them
  (robot_edge/vision/image_feed.py; the feedback callback decodes and adjusts the feed's level, nothing else);
- publisher ``tetra/<id>/sim/pose`` (DROP, low priority), only for a simulated robot:
  :meth:`EdgeTransport.open_sim_pose` declares it and the ground-truth thread
  (:class:`robot_edge.sim.ground_truth.GroundTruthPublisher`) puts through :meth:`EdgeTransport.publish_sim_pose`;
- queryables ``tetra/<id>/q/info`` and ``tetra/<id>/q/config``, answered (also to a wildcard query such
  as ``tetra/*/q/info``, for discovery) from a small server thread
  (the callback only queues the query, as the project's rule "never call Zenoh in a callback" wants;
  the thread sleeps on the queue, so it costs nothing between queries).

Recording (``tetra edge --record``, docs/recording.md): with a ``recorder`` (a
:class:`recording.writer.Recorder`, see :class:`RecordTap`) the transport hands it its own traffic
in-process, instead of the recorder subscribing to ``tetra/<id>/**`` on this session, which would make
Zenoh deliver every state and map a second time inside the edge: every state, map and ground-truth pose
right after its put succeeds (the exact bytes, with the publisher's encoding), every intent sample in
the intent callback before the inbox sees it (raw bytes, the sample's key and encoding), the consoles'
liveliness changes in their callback, the robot's own token when it is declared and undeclared, and the
q/info and q/config replies. ``offer`` only appends to a bounded queue under a lock (microseconds, never
blocks); the recorder's writer thread does the rest.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import zenoh

from common import keys
from common.config import ConfigError
from common.protocol import DeviceStatus, PoseStatus, Reason, RobotState, encode_state
from kit.process import BackgroundLoop
from kit.zenoh import zenoh_config as kit_zenoh_config
from robot_edge.acl import exposure, is_authenticated
from robot_edge.config import EdgeConfig
from robot_edge.control_loop import Inbox
from robot_edge.pacing import Pacer

log = logging.getLogger(__name__)

MSGPACK = keys.MSGPACK_ENCODING
ACCEPTED_ENCODINGS = frozenset({MSGPACK, str(zenoh.Encoding.ZENOH_BYTES)})
"""Encodings an intent may arrive with: msgpack, or none set (Zenoh's default, bytes)."""
MAP_CODEC = keys.MAP_ENCODING
IMAGE_MESSAGE = keys.IMAGE_ENCODING


class RecordTap(Protocol):
    """What the transport hands its traffic to (:class:`recording.writer.Recorder` is one).

    Every method is called from a Zenoh callback or a publishing thread: it must only store and return.
    """

    def offer(self, key: str, payload: bytes, kind: str | None = None, encoding: str = "") -> bool:
        """A message on ``key``: the exact wire bytes, kind None (from the key), its Zenoh encoding."""
        ...

    def offer_liveliness(self, key: str, alive: bool) -> bool:
        """Liveliness token ``key`` appeared (True) or went away (False)."""
        ...

    def add_query_reply(self, name: str, key: str, payload: bytes) -> None:
        """The reply this process gives on queryable ``key``, kept under ``name``."""
        ...


def zenoh_config(config: EdgeConfig, overrides: Sequence[str] = ()) -> zenoh.Config:
    """The Zenoh session configuration from the [zenoh] table (kit.zenoh: a JSON5 file, the keys, ``--set``)."""
    built: zenoh.Config = kit_zenoh_config(config.zenoh, base_dir=config.base_dir, overrides=overrides)
    return built


ZENOH_FILE_KEYS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/auth/usrpwd/dictionary_file",
)
"""Zenoh settings that name a file (relative paths are resolved from the process's working directory)."""


def referenced_files(config: EdgeConfig) -> list[tuple[str, Path, bool]]:
    """Every file the edge's configuration names: (setting, path, required to start).

    The Zenoh JSON5 file and the files it names are required; the stereo calibration is not (without
    it the vision runs with the paper's nominal camera until ``tetra calibrate`` writes one).
    """
    files: list[tuple[str, Path, bool]] = []
    z = config.zenoh
    if z.config_file:
        path = config.resolve(z.config_file)
        files.append(("zenoh.config_file", path, True))
        if path.is_file() and os.access(path, os.R_OK):
            conf = zenoh.Config.from_file(str(path))
            for key in ZENOH_FILE_KEYS:
                try:
                    value = json.loads(conf.get_json(key))
                except Exception:  # not set
                    continue
                if isinstance(value, str) and value:
                    files.append((f"{z.config_file}: {key}", Path(value).expanduser().absolute(), True))
    calibration = config.vision.calibration if config.camera is not None else None
    if isinstance(calibration, str) and calibration:
        files.append(("vision.calibration", config.resolve(calibration), False))
    return files


def check_files(config: EdgeConfig) -> tuple[list[str], list[str]]:
    """(errors, warnings) for the referenced files: each must exist and be readable by this process."""
    errors: list[str] = []
    warnings: list[str] = []
    for setting, path, required in referenced_files(config):
        if not path.is_file():
            problem = f"{setting} = {str(path)!r}: no such file"
        elif not os.access(path, os.R_OK):
            problem = f"{setting} = {str(path)!r}: not readable by this user (uid {os.getuid()})"
        else:
            continue
        (errors if required else warnings).append(problem)
    return errors, warnings


def check_authentication(config: EdgeConfig, conf: zenoh.Config) -> str | None:
    """Refuse an unauthenticated session that the network can reach unless ``edge.allow_open``.

    Returns the warning to log at every start when the edge runs without authentication (None when it
    authenticates); raises ConfigError when it would be open to the network without being asked to.
    """
    if is_authenticated(conf):
        return None
    door = exposure(conf)
    if not door:
        return "no authentication: reachable from this machine only (loopback, no scouting)"
    if not config.edge.allow_open:
        raise ConfigError(
            f"zenoh: no authentication and {'; '.join(door)}: anyone on the network could command this robot. "
            "Use the secure set-up (deploy/install.sh: a router with credentials and access control), or set "
            "edge.allow_open = true for an open LAN (docs/safety.md, section 13)"
        )
    return (
        f"OPEN LAN MODE (edge.allow_open): no authentication and {'; '.join(door)}: anyone on the network "
        "may read the state and command this robot"
    )


class EdgeTransport:
    """Owns the Zenoh session of the edge. :meth:`open` declares everything; :meth:`close` undoes it."""

    def __init__(
        self,
        config: EdgeConfig,
        inbox: Inbox,
        *,
        info_reply: bytes,
        config_reply: bytes,
        clock: Callable[[], float] = time.monotonic,
        recorder: RecordTap | None = None,
        zenoh_overrides: Sequence[str] = (),
    ) -> None:
        self.config = config
        self._zenoh_overrides = tuple(zenoh_overrides)
        self.robot_id = config.robot_id
        self.inbox = inbox
        self._replies = {keys.info_query(self.robot_id): info_reply, keys.config_query(self.robot_id): config_reply}
        self._clock = clock
        self.session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._state_pub: zenoh.Publisher | None = None
        self._disparity_pub: zenoh.Publisher | None = None
        self._sim_pose_pub: zenoh.Publisher | None = None
        self._image_pub: zenoh.Publisher | None = None
        self.image_sent = 0
        self._pending_queries: queue.SimpleQueue[zenoh.Query | None] = queue.SimpleQueue()
        self._query_thread: threading.Thread | None = None
        self.callback_errors = 0
        self.disparity_sent = 0
        self.sim_pose_sent = 0
        self.publish_errors = 0
        self.consoles_alive: set[str] = set()
        self.recorder = recorder
        """Gets every message this transport puts or receives (``tetra edge --record``), or None."""
        self.record_errors = 0
        self._state_key = keys.state(self.robot_id)
        self._disparity_key = keys.disparity(self.robot_id)
        self._sim_pose_key = keys.sim_pose(self.robot_id)
        self._token: Any = None

    # callbacks: store and return -------------------------------------------------------------------

    def _record(self, key: str, payload: bytes, encoding: str) -> None:
        """Hand one message to the recorder (it only appends); a failing recorder never stops the edge."""
        recorder = self.recorder
        if recorder is not None:
            try:
                recorder.offer(key, payload, None, encoding)
            except Exception:
                self.record_errors += 1

    def _record_liveliness(self, key: str, alive: bool) -> None:
        recorder = self.recorder
        if recorder is not None:
            try:
                recorder.offer_liveliness(key, alive)
            except Exception:
                self.record_errors += 1

    def _on_intent(self, sample: zenoh.Sample) -> None:
        received = self._clock()
        try:
            payload = sample.payload.to_bytes()
            key = str(sample.key_expr)
            encoding = str(sample.encoding)
            # Recorded first and whatever the inbox makes of it: a rejected intent is worth keeping. A
            # DELETE carries no message (a subscriber-based recorder skips it too).
            if self.recorder is not None and sample.kind != zenoh.SampleKind.DELETE:
                self._record(key, payload, encoding)
            console = keys.console_of_key(key, self.robot_id, "intent")
            if console is None:  # the subscription's wildcard matched something that names no console
                self.inbox.counters.count(Reason.IDENTITY)
            elif encoding not in ACCEPTED_ENCODINGS:
                self.inbox.reject_encoding(payload, received, console, encoding)
            else:
                self.inbox.offer(payload, received, console)
        except Exception:  # never let anything escape into Zenoh's thread
            self.callback_errors += 1
            self.inbox.counters.count(Reason.UNDECODABLE)

    def _on_estop(self, sample: zenoh.Sample) -> None:
        received = self._clock()
        try:
            key = str(sample.key_expr)
            console = keys.console_of_key(key, self.robot_id, "estop")
            # Latches whatever the payload, encoding or console id: stopping is always allowed to whoever
            # the router let put here.
            payload = sample.payload.to_bytes()
            if self.recorder is not None and sample.kind != zenoh.SampleKind.DELETE:
                self._record(key, payload, str(sample.encoding))
            self.inbox.offer_estop(payload, received, console or "unknown")
        except Exception:
            self.callback_errors += 1
            self.inbox.request_estop("unknown", received)

    def _on_legacy_intent(self, sample: zenoh.Sample) -> None:
        received = self._clock()
        try:
            self.inbox.offer_legacy(sample.payload.to_bytes(), received)
        except Exception:
            self.callback_errors += 1

    def _on_console_liveliness(self, sample: zenoh.Sample) -> None:
        received = self._clock()
        try:
            console_id = str(sample.key_expr).rsplit("/", 1)[-1]
            alive = sample.kind == zenoh.SampleKind.PUT
            if self.recorder is not None:
                self._record_liveliness(str(sample.key_expr), alive)
            if alive:
                self.consoles_alive.add(console_id)
            else:
                self.consoles_alive.discard(console_id)
            self.inbox.liveliness(console_id, alive, received)
        except Exception:
            self.callback_errors += 1

    # lifecycle ---------------------------------------------------------------------------------------

    def open(self) -> None:
        """Open the session and declare everything (raises if Zenoh cannot start, e.g. port in use)."""
        rid = self.robot_id
        conf = zenoh_config(self.config, self._zenoh_overrides)
        warning = check_authentication(self.config, conf)
        if warning is not None:
            log.warning("%s", warning)
        self.session = zenoh.open(conf)
        s = self.session
        try:
            self._state_pub = s.declare_publisher(
                keys.state(rid),
                encoding=MSGPACK,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
                express=True,
            )
            self._disparity_pub = s.declare_publisher(
                keys.disparity(rid),
                encoding=MAP_CODEC,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA_LOW,
            )
            self._declared.append(s.declare_subscriber(keys.intent_all(rid), self._on_intent))
            self._declared.append(s.declare_subscriber(keys.estop_all(rid), self._on_estop))
            self._declared.append(s.declare_subscriber(keys.legacy_intent(rid), self._on_legacy_intent))
            for key in self._replies:
                self._declared.append(s.declare_queryable(key, self._on_query))
            liveliness = s.liveliness()
            self._declared.append(
                liveliness.declare_subscriber(
                    keys.console_liveliness_all(rid), self._on_console_liveliness, history=True
                )
            )
            self._token = liveliness.declare_token(keys.robot_liveliness(rid))
            self._declared.append(self._token)
            self._record_liveliness(keys.robot_liveliness(rid), True)
            recorder = self.recorder
            if recorder is not None:
                for name, key in (("tetra.info", keys.info_query(rid)), ("tetra.config", keys.config_query(rid))):
                    recorder.add_query_reply(name, key, self._replies[key])
        except Exception:
            self.close()
            raise
        self._query_thread = threading.Thread(target=self._serve_queries, name="tetra-queries", daemon=True)
        self._query_thread.start()

    def _on_query(self, query: zenoh.Query) -> None:
        # Only queue it: the reply is a Zenoh call, made on the server thread.
        if self._pending_queries.qsize() < 64:
            self._pending_queries.put(query)
        else:
            query.drop()

    def _serve_queries(self) -> None:
        while True:
            query = self._pending_queries.get()
            if query is None:  # close() asks us to stop
                return
            try:
                asked = query.key_expr
                for key, reply in self._replies.items():  # a wildcard (tetra/*/q/info) gets every match
                    if asked.intersects(zenoh.KeyExpr(key)):
                        query.reply(key, reply, encoding=MSGPACK)
            except Exception as exc:
                log.warning("query reply failed: %s", exc)
            finally:
                query.drop()

    def publish_state(self, payload: bytes) -> None:
        """Put one encoded state (never blocks: congestion control DROP)."""
        pub = self._state_pub
        if pub is not None:
            try:
                pub.put(payload)
            except Exception:
                self.publish_errors += 1
                return
            if self.recorder is not None:
                self._record(self._state_key, payload, MSGPACK)

    def publish_disparity(self, payload: bytes) -> None:
        """Put one encoded disparity map (never blocks; dropped under congestion)."""
        pub = self._disparity_pub
        if pub is not None:
            try:
                pub.put(payload)
                self.disparity_sent += 1
            except Exception:
                self.publish_errors += 1
                return
            if self.recorder is not None:
                self._record(self._disparity_key, payload, MAP_CODEC)

    def open_image(self, on_feedback: Callable[[bytes], None]) -> None:
        """Declare the camera image publisher and the consoles' feedback subscriber (call after :meth:`open`).

        ``on_feedback`` gets each report's raw bytes on Zenoh's thread (it must only decode and store)."""
        if self.session is None:
            raise RuntimeError("open_image: the Zenoh session is not open")
        if self._image_pub is not None:
            return
        key = keys.image_feedback(self.robot_id)

        def feedback(sample: zenoh.Sample) -> None:
            try:
                payload = sample.payload.to_bytes()
                if self.recorder is not None:
                    self._record(key, payload, str(sample.encoding))
                on_feedback(payload)
            except Exception:  # never let anything escape into Zenoh's thread
                self.callback_errors += 1

        self._declared.append(self.session.declare_subscriber(key, feedback))
        pub = self.session.declare_publisher(
            keys.image(self.robot_id),
            encoding=IMAGE_MESSAGE,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.BACKGROUND,
        )
        self._declared.append(pub)
        self._image_pub = pub

    def publish_image(self, payload: bytes) -> None:
        """Put one camera image message (never blocks; dropped under congestion)."""
        pub = self._image_pub
        if pub is not None:
            try:
                pub.put(payload)
                self.image_sent += 1
            except Exception:
                self.publish_errors += 1
                return
            if self.recorder is not None:
                self._record(keys.image(self.robot_id), payload, IMAGE_MESSAGE)

    def open_sim_pose(self) -> None:
        """Declare the ground-truth pose publisher (a simulated robot only; call after :meth:`open`)."""
        if self.session is None:
            raise RuntimeError("open_sim_pose: the Zenoh session is not open")
        if self._sim_pose_pub is not None:
            return
        pub = self.session.declare_publisher(
            keys.sim_pose(self.robot_id),
            encoding=MSGPACK,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.DATA_LOW,
        )
        self._declared.append(pub)
        self._sim_pose_pub = pub

    def publish_sim_pose(self, payload: bytes) -> None:
        """Put one encoded ground-truth pose (never blocks; dropped under congestion)."""
        pub = self._sim_pose_pub
        if pub is not None:
            try:
                pub.put(payload)
                self.sim_pose_sent += 1
            except Exception:
                self.publish_errors += 1
                return
            if self.recorder is not None:
                self._record(self._sim_pose_key, payload, MSGPACK)

    def close(self) -> None:
        """Undeclare everything (the robot's liveliness token goes with it) and close the session."""
        if self._query_thread is not None:
            self._pending_queries.put(None)
            self._query_thread.join(timeout=1.0)
            self._query_thread = None
        self._state_pub = self._disparity_pub = self._sim_pose_pub = self._image_pub = None
        if self._token is not None:  # undeclared first below (declared last): the robot goes away
            self._token = None
            self._record_liveliness(keys.robot_liveliness(self.robot_id), False)
        session, self.session = self.session, None
        declared, self._declared = self._declared, []
        for entity in reversed(declared):
            try:
                entity.undeclare()
            except Exception as exc:
                log.debug("undeclare failed: %s", exc)
        if session is not None:
            try:
                session.close()
            except Exception as exc:
                log.warning("closing the Zenoh session failed: %s", exc)


class StatePublisher(BackgroundLoop):
    """Encodes and publishes robot states on its own thread, newest only (the loop hands over and returns).

    It adds what the control thread need not compute: loop statistics (from the pacer), device status,
    and the sensed pose when a simulation or IMU offers one through ``pose``.
    """

    def __init__(
        self,
        put: Callable[[bytes], None],
        pacer: Pacer,
        rate: float,
        devices: Callable[[], DeviceStatus],
        pose: Callable[[], PoseStatus] | None = None,
    ) -> None:
        self._put = put
        self._pacer = pacer
        self._rate = rate
        self._devices = devices
        self._pose = pose
        self._pending: RobotState | None = None
        self._lock = threading.Lock()
        self._wake = threading.Event()
        BackgroundLoop.__init__(self, "tetra-state")
        self.published = 0
        self.errors = 0
        self.last_error: str | None = None

    def submit(self, state: RobotState) -> None:
        """Hand over the newest state (O(1), from the control thread)."""
        with self._lock:
            self._pending = state
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            self._publish_pending()
        self._publish_pending()  # the last state handed over before stop() (the loop's "shutdown")

    def _publish_pending(self) -> None:
        with self._lock:
            state, self._pending = self._pending, None
        if state is not None:
            try:
                pose = self._pose() if self._pose is not None else PoseStatus()
                full = replace(state, loop=self._pacer.stats(self._rate), devices=self._devices(), pose=pose)
                self._put(encode_state(full))
                self.published += 1
            except Exception as exc:  # a bad status value must not kill state publishing
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.warning("state publish failed: %s", self.last_error)

    JOIN_TIMEOUT = 1.0
    """s. One state's encoding and put at most."""

    def stop(self, timeout: float | None = None) -> None:
        """Publish the last state handed over, then stop (the thread wakes at once)."""
        self._wake.set()
        BackgroundLoop.stop(self, timeout)
