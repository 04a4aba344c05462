"""The smaller items of issue 15 (section 7), each over loopback Zenoh or tick by tick: a future ``sent``
time, the ``shutdown`` state, wildcard info queries, payload encodings checked and set on every put."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from common import keys
from common.config import JoystickConfig
from common.protocol import Intent, Reason, RobotState, decode_info, decode_state, encode_intent
from console.input.keyboard import KeyboardStick
from console.link import ZenohLink
from kit.zenoh import ConsoleZenohSettings
from robot_edge.config import EdgeConfig
from robot_edge.safety import SequenceGate
from robot_edge.service import EdgeService
from tests.support import free_port, loopback_peer_config, wait_until

ROBOT = "wire1"


def intent(seq: int, sent: float, console: str = "op1") -> Intent:
    return Intent(seq=seq, sent=sent, console_id=console, epoch=1)


# -- a future `sent` time ---------------------------------------------------------------------------------


def test_one_intent_with_a_future_sent_time_does_not_make_the_following_ones_stale() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.25)
    seq = 0
    for k in range(50):
        assert gate.admit(intent(seq, sent=100.0 + 0.02 * k), 0.02 * k) is None
        seq += 1
    assert gate.admit(intent(seq, sent=100.0 + 1.0 + 3600.0), 1.0) is None  # one stamp an hour ahead
    seq += 1
    for k in range(51, 600):  # the next 11 s of a console whose clock is fine
        assert gate.admit(intent(seq, sent=100.0 + 0.02 * k), 0.02 * k) is None, k
        seq += 1
    # the stale check still works afterwards: an intent that waited 0.5 s in a queue
    assert gate.admit(intent(seq, sent=100.0 + 0.02 * 600), 0.02 * 600 + 0.5) == Reason.STALE


def test_a_future_first_intent_does_not_make_the_following_ones_stale() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.25)
    assert gate.admit(intent(0, sent=3600.0), 0.0) is None  # the track's very first stamp is bad
    for k in range(1, 600):
        assert gate.admit(intent(k, sent=0.02 * k), 0.02 * k) is None, k


def test_a_console_clock_that_steps_forward_for_good_is_followed() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.25)
    for k in range(50):
        assert gate.admit(intent(k, sent=0.02 * k), 0.02 * k) is None
    for k in range(50, 100):  # NTP stepped the console's clock 30 s ahead
        assert gate.admit(intent(k, sent=30.0 + 0.02 * k), 0.02 * k) is None
    # and a delayed intent on the new clock is caught without waiting for the old window to expire
    assert gate.admit(intent(100, sent=30.0 + 2.0), 2.0 + 0.5) == Reason.STALE


# -- an edge on loopback --------------------------------------------------------------------------------


@pytest.fixture
def edge() -> Iterator[tuple[EdgeService, int]]:
    port = free_port()
    config = EdgeConfig.from_mapping(
        {
            "robot_id": ROBOT,
            "regulator": {"driver": "lag", "tau": 0.0},
            "edge": {"control_rate": 100.0, "state_rate": 50.0, "max_intent_delay": 0.0},
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
        }
    )
    service = EdgeService(config)
    service.start()
    try:
        yield service, port
    finally:
        service.stop()


class States:
    def __init__(self) -> None:
        self.items: list[RobotState] = []
        self.lock = threading.Lock()

    def __call__(self, sample: Any) -> None:
        state = decode_state(sample.payload.to_bytes())
        with self.lock:
            self.items.append(state)

    def last(self) -> RobotState | None:
        with self.lock:
            return self.items[-1] if self.items else None


def test_the_shutdown_state_is_published_with_rest_pressures(edge: tuple[EdgeService, int]) -> None:
    service, port = edge
    states = States()
    with zenoh.open(loopback_peer_config(connect=port)) as session:
        session.declare_subscriber(keys.state(ROBOT), states)
        wait_until(lambda: states.last() is not None, "a state")
        service.stop()
        wait_until(lambda: (s := states.last()) is not None and s.safety.state == "shutdown", "the shutdown state")
    last = states.last()
    assert last is not None and last.safety.state == "shutdown"
    assert service.config.robot.pressure.offset == pytest.approx(0.5)
    assert all(p == pytest.approx(0.5) for p in last.pressures)  # rest pressures, written before it went


def test_a_wildcard_info_query_is_answered(edge: tuple[EdgeService, int]) -> None:
    _, port = edge
    with zenoh.open(loopback_peer_config(connect=port)) as session:
        found: list[str] = []

        def ask() -> bool:
            found[:] = [
                decode_info(r.ok.payload.to_bytes()).robot_id
                for r in session.get(keys.all_info_queries(), timeout=1.0)
                if r.ok is not None
            ]
            return bool(found)

        wait_until(ask, "a reply to tetra/*/q/info")
        assert found == [ROBOT]
        assert not list(r for r in session.get(f"{keys.ROOT}/*/q/nothing", timeout=0.5) if r.ok is not None)


def test_an_intent_with_a_foreign_encoding_is_rejected(edge: tuple[EdgeService, int]) -> None:
    service, port = edge
    loop = service.loop
    assert loop is not None
    payload = encode_intent(Intent(seq=0, sent=0.0, console_id="op1", epoch=1, estop=True))
    with zenoh.open(loopback_peer_config(connect=port)) as session:
        token = session.liveliness().declare_token(keys.console_liveliness(ROBOT, "op1"))
        wait_until(lambda: "op1" in loop.present, "the token")
        for encoding in ("text/plain", "application/json"):
            session.put(keys.intent(ROBOT, "op1"), payload, encoding=encoding)
        wait_until(lambda: loop.counters.snapshot()["encoding"] == 2, "two rejections for the encoding")
        wait_until(lambda: loop.estop.latched, "the e-stop in them latched anyway")
        token.undeclare()


def test_the_console_sets_the_msgpack_encoding_on_every_put(edge: tuple[EdgeService, int]) -> None:
    _, port = edge
    encodings: set[str] = set()
    lock = threading.Lock()

    def seen(sample: Any) -> None:
        with lock:
            encodings.add(f"{sample.key_expr} {sample.encoding}")

    mine = free_port()  # peers do not route for each other: the console connects to us as well as to the edge
    with zenoh.open(loopback_peer_config(listen=mine, connect=port)) as session:
        session.declare_subscriber(f"{keys.robot_prefix(ROBOT)}/cmd/**", seen)
        stick = KeyboardStick(JoystickConfig())
        settings = ConsoleZenohSettings(mode="peer", connect=(f"tcp/127.0.0.1:{port}", f"tcp/127.0.0.1:{mine}"))
        link = ZenohLink(ROBOT, "op1", settings, stick)
        link.start()
        try:
            wait_until(lambda: link.status().intents_sent > 5, "intents sent")
            link.controls.engage_estop()
            wait_until(lambda: any("cmd/estop" in e for e in encodings), "the e-stop request")
        finally:
            link.close()
    with lock:
        assert encodings == {
            f"{keys.intent(ROBOT, 'op1')} application/msgpack",
            f"{keys.estop(ROBOT, 'op1')} application/msgpack",
        }


# -- a key twice ------------------------------------------------------------------------------------------


def _map(items: list[tuple[str, Any]]) -> bytes:
    import msgpack

    return (
        bytes([0xDE]) + len(items).to_bytes(2, "big") + b"".join(msgpack.packb(k) + msgpack.packb(v) for k, v in items)
    )


def test_a_key_twice_is_undecodable_at_the_top_and_in_a_nested_map_of_the_state() -> None:
    import msgpack

    from common.protocol import ProtocolError, decode_estop, state_to_dict

    good = state_to_dict(RobotState(robot_id=ROBOT, seq=1, time=0.0, pressures=(0.5,) * 12))
    top = _map([*good.items(), ("seq", 2)])
    safety = good["safety"]
    twice = _map([*safety.items(), ("estop_latched", False)])
    others = b"".join(msgpack.packb(k) + msgpack.packb(v) for k, v in good.items() if k != "safety")
    nested = bytes([0xDE]) + len(good).to_bytes(2, "big") + others + msgpack.packb("safety") + twice
    decode_state(msgpack.packb(good))  # the well-formed state decodes
    for payload in (top, nested):
        with pytest.raises(ProtocolError, match="twice") as info:
            decode_state(payload)
        assert info.value.reason == Reason.UNDECODABLE
    with pytest.raises(ProtocolError, match="twice"):
        decode_estop(_map([("schema", 2), ("console", "op1"), ("sent", 0.0), ("console", "op2")]))
