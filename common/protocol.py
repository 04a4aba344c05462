"""The wire protocol between consoles and the edge: msgpack message schemas with a schema version.

Every message is one msgpack **map with string keys**. ``encode_*`` turns a dataclass into bytes;
``decode_*`` turns bytes from the network back into the dataclass and validates everything on the way
(size, msgpack syntax, schema version, known and required fields, types, finiteness, ranges, lengths).
Anything wrong raises :class:`ProtocolError` with a machine-readable :class:`Reason` and a message that
names the field, so the edge can count rejections by reason and a client author can see what was wrong.

The field-by-field description with units, for authors of clients in other languages, is
docs/protocol.md; keep the two in step (the tests decode the document's examples).

Time. ``Intent.sent`` is the console's own clock (s). The edge never compares it with its own clock:
cross-machine clocks are not trusted for anything but reporting. The edge measures an intent's age by
its own receive time and orders intents by ``(epoch, seq)``. ``RobotState.time`` is the edge's
monotonic clock (s), again only for reporting and for ordering states.

This module is pure (no I/O, no clock, no threads) so that both sides and the tests share it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Final

import msgpack

from common.keys import check_robot_id

SCHEMA_VERSION: Final = 2
"""Version of every schema in this module. A message with another version is rejected (``schema``).

2: intents moved to the console's own key ``tetra/<id>/cmd/intent/<console>`` (the edge takes the
console id from the key, the router's rules bind it to the authenticated identity), the e-stop key
``tetra/<id>/cmd/estop/<console>`` was added, and maps with a key twice are undecodable."""

UPGRADE_HINT: Final = (
    "protocol 2 puts intents on tetra/<id>/cmd/intent/<console> (docs/protocol.md): update this client"
)
"""Appended to the ``schema`` rejection of a protocol 1 message, and to the edge's notice about one."""

MAX_INTENT_BYTES: Final = 1024
"""Largest intent payload accepted (bytes). A full intent is about 200 bytes."""
MAX_STATE_BYTES: Final = 64 * 1024
"""Largest state payload accepted (bytes)."""
MAX_REPLY_BYTES: Final = 256 * 1024
"""Largest queryable reply accepted (bytes)."""

SIGMA_LIMIT: Final = 1.0
"""Absolute bound of a stick value on the wire. The edge narrows it to the robot's
``joystick.sigma_max`` (0.12 in the paper, Sec. V-B) through ``decode_intent(..., sigma_max=...)``."""
SEQ_LIMIT: Final = 2**63
"""Sequence numbers are integers in [0, 2**63)."""
EPOCH_LIMIT: Final = 2**32
"""Epochs are integers in [0, 2**32)."""
TIME_LIMIT: Final = 1e12
"""s. Bound on the magnitude of any time stamp on the wire (about 31 700 years)."""
ORIENTATION_COUNT: Final = 12
"""The 12 rotations of the tetrahedron onto itself (common/remap.py); indices 0..11, 0 = as built."""
PRESSURE_COUNT: Final = 12
"""Four limbs of three PMAs."""
LIMB_COUNT: Final = 4
PRESSURE_LIMIT: Final = 10.0
"""bar. No pressure on the wire is above this (the supply is 10 bar, Sec. VI-A)."""
MAX_TEXT: Final = 300
"""Longest free-text string (errors, notices) in characters."""
CONTROLLERS: Final = ("yaw_rate", "roll")
"""The edge's closed-loop controllers a state may name in ``gait.controllers`` (robot_edge.steering)."""
MAX_ERRORS: Final = 16
"""Most error strings one state carries (the newest ones)."""
MAX_STATUS_ITEMS: Final = 32
"""Most entries in a device status map (camera, vision)."""
MAX_NAME: Final = 64
"""Longest short name (modes, device names, status keys) in characters."""

COG_SHIFT_CHOICES: Final = ("auto", "on", "off")
"""Intent ``cog_shift``: Sec. IV-D shift of Limb1 toward the direction of travel."""
MANOEUVRE_CHOICES: Final = ("correct_left", "correct_right", "lift")
"""Intent ``manoeuvre`` (or nil): Sec. V-F orientation correction and self-lift."""
CONTROL_CHOICES: Final = ("keep", "take", "release")
"""Intent ``control``: keep (default), ask for the control lease, give it up."""
ASSIST_ACTIONS: Final = ("off", "none", "slow", "stop", "limit", "aside", "override")
"""State ``assist.action``: what the driving assistance did to the last forward command (docs/protocol.md)."""
ASSIST_CAUSES: Final = ("obstacle", "ledge", "no_vision", "stale_vision", "uncalibrated", "no_floor_model")
"""State ``assist.cause`` (or nil): why it acted."""
SAFETY_STATES: Final = ("starting", "rest", "running", "stopping", "estop", "fault", "shutdown")
"""State ``safety.state``: what the edge's safety layer is doing (docs/safety.md)."""


