"""One ``[zenoh]`` settings class and one builder of a Zenoh session configuration, for every process.

The edge, the console, the recorder, the replayer and the router all build their ``zenoh.Config`` here: a JSON5 file
first (deploy/zenoh/: TLS, user/password), then the table's keys, then any ``--set key=json5`` overrides (the escape
hatch Zenoh's own examples have, e.g. ``--set transport/link/tx/lease=1000``). A missing file and a bad override are
:class:`common.config.ConfigError` s naming the item.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

from common.config import ConfigError, Section, between

ZenohMode = Literal["peer", "client", "router"]

CONNECT_RETRY: Mapping[str, str] = {
    # open even when the robot or router is not there yet, and keep retrying: a console must start (and say
    # "offline") without the robot, and find it when it comes
    "connect/exit_on_failure": "false",
    # keep retrying the endpoints in the background (timeout -1; 0 would mean "never retry"), quickly enough
    # that a robot that starts late or restarts is found again within about a second
    "connect/timeout_ms": "-1",
    "connect/retry": '{"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}',
}
"""Keys that make a session keep retrying its connect endpoints (the console's and the recorder's)."""


class ZenohSettings(Section, frozen=True):
    """The ``[zenoh]`` table: how a process joins the Zenoh network (the same keys on both sides)."""

    SECTION: ClassVar[str] = "zenoh"

    mode: ZenohMode = "peer"
    """"peer", "client" or "router" (a Python session in router mode is a full router)."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on, e.g. "tcp/0.0.0.0:7447"."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to (a router, or peers). Zenoh keeps retrying them where the process asks it to."""
    multicast_scouting: bool = True
    """Discover peers by UDP multicast on the LAN. Off for tests and for routed deployments."""
    gossip_scouting: bool = True
    """Learn about peers from other peers."""
    config_file: str = ""
    """A Zenoh JSON5 configuration (deploy/zenoh/) loaded first; the keys above are applied on top.
    Relative paths are relative to the TOML file. "" = none."""
    link_lease: Annotated[float, between(0.1, 600.0, "s")] = 1.0
    """s. Zenoh transport lease: how soon a frozen or cut-off peer (and its liveliness token) is seen
    gone. Zenoh's default is 10 s; 1 s keeps the console-loss stop under a second."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("listen", "connect"):
            for i, endpoint in enumerate(getattr(self, name)):
                if "/" not in endpoint:
                    raise ConfigError(f"zenoh.{name}[{i}] = {endpoint!r}: expected an endpoint like 'tcp/host:port'")


class ConsoleZenohSettings(ZenohSettings, frozen=True):
    """The console's ``[zenoh]`` table: the same keys, no router mode, and explicit endpoints by default
    (scouting off: a console that finds a robot by multicast could take control of the wrong one)."""

    mode: Literal["peer", "client"] = "peer"
    """"peer" (direct or on one LAN) or "client" (through a router)."""
    multicast_scouting: bool = False
    """Find peers by UDP multicast on the LAN. Off by default: explicit endpoints are predictable."""
    gossip_scouting: bool = False
    """Learn about peers from other peers."""


def resolve_path(path: str, base_dir: Path | None) -> Path:
    """A path from a configuration file, relative to that file's folder unless absolute."""
    p = Path(path).expanduser()
    return p if p.is_absolute() or base_dir is None else base_dir / p


def zenoh_config(
    settings: ZenohSettings,
    *,
    base_dir: Path | None = None,
    overrides: Iterable[str] = (),
    extra: Mapping[str, str] | None = None,
) -> Any:
    """The ``zenoh.Config`` of ``settings``: its JSON5 file (relative to ``base_dir``), then its keys, then
    ``extra`` (path -> JSON5, e.g. :data:`CONNECT_RETRY`), then ``overrides`` (``path=json5`` strings)."""
    import zenoh

    if settings.config_file:
        path = resolve_path(settings.config_file, base_dir)
        if not path.is_file():
            raise ConfigError(f"zenoh.config_file = {settings.config_file!r}: no such file ({path})")
        conf = zenoh.Config.from_file(str(path))
    else:
        conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(settings.mode))
    if settings.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(settings.listen)))
    if settings.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(settings.connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(settings.multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(settings.gossip_scouting))
    conf.insert_json5("transport/link/tx/lease", str(round(settings.link_lease * 1000)))
    for key, value in (extra or {}).items():
        conf.insert_json5(key, value)
    apply_overrides(conf, overrides)
    return conf


def apply_overrides(conf: Any, overrides: Iterable[str]) -> None:
    """Apply ``path=json5-value`` strings (``--set``) to a ``zenoh.Config``; ConfigError names a bad one."""
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected path=json5-value, e.g. transport/link/tx/lease=1000")
        try:
            conf.insert_json5(key, value)
        except Exception as exc:  # zenoh raises its own error type for a bad path or value
            raise ConfigError(f"--set {item!r}: {exc}") from exc


def add_set_argument(parser: argparse.ArgumentParser) -> None:
    """``--set path=json5`` (repeatable): a Zenoh configuration key applied last."""
    parser.add_argument(
        "--set",
        dest="zenoh_set",
        action="append",
        default=[],
        metavar="PATH=JSON5",
        help="a Zenoh configuration key, applied last, e.g. --set transport/link/tx/lease=1000 (repeatable)",
    )


def loopback(*, listen: Sequence[int] = (), connect: Sequence[int] = (), mode: ZenohMode = "peer") -> ZenohSettings:
    """Settings for a session on 127.0.0.1 with scouting off (tests, benches and the demo)."""
    return ZenohSettings(
        mode=mode,
        listen=tuple(f"tcp/127.0.0.1:{p}" for p in listen),
        connect=tuple(f"tcp/127.0.0.1:{p}" for p in connect),
        multicast_scouting=False,
        gossip_scouting=False,
    )
