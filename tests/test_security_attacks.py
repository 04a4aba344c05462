"""The project's own attacker suite (issue 15): outside Zenoh clients against a router with the generated
per-identity, per-robot rules and real edges behind it, all on loopback.

Two robots (``r1``, ``r2``), each an EdgeService with lag regulators that authenticates as its robot id;
operators ``op1`` (may command r1) and ``op2`` (r1 and r2); a viewer ``viewer1`` (may watch r1). Every
test is an attack of the issue: a second session driving under the holder's id, a viewer's token named
like the holder, a robot identity publishing for another robot, an operator commanding a robot it was not
given, a viewer driving or resetting, discovery beyond what an identity may watch.
"""

from __future__ import annotations

import json
import random
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest
import zenoh

from common import keys
from common.protocol import (
    EStopRequest,
    Intent,
    ProtocolError,
    RobotState,
    decode_info,
    decode_state,
    encode_estop,
    encode_intent,
)
from robot_edge.acl import AccessPolicy, apply
from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService
from tests.support import free_port, wait_for

pytestmark = pytest.mark.slow

POLICY = AccessPolicy(
    robots={"r1": "r1", "r2": "r2"}, operators={"op1": ("r1",), "op2": ("r1", "r2")}, viewers={"viewer1": ("r1",)}
)
PASSWORDS = {name: f"{name}-secret" for name in ("r1", "r2", "op1", "op2", "viewer1")}


def client_config(endpoint: str, user: str) -> Any:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("transport/link/tx/lease", "1000")
    config.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": PASSWORDS[user]}))
    return config


class Net:
    """The router, the two edges, and a way to open a client session as any identity."""

    def __init__(self, tmp: Path, stack: ExitStack, **edge: Any) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        (tmp / "passwords.txt").write_text("".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()))
        router = zenoh.Config.from_file(str(Path(__file__).resolve().parents[1] / "deploy/zenoh/router-secure.json5"))
        router.insert_json5("listen/endpoints", json.dumps([self.endpoint]))
        router.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(tmp / "passwords.txt")))
        apply(router, POLICY)
        stack.enter_context(zenoh.open(router))
        self.stack = stack
        self.edges: dict[str, EdgeService] = {}
        for robot in ("r1", "r2"):
            zconf = tmp / f"{robot}.json5"
            zconf.write_text(
                json.dumps({"transport": {"auth": {"usrpwd": {"user": robot, "password": PASSWORDS[robot]}}}})
            )
            settings = {
                "control_rate": 100.0,
                "state_rate": 50.0,
                "watchdog": 0.3,
                "lease_timeout": 1.0,
                "max_intent_delay": 0.0,
                **edge,
            }
            config = EdgeConfig.from_mapping(
                {
                    "robot_id": robot,
                    "edge": settings,
                    "regulator": {"driver": "lag", "tau": 0.0},
                    "zenoh": {
                        "mode": "client",
                        "connect": [self.endpoint],
                        "config_file": str(zconf),
                        "multicast_scouting": False,
                        "gossip_scouting": False,
                    },
                }
            )
            service = EdgeService(config)
            service.start()
            stack.callback(service.stop)
            self.edges[robot] = service

    def session(self, user: str) -> Any:
        return self.stack.enter_context(zenoh.open(client_config(self.endpoint, user)))

    def loop(self, robot: str) -> Any:
        loop = self.edges[robot].loop
        assert loop is not None
        return loop


class Console:
    """A console session of ``identity`` for ``robot``: token, states, intents at 50 Hz from a thread."""

    def __init__(self, net: Net, identity: str, robot: str = "r1", *, token: str | None = None) -> None:
        self.net, self.id, self.robot = net, identity, robot
        self.session = net.session(identity)
        net.stack.callback(self.stop)  # before the session closes (callbacks run last in, first out)
        self.states: list[RobotState] = []
        self.foreign = 0
        self._lock = threading.Lock()
        self.session.declare_subscriber(keys.state(robot), self._on_state)
        self.token = self.session.liveliness().declare_token(keys.console_liveliness(robot, token or identity))
        self.epoch = random.Random(identity).randrange(2**32)
        self.seq = 0
        self.fields: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _on_state(self, sample: Any) -> None:
        try:
            state = decode_state(sample.payload.to_bytes())
        except ProtocolError:
            with self._lock:
                self.foreign += 1
            return
        with self._lock:
            if state.robot_id == self.robot:
                self.states.append(state)
            else:
                self.foreign += 1

    def put(self, *, key_console: str | None = None, robot: str | None = None, **fields: Any) -> None:
        intent = Intent(
            seq=fields.pop("seq", self.seq),
            sent=time.monotonic(),
            console_id=fields.pop("console", self.id),
            epoch=fields.pop("epoch", self.epoch),
            **fields,
        )
        self.seq += 1
        self.session.put(
            keys.intent(robot or self.robot, key_console or self.id),
            encode_intent(intent),
            encoding="application/msgpack",
        )

    def drive(self, **fields: Any) -> None:
        """Send ``fields`` at 50 Hz from a thread until :meth:`stop`."""
        self.fields = fields
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            self.put(**dict(self.fields))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def wait_state(self, check: Callable[[RobotState], bool], what: str, timeout: float = 15.0) -> RobotState:
        def found() -> RobotState | None:
            with self._lock:
                return next((s for s in reversed(self.states) if check(s)), None)

        assert wait_for(lambda: found() is not None, timeout), f"no state with {what}"
        state = found()
        assert state is not None
        return state

    def newest(self) -> RobotState:
        return self.wait_state(lambda s: True, "any state")


@pytest.fixture
def net(tmp_path: Path) -> Iterator[Net]:
    with ExitStack() as stack:
        yield Net(tmp_path, stack)


def holder_drives(console: Console) -> None:
    console.drive(control="take", sigma_y=0.1)
    console.wait_state(
        lambda s: s.safety.lease_holder == console.id and s.safety.state == "running", f"{console.id} driving"
    )


def test_a_second_session_cannot_drive_under_the_holders_id(net: Net) -> None:
    """Issue 15, item 1: op2 (allowed to command r1) sends intents as op1, with op1's epoch and a seq far ahead."""
    op1, op2 = Console(net, "op1"), Console(net, "op2")
    holder_drives(op1)
    before = op1.newest().rejected
    for i in range(30):
        forged = {"console": "op1", "epoch": op1.epoch, "seq": 10**9 + i, "sigma_y": -0.1, "control": "take"}
        op2.put(key_console="op1", **forged)  # on the holder's key: the router drops it
        op2.put(**forged)  # on its own key: the edge rejects the mismatch
        time.sleep(0.01)
    state = op1.wait_state(lambda s: s.rejected["identity"] >= before["identity"] + 30, "the forgeries counted")
    assert state.safety.lease_holder == "op1" and state.safety.state == "running"
    assert state.intent is not None and state.intent.epoch == op1.epoch and state.intent.seq < 10**9
    assert state.rejected["out_of_order"] == before["out_of_order"]  # the holder's own intents still go through
    loop = net.loop("r1")
    assert loop.active is not None and loop.active.sigma_y == 0.1
    # and the holder's e-stop, pressed now, latches
    op1.fields = {"estop": True}
    op1.wait_state(lambda s: s.safety.estop_latched and s.safety.estop_source == "op1", "op1's e-stop latched")
    op1.stop()


def test_a_viewer_cannot_mask_the_holders_departure_with_a_token_named_like_it(tmp_path: Path) -> None:
    """Issue 15, item 3: the viewer declares alive/console/op1; op1's token going away must still stop the robot."""
    with ExitStack() as stack:
        # A watchdog and lease far away: only the holder's token going away can stop the robot now.
        net = Net(tmp_path, stack, watchdog=10.0, lease_timeout=20.0)
        viewer = Console(net, "viewer1", token="op1")  # the router drops this token
        op1 = Console(net, "op1")
        holder_drives(op1)
        driving = viewer.wait_state(lambda s: s.safety.lease_holder == "op1", "op1 holding the lease")
        op1.stop()
        op1.token.undeclare()  # the holder leaves (as its session closing or dying does)
        state = viewer.wait_state(lambda s: s.seq > driving.seq and s.safety.lease_holder is None, "the lease released")
        assert "liveliness" in (state.safety.notice or "")
        assert net.loop("r1").watchdog_tripped


