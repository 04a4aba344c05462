"""Can this console reach its Zenoh endpoints? A TCP probe that tells "refused" from "connecting".

Zenoh retries its connect endpoints in the background and says nothing about why a connection is not
up. While no peer is connected the console probes each ``tcp/`` or ``tls/`` endpoint with one plain TCP
connect (closed at once; Zenoh's own handshake is not attempted) so the link line can say *refused*
(nothing listens there), *unreachable* (no route) or *timed out* (a firewall drops the packets) instead
of a bare "connecting". Other protocols (udp, quic, unixsock) are not probed.
"""

from __future__ import annotations

import errno
import socket

PROBE_TIMEOUT = 0.5
"""s. Longest one probe waits for a TCP connect."""


def tcp_address(endpoint: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp/host:port`` or ``tls/host:port`` endpoint (Zenoh's ``#...`` and ``?...`` suffixes
    dropped; ``[v6]:port`` understood); None for other protocols or a malformed endpoint."""
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "tls") or not rest:
        return None
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return host.strip("[]"), int(port)


def probe(endpoint: str, timeout: float = PROBE_TIMEOUT) -> str:
    """ "reachable", "refused", "unreachable: <why>", "timed out" or "not probed" (another protocol)."""
    address = tcp_address(endpoint)
    if address is None:
        return "not probed"
    try:
        with socket.create_connection(address, timeout=timeout):
            return "reachable"
    except ConnectionRefusedError:
        return "refused"
    except TimeoutError:
        return "timed out"
    except OSError as exc:
        if exc.errno == errno.ECONNREFUSED:
            return "refused"
        return f"unreachable: {exc.strerror or exc}"


def probe_all(endpoints: tuple[str, ...], timeout: float = PROBE_TIMEOUT) -> str | None:
    """The worst probe over ``endpoints`` that were probed ("reachable" if one of them is); None if none was."""
    results = [r for r in (probe(e, timeout) for e in endpoints) if r != "not probed"]
    if not results:
        return None
    return "reachable" if "reachable" in results else results[0]
