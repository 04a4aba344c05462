"""End-to-end across processes: a router, the edge and a headless console, each its own process, on loopback.

What a lab sees when things fail for real: a console killed with SIGKILL, an edge killed and restarted,
a router restarted. The test process watches the robot's state through its own Zenoh client session.
Conditions are awaited with generous timeouts (no timing thresholds: the machine is shared); the times
measured are printed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from common import keys
from common.protocol import ProtocolError, RobotState, decode_state
from tests.support import free_port

pytestmark = pytest.mark.slow

ROBOT = "e2e1"
REST = 0.5  # bar, pressure.offset: every PMA of a straight limb
TIMEOUT = 30.0


class Proc:
    """A child process whose output lines are collected by a thread."""

    def __init__(self, name: str, argv: list[str]) -> None:
        self.name = name
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._lock:
                self.lines.append(line.rstrip("\n"))

    def last_line(self, prefix: str = "t=") -> str:
        with self._lock:
            for line in reversed(self.lines):
                if line.startswith(prefix):
                    return line
        return ""

    def output(self) -> str:
        with self._lock:
            return "\n".join(self.lines[-40:])

    def stop(self, sig: int = signal.SIGINT) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(15)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        return self.popen.returncode


def tetra(*args: str) -> list[str]:
    return [sys.executable, "-m", "tetra", *args]


class StateWatch:
    """The newest robot state, from a Zenoh client session of the test's own (callback stores only)."""

    def __init__(self, session: Any) -> None:
        self._lock = threading.Lock()
        self._state: RobotState | None = None
        self._received = 0.0
        session.declare_subscriber(keys.state(ROBOT), self._on_state)

    def _on_state(self, sample: Any) -> None:
        try:
            state = decode_state(sample.payload.to_bytes())
        except ProtocolError:
            return
        with self._lock:
            self._state, self._received = state, time.monotonic()

    def fresh(self, max_age: float = 1.0) -> RobotState | None:
        with self._lock:
            if self._state is not None and time.monotonic() - self._received < max_age:
                return self._state
            return None


def wait_until(
    what: str, condition: Callable[[], bool], timeout: float = TIMEOUT, context: Callable[[], str] = lambda: ""
) -> float:
    """Wait for ``condition``; return how long it took. Fails with ``what`` and some context."""
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if condition():
            return time.monotonic() - start
        time.sleep(0.02)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}\n{context()}")


def driving(state: RobotState | None, console_id: str) -> bool:
    return (
        state is not None
        and state.safety.lease_holder == console_id
        and state.gait.mode == "forward"
        and state.gait.rho3 > 0.02
        and not state.safety.watchdog_tripped
    )


def at_rest(state: RobotState | None) -> bool:
    return state is not None and state.safety.watchdog_tripped and all(abs(p - REST) < 1e-6 for p in state.pressures)


class System:
    """Router, edge (client of the router, lag regulators) and headless console (client) as processes."""

    def __init__(self, tmp: Path) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.tmp = tmp
        self.track = tmp / "forward.csv"
        self.track.write_text("t,sigma_x,sigma_y,deadman\n0.0,0.0,0.08,1\n36000.0,0.0,0.08,1\n")
        self.edge_config = tmp / "robot.toml"
        self.edge_config.write_text(
            f'robot_id = "{ROBOT}"\n[edge]\ncontrol_rate = 100.0\nstate_rate = 20.0\nwatchdog = 0.3\n'
            f'[zenoh]\nmode = "client"\nconnect = ["{self.endpoint}"]\nmulticast_scouting = false\n'
            f'gossip_scouting = false\nlink_lease = 1.0\n[regulator]\ndriver = "lag"\n'
        )
        self.console_id = "e2e-console"
        self.router: Proc | None = None
        self.edge: Proc | None = None
        self.console: Proc | None = None

    def start_router(self) -> None:
        self.router = Proc(
            "router",
            tetra(
                "router",
                "--listen",
                self.endpoint,
                "--set",
                "scouting/gossip/enabled=false",
                "--set",
                "transport/link/tx/lease=1000",
            ),
        )

    def start_edge(self) -> None:
        self.edge = Proc("edge", tetra("edge", "--config", str(self.edge_config)))

    def start_console(self) -> None:
        self.console = Proc(
            "console",
            tetra(
                "console",
                "--headless",
                "--robot",
                ROBOT,
                "--mode",
                "client",
                "--connect",
                self.endpoint,
                "--console-id",
                self.console_id,
                "--input",
                "replay",
                "--track",
                str(self.track),
            ),
        )

    def context(self) -> str:
        return "\n".join(
            f"--- {p.name} (exit {p.popen.poll()}):\n{p.output()}"
            for p in (self.router, self.edge, self.console)
            if p is not None
        )

    def observer_config(self) -> Any:
        config = zenoh.Config()
        config.insert_json5("mode", '"client"')
        config.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
        config.insert_json5("connect/exit_on_failure", "false")
        config.insert_json5("connect/timeout_ms", "-1")
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "false")
        return config

    def stop(self) -> None:
        for proc in (self.console, self.edge, self.router):
            if proc is not None:
                proc.stop()


@pytest.fixture
def system(tmp_path: Path) -> Iterator[System]:
    system = System(tmp_path)
    system.start_router()
    time.sleep(0.5)  # the router's listen socket; the others retry anyway
    system.start_edge()
    system.start_console()
    try:
        yield system
    finally:
        system.stop()


def console_says(system: System, *fragments: str) -> Callable[[], bool]:
    def check() -> bool:
        assert system.console is not None
        line = system.console.last_line()
        return all(f in line for f in fragments)

    return check


def test_console_killed_with_sigkill_brings_the_robot_to_rest(system: System) -> None:
    with zenoh.open(system.observer_config()) as session:
        watch = StateWatch(session)
        wait_until(
            "the console to drive the robot forward",
            lambda: driving(watch.fresh(), system.console_id),
            context=system.context,
        )
        assert system.console is not None
        system.console.popen.kill()  # SIGKILL: no clean close, no last message
        took = wait_until("the edge to bring the robot to rest", lambda: at_rest(watch.fresh()), context=system.context)
        print(f"console SIGKILL -> all 12 PMAs at rest in {took:.3f} s (watchdog 0.3 s plus the gait's ramp)")
        state = watch.fresh()
        assert state is not None and state.safety.lease_holder in (None, system.console_id)


def test_edge_killed_and_restarted_console_reconnects_and_drives_again(system: System) -> None:
    wait_until(
        "the console to drive",
        console_says(system, "robot=online", "control=yes", "mode=forward"),
        context=system.context,
    )
    assert system.edge is not None
    system.edge.popen.kill()
    wait_until("the console to show the robot offline", console_says(system, "robot=offline"), context=system.context)
    system.start_edge()
    took = wait_until(
        "the console to drive again",
        console_says(system, "robot=online", "control=yes", "mode=forward"),
        context=system.context,
    )
    print(f"edge restart -> console drives again {took:.2f} s after the new edge was started")


def test_router_restart_both_sides_recover(system: System) -> None:
    wait_until(
        "the console to drive",
        console_says(system, "robot=online", "control=yes", "mode=forward"),
        context=system.context,
    )
    assert system.router is not None
    system.router.stop(signal.SIGTERM)
    wait_until("the console to show the robot offline", console_says(system, "robot=offline"), context=system.context)
    system.start_router()
    took = wait_until(
        "both sides to recover through the new router",
        console_says(system, "robot=online", "control=yes", "mode=forward"),
        context=system.context,
    )
    print(f"router restart -> console drives again {took:.2f} s after the new router was started")
