"""Helpers shared by the tests: free ports, Zenoh peers and edge configurations that stay on 127.0.0.1, polling
waits."""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
"""The project's real test data (../shared/data beside the checkout: stereo pairs too large to ship)."""


def require_data(path: Path) -> Path:
    """``path`` (under :data:`SHARED_DATA`) if it exists; else skip the calling test in a checkout without the
    data, but fail it in CI (``CI=true``), where a skip would count a test that never ran as passing."""
    if path.exists():
        return path
    message = f"real test data not found at {path} (../shared/data beside the checkout)"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{message}: CI must run this test", pytrace=False)
    pytest.skip(message)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _loopback_endpoint(where: int | str) -> str:
    """A port, or an endpoint that must already be ``tcp/127.0.0.1:<port>``: nothing leaves the machine."""
    endpoint = f"tcp/127.0.0.1:{where}" if isinstance(where, int) else where
    if not endpoint.startswith("tcp/127.0.0.1:"):
        raise ValueError(f"{endpoint!r}: tests only listen and connect on tcp/127.0.0.1")
    return endpoint


def loopback_peer_config(*, listen: int | str | None = None, connect: int | str | None = None) -> Any:
    """A ``zenoh.Config`` for a peer on 127.0.0.1 (listening and/or connecting), scouting off. ``listen`` and
    ``connect`` are a port or an endpoint ``tcp/127.0.0.1:<port>``."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps([_loopback_endpoint(listen)]))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps([_loopback_endpoint(connect)]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


def write_loopback_edge_config(
    path: Path, robot_id: str, port: int, *, edge: Mapping[str, float], regulator: Mapping[str, object]
) -> Path:
    """Write an edge TOML to ``path``: ``[edge]`` and ``[regulator]`` from the mappings, Zenoh listening on
    127.0.0.1:``port`` with scouting off."""

    def value(v: object) -> str:
        return json.dumps(v)  # numbers and strings are written the same in TOML

    lines = [
        f"robot_id = {value(robot_id)}",
        "[edge]",
        *(f"{k} = {value(v)}" for k, v in edge.items()),
        "[zenoh]",
        f'listen = ["tcp/127.0.0.1:{port}"]',
        "multicast_scouting = false",
        "gossip_scouting = false",
        "[regulator]",
        *(f"{k} = {value(v)}" for k, v in regulator.items()),
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def wait_for(condition: Callable[[], object], timeout: float = 20.0, *, interval: float = 0.01) -> bool:
    """Poll ``condition()`` every ``interval`` s until it is truthy; whether it became so within ``timeout`` s.

    The timeout only bounds a failing test on a loaded machine: it is never a measurement.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(interval)
    return bool(condition())


def wait_until(
    condition: Callable[[], object], what: str = "condition", timeout: float = 20.0, *, interval: float = 0.01
) -> None:
    """:func:`wait_for`, failing the test with ``what`` when the condition never came true."""
    if not wait_for(condition, timeout, interval=interval):
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


FAKE_CLOCK_PERIOD = 0.01
"""s. The loop period of the tick-by-tick rigs (100 Hz)."""


def fake_clock_loop(driver_class: Any, **edge: Any) -> tuple[Any, Any, Any, Any]:
    """A control loop to tick by hand on a fake clock: ``(config, driver, inbox, loop)``, the driver connected.

    ``edge`` overrides the ``[edge]`` table (defaults: 100 Hz, 0.1 s watchdog, 0.5 s lease, no delay check).
    """
    from robot_edge.config import EdgeConfig
    from robot_edge.control_loop import ControlLoop, Inbox
    from robot_edge.safety import RejectCounters, SequenceGate

    settings = {
        "control_rate": 1 / FAKE_CLOCK_PERIOD,
        "watchdog": 0.1,
        "lease_timeout": 0.5,
        "max_intent_delay": 0.0,
        **edge,
    }
    config = EdgeConfig.from_mapping({"edge": settings, "regulator": {"driver": "lag"}})
    driver = driver_class({}, config.robot, {})
    driver.connect()
    e = config.edge
    inbox = Inbox(RejectCounters(), SequenceGate(e.watchdog, e.max_intent_delay), 0.12)
    return config, driver, inbox, ControlLoop(config, driver, inbox)


async def press(pilot: Any, *keys: str, settle: float = 0.02) -> None:
    """Press ``keys`` in a Textual app under test through its public key path (``App.simulate_key``: the event a
    terminal's key press becomes) and give the app ``settle`` s after each.

    ``Pilot.press`` also waits, after each key, until the process looks idle (its CPU time nearly still), for up to
    a second twice; a test that runs an edge in the same process (a 100 Hz control thread, a simulation) never
    looks idle, so every key would cost two seconds. This helper leaves Textual's internals alone."""
    for key in keys:
        pilot.app.simulate_key(key)
        await pilot.pause(settle)
