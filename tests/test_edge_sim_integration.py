"""The edge with the simulated robot: ground-truth pose on ``sim/pose``, the topple monitor in the state, and
the automatic remap (docs/safety.md section 12, docs/simulation.md).

Two levels. The orientation rules of the control loop (the edge's own remap, the operator's winning over
it, a stale request dropped) and the settling rule of the state's pose are checked tick by tick on a fake
clock with a recording driver and a scripted IMU. The whole edge then runs in-process with the MuJoCo
driver over loopback Zenoh (tcp/127.0.0.1 on a free port, multicast and gossip scouting off): its pose
messages decode and move when a console drives, and a robot put down on another face is reported once it
has settled and, with ``auto_remap``, remapped once. No timing thresholds: every wait is for a condition,
with a generous timeout.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import random
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from common import keys
from common.config import ConfigError, RobotConfig
from common.protocol import Intent, RobotState, decode_state, encode_intent
from common.remap import ORIENTATIONS
from robot_edge.config import EdgeConfig
from robot_edge.control_loop import ControlLoop, Inbox
from robot_edge.pose import ToppleWatch
from robot_edge.regulators.base import FloatArray, RegulatorDriver
from robot_edge.safety import RejectCounters, SequenceGate
from robot_edge.service import EdgeService
from tests.support import free_port, wait_until

pytest.importorskip("mujoco")  # the simulated robot needs MuJoCo (an install without it falls back to "lag")

ROBOT_ID = "simedge"
PERIOD = 0.01
WAIT = 60.0  # s; generous, for a loaded 2-core machine running MuJoCo in real time
# One orientation per top limb other than Limb1 (index = 3 (top - 1) + front position, common/remap.py).
TOP3 = next(o.index for o in ORIENTATIONS if o.top_limb == 3)


wait_until = functools.partial(wait_until, timeout=WAIT)


def quat_to_matrix(q: list[float]) -> np.ndarray:
    """Independent oracle: the rotation matrix of a unit quaternion (w, x, y, z), written out."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --- tick by tick: the control loop's orientation rules -------------------------------------------------


class RecordingDriver(RegulatorDriver):
    name = "recording"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        super().__init__(section, robot, shared)
        self.writes: list[FloatArray] = []

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def _send(self, pressures: FloatArray) -> None:
        self.writes.append(pressures.copy())


class Rig:
    """A control loop on a fake clock and a console that holds the lease."""

    def __init__(self) -> None:
        self.config = EdgeConfig.from_mapping(
            {
                "edge": {
                    "control_rate": 1 / PERIOD,
                    "watchdog": 0.1,
                    "lease_timeout": 0.5,
                    "max_intent_delay": 0.0,
                    "slew_rate": 1e4,
                },
                "regulator": {"driver": "lag"},
            }
        )
        self.driver = RecordingDriver({}, self.config.robot, {})
        self.driver.connect()
        e = self.config.edge
        self.inbox = Inbox(RejectCounters(), SequenceGate(e.watchdog, e.max_intent_delay), 0.12)
        self.loop = ControlLoop(self.config, self.driver, self.inbox)
        self.t = 0.0
        self.seq = 0
        self.inbox.liveliness("op1", True, self.t)  # the console's liveliness token

    def drive(self, ticks: int, **fields: Any) -> None:
        for _ in range(ticks):
            intent = Intent(seq=self.seq, sent=self.t, console_id="op1", epoch=1, control="take", **fields)
            self.seq += 1
            assert self.inbox.offer(encode_intent(intent), self.t) is None
            self.t += PERIOD
            self.loop.tick(self.t)


