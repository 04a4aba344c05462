"""Helpers shared by the loopback tests: free ports and Zenoh peers that stay on 127.0.0.1."""

from __future__ import annotations

import json
import socket
from typing import Any


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_peer_config(*, listen: int | None = None, connect: int | None = None) -> Any:
    """A ``zenoh.Config`` for a peer on 127.0.0.1 (listening and/or connecting), scouting off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    if listen is not None:
        conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{listen}"]))
    if connect is not None:
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{connect}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf
