"""Zenoh access-control rules generated per identity and per robot, from one small policy file.

Who may do what is decided by the router (Zenoh's ``access_control``), on key expressions and the
identity a client authenticated as: its user name (``transport/auth/usrpwd``) or the common name of its
TLS certificate. Protocol 2 puts the console's id into the keys it writes (``tetra/<id>/cmd/intent/<console>``,
``tetra/<id>/cmd/estop/<console>``, ``tetra/<id>/alive/console/<console>``), so a rule can say "identity
``op1`` writes only on keys ending in ``op1``", and the edge takes the console id from the key. Identity
and console id are then the same string: a console authenticated as ``op1`` runs with ``console_id = "op1"``.

The policy (TOML, deploy/zenoh/access.example.toml)::

    match = "usernames"        # or "cert_common_names" (TLS)
    estop = "watchers"         # who may put an e-stop: "watchers" (everyone allowed to watch) or "operators"
    [robots]                   # robot id = the identity its edge authenticates as
    tetra1 = "robot-tetra1"
    [operators]                # identity = the robots it may command (and watch)
    op1 = ["tetra1"]
    [viewers]                  # identity = the robots it may watch
    viewer1 = ["tetra1"]

What each role gets (everything else is denied, ``default_permission: "deny"``):

- robot ``r`` (identity R): puts ``tetra/r/state``, ``tetra/r/disparity``, ``tetra/r/sim/**``; serves
  ``tetra/r/q/**``; declares the token ``tetra/r/alive/robot``; subscribes to ``tetra/r/cmd/**`` and
  watches ``tetra/r/alive/console/*``. Nothing under another robot's id.
- operator O, for each of its robots ``r``: puts ``tetra/r/cmd/intent/O`` (and ``tetra/r/cmd/estop/O``),
  declares only the token ``tetra/r/alive/console/O``; watches ``tetra/r/**`` (state, maps, pose,
  queries, the robot's token).
- viewer V, for each of its robots: watches as an operator does; declares only ``tetra/r/alive/console/V``;
  puts ``tetra/r/cmd/estop/V`` when ``estop = "watchers"`` (on a physical robot whoever sees it may stop
  it), nothing else under ``cmd``.
- everyone with a robot may discover robots by their tokens (``tetra/*/alive/robot``) and by ``q/info``,
  but the router forwards only the tokens and replies of the robots the identity may watch.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common import keys

MATCH_CHOICES = ("usernames", "cert_common_names")
ESTOP_CHOICES = ("watchers", "operators")


class PolicyError(ValueError):
    """The access policy is invalid; the message names the entry."""


@dataclass(frozen=True)
class AccessPolicy:
    """Robots, operators and viewers by identity (see the module docstring)."""

    robots: Mapping[str, str] = field(default_factory=dict)
    """robot id -> the identity its edge authenticates as."""
    operators: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """identity -> robot ids it may command."""
    viewers: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """identity -> robot ids it may watch."""
    match: str = "usernames"
    estop: str = "watchers"

    def __post_init__(self) -> None:
        if self.match not in MATCH_CHOICES:
            raise PolicyError(f"match = {self.match!r}: allowed values are {', '.join(MATCH_CHOICES)}")
        if self.estop not in ESTOP_CHOICES:
            raise PolicyError(f"estop = {self.estop!r}: allowed values are {', '.join(ESTOP_CHOICES)}")
        seen: dict[str, str] = {}
        for robot_id, identity in self.robots.items():
            _check(f"robots.{robot_id}", robot_id)
            _check(f"robots.{robot_id}", identity)
            if identity in seen:
                raise PolicyError(f"robots.{robot_id}: identity {identity!r} is already {seen[identity]}")
            seen[identity] = f"robot {robot_id}"
        for table in ("operators", "viewers"):
            for identity, robots in getattr(self, table).items():
                _check(f"{table}.{identity}", identity)
                if identity in seen:
                    raise PolicyError(f"{table}.{identity}: identity {identity!r} is already {seen[identity]}")
                seen[identity] = table[:-1]
                if isinstance(robots, str) or not all(isinstance(r, str) for r in robots):
                    raise PolicyError(f"{table}.{identity}: expected a list of robot ids")
                for robot_id in robots:
                    if robot_id not in self.robots:
                        raise PolicyError(f"{table}.{identity}: robot {robot_id!r} is not in [robots]")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> AccessPolicy:
        unknown = sorted(set(data) - {"robots", "operators", "viewers", "match", "estop"})
        if unknown:
            raise PolicyError(f"unknown key {unknown[0]!r} (allowed: robots, operators, viewers, match, estop)")
        return cls(
            robots=dict(data.get("robots", {})),
            operators={k: tuple(v) if isinstance(v, list) else v for k, v in data.get("operators", {}).items()},
            viewers={k: tuple(v) if isinstance(v, list) else v for k, v in data.get("viewers", {}).items()},
            match=data.get("match", "usernames"),
            estop=data.get("estop", "watchers"),
        )

    @classmethod
    def load(cls, path: str | Path) -> AccessPolicy:
        try:
            with open(path, "rb") as fh:
                return cls.from_mapping(tomllib.load(fh))
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise PolicyError(f"access policy {str(path)!r}: {exc}") from None


def _check(where: str, name: object) -> None:
    if not isinstance(name, str):
        raise PolicyError(f"{where}: {name!r} is not a string")
    try:
        keys.check_robot_id(name)
    except ValueError as exc:
        raise PolicyError(f"{where}: {exc}") from None


def _rule(
    rule_id: str, flows: list[str], messages: list[str], key_exprs: list[str], permission: str = "allow"
) -> dict[str, Any]:
    return {"id": rule_id, "permission": permission, "flows": flows, "messages": messages, "key_exprs": key_exprs}


WATCH_DECLARE = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]


def _watch_rules(prefix: str, robots: tuple[str, ...]) -> list[dict[str, Any]]:
    """A console's right to watch ``robots`` (and to discover robots)."""
    watched = [
        f"{keys.robot_prefix(r)}/{tail}"
        for r in robots
        for tail in ("state", "disparity", "sim/**", "q/**", "alive/robot")
    ]
    return [
        _rule(
            f"{prefix}-watch",
            ["ingress"],
            WATCH_DECLARE,
            [*watched, keys.all_robots_liveliness(), keys.all_info_queries()],
        ),
        _rule(f"{prefix}-deliver", ["egress"], ["put", "delete", "reply", "liveliness_token"], watched),
        # the robot's subscriptions to cmd/**, so that the console's publishers know someone listens
        _rule(
            f"{prefix}-see-subscribers",
            ["egress"],
            ["declare_subscriber", "declare_queryable"],
            [f"{keys.robot_prefix(r)}/{tail}" for r in robots for tail in ("cmd/**", "q/**")],
        ),
    ]


