"""Loopback integration: the edge service and test consoles as Zenoh peers in one process.

Every session listens or connects on tcp/127.0.0.1 with a free port, multicast and gossip scouting off,
so nothing leaves the machine. No timing thresholds: each test waits for a condition with a generous
timeout, and timing rules (watchdog + one tick) are checked on the edge's own tick log.
"""

from __future__ import annotations

import functools
import json
import random
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from common import keys
from common.config import RobotConfig
from common.gait import rest_pressures
from common.protocol import (
    Intent,
    RobotState,
    decode_config,
    decode_info,
    decode_state,
    encode_intent,
    intent_to_dict,
)
from robot_edge.config import EdgeConfig
from robot_edge.control_loop import Inbox, TickReport
from robot_edge.safety import RejectCounters, SequenceGate
from robot_edge.service import EdgeService
from tests.support import free_port, wait_until

ROBOT = "loop1"
REST = np.array(rest_pressures(RobotConfig()))
WAIT = 30.0  # s; generous, for a loaded 2-core machine


wait_until = functools.partial(wait_until, timeout=WAIT)


@dataclass
class Tick:
    now: float
    commanded: np.ndarray
    tripped: bool
    age: float | None
    safety: str
    mode: str | None
    gait_pressures: tuple[float, ...] | None
    holder: str | None


class Edge:
    """An EdgeService on a free port with a tick log."""

    def __init__(self, **edge: Any) -> None:
        self.port = free_port()
        settings = {
            "control_rate": 100.0,
            "state_rate": 50.0,
            "watchdog": 0.15,
            "lease_timeout": 0.3,
            "slew_rate": 1e4,
            "max_intent_delay": 0.0,
            **edge,
        }
        self.config = EdgeConfig.from_mapping(
            {
                "robot_id": ROBOT,
                "edge": settings,
                "zenoh": {
                    "listen": [f"tcp/127.0.0.1:{self.port}"],
                    "multicast_scouting": False,
                    "gossip_scouting": False,
                },
                "regulator": {"driver": "lag", "tau": 0.0},
            }
        )
        self.service = EdgeService(self.config)
        self.ticks: list[Tick] = []
        self._lock = threading.Lock()

    def _hook(self, report: TickReport) -> None:
        loop = self.service.loop
        assert loop is not None
        out = report.output
        tick = Tick(
            report.now,
            report.commanded.copy(),
            report.watchdog_tripped,
            report.intent_age,
            report.safety,
            None if out is None else out.mode.value,
            None if out is None else out.pressures,
            loop.lease.holder,
        )
        with self._lock:
            self.ticks.append(tick)

    def start(self) -> None:
        self.service.start()
        assert self.service.loop is not None
        self.service.loop.tick_hook = self._hook

    def log(self) -> list[Tick]:
        with self._lock:
            return list(self.ticks)

    def mark(self) -> int:
        with self._lock:
            return len(self.ticks)