class Reason(StrEnum):
    """Why an incoming message was rejected. The edge counts every rejection under one of these."""

    UNDECODABLE = "undecodable"
    """Not msgpack, truncated, trailing bytes, or not a map with string keys."""
    SIZE = "size"
    """Payload larger than the schema allows, or an array of the wrong length, or a string too long."""
    SCHEMA = "schema"
    """Missing or unknown schema version."""
    FIELD = "field"
    """A required field is missing or an unknown field is present."""
    TYPE = "type"
    """A field has the wrong type (e.g. a string where a number belongs, an int where a bool belongs)."""
    NON_FINITE = "non_finite"
    """A number is NaN or infinite."""
    RANGE = "range"
    """A number or a choice is outside its allowed set."""
    DUPLICATE = "duplicate"
    """Edge only: the same (epoch, seq) as the last accepted intent of that console."""
    OUT_OF_ORDER = "out_of_order"
    """Edge only: a sequence number below the last accepted one, or an old epoch."""
    STALE = "stale"
    """Edge only: the intent was older than the allowed age (edge receive time) when a tick came to use it."""
    NOT_HOLDER = "not_holder"
    """Edge only: a drive intent from a console that does not hold the control lease."""
    IDENTITY = "identity"
    """Edge only: the message's ``console`` differs from the console id in the key it arrived on."""
    ENCODING = "encoding"
    """Edge only: the sample's Zenoh encoding is neither application/msgpack nor unset."""


class ProtocolError(ValueError):
    """A message failed validation. ``reason`` says why (for counters); the text names the field."""

    def __init__(self, reason: Reason, message: str) -> None:
        super().__init__(f"{reason.value}: {message}")
        self.reason = reason
        self.detail = message
        self.estop = False
        """Set by :func:`decode_intent`: the rejected map had ``estop`` true (the edge latches anyway)."""


# ---------------------------------------------------------------------------------------------------
# messages


@dataclass(frozen=True, slots=True)
class Intent:
    """The operator's intent, console -> edge on ``keys.intent(robot_id, console_id)``, at a fixed rate (50 Hz).

    A console sends it at a fixed rate even when the stick is still: the stream is the heartbeat that
    keeps the edge's watchdog satisfied.
    """

    seq: int
    """Sequence number, strictly increasing within one epoch of one console, [0, 2**63)."""
    sent: float
    """s. The console's clock when it sent the intent. Reported back in state; never compared with the
    edge's clock."""
    console_id: str
    """The sender's id (1-64 of A-Z a-z 0-9 _ -), the same id as in its key and its liveliness token."""
    epoch: int
    """[0, 2**32). A number the console draws at random when it starts, so that a restarted console's
    sequence numbers (from 0 again) are not mistaken for old ones."""
    sigma_x: float = 0.0
    """Stick x (Sec. V-B), [-sigma_max, sigma_max]: turn (x) in the gait-joystick map of eq. (10)."""
    sigma_y: float = 0.0
    """Stick y (Sec. V-B), [-sigma_max, sigma_max]: forward (+) / backward (-)."""
    estop: bool = False
    """True while the operator's e-stop is pressed. Latches the edge's e-stop (any console may do it)."""
    reset: bool = False
    """Rising edge (false -> true as seen by the edge) clears a latched e-stop, only from the lease
    holder, only with the e-stop released and the stick inside the dead zone."""
    cog_shift: str = "auto"
    """"auto" | "on" | "off": the CoG shift of Sec. IV-D."""
    orientation: int = 0
    """0..11: which of the 12 tetrahedral orientations the robot is in (limb remapping, Sec. V-E).
    Absolute, so a lost intent changes nothing."""
    manoeuvre: str | None = None
    """None | "correct_left" | "correct_right" | "lift": orientation correction (Sec. V-F) or self-lift."""
    control: str = "keep"
    """"keep" | "take" | "release": the control lease (docs/safety.md)."""
    controllers: tuple[str, ...] | None = None
    """The edge's closed-loop controllers the operator allows (robot_edge.steering, beyond the paper): a subset of
    :data:`CONTROLLERS` in that order; None (absent on the wire): every controller the edge's ``[steering]``
    switches on. The edge runs those both configured and allowed (``gait.controllers`` in the state says which)."""
    assist: bool | None = None
    """The edge's driving assistance (speed and ledge guards, robot_edge/assist.py): True on, False off, None the
    edge's default (``assist.engaged``). Only sent when not None, so an edge without it reads the intent as before."""
    ledge_override: bool = False
    """True while the operator deliberately drives over a ledge the ledge guard stops at (a planned fall, Fig. 9).
    Only sent when true."""


@dataclass(frozen=True, slots=True)
class EStopRequest:
    """An e-stop request, console -> edge on ``keys.estop(robot_id, console_id)``.

    Any put on that key latches the e-stop, whatever its payload (an undecodable one is counted and
    still latches): whoever may put there may stop the robot (docs/safety.md). Send it once per press,
    and keep ``estop`` true in the intents while the button is held.
    """

    console_id: str
    """The sender's id, as in the key."""
    sent: float = 0.0
    """s. The console's clock (reporting only)."""


@dataclass(frozen=True, slots=True)
class GaitStatus:
    """What the gait core is doing (Sec. IV)."""

    mode: str = "rest"
    """The gait mode's name (common/gait.py GaitMode)."""
    rho3: float = 0.0
    """m. Limb-tip circle radius of role Limb3 (Sec. IV-A)."""
    rho4: float = 0.0
    """m. Limb-tip circle radius of role Limb4."""
    phase: float = 0.0
    """[0, 1). Phase of the gait cycle."""
    cog_shift: float = 0.0
    """[0, 1]. How far the CoG shift of Sec. IV-D is engaged."""
    orientation: int = 0
    """0..11. The orientation the gait is using (limb remapping, Sec. V-E)."""
    roles: tuple[int, int, int, int] = (1, 2, 3, 4)
    """Physical limb (1..4) playing roles Limb1..Limb4 after remapping."""
    controllers: tuple[str, ...] = ()
    """The edge's closed-loop controllers shaping the gait on the last tick (robot_edge.steering), a subset of
    CONTROLLERS in that order; empty: the open-loop gaits of the paper."""