def test_edge_remap_waits_for_rest_and_stands_while_the_console_repeats_its_old_orientation() -> None:
    rig = Rig()
    rig.drive(100, sigma_y=0.1, orientation=0)
    assert rig.loop.last_output is not None and rig.loop.last_output.mode.value == "forward"
    rig.loop.request_remap(TOP3, based_on=0, notice="auto remap (test)")
    rig.drive(1, sigma_y=0.1, orientation=0)
    assert rig.loop.remap_override == TOP3 and rig.loop.auto_remaps == 1
    assert rig.loop.command_orientation == TOP3
    assert rig.loop.gait_state.orientation == 0  # the gait is still walking: it must come to rest first
    assert rig.loop.notice == "auto remap (test)"
    # The console keeps sending orientation 0 (its operator has not remapped): the edge's remap stands.
    for _ in range(400):
        rig.drive(1, sigma_y=0.1, orientation=0)
        if rig.loop.gait_state.orientation == TOP3:
            break
    assert rig.loop.gait_state.orientation == TOP3
    rig.drive(200, sigma_y=0.1, orientation=0)
    assert rig.loop.gait_state.orientation == TOP3 and rig.loop.auto_remaps == 1
    out = rig.loop.last_output
    assert out is not None and out.roles == ORIENTATIONS[TOP3].roles and out.mode.value == "forward"


def test_operator_remap_after_the_edge_remap_wins() -> None:
    rig = Rig()
    rig.drive(10, orientation=0)
    rig.loop.request_remap(TOP3, based_on=0, notice="auto")
    rig.drive(10, orientation=0)
    assert rig.loop.gait_state.orientation == TOP3  # at rest already: the switch is immediate
    rig.drive(10, orientation=5)  # the operator picks another orientation: a new level in the intents
    assert rig.loop.remap_override is None
    assert rig.loop.gait_state.orientation == 5 and rig.loop.command_orientation == 5
    assert rig.loop.notice is not None and "remapped to orientation 5" in rig.loop.notice


def test_console_adopting_the_edge_remap_ends_the_override() -> None:
    rig = Rig()
    rig.drive(10, orientation=0)
    rig.loop.request_remap(TOP3, based_on=0, notice="auto")
    rig.drive(10, orientation=0)
    rig.drive(10, orientation=TOP3)  # e.g. the operator accepted the suggestion
    assert rig.loop.remap_override is None and rig.loop.gait_state.orientation == TOP3
    rig.drive(10, orientation=0)  # and a later change back is the operator's to make
    assert rig.loop.gait_state.orientation == 0


def test_stale_remap_request_loses_to_the_operator_remap_sent_before_it() -> None:
    rig = Rig()
    rig.drive(10, orientation=0)
    rig.drive(1, orientation=7)  # the operator's remap: now the commanded target
    rig.loop.request_remap(TOP3, based_on=0, notice="auto")  # computed for the old target
    rig.drive(20, orientation=7)
    assert rig.loop.remap_override is None and rig.loop.auto_remaps == 0
    assert rig.loop.gait_state.orientation == 7


def test_remap_request_validates_the_orientation() -> None:
    rig = Rig()
    for bad in (-1, 12, True, 1.0):
        with pytest.raises(ValueError, match="orientation"):
            rig.loop.request_remap(bad, based_on=0, notice="")  # type: ignore[arg-type]


# --- the state's pose from the topple monitor, with a scripted IMU --------------------------------------


@dataclass
class Reading:
    time: float
    rotation: np.ndarray
    gyro: np.ndarray


class ScriptedImu:
    def __init__(self) -> None:
        self.reading = Reading(0.0, np.eye(3), np.zeros(3))

    def set(self, t: float, rotation: np.ndarray, rate: float) -> None:
        self.reading = Reading(t, rotation, np.array([0.0, rate, 0.0]))

    def __call__(self) -> Reading:
        return self.reading


def _watch(auto_remap: bool) -> tuple[ToppleWatch, Rig, ScriptedImu]:
    """A topple watch over a scripted IMU, asked with the rig's control loop as the state thread asks it."""
    from robot_edge.sim.topple import ToppleMonitor

    rig = Rig()
    imu = ScriptedImu()
    return ToppleWatch(ToppleMonitor(auto_remap=auto_remap, settle_time=1.0), imu), rig, imu