def test_a_watchers_estop_latches_but_it_can_neither_drive_nor_reset(net: Net) -> None:
    op1, viewer = Console(net, "op1"), Console(net, "viewer1")
    holder_drives(op1)
    accepted = net.loop("r1").inbox.accepted
    for _ in range(20):
        viewer.put(control="take", sigma_y=-0.1)  # its intents are denied by the router
    viewer.session.put(
        keys.estop("r1", "viewer1"), encode_estop(EStopRequest("viewer1", 1.0)), encoding="application/msgpack"
    )
    state = op1.wait_state(lambda s: s.safety.estop_latched, "the viewer's e-stop latched")
    assert state.safety.estop_source == "viewer1" and state.safety.lease_holder == "op1"
    loop = net.loop("r1")
    rejected, requests = loop.inbox.counters.snapshot(), loop.inbox.estop_requests
    for _ in range(20):
        viewer.put(reset=True)
    # A barrier instead of a sleep: a second e-stop put by the viewer after its resets, on a key it may use,
    # has reached the edge; the resets, sent before it over the same session and router, had as long.
    viewer.session.put(
        keys.estop("r1", "viewer1"), encode_estop(EStopRequest("viewer1", 2.0)), encoding="application/msgpack"
    )
    assert wait_for(lambda: loop.inbox.estop_requests > requests), "the viewer's second e-stop never arrived"
    assert loop.estop.latched
    # and the router, not the edge, stopped them: none of the viewer's intents reached the edge to be refused
    # as a non-holder's (which the edge counts: tests/test_edge_control_loop.py, "not_holder")
    after = loop.inbox.counters.snapshot()
    assert after["not_holder"] == rejected["not_holder"] and after["identity"] == rejected["identity"]
    assert all(i.console_id != "viewer1" for i in [net.loop("r1").active] if i is not None)
    assert net.loop("r1").inbox.accepted >= accepted  # (op1's keep arriving; none of the viewer's)
    assert "viewer1" not in {s.intent.console_id for s in op1.states if s.intent is not None}
    op1.fields = {"sigma_y": 0.0}
    time.sleep(0.1)
    op1.fields = {"sigma_y": 0.0, "reset": True}
    op1.wait_state(lambda s: not s.safety.estop_latched, "the holder's reset")
    op1.stop()


def test_a_robot_identity_cannot_publish_for_another_robot(net: Net) -> None:
    watcher = Console(net, "op2", robot="r1")
    first = watcher.newest()
    r2 = net.session("r2")
    forged = bytearray(b"forged")
    for _ in range(30):
        r2.put(keys.state("r1"), bytes(forged))
        time.sleep(0.01)
    token = r2.liveliness().declare_token(keys.robot_liveliness("r1"))
    watcher.wait_state(lambda s: s.seq > first.seq + 20, "more states of r1")
    assert watcher.foreign == 0  # nothing but r1's own, valid states arrived
    replies = list(watcher.session.liveliness().get(keys.robot_liveliness("r1"), timeout=2.0))
    assert len(replies) == 1  # only r1's own token
    token.undeclare()


def test_an_operator_commands_only_the_robots_it_was_given(net: Net) -> None:
    op1, op2 = Console(net, "op1", robot="r2"), Console(net, "op2", robot="r2")
    op1.drive(control="take", sigma_y=0.1)  # op1 may watch and command r1 only
    time.sleep(0.5)
    assert net.loop("r2").lease.holder is None and net.loop("r2").inbox.accepted == 0
    op1.stop()
    holder_drives(op2)


def test_wildcard_discovery_answers_only_for_robots_the_identity_may_watch(net: Net) -> None:
    def robots(identity: str) -> set[str]:
        session = net.session(identity)
        found: set[str] = set()
        for _ in range(3):  # the robots' queryables may still be propagating
            found = {
                decode_info(r.ok.payload.to_bytes()).robot_id
                for r in session.get(keys.all_info_queries(), timeout=2.0)
                if r.ok is not None
            }
            if found:
                break
        return found

    assert robots("viewer1") == {"r1"}
    assert robots("op2") == {"r1", "r2"}
