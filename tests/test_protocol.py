"""The wire protocol: round trips, every rejection reason, and fuzzing (nothing but ProtocolError escapes)."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common import protocol as p
from common.config import RobotConfig
from common.protocol import Intent, ProtocolError, Reason

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"

ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
sigmas = st.floats(min_value=-0.12, max_value=0.12, allow_nan=False)
intents = st.builds(
    Intent,
    seq=st.integers(0, 2**63 - 1),
    sent=st.floats(-1e9, 1e9, allow_nan=False),
    console_id=ids,
    epoch=st.integers(0, 2**32 - 1),
    sigma_x=sigmas,
    sigma_y=sigmas,
    estop=st.booleans(),
    reset=st.booleans(),
    cog_shift=st.sampled_from(p.COG_SHIFT_CHOICES),
    orientation=st.integers(0, 11),
    manoeuvre=st.none() | st.sampled_from(p.MANOEUVRE_CHOICES),
    control=st.sampled_from(p.CONTROL_CHOICES),
)


def wire(**changes: object) -> bytes:
    """A valid intent map with some fields changed (a value of ... removes the field)."""
    data = p.intent_to_dict(Intent(seq=5, sent=1.5, console_id="op1", epoch=9, sigma_y=0.1))
    for key, value in changes.items():
        if value is ...:
            data.pop(key, None)
        else:
            data[key] = value
    return msgpack.packb(data)


def reason_of(payload: object, **kwargs: float) -> Reason:
    with pytest.raises(ProtocolError) as info:
        p.decode_intent(payload, **kwargs)
    return info.value.reason


@given(intents)
def test_intent_round_trip(intent: Intent) -> None:
    assert p.decode_intent(p.encode_intent(intent)) == intent


def test_optional_fields_take_documented_defaults() -> None:
    payload = msgpack.packb(
        {"schema": p.SCHEMA_VERSION, "seq": 0, "sent": 0.0, "console": "c", "epoch": 0, "sigma_x": 0, "sigma_y": 0.05}
    )
    intent = p.decode_intent(payload)
    assert intent == Intent(seq=0, sent=0.0, console_id="c", epoch=0, sigma_x=0.0, sigma_y=0.05)
    assert (intent.estop, intent.reset, intent.cog_shift, intent.orientation, intent.manoeuvre, intent.control) == (
        False,
        False,
        "auto",
        0,
        None,
        "keep",
    )


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"", Reason.UNDECODABLE),
        (b"\xc1", Reason.UNDECODABLE),  # never-used msgpack byte
        (msgpack.packb({"schema": 1})[:-1], Reason.UNDECODABLE),  # truncated
        (wire() + b"\x00", Reason.UNDECODABLE),  # trailing bytes
        (msgpack.packb([1, 2, 3]), Reason.UNDECODABLE),  # not a map
        (msgpack.packb({1: 2}), Reason.UNDECODABLE),  # non-string keys
        ("text, not bytes", Reason.UNDECODABLE),
        (b"\x80" * (p.MAX_INTENT_BYTES + 1), Reason.SIZE),
        (wire(schema=...), Reason.SCHEMA),
        (wire(schema=1), Reason.SCHEMA),  # protocol 1: the old client is told to update
        (wire(schema=3), Reason.SCHEMA),
        (wire(schema="1"), Reason.SCHEMA),
        (wire(seq=...), Reason.FIELD),
        (wire(extra=1), Reason.FIELD),
        (wire(estopp=True), Reason.FIELD),  # a typo must not be ignored
        (wire(seq=1.0), Reason.TYPE),
        (wire(seq=True), Reason.TYPE),
        (wire(sigma_x="0.1"), Reason.TYPE),
        (wire(estop=1), Reason.TYPE),
        (wire(console=7), Reason.TYPE),
        (wire(sigma_x=math.nan), Reason.NON_FINITE),
        (wire(sigma_y=math.inf), Reason.NON_FINITE),
        (wire(sent=-math.inf), Reason.NON_FINITE),
        (wire(sigma_y=0.5), Reason.RANGE),  # beyond the robot's 0.12 (sigma_max below)
        (wire(sigma_x=-1.5), Reason.RANGE),
        (wire(seq=-1), Reason.RANGE),
        (wire(epoch=2**32), Reason.RANGE),
        (wire(orientation=12), Reason.RANGE),
        (wire(cog_shift="sometimes"), Reason.RANGE),
        (wire(manoeuvre="dance"), Reason.RANGE),
        (wire(control="steal"), Reason.RANGE),
        (wire(console="op/1"), Reason.RANGE),
        (wire(console="x" * 65), Reason.RANGE),
        (wire(cog_shift="a" * 100), Reason.SIZE),
    ],
)
def test_every_rejection_reason(payload: object, reason: Reason) -> None:
    assert reason_of(payload, sigma_max=0.12) == reason


def test_sigma_max_narrows_the_range_but_never_widens_it() -> None:
    assert p.decode_intent(wire(sigma_y=0.5)).sigma_y == 0.5  # wire bound 1.0
    assert reason_of(wire(sigma_y=0.5), sigma_max=0.12) == Reason.RANGE
    assert reason_of(wire(sigma_y=1.5), sigma_max=5.0) == Reason.RANGE


def test_encode_refuses_what_decode_would_reject() -> None:
    with pytest.raises(ProtocolError) as info:
        p.encode_intent(Intent(seq=1, sent=0.0, console_id="op1", epoch=0, sigma_x=math.nan))
    assert info.value.reason == Reason.NON_FINITE
    with pytest.raises(ProtocolError):
        p.encode_intent(Intent(seq=1, sent=0.0, console_id="op1", epoch=0, estop=1))  # type: ignore[arg-type]


def test_error_message_names_the_field() -> None:
    with pytest.raises(ProtocolError, match=r"sigma_y = 0\.5: allowed range is \[-0\.12, 0\.12\]"):
        p.decode_intent(wire(sigma_y=0.5), sigma_max=0.12)


# ---------------------------------------------------------------------------------------------------
# fuzzing: nothing but ProtocolError may come out of a decoder, whatever the bytes


json_like = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=12), children, max_size=6),
    max_leaves=20,
)


def _mutated_intent_maps() -> st.SearchStrategy[dict[str, object]]:
    base = p.intent_to_dict(Intent(seq=1, sent=0.0, console_id="op1", epoch=0))
    return st.dictionaries(st.sampled_from([*base, "junk"]), json_like, max_size=14).map(lambda d: {**base, **d})


@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=300) | json_like.map(lambda o: msgpack.packb(o)) | _mutated_intent_maps().map(msgpack.packb))
def test_fuzz_decoders_raise_only_protocol_errors(payload: bytes) -> None:
    for decode in (p.decode_intent, p.decode_state, p.decode_info, p.decode_config):
        try:
            result = decode(payload)
        except ProtocolError as exc:
            assert isinstance(exc.reason, Reason)
        else:
            if decode is p.decode_intent:
                assert isinstance(result, Intent)
                assert all(math.isfinite(v) for v in (result.sigma_x, result.sigma_y, result.sent))


@settings(max_examples=200)
@given(st.binary(min_size=1, max_size=200), st.integers(0, 199))
def test_fuzz_bit_flips_of_a_valid_intent(noise: bytes, where: int) -> None:
    valid = bytearray(wire())
    for i, b in enumerate(noise[:8]):
        valid[(where + i) % len(valid)] ^= b
    try:
        intent = p.decode_intent(bytes(valid), sigma_max=0.12)
    except ProtocolError:
        return
    assert abs(intent.sigma_x) <= 0.12 and abs(intent.sigma_y) <= 0.12


# ---------------------------------------------------------------------------------------------------
# state and replies


def full_state(**changes: object) -> p.RobotState:
    state = p.RobotState(
        robot_id="tetra1",
        seq=3,
        time=12.5,
        pressures=tuple(0.5 + 0.1 * i for i in range(12)),
        gait=p.GaitStatus(
            mode="forward", rho3=0.1, rho4=0.08, phase=0.25, cog_shift=0.5, orientation=4, roles=(2, 1, 4, 3)
        ),
        pose=p.PoseStatus(top_limb=2, suggested_orientation=4),
        safety=p.SafetyStatus(
            state="running",
            watchdog_tripped=False,
            intent_age=0.01,
            watchdog_timeout=0.3,
            estop_latched=False,
            estop_source=None,
            lease_holder="op1",
            notice="hello",
        ),
        intent=p.IntentEcho(seq=99, epoch=7, sent=1234.5, console_id="op1"),
        rejected={"stale": 2, "not_holder": 5},
        loop=p.LoopStats(
            rate=500.0,
            ticks=10,
            window=9,
            period_mean=0.002,
            jitter_p50=1e-5,
            jitter_p99=2e-4,
            jitter_max=5e-4,
            work_p99=1e-4,
            overruns=1,
        ),
        devices=p.DeviceStatus(
            regulator="nidaqmx",
            camera={"driver": "opencv", "frames": 10, "frame_age": 0.01},
            vision={"fps": 30.0, "last_error": None, "ok": True},
        ),
        errors=("one", "two"),
    )
    return p.RobotState(**{**{f: getattr(state, f) for f in state.__dataclass_fields__}, **changes})


def test_state_round_trip() -> None:
    state = full_state()
    assert p.decode_state(p.encode_state(state)) == state
    minimal = p.RobotState(robot_id="r", seq=0, time=0.0, pressures=(0.5,) * 12)
    assert p.decode_state(p.encode_state(minimal)) == minimal


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"pressures": (0.5,) * 11}, Reason.SIZE),
        ({"pressures": (0.5,) * 11 + (math.nan,)}, Reason.NON_FINITE),
        ({"pressures": (0.5,) * 11 + (11.0,)}, Reason.RANGE),
        ({"gait": p.GaitStatus(roles=(1, 1, 3, 4))}, Reason.RANGE),
        ({"gait": p.GaitStatus(controllers=("autopilot",))}, Reason.RANGE),
        ({"gait": p.GaitStatus(controllers=("roll", "yaw_rate"))}, Reason.RANGE),
        ({"gait": p.GaitStatus(controllers=("roll", "roll"))}, Reason.RANGE),
        ({"safety": p.SafetyStatus(state="dancing")}, Reason.RANGE),
        ({"rejected": {"bogus": 1}}, Reason.RANGE),
        ({"errors": ("e",) * (p.MAX_ERRORS + 1)}, None),  # the encoder keeps the newest MAX_ERRORS
        ({"devices": p.DeviceStatus(camera={"k": [1, 2]})}, Reason.TYPE),
    ],
)
def test_state_validation(changes: dict[str, object], reason: Reason | None) -> None:
    state = full_state(**changes)
    if reason is None:
        assert len(p.decode_state(p.encode_state(state)).errors) == p.MAX_ERRORS
        return
    with pytest.raises(ProtocolError) as info:
        p.encode_state(state)
    assert info.value.reason == reason


def test_replies_round_trip() -> None:
    info = p.InfoReply(
        robot_id="r1",
        software="0.1.0",
        schema=1,
        regulator="lag",
        camera=None,
        control_rate=100.0,
        state_rate=20.0,
        watchdog=0.3,
        sigma_max=0.12,
    )
    assert p.decode_info(p.encode_info(info)) == info
    robot = RobotConfig().to_mapping()
    reply = p.decode_config(p.encode_config(p.ConfigReply(robot_id="r1", robot=robot, edge={"watchdog": 0.3})))
    assert RobotConfig.from_mapping(reply.robot) == RobotConfig()
    assert reply.edge == {"watchdog": 0.3}


# ---------------------------------------------------------------------------------------------------
# the document: its examples decode, and it names every field


def _doc_examples() -> list[dict[str, object]]:
    text = DOC.read_text(encoding="utf-8")
    blocks = re.findall(r"```json\n(.*?)```", text, flags=re.S)
    return [json.loads(block) for block in blocks]


def test_protocol_document_examples_decode() -> None:
    examples = _doc_examples()
    assert len(examples) >= 4
    decoded = {"intent": 0, "estop": 0, "state": 0, "info": 0, "config": 0}
    for example in examples:
        payload = msgpack.packb(example)
        if set(example) == {"schema", "console", "sent"}:
            p.decode_estop(payload)
            decoded["estop"] += 1
        elif "console" in example:
            p.decode_intent(payload, sigma_max=0.12)
            decoded["intent"] += 1
        elif "pressures" in example:
            p.decode_state(payload)
            decoded["state"] += 1
        elif "software" in example:
            p.decode_info(payload)
            decoded["info"] += 1
        else:
            p.decode_config(payload)
            decoded["config"] += 1
    assert all(decoded.values()), decoded


def test_protocol_document_names_every_wire_field() -> None:
    text = DOC.read_text(encoding="utf-8")
    intent_fields = p.intent_to_dict(Intent(seq=0, sent=0.0, console_id="c", epoch=0))
    state_fields = p.state_to_dict(full_state())
    names = set(intent_fields) | set(state_fields)
    for section in ("gait", "pose", "safety", "intent", "loop", "devices"):
        names |= {f"{section}.{k}" for k in state_fields[section]}
    missing = sorted(n for n in names if f"`{n}`" not in text)
    assert not missing, f"docs/protocol.md does not document {missing}"
    for reason in Reason:
        assert f"`{reason.value}`" in text


@pytest.mark.parametrize("controllers", [(), ("yaw_rate",), ("roll",), ("yaw_rate", "roll")])
def test_state_names_the_closed_loop_controllers_that_run(controllers: tuple[str, ...]) -> None:
    state = full_state(gait=p.GaitStatus(controllers=controllers))
    assert p.decode_state(p.encode_state(state)).gait.controllers == controllers


@pytest.mark.parametrize("controllers", [None, (), ("yaw_rate",), ("roll",), ("yaw_rate", "roll")])
def test_intent_carries_the_controllers_the_operator_allows(controllers: tuple[str, ...] | None) -> None:
    intent = Intent(seq=1, sent=0.0, console_id="op1", epoch=0, controllers=controllers)
    wire = p.intent_to_dict(intent)
    assert ("controllers" in wire) == (controllers is not None)  # absent until used: older edges still accept it
    assert p.decode_intent(p.encode_intent(intent)).controllers == controllers


@pytest.mark.parametrize(
    ("value", "reason"),
    [
        (["roll", "yaw_rate"], p.Reason.RANGE),
        (["yaw"], p.Reason.RANGE),
        ("roll", p.Reason.TYPE),
        (["roll", "roll"], p.Reason.RANGE),
    ],
)
def test_intent_controllers_must_be_an_ordered_subset(value: object, reason: p.Reason) -> None:
    wire = {**p.intent_to_dict(Intent(seq=1, sent=0.0, console_id="op1", epoch=0)), "controllers": value}
    with pytest.raises(p.ProtocolError) as exc:
        p.decode_intent(msgpack.packb(wire))
    assert exc.value.reason == reason


# ---------------------------------------------------------------------------------------------------
# non-finite numbers: refused as such in every float field of every message, whatever the fuzzer sends


def _float_leaves(obj: object, path: tuple[object, ...] = ()) -> list[tuple[object, ...]]:
    """The paths of every float leaf in a decoded-wire structure (maps and lists)."""
    if isinstance(obj, float):
        return [path]
    if isinstance(obj, dict):
        return [leaf for key, item in obj.items() for leaf in _float_leaves(item, (*path, key))]
    if isinstance(obj, list | tuple):
        return [leaf for i, item in enumerate(obj) for leaf in _float_leaves(item, (*path, i))]
    return []


def _replaced(obj: object, path: tuple[object, ...], value: object) -> object:
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(obj, dict):
        return {**obj, head: _replaced(obj[head], rest, value)}
    assert isinstance(obj, list | tuple) and isinstance(head, int)
    return [*obj[:head], _replaced(obj[head], rest, value), *obj[head + 1 :]]


def _all_finite(obj: object) -> bool:
    """Every float anywhere in a decoded message (dataclasses, maps, sequences) is finite."""
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_all_finite(v) for v in obj.values())
    if isinstance(obj, list | tuple):
        return all(_all_finite(v) for v in obj)
    if hasattr(obj, "__dataclass_fields__"):
        return all(_all_finite(getattr(obj, f)) for f in obj.__dataclass_fields__)
    return True


STATE_WIRE = p.state_to_dict(full_state())
STATE_FLOATS = _float_leaves(STATE_WIRE)


def test_the_full_state_has_float_fields_in_every_part() -> None:
    # the parametrised test below must cover the nested parts too, not only the top level
    parts = {path[0] for path in STATE_FLOATS}
    assert {"time", "pressures", "gait", "safety", "loop", "devices"} <= parts, parts


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("path", STATE_FLOATS, ids=lambda path: ".".join(map(str, path)))
def test_every_float_of_the_state_refuses_non_finite_numbers(path: tuple[object, ...], bad: float) -> None:
    payload = msgpack.packb(_replaced(STATE_WIRE, path, bad))
    with pytest.raises(ProtocolError) as info:
        p.decode_state(payload)
    assert info.value.reason is Reason.NON_FINITE, info.value


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", [k for k, v in p.intent_to_dict(Intent(seq=1, sent=0.5, console_id="op1", epoch=0,
                                                                          sigma_x=0.01, sigma_y=0.02)).items()
                                 if isinstance(v, float)])  # fmt: skip
def test_every_float_of_the_intent_refuses_non_finite_numbers(key: str, bad: float) -> None:
    base = p.intent_to_dict(Intent(seq=1, sent=0.5, console_id="op1", epoch=0, sigma_x=0.01, sigma_y=0.02))
    with pytest.raises(ProtocolError) as info:
        p.decode_intent(msgpack.packb({**base, key: bad}))
    assert info.value.reason is Reason.NON_FINITE, info.value


def _state_with_fuzzed_leaves() -> st.SearchStrategy[bytes]:
    """A valid state with some of its float leaves replaced by any float, NaN and infinities included."""
    values = st.sampled_from([math.nan, math.inf, -math.inf]) | st.floats()  # the non-finite ones often
    return st.lists(st.tuples(st.sampled_from(STATE_FLOATS), values), min_size=1, max_size=6).map(
        lambda changes: msgpack.packb(_apply_all(STATE_WIRE, changes))
    )


def _apply_all(obj: object, changes: list[tuple[tuple[object, ...], float]]) -> object:
    for path, value in changes:
        obj = _replaced(obj, path, value)
    return obj


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(_state_with_fuzzed_leaves() | _mutated_intent_maps().map(msgpack.packb) | json_like.map(msgpack.packb))
def test_fuzz_nothing_non_finite_gets_through_a_decoder(payload: bytes) -> None:
    for decode in (p.decode_intent, p.decode_state, p.decode_info, p.decode_config):
        try:
            result = decode(payload)
        except ProtocolError:
            continue
        assert _all_finite(result), result