@dataclass(frozen=True, slots=True)
class PoseStatus:
    """Orientation sensing, when a simulation or an IMU provides it (else both None)."""

    top_limb: int | None = None
    """Physical limb (1..4) nearest to vertical-up."""
    suggested_orientation: int | None = None
    """0..11. The remap orientation that matches the sensed pose."""


@dataclass(frozen=True, slots=True)
class SafetyStatus:
    """The edge's safety layer (docs/safety.md)."""

    state: str = "starting"
    """One of SAFETY_STATES."""
    watchdog_tripped: bool = True
    """True when no valid intent from the lease holder arrived within the watchdog time, or the holder's
    liveliness token went away; the gait then ramps to a stop and the limbs go to rest pressures."""
    intent_age: float | None = None
    """s, edge clock. Time since the last accepted intent was received; None before the first."""
    watchdog_timeout: float = 0.3
    """s. The configured watchdog time."""
    estop_latched: bool = False
    """True while the e-stop is latched (until a reset from the lease holder)."""
    estop_source: str | None = None
    """Who latched it: a console id, or "edge" (driver fault, start-up, shutdown)."""
    lease_holder: str | None = None
    """Console id holding the control lease, None when free."""
    notice: str | None = None
    """The latest operator-facing notice, e.g. why a reset was refused."""


@dataclass(frozen=True, slots=True)
class IntentEcho:
    """The last intent the edge applied, echoed so a console can measure its own round trip."""

    seq: int
    epoch: int
    sent: float
    """s, the console's clock, as it was sent."""
    console_id: str


@dataclass(frozen=True, slots=True)
class LoopStats:
    """Control-loop timing over the recent window (robot_edge/pacing.py)."""

    rate: float = 100.0
    """Hz. Configured control rate."""
    ticks: int = 0
    """Ticks since start."""
    window: int = 0
    """Ticks the percentiles below are taken over."""
    period_mean: float = 0.0
    """s. Mean measured period."""
    jitter_p50: float = 0.0
    """s. Median of |measured period - nominal period|."""
    jitter_p99: float = 0.0
    """s. 99th percentile of the same."""
    jitter_max: float = 0.0
    """s. Largest in the window."""
    work_p99: float = 0.0
    """s. 99th percentile of the time one tick's work takes (gait, safety, driver write)."""
    overruns: int = 0
    """Ticks since start that missed their deadline (the tick began after the next deadline)."""


@dataclass(frozen=True, slots=True)
class DeviceStatus:
    """The edge's devices. ``camera`` and ``vision`` are small maps of scalars written by those drivers."""

    regulator: str = ""
    """The regulator driver's name ("sim", "lag", "nidaqmx", "dry-run")."""
    camera: Mapping[str, str | int | float | bool | None] = field(default_factory=dict)
    vision: Mapping[str, str | int | float | bool | None] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class AssistStatus:
    """The edge's driving assistance (robot_edge/assist.py): whether it is on and what it did on the last tick."""

    engaged: bool = False
    """The guards are on for the lease holder (its intents' ``assist``, else the edge's ``assist.engaged``)."""
    action: str = "none"
    """One of ASSIST_ACTIONS: ``off`` (not engaged), ``none`` (not limiting), ``slow`` (forward part scaled down),
    ``stop`` (forward crawl stopped), ``limit`` (blind: forward part limited), ``aside`` (blind: standing aside),
    ``override`` (the operator drives over a ledge on purpose)."""
    cause: str | None = None
    """One of ASSIST_CAUSES, or None when nothing limits the robot."""
    scale: float = 1.0
    """[0, 1]. Factor on the stick's forward part beyond the dead zone (1: unchanged, 0: no forward crawl)."""
    obstacle_m: float | None = None
    """m. Ground distance of the nearest obstacle in the direction of travel (seen, or held once too near to
    see), None if none."""
    ledge_m: float | None = None
    """m. Ground distance at which the floor ahead ends, None if it does not."""
    vision_age: float | None = None
    """s. Age of the newest map the guards use (edge clock), None before the first."""
    reason: str | None = None
    """The same in words, for the operator ("obstacle 0.52 m ahead: forward 16 %")."""


@dataclass(frozen=True, slots=True)
class RobotState:
    """The robot's state, edge -> consoles on ``keys.state(robot_id)`` at ``state_rate`` (20 Hz)."""

    robot_id: str
    seq: int
    """State sequence number since the edge started, [0, 2**63)."""
    time: float
    """s. The edge's monotonic clock."""
    pressures: tuple[float, ...]
    """bar. The 12 pressures commanded to the regulators (after clamping and slew limiting), ordered
    limb-major by physical limb: L1P1, L1P2, L1P3, L2P1, ..., L4P3."""
    gait: GaitStatus = field(default_factory=GaitStatus)
    pose: PoseStatus = field(default_factory=PoseStatus)
    safety: SafetyStatus = field(default_factory=SafetyStatus)
    intent: IntentEcho | None = None
    rejected: Mapping[str, int] = field(default_factory=dict)
    """Rejected intents since start, by Reason value."""
    loop: LoopStats = field(default_factory=LoopStats)
    devices: DeviceStatus = field(default_factory=DeviceStatus)
    errors: tuple[str, ...] = ()
    """The newest error messages (at most MAX_ERRORS), oldest first."""
    assist: AssistStatus | None = None
    """The driving assistance, None when the edge has none configured (the field is then absent on the wire)."""