def test_pose_reports_the_top_limb_only_once_the_robot_has_settled() -> None:
    watch, rig, imu = _watch(auto_remap=False)
    upright, toppled = np.eye(3), ORIENTATIONS[TOP3].rotation.T  # limb 3 up in the second
    imu.set(0.0, upright, 2.0)
    pose = watch.pose(rig.loop)
    assert pose.top_limb is None and pose.suggested_orientation is None  # moving since start: unknown
    for t in (0.1, 0.5, 1.2):
        imu.set(t, upright, 0.0)
        pose = watch.pose(rig.loop)
    assert (pose.top_limb, pose.suggested_orientation) == (1, 0)
    # It tumbles: while it moves the state keeps the last settled pose, however the limbs point now.
    for t in (1.3, 1.4, 1.5):
        imu.set(t, toppled, 3.0)
        assert (watch.pose(rig.loop).top_limb, watch.pose(rig.loop).suggested_orientation) == (1, 0)
    for t in (1.6, 2.0, 2.5):
        imu.set(t, toppled, 0.0)
        assert watch.pose(rig.loop).top_limb == 1  # calm, but not yet for settle_time
    imu.set(2.7, toppled, 0.0)
    pose = watch.pose(rig.loop)
    assert pose.top_limb == 3
    assert pose.suggested_orientation is not None and ORIENTATIONS[pose.suggested_orientation].top_limb == 3
    assert watch.status is not None and watch.status.needs_remap and not watch.status.apply
    rig.drive(5, orientation=0)
    assert rig.loop.gait_state.orientation == 0 and rig.loop.auto_remaps == 0  # only suggested


def test_auto_remap_applies_the_suggestion_once_per_topple() -> None:
    watch, rig, imu = _watch(auto_remap=True)
    toppled = ORIENTATIONS[TOP3].rotation.T
    rig.drive(5, orientation=0)
    for k in range(20):
        imu.set(0.1 * k, toppled, 0.0)
        pose = watch.pose(rig.loop)
        rig.drive(1, orientation=0)
    assert pose.suggested_orientation is not None
    suggested = pose.suggested_orientation
    assert ORIENTATIONS[suggested].top_limb == 3
    assert rig.loop.auto_remaps == 1 and rig.loop.gait_state.orientation == suggested
    assert rig.loop.notice is not None and "auto remap" in rig.loop.notice
    # Settled in the new roles: nothing more to remap, however long it rests, and the console's repeated
    # orientation 0 does not undo it.
    for k in range(20, 40):
        imu.set(0.1 * k, toppled, 0.0)
        pose = watch.pose(rig.loop)
        rig.drive(1, orientation=0)
    assert rig.loop.auto_remaps == 1 and rig.loop.gait_state.orientation == suggested
    assert pose.top_limb == 3 and pose.suggested_orientation == suggested


def test_a_failing_imu_never_breaks_the_state() -> None:
    watch, rig, imu = _watch(auto_remap=False)
    imu.set(0.0, np.full((3, 3), math.nan), 0.0)
    assert watch.pose(rig.loop).top_limb is None and watch.errors == 1


# --- the whole edge with MuJoCo over loopback Zenoh -------------------------------------------------------


def _session(port: int) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)


class Console:
    """Subscribes to state and sim/pose, holds a liveliness token, sends intents at 50 Hz when asked."""

    def __init__(self, port: int) -> None:
        self.session = _session(port)
        self._lock = threading.Lock()
        self.states: list[RobotState] = []
        self.poses: list[dict[str, Any]] = []
        self.bad_poses = 0
        self._subs = [
            self.session.declare_subscriber(keys.state(ROBOT_ID), self._on_state),
            self.session.declare_subscriber(keys.sim_pose(ROBOT_ID), self._on_pose),
        ]
        self.token = self.session.liveliness().declare_token(keys.console_liveliness(ROBOT_ID, "op1"))
        self.pub = self.session.declare_publisher(keys.intent(ROBOT_ID, "op1"))
        self.fields: dict[str, Any] = {}
        self.seq = 0
        self.epoch = random.Random(1).randrange(2**32)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send_loop, daemon=True)

    def _on_state(self, sample: zenoh.Sample) -> None:
        state = decode_state(sample.payload.to_bytes())
        with self._lock:
            self.states.append(state)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        try:
            pose = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        except Exception:
            self.bad_poses += 1
            return
        with self._lock:
            self.poses.append(pose)

    def latest_state(self) -> RobotState | None:
        with self._lock:
            return self.states[-1] if self.states else None

    def state_count(self) -> int:
        with self._lock:
            return len(self.states)

    def pose_list(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self.poses)

    def drive(self, **fields: Any) -> None:
        with self._lock:
            self.fields = fields
        if not self._thread.is_alive():
            self._thread.start()

    def _send_loop(self) -> None:
        while not self._stop.wait(0.02):
            with self._lock:
                fields = dict(self.fields)
            intent = Intent(
                seq=self.seq, sent=time.monotonic(), console_id="op1", epoch=self.epoch, control="take", **fields
            )
            self.seq += 1
            self.pub.put(encode_intent(intent))

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.session.close()


