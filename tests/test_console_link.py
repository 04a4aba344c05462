"""The console's Zenoh link against a real edge in this process (loopback, free port, no scouting).

Also holds the helpers the app's Pilot tests share: a free port, an edge config, a link factory.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import zenoh

from common import keys
from common.config import JoystickConfig
from common.mapcodec import Nearest, encode_map
from common.protocol import RobotState
from console.input.base import StickInput, StickSample
from console.input.keyboard import KeyboardStick
from console.link import LinkStatus, ZenohLink, zenoh_config
from kit.zenoh import ConsoleZenohSettings
from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService
from tests.support import free_port, loopback_peer_config, wait_until

ROBOT = "tconsole"


def edge_config(port: int, robot_id: str = ROBOT) -> EdgeConfig:
    return EdgeConfig.from_mapping({
        "robot_id": robot_id,
        "regulator": {"driver": "lag"},
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False,
                  "gossip_scouting": False, "link_lease": 1.0},
    })  # fmt: skip


def link_settings(port: int) -> ConsoleZenohSettings:
    return ConsoleZenohSettings(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), link_lease=1.0)


wait_until = functools.partial(wait_until, timeout=10.0)


def state_of(link: ZenohLink) -> RobotState | None:
    return link.status().state


class ScriptedStick(StickInput):
    """A stick whose value and deadman the test sets directly."""

    name = "scripted"
    has_deadman = True

    def __init__(self) -> None:
        super().__init__(JoystickConfig())
        self.value = StickSample()
        self.reads = 0

    def read(self, now: float) -> StickSample:
        self.reads += 1
        return self.value


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def edge(port: int) -> Iterator[EdgeService]:
    service = EdgeService(edge_config(port))
    service.start()
    yield service
    service.stop()


@pytest.fixture
def make_link(port: int) -> Iterator[Callable[..., ZenohLink]]:
    links: list[ZenohLink] = []

    def make(stick: StickInput | None = None, console_id: str = "op1", **kw: object) -> ZenohLink:
        link = ZenohLink(ROBOT, console_id, link_settings(port), stick or KeyboardStick(JoystickConfig()), **kw)  # type: ignore[arg-type]
        links.append(link)
        link.start()
        return link

    yield make
    for link in links:
        link.close()


def holds(link: ZenohLink) -> bool:
    st = link.status()
    return st.holds_control


# -- tests --------------------------------------------------------------------------------------------
def test_zenoh_config_carries_endpoints_lease_and_no_scouting() -> None:
    conf = zenoh_config(ConsoleZenohSettings(connect=("tcp/127.0.0.1:7447",), link_lease=0.5))
    assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert conf.get_json("transport/link/tx/lease") == "500"
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("connect/exit_on_failure") == "false"
    assert conf.get_json("connect/timeout_ms") == "-1"  # 0 would disable the background retry


@pytest.mark.slow
def test_link_takes_control_drives_and_keeps_a_heartbeat(
    edge: EdgeService, make_link: Callable[..., ZenohLink]
) -> None:
    stick = ScriptedStick()
    link = make_link(stick)
    wait_until(lambda: holds(link), what="the lease")
    stick.value = StickSample(0.0, 0.1)
    wait_until(
        lambda: (s := state_of(link)) is not None and s.gait.mode == "forward" and s.gait.rho3 > 0.05,
        what="forward crawl",
    )
    # the stick stays still for several watchdog times: the heartbeat keeps the robot driving
    seq_before = link.status().intents_sent
    time.sleep(4 * edge.config.edge.watchdog)
    st = link.status()
    assert st.state is not None and not st.state.safety.watchdog_tripped and st.state.gait.mode == "forward"
    assert st.intents_sent > seq_before
    # the edge echoes our intents: a round trip is measured, and nothing we sent was rejected
    assert st.round_trip is not None and st.round_trip > 0
    assert sum(st.state.rejected.values()) == 0
    wait_until(lambda: link.robot_config is not None, what="the robot configuration")
    assert link.robot_config is not None and link.robot_config.joystick.sigma_max == 0.12


@pytest.mark.slow
def test_releasing_the_deadman_stops_the_robot(edge: EdgeService, make_link: Callable[..., ZenohLink]) -> None:
    stick = ScriptedStick()
    stick.value = StickSample(0.0, 0.1, enabled=True)
    link = make_link(stick)
    wait_until(lambda: (s := state_of(link)) is not None and s.gait.rho3 > 0.05, what="driving")
    stick.value = StickSample(0.0, 0.1, enabled=False)  # stick still pushed, enable let go
    wait_until(
        lambda: (s := state_of(link)) is not None and s.gait.rho3 == 0.0 and s.gait.rho4 == 0.0, what="the gait to stop"
    )
    st = link.status()
    assert st.state is not None and not st.state.safety.watchdog_tripped  # a commanded stop, not a lost link
    assert st.stick.active == (0.0, 0.0)


@pytest.mark.slow
def test_estop_latches_on_the_robot_until_reset(edge: EdgeService, make_link: Callable[..., ZenohLink]) -> None:
    stick = ScriptedStick()
    link = make_link(stick)
    wait_until(lambda: holds(link), what="the lease")
    link.controls.engage_estop()
    wait_until(lambda: (s := state_of(link)) is not None and s.safety.estop_latched, what="the e-stop latch")
    stick.value = StickSample(0.0, 0.1)
    time.sleep(0.3)
    s = state_of(link)
    assert s is not None and s.safety.estop_latched and s.gait.rho3 == 0.0
    stick.value = StickSample()
    link.controls.reset()
    wait_until(lambda: (s := state_of(link)) is not None and not s.safety.estop_latched, what="the reset")


@pytest.mark.slow
def test_offline_at_start_then_online_then_edge_restart_reconnects(
    port: int, make_link: Callable[..., ZenohLink]
) -> None:
    link = make_link(ScriptedStick())
    wait_until(lambda: link.status().session == "open", what="the session")
    time.sleep(0.3)
    st = link.status()
    assert not st.robot_alive and not st.robot_seen and st.state is None
    assert st.intents_sent == 0  # nothing is sent before the robot's orientation is known
    other = EdgeService(edge_config(port, robot_id="someone-else"))  # a robot, but not ours
    other.start()
    try:
        wait_until(lambda: link.status().robots_online == ("someone-else",), what="the other robot listed")
        assert not link.status().robot_alive
    finally:
        other.stop()
    first = EdgeService(edge_config(port))
    first.start()
    try:
        wait_until(lambda: link.status().robot_alive and holds(link), what="the robot to appear")
    finally:
        first.stop()
    wait_until(lambda: not link.status().robot_alive, what="the robot to go")
    assert link.status().robot_seen
    second = EdgeService(edge_config(port))
    second.start()
    try:
        wait_until(lambda: link.status().robot_alive and holds(link), what="the restarted robot")
        assert link.status().counters["robot_restarts"] >= 1
    finally:
        second.stop()


@pytest.mark.slow
def test_malformed_state_and_maps_are_dropped_and_counted(port: int, make_link: Callable[..., ZenohLink]) -> None:
    link = make_link(ScriptedStick())
    conf = loopback_peer_config(listen=port)
    good = encode_map(
        np.full((24, 32), 16 * 20, np.int16),
        sequence=3,
        capture_time=0.0,
        focal_px=300.0,
        baseline_m=0.06,
        min_disparity=0,
        num_disparities=64,
        nearest=Nearest(0.9, 1.0, 1.0),
    )
    with zenoh.open(conf) as session:
        block = zenoh.CongestionControl.BLOCK
        state_pub = session.declare_publisher(keys.state(ROBOT), congestion_control=block)
        map_pub = session.declare_publisher(keys.disparity(ROBOT), congestion_control=block)

        def probe() -> bool:  # until the link's subscriptions have reached this peer
            map_pub.put(good)
            time.sleep(0.05)
            return link.take_map() is not None

        wait_until(probe, what="the link to subscribe")
        for garbage in (b"", b"\xc1", b"\x81\xa6schema\x02", good[:40]):
            state_pub.put(garbage)
            wait_until(lambda: link.status().counters["states"] > 0 and link._state_raw is None, what="absorb")
            link._counters["states"] = 0
        for garbage in (b"", b"TDMP", good[:-3], good[:60] + bytes(len(good) - 60)):
            map_pub.put(garbage)
            wait_until(lambda: link._map_raw is not None, what="a map sample")
            assert link.take_map() is None
        map_pub.put(good)
        wait_until(lambda: link._map_raw is not None, what="the good map")
        frame = link.take_map()
    st = link.status()
    assert st.counters["state_malformed"] == 4 and st.counters["map_malformed"] == 4
    assert st.counters["callback_errors"] == 0 and st.state is None
    assert frame is not None and frame.nearest == pytest.approx(0.9) and frame.header.sequence == 3
    assert float(np.nanmax(frame.depth)) == pytest.approx(300.0 * 0.06 / 20.0)


@pytest.mark.slow
def test_newest_map_wins_without_backlog(port: int, make_link: Callable[..., ZenohLink]) -> None:
    link = make_link(ScriptedStick())
    conf = loopback_peer_config(listen=port)

    def message(seq: int) -> bytes:
        return encode_map(
            np.full((12, 16), 16 * (10 + seq % 50), np.int16),
            sequence=seq,
            capture_time=0.0,
            focal_px=300.0,
            baseline_m=0.06,
            min_disparity=0,
            num_disparities=64,
        )

    with zenoh.open(conf) as session:
        # BLOCK: the test must know every map of the burst was delivered, so none can be dropped on the way
        pub = session.declare_publisher(keys.disparity(ROBOT), congestion_control=zenoh.CongestionControl.BLOCK)

        def probe() -> bool:  # until the link's subscription has reached this peer
            pub.put(message(1000))
            time.sleep(0.05)
            return link.take_map() is not None

        wait_until(probe, what="the link to subscribe")
        time.sleep(0.2)
        link.take_map()
        before = link.status().counters["maps"]
        for seq in range(30):
            pub.put(message(seq))
        wait_until(lambda: link.status().counters["maps"] == before + 30, what="all maps received")
        frame = link.take_map()
        assert frame is not None and frame.header.sequence == 29  # only the newest is decoded
        assert link.take_map() is None  # and nothing is queued behind it


def status_text(status: LinkStatus) -> str:
    """(for the app tests) a compact description used in assertion messages."""
    s = status.state
    return f"alive={status.robot_alive} state={None if s is None else (s.gait.mode, s.safety.lease_holder)}"


@pytest.mark.slow
def test_one_console_drives_the_other_watches_until_control_is_released(
    edge: EdgeService, make_link: Callable[..., ZenohLink]
) -> None:
    first = make_link(ScriptedStick(), console_id="op1")
    wait_until(lambda: holds(first), what="the first console's lease")
    second_stick = ScriptedStick()
    second_stick.value = StickSample(0.0, 0.1)
    second = make_link(second_stick, console_id="op2")
    wait_until(lambda: state_of(second) is not None, what="the watcher to see the robot")
    time.sleep(0.3)  # the watcher's intents (stick pushed) are reaching the edge meanwhile
    st = second.status()
    assert st.state is not None and st.state.safety.lease_holder == "op1" and not st.holds_control
    assert st.state.gait.rho3 == 0.0  # the watcher's stick does not drive
    first.controls.set_want_control(False)
    wait_until(lambda: holds(second), what="the second console to take over")
    wait_until(lambda: (s := state_of(second)) is not None and s.gait.rho3 > 0.05, what="the new holder driving")
    assert not holds(first)