@dataclass(frozen=True, slots=True)
class InfoReply:
    """Reply of the info queryable ``keys.info_query(robot_id)``."""

    robot_id: str
    software: str
    """The edge's software version."""
    schema: int
    """The schema version the edge speaks (SCHEMA_VERSION)."""
    regulator: str
    """Regulator driver name."""
    camera: str | None
    """Camera driver name, None when the edge runs without a camera."""
    control_rate: float
    """Hz."""
    state_rate: float
    """Hz."""
    watchdog: float
    """s."""
    sigma_max: float
    """Largest |sigma_x|, |sigma_y| the edge accepts."""


@dataclass(frozen=True, slots=True)
class ConfigReply:
    """Reply of the config queryable ``keys.config_query(robot_id)``: the robot and edge settings."""

    robot_id: str
    robot: Mapping[str, Any]
    """RobotConfig.to_mapping(): rebuild with RobotConfig.from_mapping (validated)."""
    edge: Mapping[str, Any]
    """The edge's [edge] settings (rates, watchdog, slew limit, ...), scalars only."""


# ---------------------------------------------------------------------------------------------------
# encoding


def _pack(obj: Mapping[str, Any]) -> bytes:
    data: bytes = msgpack.packb(obj, use_bin_type=True)
    return data


def intent_to_dict(intent: Intent) -> dict[str, Any]:
    """The wire map of an intent (see docs/protocol.md). ``controllers`` is left out while None, so a console
    whose operator never used the switch speaks to an edge older than the field."""
    out = {
        "schema": SCHEMA_VERSION,
        "seq": intent.seq,
        "sent": float(intent.sent),
        "console": intent.console_id,
        "epoch": intent.epoch,
        "sigma_x": float(intent.sigma_x),
        "sigma_y": float(intent.sigma_y),
        "estop": bool(intent.estop),
        "reset": bool(intent.reset),
        "cog_shift": intent.cog_shift,
        "orientation": intent.orientation,
        "manoeuvre": intent.manoeuvre,
        "control": intent.control,
        **_assist_fields(intent),
    }
    if intent.controllers is not None:
        out["controllers"] = list(intent.controllers)
    return out


def _assist_fields(intent: Intent) -> dict[str, Any]:
    """The assistance fields of an intent, only where they differ from their defaults (so an edge that predates
    them reads the intents of a console that does not use them)."""
    out: dict[str, Any] = {}
    if intent.assist is not None:
        out["assist"] = intent.assist
    if intent.ledge_override is not False:
        out["ledge_override"] = intent.ledge_override
    return out


def encode_intent(intent: Intent) -> bytes:
    """Intent -> msgpack bytes. Validates first, so a console cannot send what the edge would reject."""
    validate_intent(intent)
    return _pack(intent_to_dict(intent))


def encode_estop(request: EStopRequest) -> bytes:
    """EStopRequest -> msgpack bytes (validated)."""
    data = _pack({"schema": SCHEMA_VERSION, "console": request.console_id, "sent": float(request.sent)})
    decode_estop(data)
    return data


def decode_estop(payload: object) -> EStopRequest:
    """msgpack bytes -> EStopRequest, validated; ProtocolError otherwise (the edge latches regardless)."""
    f = _Fields(_unpack(payload, MAX_INTENT_BYTES), "")
    f.seen.add("schema")
    request = EStopRequest(console_id=f.ident("console"), sent=f.number("sent", -TIME_LIMIT, TIME_LIMIT))
    f.done()
    return request


def state_to_dict(state: RobotState) -> dict[str, Any]:
    """The wire map of a robot state (see docs/protocol.md)."""
    g, p, s, lp, d = state.gait, state.pose, state.safety, state.loop, state.devices
    return {
        "schema": SCHEMA_VERSION,
        "robot": state.robot_id,
        "seq": state.seq,
        "time": float(state.time),
        "pressures": [float(v) for v in state.pressures],
        "gait": {
            "mode": g.mode,
            "rho3": float(g.rho3),
            "rho4": float(g.rho4),
            "phase": float(g.phase),
            "cog_shift": float(g.cog_shift),
            "orientation": g.orientation,
            "roles": list(g.roles),
            "controllers": list(g.controllers),
        },
        "pose": {"top_limb": p.top_limb, "suggested_orientation": p.suggested_orientation},
        "safety": {
            "state": s.state,
            "watchdog_tripped": s.watchdog_tripped,
            "intent_age": None if s.intent_age is None else float(s.intent_age),
            "watchdog_timeout": float(s.watchdog_timeout),
            "estop_latched": s.estop_latched,
            "estop_source": s.estop_source,
            "lease_holder": s.lease_holder,
            "notice": s.notice,
        },
        "intent": None
        if state.intent is None
        else {
            "seq": state.intent.seq,
            "epoch": state.intent.epoch,
            "sent": float(state.intent.sent),
            "console": state.intent.console_id,
        },
        "rejected": {str(k): int(v) for k, v in state.rejected.items()},
        "loop": {
            "rate": float(lp.rate),
            "ticks": lp.ticks,
            "window": lp.window,
            "period_mean": float(lp.period_mean),
            "jitter_p50": float(lp.jitter_p50),
            "jitter_p99": float(lp.jitter_p99),
            "jitter_max": float(lp.jitter_max),
            "work_p99": float(lp.work_p99),
            "overruns": lp.overruns,
        },
        "devices": {"regulator": d.regulator, "camera": dict(d.camera), "vision": dict(d.vision)},
        "errors": [str(e)[:MAX_TEXT] for e in state.errors[-MAX_ERRORS:]],
        **({} if state.assist is None else {"assist": _assist_to_dict(state.assist)}),
    }