@pytest.fixture
def sim_edge() -> Iterator[Callable[..., tuple[EdgeService, Console]]]:
    opened: list[tuple[EdgeService, Console]] = []

    def factory(**sim: Any) -> tuple[EdgeService, Console]:
        port = free_port()
        config = EdgeConfig.from_mapping(
            {
                "robot_id": ROBOT_ID,
                "edge": {"control_rate": 100.0, "state_rate": 20.0, "watchdog": 0.3, "lease_timeout": 1.0},
                "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
                "regulator": {"driver": "sim"},
                "sim": {"world": "carpet", **sim},
            }
        )
        service = EdgeService(config)
        service.start()
        console = Console(port)
        opened.append((service, console))
        return service, console

    yield factory
    for service, console in opened:
        console.close()
        service.stop()


def _check_pose_message(pose: dict[str, Any]) -> None:
    assert set(pose) == {"schema", "time", "position", "rotation", "quaternion", "heading", "top_limb"}
    assert pose["schema"] == 1
    r = np.array(pose["rotation"])
    assert r.shape == (3, 3) and np.allclose(r @ r.T, np.eye(3), atol=1e-9)
    q = pose["quaternion"]
    assert math.isclose(float(np.linalg.norm(q)), 1.0, abs_tol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(q), r, atol=1e-9)
    assert len(pose["position"]) == 3 and pose["top_limb"] in (1, 2, 3, 4)
    assert -math.pi <= pose["heading"] <= math.pi


@pytest.mark.slow
@pytest.mark.sim
def test_sim_pose_messages_decode_and_move_when_driven(sim_edge: Any) -> None:
    service, console = sim_edge(pose_rate=25.0)
    from robot_edge.sim.ground_truth import GroundTruthPart

    part = service.parts[0]
    assert isinstance(part, GroundTruthPart) and part.publisher is not None and part.publisher.rate == 25.0
    wait_until(lambda: len(console.pose_list()) >= 5, "ground-truth poses")
    first = console.pose_list()[-1]
    _check_pose_message(first)
    assert first["top_limb"] == 1  # standing as built
    start = np.array(first["position"][:2])
    console.drive(sigma_y=0.12)  # full forward stick

    def moved() -> bool:
        last = console.pose_list()[-1]
        return float(np.linalg.norm(np.array(last["position"][:2]) - start)) > 0.01

    wait_until(moved, "the robot to crawl 10 mm (seen in sim/pose)")
    poses = console.pose_list()
    for pose in poses[-20:]:
        _check_pose_message(pose)
    times = [p["time"] for p in poses]
    assert all(b >= a for a, b in itertools.pairwise(times)) and times[-1] > times[0]
    state = console.latest_state()
    assert state is not None and state.safety.lease_holder == "op1" and state.gait.mode == "forward"
    assert console.bad_poses == 0
    # Stopped and at rest, the last message is where the simulation says the robot is.
    console.drive()
    sim: Any = service.driver.simulation  # type: ignore[union-attr]
    wait_until(
        lambda: (
            (s := console.latest_state()) is not None
            and s.gait.mode == "rest"
            and s.gait.rho3 == 0.0
            and s.gait.rho4 == 0.0
        ),
        "the gait at rest",
    )
    sent = service.transport.sim_pose_sent if service.transport is not None else 0
    wait_until(lambda: service.transport is not None and service.transport.sim_pose_sent > sent + 25, "more poses")
    wait_until(
        lambda: np.allclose(console.pose_list()[-1]["position"], sim.pose().position, atol=1e-3),
        "the pose message to match the simulation at rest",
    )