def access_control(policy: AccessPolicy) -> dict[str, Any]:
    """The ``access_control`` section of a router configuration for ``policy``."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def subject(identity: str, rule_ids: list[str]) -> None:
        subjects.append({"id": identity, policy.match: [identity]})
        policies.append({"rules": rule_ids, "subjects": [identity]})

    for robot_id, identity in policy.robots.items():
        p = keys.robot_prefix(robot_id)
        own = [f"{p}/state", f"{p}/disparity", f"{p}/sim/**"]
        group = [
            _rule(f"{identity}-publish", ["ingress"], ["put", "delete"], own),
            _rule(f"{identity}-serve", ["ingress"], ["declare_queryable", "reply"], [f"{p}/q/**"]),
            _rule(f"{identity}-token", ["ingress"], ["liveliness_token"], [keys.robot_liveliness(robot_id)]),
            _rule(f"{identity}-listen", ["ingress"], ["declare_subscriber"], [f"{p}/cmd/**"]),
            _rule(
                f"{identity}-watch-consoles",
                ["ingress"],
                ["declare_liveliness_subscriber", "liveliness_query"],
                [keys.console_liveliness_all(robot_id)],
            ),
            _rule(
                f"{identity}-receive",
                ["egress"],
                ["put", "query", "liveliness_token"],
                [f"{p}/cmd/**", f"{p}/q/**", keys.all_info_queries(), keys.console_liveliness_all(robot_id)],
            ),
            # A publisher sends only while it knows a matching subscriber (write-side filtering): the
            # robot must see who subscribes to its keys, or it would never send its state.
            _rule(f"{identity}-see-subscribers", ["egress"], ["declare_subscriber"], [f"{p}/**"]),
        ]
        rules += group
        subject(identity, [r["id"] for r in group])

    for table in ("operators", "viewers"):
        for identity, robots in getattr(policy, table).items():
            group = _watch_rules(identity, robots) if robots else []
            mine = [keys.console_liveliness(r, identity) for r in robots]
            if mine:
                group.append(_rule(f"{identity}-token", ["ingress"], ["liveliness_token"], mine))
            puts: list[str] = []
            if table == "operators":
                puts += [keys.intent(r, identity) for r in robots]
            if table == "operators" or policy.estop == "watchers":
                puts += [keys.estop(r, identity) for r in robots]
            if puts:
                group.append(_rule(f"{identity}-command", ["ingress"], ["put"], puts))
            rules += group
            if group:
                subject(identity, [r["id"] for r in group])

    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _config_get(config: Any, path: str) -> Any:
    try:
        return json.loads(config.get_json(path))
    except Exception:  # an absent key
        return None


def is_authenticated(config: Any) -> bool:
    """True if a ``zenoh.Config`` authenticates (user/password, or TLS with mutual authentication)."""
    usrpwd = _config_get(config, "transport/auth/usrpwd") or {}
    mtls = _config_get(config, "transport/link/tls/enable_mtls") is True
    return bool(usrpwd.get("dictionary_file") or usrpwd.get("user")) or mtls


LOOPBACK_HOSTS = ("127.", "localhost", "[::1]")


def exposure(config: Any) -> list[str]:
    """Why an unauthenticated session with this config is reachable from beyond this machine (empty: it is not).

    A session that only listens on and connects to loopback addresses, without scouting, is reachable
    by local processes only; anything else (a non-loopback or unspecified listen address, the default
    listen endpoints of a peer or router, multicast scouting) is an open door on the network.
    """
    reasons: list[str] = []
    mode = _config_get(config, "mode") or "peer"
    listen = _config_get(config, "listen/endpoints")
    if isinstance(listen, dict):  # per-mode endpoints
        listen = listen.get(mode)
    if listen is None and mode in ("peer", "router"):
        reasons.append(f"a {mode} listens on every interface by default")
    for endpoint in listen or []:
        host = str(endpoint).split("/", 1)[-1]
        if not host.startswith(LOOPBACK_HOSTS):
            reasons.append(f"listens on {endpoint}")
    connect = _config_get(config, "connect/endpoints")
    if isinstance(connect, dict):
        connect = connect.get(mode)
    for endpoint in connect or []:
        host = str(endpoint).split("/", 1)[-1]
        if not host.startswith(LOOPBACK_HOSTS):
            reasons.append(f"connects to {endpoint}")
    if _config_get(config, "scouting/multicast/enabled") is not False:
        reasons.append("multicast scouting is on")
    return reasons


def apply(config: Any, policy: AccessPolicy) -> None:
    """Replace the access control of a ``zenoh.Config`` by the rules generated for ``policy``."""
    config.insert_json5("access_control", json.dumps(access_control(policy)))