def _assist_to_dict(a: AssistStatus) -> dict[str, Any]:
    def opt(v: float | None) -> float | None:
        return None if v is None else float(v)

    return {
        "engaged": a.engaged,
        "action": a.action,
        "cause": a.cause,
        "scale": float(a.scale),
        "obstacle_m": opt(a.obstacle_m),
        "ledge_m": opt(a.ledge_m),
        "vision_age": opt(a.vision_age),
        "reason": a.reason,
    }


def encode_state(state: RobotState) -> bytes:
    """RobotState -> msgpack bytes. Validated on the way (the edge must not publish garbage either)."""
    data = _pack(state_to_dict(state))
    # Round-trip validation costs ~50 us at 20 Hz; it catches an edge bug before a console does.
    decode_state(data)
    return data


def encode_info(info: InfoReply) -> bytes:
    """InfoReply -> msgpack bytes."""
    return _pack(
        {
            "schema": SCHEMA_VERSION,
            "robot": info.robot_id,
            "software": info.software,
            "protocol": info.schema,
            "regulator": info.regulator,
            "camera": info.camera,
            "control_rate": float(info.control_rate),
            "state_rate": float(info.state_rate),
            "watchdog": float(info.watchdog),
            "sigma_max": float(info.sigma_max),
        }
    )


def encode_config(reply: ConfigReply) -> bytes:
    """ConfigReply -> msgpack bytes."""
    return _pack(
        {"schema": SCHEMA_VERSION, "robot_id": reply.robot_id, "robot": dict(reply.robot), "edge": dict(reply.edge)}
    )


# ---------------------------------------------------------------------------------------------------
# decoding and validation


