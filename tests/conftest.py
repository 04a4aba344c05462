"""Fixtures shared by the test modules (helpers without pytest's injection live in tests/support.py and
tests/sessions.py)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import settings

from tests.sessions import Collector
from tests.support import free_port, loopback_peer_config, wait_for

# No timing thresholds in the suite (the machines are shared and noisy): hypothesis's per-example deadline is one,
# and it failed a pure-arithmetic property under load. Every property test runs without it.
settings.register_profile("tetra", deadline=None)
settings.load_profile("tetra")


@pytest.fixture()
def zenoh_pair() -> Iterator[tuple[Any, Any]]:
    """(publisher side, recorder side): two peers over tcp/127.0.0.1 on a free port."""
    import zenoh

    port = free_port()
    with zenoh.open(loopback_peer_config(listen=port)) as a, zenoh.open(loopback_peer_config(connect=port)) as b:
        yield a, b


@pytest.fixture()
def network() -> Iterator[tuple[Any, Any, Collector]]:
    """(replay session, watcher session, collector subscribed to every robot key on the watcher)."""
    import zenoh

    port = free_port()
    with zenoh.open(loopback_peer_config(listen=port)) as a, zenoh.open(loopback_peer_config(connect=port)) as b:
        collector = Collector()
        sub = b.declare_subscriber("tetra/**", collector)
        probe = "tetra/probe/x"
        assert wait_for(lambda: (a.put(probe, b"p"), any(k == probe for k, _, _ in collector.items))[1])
        yield a, b, collector
        sub.undeclare()
