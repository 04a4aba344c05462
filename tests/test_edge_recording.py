"""`tetra edge --record`: the edge feeds the recorder its own traffic in-process (no second subscription).

The oracle is what the edge actually did: spies on its two publishers (the bytes each successful put
sent) and on its inbox (the bytes each intent callback received), installed right after the transport
opens. The recording must hold exactly those messages, once each, in the same order per key, with the
same keys and Zenoh encodings a subscriber would have seen, plus the liveliness changes and the
robot's q/info and q/config replies.
"""

from __future__ import annotations

import base64
import json
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from common import keys, protocol
from recording import (
    KIND_INTENT,
    KIND_LIVELINESS,
    KIND_MAP,
    KIND_MAP_HEADER,
    KIND_SIM_POSE,
    KIND_STATE,
    RecordedMessage,
    RecordingSummary,
    read_recording,
)
from tests.sessions import map_payload, sim_pose_payload
from tests.support import free_port, wait_for, write_loopback_edge_config
from tests.support import loopback_peer_config as loopback_config


def _spy(put: Any, transport: Any, sent: list[bytes]) -> Any:
    """Wraps a transport's publish method: keeps the bytes of every put that went out (no publish error)."""

    def spied(payload: bytes) -> None:
        errors = transport.publish_errors
        put(payload)
        if transport.publish_errors == errors:
            sent.append(bytes(payload))

    return spied


def _read(path: Path) -> tuple[list[RecordedMessage], RecordingSummary]:
    summary = RecordingSummary()
    return list(read_recording(path, summary=summary)), summary


def _channel_encodings(path: Path) -> dict[tuple[str, str], str]:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        channels = make_reader(stream).get_summary().channels  # type: ignore[union-attr]
    return {(c.metadata["key"], c.metadata["kind"]): c.metadata["zenoh_encoding"] for c in channels.values()}


@pytest.mark.slow
def test_tetra_edge_record_in_process_records_exactly_what_the_edge_sent_and_received(tmp_path: Path) -> None:
    import zenoh

    from robot_edge import service as service_module

    robot = "taprec"
    port = free_port()
    config = write_loopback_edge_config(
        tmp_path / "edge.toml",
        robot,
        port,
        edge={"control_rate": 100.0, "state_rate": 100.0, "watchdog": 0.3},
        regulator={"driver": "lag", "tau": 0.0},
    )
    path = tmp_path / "edge.mcap"
    states_put: list[bytes] = []
    maps_put: list[bytes] = []
    intents_received: list[bytes] = []
    built: list[Any] = []

    class SpyBuilder(service_module.EdgeBuilder):
        """The edge's own parts, with its two publishing paths and its intent inbox watched (the seam)."""

        def control_loop(self, driver: Any, inbox: Any) -> Any:
            self.built_loop = super().control_loop(driver, inbox)
            return self.built_loop

        def transport(self, inbox: Any, *, info_reply: bytes, config_reply: bytes) -> Any:
            transport = super().transport(inbox, info_reply=info_reply, config_reply=config_reply)
            transport.publish_state = _spy(transport.publish_state, transport, states_put)
            transport.publish_disparity = _spy(transport.publish_disparity, transport, maps_put)
            offer = inbox.offer

            def spied_offer(payload: bytes, received: float, console: str | None = None) -> Any:
                intents_received.append(bytes(payload))
                return offer(payload, received, console)

            inbox.offer = spied_offer
            self.built_transport = transport
            built.append(self)
            return transport

    args = service_module._parser().parse_args(["--config", str(config), "--record", str(path)])
    stop = threading.Event()
    result: list[int] = []
    edge = threading.Thread(target=lambda: result.append(service_module.serve(args, stop, SpyBuilder)), daemon=True)
    edge.start()
    sent: list[bytes] = []
    poses: list[bytes] = []
    rng = np.random.default_rng(3)
    try:
        assert wait_for(lambda: bool(built) and len(states_put) > 5)
        recorder = built[0].recorder
        transport = built[0].built_transport
        assert recorder is not None and transport.recorder is recorder
        # its writer steps aside for the control loop's ticks
        assert recorder.next_tick == built[0].built_loop.pacer.next_deadline
        transport.open_sim_pose()
        with zenoh.open(loopback_config(connect=f"tcp/127.0.0.1:{port}")) as console:
            token = console.liveliness().declare_token(keys.console_liveliness(robot, "op"))
            seen: list[bytes] = []
            sub = console.declare_subscriber(keys.state(robot), lambda s: seen.append(s.payload.to_bytes()))
            pub = console.declare_publisher(keys.intent(robot, "op"))
            assert wait_for(lambda: "op" in transport.consoles_alive)
            for i in range(60):
                payload = protocol.encode_intent(
                    protocol.Intent(
                        seq=i,
                        sent=time.time(),
                        console_id="op",
                        epoch=5,
                        sigma_y=0.1,
                        control="take" if i == 0 else "keep",
                    )
                )
                pub.put(payload)
                sent.append(payload)
                if i % 2 == 0:  # the vision worker's and the ground-truth thread's publishing paths
                    transport.publish_disparity(map_payload(i, time.time(), rng))
                    pose = sim_pose_payload(i / 50, 0.01 * i, 0.0, 0.02 * i, 1)
                    transport.publish_sim_pose(pose)
                    poses.append(pose)
                time.sleep(0.02)
            assert wait_for(lambda: len(intents_received) >= len(sent))
            assert wait_for(lambda: bool(seen))
            sub.undeclare()
            token.undeclare()
            assert wait_for(lambda: "op" not in transport.consoles_alive)
    finally:
        stop.set()
        edge.join(timeout=30.0)
    assert result == [0]

    recorded, summary = _read(path)
    assert summary.complete and summary.error is None
    assert summary.metadata["tetra.recording.end"]["dropped"] == "0"

    def payloads(kind: str, key: str) -> list[bytes]:
        return [m.payload() for m in recorded if m.kind == kind and m.key == key]

    # Every put and every received intent, exactly once, in order, on the key a subscriber sees.
    assert payloads(KIND_STATE, keys.state(robot)) == states_put
    assert payloads(KIND_MAP, keys.disparity(robot)) == maps_put and len(maps_put) == 30
    assert payloads(KIND_SIM_POSE, keys.sim_pose(robot)) == poses
    assert payloads(KIND_INTENT, keys.intent(robot, "op")) == intents_received == sent
    assert all(p in set(states_put) for p in seen)  # what the console received is what was recorded
    headers = [m.json()["header"]["sequence"] for m in recorded if m.kind == KIND_MAP_HEADER]
    assert headers == list(range(0, 60, 2))
    assert {m.kind for m in recorded} <= {
        KIND_STATE,
        KIND_MAP,
        KIND_MAP_HEADER,
        KIND_SIM_POSE,
        KIND_INTENT,
        KIND_LIVELINESS,
    }
    assert [m.log_time for m in recorded] == sorted(m.log_time for m in recorded)

    # Liveliness: the robot's token spans the recording; the console came and went.
    alive = [(m.key, m.json()["alive"]) for m in recorded if m.kind == KIND_LIVELINESS]
    assert alive[0] == (keys.robot_liveliness(robot), True) and alive[-1] == (keys.robot_liveliness(robot), False)
    assert [a for k, a in alive if k == keys.console_liveliness(robot, "op")] == [True, False]

    # The Zenoh encodings a subscriber would have read (replay publishes with them).
    encodings = _channel_encodings(path)
    assert encodings[(keys.state(robot), KIND_STATE)] == str(zenoh.Encoding("application/msgpack"))
    assert encodings[(keys.disparity(robot), KIND_MAP)] == str(zenoh.Encoding("application/x-tetra-mapcodec"))
    assert encodings[(keys.sim_pose(robot), KIND_SIM_POSE)] == str(zenoh.Encoding("application/msgpack"))
    assert encodings[(keys.intent(robot, "op"), KIND_INTENT)] == str(zenoh.Encoding.ZENOH_BYTES)

    # The robot's replies, from the edge itself rather than asked over Zenoh.
    info = summary.metadata["tetra.info"]
    assert info["key"] == keys.info_query(robot)
    assert protocol.decode_info(base64.b64decode(info["payload"])).robot_id == robot
    reply = summary.metadata["tetra.config"]
    assert reply["key"] == keys.config_query(robot)
    assert protocol.decode_config(base64.b64decode(reply["payload"])).robot_id == robot
    assert json.loads(reply["json"]) == msgpack.unpackb(base64.b64decode(reply["payload"]))
    assert summary.metadata["tetra.recording"]["command"].startswith("tetra edge --config")