def _unique_map(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
    """msgpack's map hook: a map that names a key twice is undecodable (which of two ``estop`` would count?)."""
    out = dict(pairs)
    if len(out) != len(pairs):
        names = [k for k, _ in pairs]
        twice = next(k for i, k in enumerate(names) if k in names[:i])
        raise ValueError(f"key {twice!r} appears twice in one map")
    return out


def _unpack(payload: object, limit: int, *, nested: bool = False) -> dict[str, Any]:
    """msgpack bytes -> a map with string keys, or ProtocolError (undecodable / size / schema)."""
    obj = _parse(payload, limit, nested=nested)
    _check_schema(obj)
    return obj


def _map_length(payload: bytes) -> int | None:
    """The entry count in the header of the top-level msgpack map, or None if it does not start with one."""
    first = payload[0] if payload else 0
    if 0x80 <= first <= 0x8F:
        return first & 0x0F
    if first == 0xDE and len(payload) >= 3:
        return int.from_bytes(payload[1:3], "big")
    if first == 0xDF and len(payload) >= 5:
        return int.from_bytes(payload[1:5], "big")
    return None


def _parse(payload: object, limit: int, *, nested: bool = False) -> dict[str, Any]:
    """msgpack bytes -> a map with string keys and no key twice, or ProtocolError (undecodable / size).

    A key twice in the top-level map is found from its header's entry count (free); ``nested`` also
    checks every nested map, with a hook per map (the state's nested maps; intents have none).
    """
    if isinstance(payload, memoryview | bytearray):
        payload = bytes(payload)
    if not isinstance(payload, bytes):
        raise ProtocolError(Reason.UNDECODABLE, f"payload is {type(payload).__name__}, expected bytes")
    if len(payload) > limit:
        raise ProtocolError(Reason.SIZE, f"payload of {len(payload)} bytes exceeds {limit}")
    try:
        if nested:
            obj = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True, object_pairs_hook=_unique_map)
        else:
            obj = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=True)
    except Exception as exc:  # msgpack raises several unrelated types for bad input; all mean the same
        raise ProtocolError(Reason.UNDECODABLE, f"not valid msgpack ({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, dict):
        raise ProtocolError(Reason.UNDECODABLE, f"top level is {type(obj).__name__}, expected a map")
    if not nested and _map_length(payload) != len(obj):
        raise ProtocolError(Reason.UNDECODABLE, "not valid msgpack (a key appears twice in one map)")
    return obj


def _check_schema(obj: dict[str, Any]) -> None:
    if "schema" not in obj:
        raise ProtocolError(Reason.SCHEMA, "missing field 'schema'")
    version = obj["schema"]
    if isinstance(version, bool) or not isinstance(version, int):
        raise ProtocolError(Reason.SCHEMA, f"schema = {version!r}: expected an integer")
    if version != SCHEMA_VERSION:
        hint = f" ({UPGRADE_HINT})" if version < SCHEMA_VERSION else ""
        raise ProtocolError(Reason.SCHEMA, f"schema = {version}: this side speaks {SCHEMA_VERSION}{hint}")


class _Fields:
    """Reads the fields of one map, checking each; ``done()`` rejects fields nobody asked for."""

    def __init__(self, data: object, where: str) -> None:
        if not isinstance(data, dict):
            raise ProtocolError(Reason.TYPE, f"{where}: expected a map, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.where = where
        self.seen: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def raw(self, key: str, *, required: bool = True, default: Any = None) -> Any:
        self.seen.add(key)
        if key not in self.data:
            if required:
                raise ProtocolError(Reason.FIELD, f"missing field '{self._name(key)}'")
            return default
        return self.data[key]

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            raise ProtocolError(Reason.FIELD, f"unknown field '{self._name(unknown[0])}'")

    # typed readers ----------------------------------------------------------------------------------

    def number(
        self, key: str, lo: float, hi: float, *, required: bool = True, default: float = 0.0, nullable: bool = False
    ) -> Any:
        value = self.raw(key, required=required, default=default)
        if value is None and nullable:
            return None
        return check_number(self._name(key), value, lo, hi)

    def integer(
        self, key: str, lo: int, hi: int, *, required: bool = True, default: int = 0, nullable: bool = False
    ) -> Any:
        value = self.raw(key, required=required, default=default)
        if value is None and nullable:
            return None
        return check_integer(self._name(key), value, lo, hi)

    def boolean(self, key: str, *, required: bool = True, default: bool | None = False, nullable: bool = False) -> Any:
        value = self.raw(key, required=required, default=default)
        if value is None and nullable:
            return None
        if not isinstance(value, bool):
            raise ProtocolError(Reason.TYPE, f"{self._name(key)} = {value!r}: expected a bool")
        return value

    def text(
        self,
        key: str,
        *,
        max_len: int = MAX_NAME,
        required: bool = True,
        default: str | None = None,
        nullable: bool = False,
        choices: tuple[str, ...] | None = None,
    ) -> Any:
        value = self.raw(key, required=required, default=default)
        if value is None and nullable:
            return None
        return check_text(self._name(key), value, max_len=max_len, choices=choices)

    def ident(self, key: str, *, nullable: bool = False) -> Any:
        value = self.raw(key)
        if value is None and nullable:
            return None
        return check_ident(self._name(key), value)


def check_number(name: str, value: object, lo: float, hi: float) -> float:
    """A finite float (msgpack int accepted) within [lo, hi], else ProtocolError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProtocolError(Reason.TYPE, f"{name} = {value!r}: expected a number")
    try:
        number = float(value)
    except OverflowError:  # an int beyond the float range (msgpack ints are 64-bit, so only from Python)
        raise ProtocolError(Reason.RANGE, f"{name} = {value!r}: allowed range is [{lo}, {hi}]") from None
    if not math.isfinite(number):
        raise ProtocolError(Reason.NON_FINITE, f"{name} = {value!r}: expected a finite number")
    if not lo <= number <= hi:
        raise ProtocolError(Reason.RANGE, f"{name} = {number!r}: allowed range is [{lo}, {hi}]")
    return number


def check_integer(name: str, value: object, lo: int, hi: int) -> int:
    """An int (not a bool, not a float) within [lo, hi], else ProtocolError."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(Reason.TYPE, f"{name} = {value!r}: expected an integer")
    if not lo <= value <= hi:
        raise ProtocolError(Reason.RANGE, f"{name} = {value!r}: allowed range is [{lo}, {hi}]")
    return value


def check_text(name: str, value: object, *, max_len: int = MAX_NAME, choices: tuple[str, ...] | None = None) -> str:
    """A string of at most ``max_len`` characters (and one of ``choices`` if given), else ProtocolError."""
    if not isinstance(value, str):
        raise ProtocolError(Reason.TYPE, f"{name} = {value!r}: expected a string")
    if len(value) > max_len:
        raise ProtocolError(Reason.SIZE, f"{name}: string of {len(value)} characters exceeds {max_len}")
    if choices is not None and value not in choices:
        raise ProtocolError(Reason.RANGE, f"{name} = {value!r}: allowed values are {', '.join(choices)}")
    return value


def check_ident(name: str, value: object) -> str:
    """A robot or console id (1-64 of A-Z a-z 0-9 _ -), else ProtocolError."""
    if not isinstance(value, str):
        raise ProtocolError(Reason.TYPE, f"{name} = {value!r}: expected a string id")
    try:
        return check_robot_id(value)
    except ValueError:
        raise ProtocolError(Reason.RANGE, f"{name} = {value[:80]!r}: use 1-64 of A-Z a-z 0-9 _ -") from None


def validate_intent(intent: Intent, *, sigma_max: float = SIGMA_LIMIT) -> Intent:
    """Check every field of an Intent built in Python (encode side); returns it, or raises ProtocolError."""
    decoded = decode_intent(_pack(_loose_intent_dict(intent)), sigma_max=sigma_max)
    return decoded


def _loose_intent_dict(intent: Intent) -> dict[str, Any]:
    # Like intent_to_dict but without coercions, so that validation sees the caller's real types.
    out = {
        "schema": SCHEMA_VERSION,
        "seq": intent.seq,
        "sent": intent.sent,
        "console": intent.console_id,
        "epoch": intent.epoch,
        "sigma_x": intent.sigma_x,
        "sigma_y": intent.sigma_y,
        "estop": intent.estop,
        "reset": intent.reset,
        "cog_shift": intent.cog_shift,
        "orientation": intent.orientation,
        "manoeuvre": intent.manoeuvre,
        "control": intent.control,
        **_assist_fields(intent),
    }
    if intent.controllers is not None:
        controllers = intent.controllers
        out["controllers"] = list(controllers) if isinstance(controllers, tuple) else controllers
    return out


def decode_intent(payload: object, *, sigma_max: float = SIGMA_LIMIT) -> Intent:
    """msgpack bytes -> Intent, validating everything; ProtocolError (with a Reason) otherwise.

    ``sigma_max`` narrows the stick range to the robot's (``joystick.sigma_max``); it may not exceed
    SIGMA_LIMIT. Optional fields take the defaults documented on :class:`Intent`.
    """
    limit = min(float(sigma_max), SIGMA_LIMIT)
    obj = _parse(payload, MAX_INTENT_BYTES)
    try:
        _check_schema(obj)
        return _intent_fields(obj, limit)
    except ProtocolError as exc:
        # An e-stop is never lost to a bad field: the edge latches on this flag before anything else.
        exc.estop = obj.get("estop") is True
        raise


def _intent_fields(obj: dict[str, Any], limit: float) -> Intent:
    f = _Fields(obj, "")
    f.seen.add("schema")
    intent = Intent(
        seq=f.integer("seq", 0, SEQ_LIMIT - 1),
        sent=f.number("sent", -TIME_LIMIT, TIME_LIMIT),
        console_id=f.ident("console"),
        epoch=f.integer("epoch", 0, EPOCH_LIMIT - 1),
        sigma_x=f.number("sigma_x", -limit, limit),
        sigma_y=f.number("sigma_y", -limit, limit),
        estop=f.boolean("estop", required=False),
        reset=f.boolean("reset", required=False),
        cog_shift=f.text("cog_shift", required=False, default="auto", choices=COG_SHIFT_CHOICES),
        orientation=f.integer("orientation", 0, ORIENTATION_COUNT - 1, required=False),
        manoeuvre=f.text("manoeuvre", required=False, nullable=True, choices=MANOEUVRE_CHOICES),
        control=f.text("control", required=False, default="keep", choices=CONTROL_CHOICES),
        controllers=_controllers("controllers", f.raw("controllers", required=False), nullable=True),
        assist=f.boolean("assist", required=False, default=None, nullable=True),
        ledge_override=f.boolean("ledge_override", required=False),
    )
    f.done()
    return intent


def _controllers(name: str, value: object, *, nullable: bool = False) -> tuple[str, ...] | None:
    """A list of closed-loop controllers: a subset of CONTROLLERS in that order (nil allowed if ``nullable``)."""
    if value is None and nullable:
        return None
    if not isinstance(value, list):
        raise ProtocolError(Reason.TYPE, f"{name}: expected an array")
    controllers = tuple(check_text(f"{name}[{i}]", v, choices=CONTROLLERS) for i, v in enumerate(value))
    if list(controllers) != [c for c in CONTROLLERS if c in controllers]:
        raise ProtocolError(
            Reason.RANGE, f"{name} = {list(controllers)}: expected a subset of {list(CONTROLLERS)} in that order"
        )
    return controllers


def _status_map(name: str, value: object) -> dict[str, str | int | float | bool | None]:
    if not isinstance(value, dict):
        raise ProtocolError(Reason.TYPE, f"{name}: expected a map, got {type(value).__name__}")
    if len(value) > MAX_STATUS_ITEMS:
        raise ProtocolError(Reason.SIZE, f"{name}: {len(value)} entries exceed {MAX_STATUS_ITEMS}")
    out: dict[str, str | int | float | bool | None] = {}
    for key, item in value.items():
        check_text(f"{name} key", key)
        if item is None or isinstance(item, bool):
            out[key] = item
        elif isinstance(item, int):
            out[key] = check_integer(f"{name}.{key}", item, -(2**63), 2**64 - 1)
        elif isinstance(item, float):
            if not math.isfinite(item):
                raise ProtocolError(Reason.NON_FINITE, f"{name}.{key} = {item!r}: expected a finite number")
            out[key] = item
        elif isinstance(item, str):
            out[key] = check_text(f"{name}.{key}", item, max_len=MAX_TEXT)
        else:
            raise ProtocolError(Reason.TYPE, f"{name}.{key} = {item!r}: expected a scalar")
    return out


def _fixed_list(name: str, value: object, length: int) -> list[Any]:
    if not isinstance(value, list):
        raise ProtocolError(Reason.TYPE, f"{name}: expected an array, got {type(value).__name__}")
    if len(value) != length:
        raise ProtocolError(Reason.SIZE, f"{name}: {len(value)} items, expected {length}")
    return value


def decode_state(payload: object) -> RobotState:
    """msgpack bytes -> RobotState, validating everything; ProtocolError otherwise."""
    top = _Fields(_unpack(payload, MAX_STATE_BYTES, nested=True), "")
    top.seen.add("schema")
    robot_id = top.ident("robot")
    seq = top.integer("seq", 0, SEQ_LIMIT - 1)
    time = top.number("time", -TIME_LIMIT, TIME_LIMIT)
    pressures = tuple(
        check_number(f"pressures[{i}]", v, 0.0, PRESSURE_LIMIT)
        for i, v in enumerate(_fixed_list("pressures", top.raw("pressures"), PRESSURE_COUNT))
    )

    g = _Fields(top.raw("gait"), "gait")
    roles_raw = _fixed_list("gait.roles", g.raw("roles"), LIMB_COUNT)
    roles = tuple(check_integer(f"gait.roles[{i}]", v, 1, LIMB_COUNT) for i, v in enumerate(roles_raw))
    if sorted(roles) != [1, 2, 3, 4]:
        raise ProtocolError(Reason.RANGE, f"gait.roles = {list(roles)}: expected a permutation of 1..4")
    controllers = _controllers("gait.controllers", g.raw("controllers"))
    assert controllers is not None
    gait = GaitStatus(
        mode=g.text("mode"),
        rho3=g.number("rho3", 0.0, 1.0),
        rho4=g.number("rho4", 0.0, 1.0),
        phase=g.number("phase", 0.0, 1.0),
        cog_shift=g.number("cog_shift", 0.0, 1.0),
        orientation=g.integer("orientation", 0, ORIENTATION_COUNT - 1),
        roles=(roles[0], roles[1], roles[2], roles[3]),
        controllers=controllers,
    )
    g.done()

    p = _Fields(top.raw("pose"), "pose")
    pose = PoseStatus(
        top_limb=p.integer("top_limb", 1, LIMB_COUNT, nullable=True),
        suggested_orientation=p.integer("suggested_orientation", 0, ORIENTATION_COUNT - 1, nullable=True),
    )
    p.done()

    s = _Fields(top.raw("safety"), "safety")
    safety = SafetyStatus(
        state=s.text("state", choices=SAFETY_STATES),
        watchdog_tripped=s.boolean("watchdog_tripped"),
        intent_age=s.number("intent_age", 0.0, TIME_LIMIT, nullable=True),
        watchdog_timeout=s.number("watchdog_timeout", 0.0, 3600.0),
        estop_latched=s.boolean("estop_latched"),
        estop_source=s.text("estop_source", nullable=True),
        lease_holder=s.ident("lease_holder", nullable=True),
        notice=s.text("notice", max_len=MAX_TEXT, nullable=True),
    )
    s.done()

    echo_raw = top.raw("intent")
    echo: IntentEcho | None = None
    if echo_raw is not None:
        e = _Fields(echo_raw, "intent")
        echo = IntentEcho(
            seq=e.integer("seq", 0, SEQ_LIMIT - 1),
            epoch=e.integer("epoch", 0, EPOCH_LIMIT - 1),
            sent=e.number("sent", -TIME_LIMIT, TIME_LIMIT),
            console_id=e.ident("console"),
        )
        e.done()

    rejected_raw = top.raw("rejected")
    if not isinstance(rejected_raw, dict):
        raise ProtocolError(Reason.TYPE, "rejected: expected a map")
    known = {r.value for r in Reason}
    rejected: dict[str, int] = {}
    for key, count in rejected_raw.items():
        check_text("rejected key", key, choices=tuple(sorted(known)))
        rejected[key] = check_integer(f"rejected.{key}", count, 0, 2**64 - 1)

    lp = _Fields(top.raw("loop"), "loop")
    loop = LoopStats(
        rate=lp.number("rate", 0.0, 1e5),
        ticks=lp.integer("ticks", 0, 2**64 - 1),
        window=lp.integer("window", 0, 2**32),
        period_mean=lp.number("period_mean", 0.0, 3600.0),
        jitter_p50=lp.number("jitter_p50", 0.0, 3600.0),
        jitter_p99=lp.number("jitter_p99", 0.0, 3600.0),
        jitter_max=lp.number("jitter_max", 0.0, 3600.0),
        work_p99=lp.number("work_p99", 0.0, 3600.0),
        overruns=lp.integer("overruns", 0, 2**64 - 1),
    )
    lp.done()

    d = _Fields(top.raw("devices"), "devices")
    devices = DeviceStatus(
        regulator=d.text("regulator"),
        camera=_status_map("devices.camera", d.raw("camera")),
        vision=_status_map("devices.vision", d.raw("vision")),
    )
    d.done()

    errors_raw = top.raw("errors")
    if not isinstance(errors_raw, list):
        raise ProtocolError(Reason.TYPE, "errors: expected an array")
    if len(errors_raw) > MAX_ERRORS:
        raise ProtocolError(Reason.SIZE, f"errors: {len(errors_raw)} items exceed {MAX_ERRORS}")
    errors = tuple(check_text(f"errors[{i}]", v, max_len=MAX_TEXT) for i, v in enumerate(errors_raw))
    assist_raw = top.raw("assist", required=False)  # optional: an edge without assistance leaves it out
    assist = None if assist_raw is None else _assist_fields_of(assist_raw)
    top.done()
    return RobotState(
        robot_id=robot_id,
        seq=seq,
        time=time,
        pressures=pressures,
        gait=gait,
        pose=pose,
        safety=safety,
        intent=echo,
        rejected=rejected,
        loop=loop,
        devices=devices,
        errors=errors,
        assist=assist,
    )


def _assist_fields_of(raw: object) -> AssistStatus:
    a = _Fields(raw, "assist")
    status = AssistStatus(
        engaged=a.boolean("engaged"),
        action=a.text("action", choices=ASSIST_ACTIONS),
        cause=a.text("cause", nullable=True, choices=ASSIST_CAUSES),
        scale=a.number("scale", 0.0, 1.0),
        obstacle_m=a.number("obstacle_m", 0.0, 1e3, nullable=True),
        ledge_m=a.number("ledge_m", 0.0, 1e3, nullable=True),
        vision_age=a.number("vision_age", 0.0, TIME_LIMIT, nullable=True),
        reason=a.text("reason", max_len=MAX_TEXT, nullable=True),
    )
    a.done()
    return status


def decode_info(payload: object) -> InfoReply:
    """msgpack bytes -> InfoReply, validated."""
    f = _Fields(_unpack(payload, MAX_REPLY_BYTES), "")
    f.seen.add("schema")
    info = InfoReply(
        robot_id=f.ident("robot"),
        software=f.text("software"),
        schema=f.integer("protocol", 0, 2**31),
        regulator=f.text("regulator"),
        camera=f.text("camera", nullable=True),
        control_rate=f.number("control_rate", 0.0, 1e5),
        state_rate=f.number("state_rate", 0.0, 1e5),
        watchdog=f.number("watchdog", 0.0, 3600.0),
        sigma_max=f.number("sigma_max", 0.0, SIGMA_LIMIT),
    )
    f.done()
    return info


def decode_config(payload: object) -> ConfigReply:
    """msgpack bytes -> ConfigReply. ``robot`` is checked to be a map; build it with RobotConfig.from_mapping."""
    f = _Fields(_unpack(payload, MAX_REPLY_BYTES), "")
    f.seen.add("schema")
    robot_id = f.ident("robot_id")
    robot = f.raw("robot")
    edge = f.raw("edge")
    if not isinstance(robot, dict):
        raise ProtocolError(Reason.TYPE, "robot: expected a map")
    if not isinstance(edge, dict):
        raise ProtocolError(Reason.TYPE, "edge: expected a map")
    f.done()
    return ConfigReply(robot_id=robot_id, robot=robot, edge=edge)
