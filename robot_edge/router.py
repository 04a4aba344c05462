"""``tetra router``: a Zenoh router in a Python session, for consoles and robots that connect as clients.

A Python session opened in mode "router" is a full Zenoh router (routing, authentication, access
control), so a lab needs no separate zenohd binary. The configurations in deploy/zenoh/ cover plain TCP
(router.json5), user/password with access control (router-secure.json5) and TLS with mutual
authentication (router-tls.json5).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

log = logging.getLogger("tetra.router")


def build_config(config_file: Path | None, listen: Sequence[str], overrides: Sequence[str]) -> Any:
    """A ``zenoh.Config`` in router mode from an optional JSON5 file, listen endpoints and overrides.

    ``overrides`` are ``path=json5-value`` strings, e.g. ``transport/link/tx/lease=1000``.
    Raises ValueError with the offending item for a missing file or a bad override.
    """
    import zenoh

    if config_file is not None:
        if not config_file.is_file():
            raise ValueError(f"router config {str(config_file)!r} does not exist")
        config = zenoh.Config.from_file(str(config_file))
    else:
        config = zenoh.Config()
        config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("mode", '"router"')
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"override {item!r}: expected path=json5-value")
        try:
            config.insert_json5(key, value)
        except Exception as exc:  # zenoh raises its own error type for a bad path or value
            raise ValueError(f"override {item!r}: {exc}") from exc
    return config


def run_router(config: Any, stop: threading.Event) -> None:
    """Open the router session and keep it until ``stop`` is set; the session is always closed."""
    import zenoh

    with zenoh.open(config) as session:
        log.info("router %s up; listening on %s", session.zid(), _listen_endpoints(config))
        while not stop.wait(5.0):
            log.debug("connected routers %d, peers %d", len(list(session.info.routers_zid())),
                      len(list(session.info.peers_zid())))
    log.info("router closed")


def _listen_endpoints(config: Any) -> str:
    try:
        return str(config.get_json("listen/endpoints"))
    except Exception:  # older bindings have no get_json; the endpoints are only for the log line
        return "(see config)"


def main(argv: list[str]) -> int:
    """Entry point of ``tetra router``."""
    parser = argparse.ArgumentParser(prog="tetra router", description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, help="Zenoh JSON5 configuration (see deploy/zenoh/)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="listen endpoint, e.g. tcp/0.0.0.0:7447 (repeatable; replaces the file's)")
    parser.add_argument("--set", action="append", default=[], metavar="PATH=JSON5",
                        help="override one configuration value (repeatable)")
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        config = build_config(args.config, args.listen, args.set)
    except ValueError as exc:
        parser.error(str(exc))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        run_router(config, stop)
    except Exception as exc:  # a port in use or an unreadable certificate: say so, exit non-zero
        log.error("router failed: %s", exc)
        return 1
    return 0
