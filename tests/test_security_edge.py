"""Attacks on the edge itself, tick by tick through Inbox and ControlLoop (issue 15, issue 21 items 2 and 4).

Every intent enters as the transport hands it over: with the console id of the key it arrived on. The
network side of the same attacks (a router with the generated rules, real processes) is
tests/test_security_attacks.py.
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np
import pytest

from common.config import RobotConfig
from common.gait import rest_pressures
from common.protocol import (
    EStopRequest,
    Intent,
    ProtocolError,
    Reason,
    decode_intent,
    encode_estop,
    encode_intent,
    intent_to_dict,
)
from robot_edge.regulators.lag import LagRegulator
from tests.support import FAKE_CLOCK_PERIOD, fake_clock_loop

PERIOD = FAKE_CLOCK_PERIOD
REST = np.array(rest_pressures(RobotConfig()))


class Edge:
    """A control loop with lag regulators on a fake clock; consoles send through :meth:`send`."""

    def __init__(self, **edge: Any) -> None:
        self.config, self.driver, self.inbox, self.loop = fake_clock_loop(LagRegulator, **edge)
        self.t = 0.0
        self.seq: dict[str, int] = {}

    def token(self, console: str, alive: bool = True) -> None:
        self.inbox.liveliness(console, alive, self.t)

    def intent(self, console: str, **fields: Any) -> Intent:
        if "seq" in fields:  # an explicit seq (a forgery, a replay) does not move the console's own count
            seq = fields.pop("seq")
        else:
            seq = self.seq.get(console, 0)
            self.seq[console] = seq + 1
        return Intent(seq=seq, sent=self.t, console_id=console, epoch=fields.pop("epoch", 1), **fields)

    def send(self, console: str, key: str | None = None, **fields: Any) -> Reason | None:
        """An intent of ``console`` arriving on the key of ``key`` (default: its own)."""
        return self.inbox.offer(encode_intent(self.intent(console, **fields)), self.t, key or console)

    def raw(self, payload: bytes, key: str) -> Reason | None:
        return self.inbox.offer(payload, self.t, key)

    def tick(self) -> Any:
        self.t += PERIOD
        return self.loop.tick(self.t)

    def drive(self, ticks: int, console: str = "op1", **fields: Any) -> None:
        for _ in range(ticks):
            self.send(console, **fields)
            self.tick()

    def holder_drives(self, console: str = "op1") -> None:
        self.token(console)
        self.drive(50, console, control="take", sigma_y=0.1)
        assert self.loop.lease.holder == console and self.loop.safety_state == "running"


def wire(**fields: Any) -> dict[str, Any]:
    return {**intent_to_dict(Intent(seq=10_000, sent=0.0, console_id="op1", epoch=1)), **fields}


# -- identity bound to the key -----------------------------------------------------------------------


def test_an_intent_naming_another_console_than_its_key_is_rejected_and_the_holder_keeps_driving() -> None:
    edge = Edge()
    edge.holder_drives("op1")
    # The hijack of issue 15: the holder's id and epoch, a seq far ahead, sent by someone else.
    for i in range(20):
        assert edge.send("op1", key="intruder", seq=10**9 + i, sigma_y=-0.1) == Reason.IDENTITY
        edge.send("op1", sigma_y=0.1)
        edge.tick()
    assert edge.inbox.counters.snapshot()["identity"] == 20
    echo = edge.loop.snapshot(edge.t, 0.0).intent
    assert echo is not None and echo.seq < 10**9  # the state echoes the holder's own intents
    assert edge.loop.active is not None and edge.loop.active.sigma_y == 0.1
    assert "identity" in (edge.loop.notice or "")
    assert edge.send("op1", sigma_y=0.1) is None  # and the holder's sequence is not poisoned


def test_a_console_without_a_liveliness_token_cannot_take_control() -> None:
    edge = Edge()
    edge.drive(30, "ghost", control="take", sigma_y=0.1)
    assert edge.loop.lease.holder is None and edge.loop.safety_state != "running"
    assert "no liveliness token" in (edge.loop.notice or "")
    edge.token("ghost")
    edge.drive(5, "ghost", control="take", sigma_y=0.1)
    assert edge.loop.lease.holder == "ghost"


# -- the e-stop is never lost --------------------------------------------------------------------------


def assert_latched(edge: Edge, source: str) -> None:
    report = edge.tick()
    assert edge.loop.estop.latched and edge.loop.estop.source == source
    assert report.safety == "estop" and np.allclose(report.commanded, REST)


def test_estop_in_an_out_of_order_intent_latches() -> None:
    edge = Edge()
    edge.holder_drives("op1")
    edge.send("op1", seq=10**6, sigma_y=0.1)  # the seq jumps ahead (a bug, or a hijack on an open LAN)
    edge.tick()
    assert edge.send("op1", seq=100, estop=True) == Reason.OUT_OF_ORDER
    assert_latched(edge, "op1")


def test_estop_in_an_intent_rejected_for_a_bad_field_latches() -> None:
    for broken in (
        wire(estop=True, sigma_y=0.5),  # stick out of range
        {k: v for k, v in wire(estop=True).items() if k != "seq"},  # missing field
        wire(estop=True, extra=1),  # unknown field
        wire(estop=True, schema=1),  # an old client
        wire(estop=True, console="x" * 80),
    ):  # an impossible console id
        edge = Edge()
        edge.holder_drives("op1")
        assert edge.raw(msgpack.packb(broken), "op1") is not None
        assert_latched(edge, "op1")


def test_estop_from_a_watcher_that_is_not_the_holder_latches_and_only_the_holder_resets() -> None:
    edge = Edge()
    edge.holder_drives("op1")
    edge.token("viewer1")
    assert edge.send("viewer1", estop=True) is None
    assert_latched(edge, "viewer1")
    edge.send("viewer1", reset=True)
    edge.tick()
    assert edge.loop.estop.latched  # the watcher cannot reset
    edge.send("op1", reset=False)
    edge.tick()
    edge.send("op1", reset=True)
    edge.tick()
    assert not edge.loop.estop.latched


def test_a_map_with_estop_twice_is_undecodable_not_the_last_value() -> None:
    body = wire()
    del body["estop"]
    items = [*body.items(), ("estop", True), ("estop", False)]
    payload = (
        bytes([0xDE]) + len(items).to_bytes(2, "big") + b"".join(msgpack.packb(k) + msgpack.packb(v) for k, v in items)
    )
    assert msgpack.unpackb(payload)["estop"] is False  # what a plain decoder makes of it: no e-stop
    edge = Edge()
    assert edge.raw(payload, "op1") == Reason.UNDECODABLE
    with pytest.raises(ProtocolError, match="twice"):
        decode_intent(payload)


def test_estop_key_latches_whatever_the_payload() -> None:
    for payload in (
        encode_estop(EStopRequest("viewer1", 1.0)),
        b"",
        b"\xc1garbage",
        msgpack.packb({"schema": 1}),
        encode_estop(EStopRequest("someone-else", 1.0)),
    ):
        edge = Edge()
        edge.holder_drives("op1")
        edge.inbox.offer_estop(payload, edge.t, "viewer1")
        assert_latched(edge, "viewer1")


def test_estop_superseded_by_a_newer_intent_within_one_tick_is_not_lost() -> None:
    """Issue 21, item 2: several intents of one console between two ticks, only the first with e-stop."""
    edge = Edge()
    edge.holder_drives("op1")
    assert edge.send("op1", estop=True) is None
    for _ in range(3):
        assert edge.send("op1", sigma_y=0.1) is None  # released again before the loop looked
    assert_latched(edge, "op1")


def test_estop_with_the_wrong_encoding_still_latches() -> None:
    edge = Edge()
    edge.holder_drives("op1")
    payload = encode_intent(edge.intent("op1", estop=True))
    assert edge.inbox.reject_encoding(payload, edge.t, "op1", "text/plain") == Reason.ENCODING
    assert_latched(edge, "op1")


def test_an_intent_on_the_protocol_1_key_is_refused_with_a_notice_but_its_estop_latches() -> None:
    edge = Edge()
    edge.holder_drives("op1")
    old = msgpack.packb({**wire(schema=1, estop=True)})
    assert edge.inbox.offer_legacy(old, edge.t) == Reason.SCHEMA
    assert_latched(edge, "unknown")
    assert "update" in (edge.loop.notice or "") or "protocol 1" in (edge.loop.notice or "")
    # a protocol 2 intent on the old key is not accepted either: that key names no console
    edge2 = Edge()
    edge2.holder_drives("op1")
    new = encode_intent(edge2.intent("op1", sigma_y=-0.1))
    assert edge2.inbox.offer_legacy(new, edge2.t) == Reason.SCHEMA
    edge2.tick()
    assert edge2.loop.active is not None and edge2.loop.active.sigma_y == 0.1


# -- the holder's sequence track survives a flood --------------------------------------------------------


def test_a_flood_of_console_ids_cannot_evict_the_holder_track_and_replay_its_old_intent() -> None:
    """Issue 21, item 4: 200 other console ids between two ticks, then an old intent of the holder."""
    edge = Edge(lease_timeout=5.0, watchdog=2.0)
    edge.holder_drives("op1")
    replayed = encode_intent(Intent(seq=3, sent=edge.t, console_id="op1", epoch=1, sigma_y=-0.1))
    for i in range(200):
        edge.send(f"flood{i}", sigma_y=0.0)
        if i % 50 == 0:
            edge.tick()
    assert edge.raw(replayed, "op1") == Reason.OUT_OF_ORDER
    edge.tick()
    assert edge.loop.active is not None and edge.loop.active.sigma_y == 0.1  # the replay never drove


def test_a_flood_of_console_ids_cannot_turn_the_holders_held_reset_into_a_new_press() -> None:
    """A reset held down across a new e-stop does not clear it (a rising edge is needed). A flood of other
    console ids in one tick must not make the edge forget that the holder's reset is held (found by mutation
    testing: the reset tracker's bound evicted the holder's entry, and the held reset became a press)."""
    edge = Edge(lease_timeout=5.0, watchdog=2.0)
    edge.holder_drives("op1")
    edge.send("op1", estop=True)
    edge.tick()
    edge.drive(2, "op1", reset=True)  # released the e-stop, reset pressed: cleared
    assert not edge.loop.estop.latched
    edge.send("viewer1", estop=True)  # a new e-stop while op1 still holds reset down
    edge.send("op1", reset=True)
    edge.tick()
    assert edge.loop.estop.latched
    for i in range(100):
        edge.send(f"flood{i}", reset=True)  # each holding its own reset down
    edge.send("op1", reset=True)
    edge.tick()
    edge.drive(3, "op1", reset=True)  # still held: no new press
    assert edge.loop.estop.latched
    edge.drive(1, "op1", reset=False)
    edge.drive(1, "op1", reset=True)  # a real new press clears it
    assert not edge.loop.estop.latched
