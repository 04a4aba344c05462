"""``tetra router``: a Zenoh router in a Python session, for consoles and robots that connect as clients.

A Python session opened in mode "router" is a full Zenoh router (routing, authentication, access
control), so a lab needs no separate zenohd binary. The configurations in deploy/zenoh/ cover
user/password (router-secure.json5) and TLS with mutual authentication (router-tls.json5), both with
access control generated from an access policy (``--policy``, robot_edge/acl.py: per identity, per robot),
and plain TCP without authentication (router.json5, an open lab network only: it must be asked for with
``--open``, and the router logs a warning at every start).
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

from robot_edge.acl import AccessPolicy, PolicyError, access_control, apply, exposure, is_authenticated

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
            log.debug(
                "connected routers %d, peers %d",
                len(list(session.info.routers_zid())),
                len(list(session.info.peers_zid())),
            )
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
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="listen endpoint, e.g. tcp/0.0.0.0:7447 (repeatable; replaces the file's)",
    )
    parser.add_argument(
        "--set", action="append", default=[], metavar="PATH=JSON5", help="override one configuration value (repeatable)"
    )
    parser.add_argument(
        "--policy",
        type=Path,
        metavar="TOML",
        help="access policy (deploy/zenoh/access.example.toml): generates the access control",
    )
    parser.add_argument("--print-acl", action="store_true", help="print the generated access control and exit")
    parser.add_argument(
        "--open", action="store_true", help="allow a router that authenticates nobody (an open lab network)"
    )
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    try:
        policy = AccessPolicy.load(args.policy) if args.policy is not None else None
    except PolicyError as exc:
        parser.error(str(exc))
    if args.print_acl:
        if policy is None:
            parser.error("--print-acl needs --policy")
        print(json.dumps(access_control(policy), indent=2))
        return 0
    try:
        config = build_config(args.config, args.listen, args.set)
        if policy is not None:
            apply(config, policy)
    except ValueError as exc:
        parser.error(str(exc))
    open_door = exposure(config)
    if not is_authenticated(config):
        if open_door and not args.open:
            parser.error(
                f"this router authenticates nobody and {'; '.join(open_door)}: anyone who reaches it may "
                "command every robot. Use router-secure.json5 or router-tls.json5 with --policy, or pass "
                "--open for an open lab network"
            )
        if open_door:
            log.warning(
                "OPEN ROUTER (--open): no authentication, no access control, and %s: anyone who reaches "
                "it may drive the robots",
                "; ".join(open_door),
            )
        else:
            log.warning("router without authentication, reachable from this machine only")
    elif policy is None:
        log.warning("no --policy: the configuration's own access control applies")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        run_router(config, stop)
    except Exception as exc:  # a port in use or an unreadable certificate: say so, exit non-zero
        log.error("router failed: %s", exc)
        return 1
    return 0