class _FailingTap:
    def offer(self, key: str, payload: bytes, kind: str | None = None, encoding: str = "") -> bool:
        raise RuntimeError("broken recorder")

    def offer_liveliness(self, key: str, alive: bool) -> bool:
        raise RuntimeError("broken recorder")

    def add_query_reply(self, name: str, key: str, payload: bytes) -> None:
        raise RuntimeError("broken recorder")


class _FakePublisher:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(payload)


class _FakeSample:
    def __init__(self, key: str, payload: bytes, kind: Any) -> None:
        self.key_expr = key
        self.encoding = "zenoh/bytes"
        self.kind = kind

        class _Payload:
            def to_bytes(self) -> bytes:
                return payload

        self.payload = _Payload()


def test_a_failing_recorder_never_stops_publishing_or_the_intent_callback() -> None:
    """The tap runs on the publishing threads and in Zenoh callbacks: its failure is counted, not raised."""
    import zenoh

    from robot_edge.config import EdgeConfig
    from robot_edge.control_loop import Inbox
    from robot_edge.safety import RejectCounters, SequenceGate
    from robot_edge.transport import EdgeTransport

    config = EdgeConfig.from_mapping({"robot_id": "tapfail", "regulator": {"driver": "lag"}})
    inbox = Inbox(
        RejectCounters(), SequenceGate(epoch_grace=0.3, max_delay=1.0), sigma_max=config.robot.joystick.sigma_max
    )
    offered: list[bytes] = []
    original = inbox.offer
    inbox.offer = lambda payload, *rest: (offered.append(payload), original(payload, *rest))[1]  # type: ignore[method-assign]
    transport = EdgeTransport(config, inbox, info_reply=b"", config_reply=b"", recorder=_FailingTap())
    state_pub, map_pub = _FakePublisher(), _FakePublisher()
    transport._state_pub = state_pub  # type: ignore[assignment]
    transport._disparity_pub = map_pub  # type: ignore[assignment]
    transport.publish_state(b"state")
    transport.publish_disparity(b"map")
    intent = protocol.encode_intent(protocol.Intent(seq=0, sent=time.time(), console_id="op", epoch=1))
    transport._on_intent(_FakeSample(keys.intent("tapfail", "op"), intent, zenoh.SampleKind.PUT))  # type: ignore[arg-type]
    transport._on_console_liveliness(
        _FakeSample(
            keys.console_liveliness("tapfail", "op"),
            b"",  # type: ignore[arg-type]
            zenoh.SampleKind.PUT,
        )
    )
    assert state_pub.sent == [b"state"] and map_pub.sent == [b"map"]
    assert offered == [intent] and transport.consoles_alive == {"op"}
    assert transport.record_errors == 4 and transport.publish_errors == 0 and transport.callback_errors == 0