class Console:
    """A test console: its own Zenoh session, liveliness token, state subscriber, 50 Hz intent sender."""

    def __init__(self, edge: Edge, console_id: str, *, token: bool = True) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{edge.port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        self.id = console_id
        self.session = zenoh.open(conf)
        self.states: list[RobotState] = []
        self._lock = threading.Lock()
        self._sub = self.session.declare_subscriber(keys.state(ROBOT), self._on_state)
        liveliness = self.session.liveliness()
        self.token = liveliness.declare_token(keys.console_liveliness(ROBOT, console_id)) if token else None
        self.pub = self.session.declare_publisher(
            keys.intent(ROBOT, console_id), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.fields: dict[str, Any] = {}
        self.seq = 0
        self.epoch = random.Random(console_id).randrange(2**32)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.closed = False

    def _on_state(self, sample: zenoh.Sample) -> None:
        state = decode_state(sample.payload.to_bytes())
        with self._lock:
            self.states.append(state)

    def latest(self) -> RobotState | None:
        with self._lock:
            return self.states[-1] if self.states else None

    def send(self, **fields: Any) -> None:
        intent = Intent(
            seq=self.seq, sent=time.monotonic(), console_id=self.id, epoch=self.epoch, **{**self.fields, **fields}
        )
        self.seq += 1
        self.pub.put(encode_intent(intent))

    def start_sending(self, **fields: Any) -> None:
        self.fields = dict(fields)

        def run() -> None:
            while not self._stop.wait(0.02):
                self.send()

        self._stop.clear()
        self._thread = threading.Thread(target=run, daemon=True)
        self._thread.start()

    def stop_sending(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.stop_sending()
        self.session.close()

    def wait_state(self, condition: Callable[[RobotState], bool], what: str) -> RobotState:
        found: list[RobotState] = []

        def check() -> bool:
            state = self.latest()
            if state is not None and condition(state):
                found.append(state)
                return True
            return False

        wait_until(check, what=what)
        return found[0]


@pytest.fixture
def make_edge() -> Iterator[Callable[..., Edge]]:
    edges: list[Edge] = []
    consoles: list[Console] = []

    def factory(**settings: Any) -> Edge:
        edge = Edge(**settings)
        edge.start()
        edges.append(edge)
        return edge

    factory.consoles = consoles  # type: ignore[attr-defined]
    yield factory
    for console in consoles:
        console.close()
    for edge in edges:
        edge.service.stop()


def console(make_edge: Any, edge: Edge, console_id: str, **kw: Any) -> Console:
    c = Console(edge, console_id, **kw)
    make_edge.consoles.append(c)
    return c


def take_control(c: Console, **fields: Any) -> None:
    c.start_sending(control="take", **fields)
    c.wait_state(lambda s: s.safety.lease_holder == c.id and not s.safety.watchdog_tripped, f"{c.id} in control")


# ---------------------------------------------------------------------------------------------------


def test_queryables_answer_info_and_config(make_edge: Any) -> None:
    edge = make_edge()
    c = console(make_edge, edge, "op1")
    c.wait_state(lambda s: True, "a first state")
    replies = list(c.session.get(keys.info_query(ROBOT), timeout=10.0))
    info = decode_info(replies[0].ok.payload.to_bytes())
    assert (info.robot_id, info.regulator, info.control_rate, info.watchdog) == (ROBOT, "lag", 100.0, 0.15)
    replies = list(c.session.get(keys.config_query(ROBOT), timeout=10.0))
    config = decode_config(replies[0].ok.payload.to_bytes())
    assert RobotConfig.from_mapping(config.robot) == RobotConfig()
    assert config.edge["watchdog"] == 0.15


def test_stick_forward_pressures_follow_the_gait(make_edge: Any) -> None:
    edge = make_edge()
    c = console(make_edge, edge, "op1")
    take_control(c, sigma_y=0.1)
    state = c.wait_state(lambda s: s.gait.mode == "forward" and s.gait.rho3 > 0.08, "forward, radius ramped up")
    assert state.safety.state == "running" and state.intent is not None and state.intent.console_id == "op1"
    start = edge.mark()
    wait_until(lambda: edge.mark() > start + 100, what="100 more ticks")
    ticks = edge.log()[start:]
    driving = [t for t in ticks if not t.tripped]
    assert len(driving) > 50
    for t in driving:  # slew limit off in this config: the regulators get exactly the gait's pressures
        assert t.mode == "forward" and np.allclose(t.commanded, t.gait_pressures, atol=1e-12)
    assert np.ptp(np.array([t.commanded for t in driving]), axis=0).max() > 0.3  # and they move
    # What the console sees is what the regulators got on some tick.
    seen = c.wait_state(lambda s: s.time >= ticks[-1].now, "a state after those ticks")
    assert any(np.allclose(seen.pressures, t.commanded) for t in edge.log() if abs(t.now - seen.time) < 1e-9)


def test_client_stops_sending_rest_within_watchdog_plus_one_tick(make_edge: Any) -> None:
    edge = make_edge(watchdog=0.15, lease_timeout=5.0)
    c = console(make_edge, edge, "op1")
    take_control(c, sigma_y=0.12)
    c.wait_state(lambda s: s.gait.mode == "forward", "forward")
    start = edge.mark()
    c.stop_sending()
    c.wait_state(lambda s: s.safety.state == "rest", "rest")
    ticks = edge.log()[start:]
    first = next(i for i, t in enumerate(ticks) if t.tripped)
    # The watchdog trips on the first tick whose intent age exceeds it: within watchdog + one tick.
    assert ticks[first].age is not None and ticks[first].age > 0.15
    assert ticks[first - 1].age is not None and ticks[first - 1].age <= 0.15
    assert all(t.tripped for t in ticks[first:])
    assert all(t.mode == "rest" for t in ticks[first + 1 :])  # the gait ramps down, no more crawling
    assert np.allclose(ticks[-1].commanded, REST)
    assert c.latest() is not None and c.latest().safety.lease_holder == "op1"  # lease kept until lease_timeout


def test_client_closes_session_liveliness_loss_means_rest(make_edge: Any) -> None:
    edge = make_edge(watchdog=5.0, lease_timeout=10.0)  # only the token can stop it this quickly
    c = console(make_edge, edge, "op1")
    watcher = console(make_edge, edge, "watch", token=False)
    take_control(c, sigma_y=0.12)
    c.wait_state(lambda s: s.gait.mode == "forward", "forward")
    c.close()
    state = watcher.wait_state(lambda s: s.safety.lease_holder is None and s.safety.watchdog_tripped, "lease gone")
    assert "liveliness" in (state.safety.notice or "")
    watcher.wait_state(lambda s: s.safety.state == "rest", "rest")
    assert np.allclose(edge.log()[-1].commanded, REST)
    tripped = [t for t in edge.log() if t.tripped and t.holder is None]
    assert tripped and all(t.age is None or t.age < 5.0 for t in tripped)  # long before the watchdog


def test_estop_latches_until_the_holder_resets(make_edge: Any) -> None:
    edge = make_edge(watchdog=0.5, lease_timeout=2.0)
    op = console(make_edge, edge, "op1")
    other = console(make_edge, edge, "op2")
    take_control(op, sigma_y=0.1)
    op.wait_state(lambda s: s.gait.mode == "forward", "forward")
    other.send(estop=True)  # a watcher may stop the robot
    state = op.wait_state(lambda s: s.safety.estop_latched, "e-stop latched")
    assert state.safety.estop_source == "op2"
    op.wait_state(lambda s: s.safety.state == "estop" and np.allclose(s.pressures, REST), "rest under e-stop")
    for _ in range(3):
        other.send(reset=False)
        other.send(reset=True)  # not the holder: refused
    op.fields = {"sigma_y": 0.1, "reset": True}  # holder, stick not centred: refused
    op.wait_state(lambda s: "centre the stick" in (s.safety.notice or ""), "refusal notice")
    assert op.latest() is not None and op.latest().safety.estop_latched
    op.fields = {"reset": False}
    time.sleep(0.1)
    op.fields = {"reset": True}
    op.wait_state(lambda s: not s.safety.estop_latched, "e-stop cleared")
    op.fields = {"sigma_y": 0.1}
    op.wait_state(lambda s: s.gait.mode == "forward" and s.safety.state == "running", "driving again")


def test_second_client_cannot_drive_while_the_first_holds_control(make_edge: Any) -> None:
    edge = make_edge(watchdog=0.2, lease_timeout=0.6)
    first = console(make_edge, edge, "op1")
    second = console(make_edge, edge, "op2")
    take_control(first)  # holds still
    start = edge.mark()
    second.start_sending(control="take", sigma_y=0.12)
    second.wait_state(lambda s: s.rejected["not_holder"] >= 25, "25 not_holder rejections")
    ticks = edge.log()[start:]
    assert all(t.holder == "op1" and t.mode == "rest" for t in ticks)
    assert all(np.allclose(t.commanded, REST) for t in ticks)
    # Once the first releases, the second takes over.
    first.stop_sending()
    first.send(control="release")
    second.wait_state(lambda s: s.safety.lease_holder == "op2" and s.gait.mode == "forward", "op2 driving")


def test_fuzzed_payloads_over_the_wire_are_counted_and_harmless(make_edge: Any) -> None:
    edge = make_edge(watchdog=0.3, lease_timeout=1.0)
    op = console(make_edge, edge, "op1")
    take_control(op, sigma_y=0.1)
    fuzzer = console(make_edge, edge, "fuzz", token=False)
    rng = random.Random(1234)
    base = intent_to_dict(Intent(seq=0, sent=0.0, console_id="fuzz", epoch=1))
    junk: list[object] = [
        None,
        True,
        -1,
        2**40,
        1e308,
        float("nan"),
        float("inf"),
        "x" * 70,
        "",
        [1],
        {"a": 1},
        b"\x00\x01",
    ]
    payloads: list[bytes] = []
    for i in range(400):
        kind = i % 4
        if kind == 0:
            payloads.append(rng.randbytes(rng.randrange(0, 200)))
        elif kind == 1:
            data = dict(base)
            for key in rng.sample([*base, "extra"], rng.randrange(1, 4)):
                data[key] = rng.choice(junk)
            payloads.append(msgpack.packb(data))
        elif kind == 2:
            payloads.append(msgpack.packb({**base, "seq": rng.randrange(0, 5)}))  # duplicates / out of order
        else:
            payloads.append(rng.randbytes(1500))  # oversize
    # The oracle: the same payloads through a fresh inbox give the exact rejection counts to expect.
    replay = Inbox(RejectCounters(), SequenceGate(0.3, 0.0), sigma_max=0.12)
    for payload in payloads:
        replay.offer(payload, 0.0)
    expected = replay.counters.snapshot()
    assert sum(expected.values()) > 300
    before = op.wait_state(lambda s: True, "a state")
    inbox = edge.service.loop.inbox  # type: ignore[union-attr]
    base_counts = inbox.counters.snapshot()
    ticks_before = edge.mark()
    for payload in payloads:
        fuzzer.pub.put(payload)

    def accounted() -> bool:
        now = inbox.counters.snapshot()
        return all(now[k] - base_counts[k] == v for k, v in expected.items() if k != "not_holder")

    wait_until(accounted, what="every fuzz payload rejected for the same reason as in the replay")
    # A state published after the inbox counted them all (an earlier one in the console's history won't do).
    state = op.wait_state(
        lambda s: all(s.rejected[k] >= base_counts[k] + v for k, v in expected.items() if k != "not_holder"),
        "a state with every fuzz rejection counted",
    )
    assert state.safety.lease_holder == "op1" and state.safety.state == "running"  # op1 still drives
    for reason in ("undecodable", "size", "field", "type", "range"):
        assert state.rejected[reason] > before.rejected[reason], reason
    assert edge.mark() > ticks_before  # the loop kept ticking
    assert all(np.all(np.isfinite(t.commanded)) and t.commanded.max() <= 3.0 for t in edge.log())