@pytest.mark.slow
@pytest.mark.sim
def test_topple_reaches_the_state_once_settled_and_is_only_suggested(sim_edge: Any) -> None:
    service, console = sim_edge()
    wait_until(lambda: (s := console.latest_state()) is not None and s.pose.top_limb == 1, "upright, settled")
    sim: Any = service.driver.simulation  # type: ignore[union-attr]
    sim.place(0.0, 0.0, 0.0, rotation=ORIENTATIONS[TOP3].rotation.T)  # put down on another face: limb 3 up
    wait_until(lambda: (s := console.latest_state()) is not None and s.pose.top_limb == 3, "top limb 3 in the state")
    state = console.latest_state()
    assert state is not None and state.pose.suggested_orientation is not None
    assert ORIENTATIONS[state.pose.suggested_orientation].top_limb == 3
    watch = service.pose_source
    assert isinstance(watch, ToppleWatch) and watch.status.settled and watch.status.needs_remap
    assert state.gait.orientation == 0 and service.loop is not None and service.loop.auto_remaps == 0
    wait_until(lambda: console.pose_list() and console.pose_list()[-1]["top_limb"] == 3, "top limb 3 in sim/pose")


@pytest.mark.slow
@pytest.mark.sim
def test_auto_remap_applies_the_suggestion_once_and_the_operator_still_wins(sim_edge: Any) -> None:
    service, console = sim_edge(auto_remap=True)
    console.drive(orientation=0)  # holds the lease, stick centred, repeating orientation 0 throughout
    wait_until(
        lambda: (s := console.latest_state()) is not None and s.safety.lease_holder == "op1" and s.pose.top_limb == 1,
        "control and an upright, settled robot",
    )
    sim: Any = service.driver.simulation  # type: ignore[union-attr]
    sim.place(0.0, 0.0, 0.0, rotation=ORIENTATIONS[TOP3].rotation.T)
    wait_until(
        lambda: (s := console.latest_state()) is not None and ORIENTATIONS[s.gait.orientation].top_limb == 3,
        "the edge to remap by itself",
    )
    state = console.latest_state()
    assert state is not None
    remapped = state.gait.orientation
    assert service.loop is not None and service.loop.auto_remaps == 1
    assert state.safety.notice is not None and "auto remap" in state.safety.notice
    # Once more states have gone by, still one remap, still in force despite the console's orientation 0.
    seen = console.state_count()
    wait_until(lambda: console.state_count() > seen + 40, "40 more states")
    state = console.latest_state()
    assert state is not None and state.gait.orientation == remapped and service.loop.auto_remaps == 1
    assert state.pose.top_limb == 3 and state.pose.suggested_orientation == remapped
    # The operator remaps (another front limb): the operator's choice wins and the edge does not fight it.
    other = next(o.index for o in ORIENTATIONS if o.top_limb == 3 and o.index != remapped)
    console.drive(orientation=other)
    wait_until(
        lambda: (s := console.latest_state()) is not None and s.gait.orientation == other, "the operator's remap"
    )
    seen = console.state_count()
    wait_until(lambda: console.state_count() > seen + 40, "40 more states")
    state = console.latest_state()
    assert state is not None and state.gait.orientation == other and service.loop.auto_remaps == 1


@pytest.mark.parametrize("bad", [0.0, -5.0, 2000.0, math.nan, "fast", True])
def test_a_bad_pose_rate_is_a_config_error_naming_the_key(bad: Any) -> None:
    with pytest.raises(ConfigError, match=r"sim\.pose_rate"):  # refused on reading the file: nothing is opened
        EdgeConfig.from_mapping(
            {
                "robot_id": ROBOT_ID,
                "zenoh": {
                    "listen": [f"tcp/127.0.0.1:{free_port()}"],
                    "multicast_scouting": False,
                    "gossip_scouting": False,
                },
                "regulator": {"driver": "sim"},
                "sim": {"pose_rate": bad},
            }
        )
