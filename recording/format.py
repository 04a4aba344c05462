"""The recording format: channels, kinds, JSON schemas and the conversion of one sample and back.

What a recording holds (docs/recording.md) and how a wire message becomes MCAP records and back, shared by the
writer (:mod:`recording.writer`), the reader (:mod:`recording.reader`), the replay and the console's report, so
none of them guesses a field name:

- One channel per Zenoh key, topic = the key. Messages are JSON with a JSON Schema channel.
- ``cmd/intent`` and ``state`` are validated with common/protocol.py's decoders and written as the wire
  map in JSON (schema ``tetra.Intent`` / ``tetra.RobotState``). The wire bytes are restored exactly by
  msgpack-encoding the JSON again; the recorder checks that this round trip is exact before it relies on
  it, else the message goes to the raw channel.
- ``image`` camera images likewise: exact wire bytes (message encoding ``tetra-image``, common/imagemsg.py) and
  their header as JSON on ``<key>#header`` (schema ``tetra.ImageHeader``); the image is never re-encoded;
- ``disparity`` maps are kept as their exact wire bytes on topic ``<key>`` (message encoding
  ``tetra-mapcodec``, no schema: common/mapcodec.py is the format), and their codec header is decoded to
  JSON on topic ``<key>#header`` (schema ``tetra.MapHeader``): no decompression, no re-encoding and no
  base64 on the robot, exact for replay, and the header (nearest obstacle, valid fraction, sequence,
  capture time) plots in Foxglove. docs/recording.md gives the measured alternatives (base64 inside JSON,
  a foxglove.CompressedImage PNG per map) and why they are not the default.
- ``sim/pose`` is validated with common/sim_pose.py and written as JSON under its real schema ``tetra.SimPose``;
  a pose in another form goes to the generic channel. Any other msgpack map (future keys) is written as JSON
  (schema ``tetra.Message``).
- With ``well_known`` (``tetra record``'s default, not the edge's), each map's depth image and each camera
  image's picture are added in Foxglove's schemas on ``<key>#depth`` (``foxglove.RawImage``) and
  ``<key>#compressed`` (``foxglove.CompressedImage``), recording/wellknown.py; they are not wire messages.
- Messages that fail validation, or do not convert to JSON exactly, are kept byte for byte on a channel
  with topic ``<key>#raw`` (schema ``tetra.RawMessage``: reason, error, base64 payload). Nothing on the
  robot's keys is lost because it is malformed: that is exactly what one wants to look at afterwards.
- Liveliness changes of ``tetra/<robot>/alive/**`` go to topic ``<key>`` as ``{"alive": bool}``.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import json
import math
import struct
from collections.abc import Sequence
from typing import Any, Final

import msgpack

from common import keys, protocol
from common.sim_pose import SIM_POSE_SCHEMA, SimPoseError, decode_sim_pose

PROFILE: Final = "tetra"
"""MCAP header profile."""
FORMAT_VERSION: Final = 1
"""Version of this file layout, in the ``tetra.recording`` metadata record."""

# Message kinds: how a channel's JSON turns back into wire bytes.
KIND_INTENT: Final = "intent"
KIND_STATE: Final = "state"
KIND_MAP: Final = "map"
KIND_MAP_HEADER: Final = "map_header"
KIND_IMAGE: Final = "image"
KIND_IMAGE_HEADER: Final = "image_header"
KIND_MSGPACK: Final = "msgpack"
KIND_RAW: Final = "raw"
KIND_LIVELINESS: Final = "liveliness"
KIND_SIM_POSE: Final = "sim_pose"
KIND_DEPTH: Final = "depth_image"
"""A map's depth image as ``foxglove.RawImage`` on ``<key>#depth`` (recording/wellknown.py)."""
KIND_COMPRESSED: Final = "compressed_image"
"""A camera image's picture as ``foxglove.CompressedImage`` on ``<key>#compressed``."""
_JSON_KINDS: Final = (KIND_INTENT, KIND_STATE, KIND_MSGPACK, KIND_SIM_POSE)
"""Kinds whose JSON message *is* the msgpack wire map."""
_B64_KINDS: Final = (KIND_RAW,)
"""Kinds whose JSON message carries the wire bytes in base64 field ``payload``."""
MAP_ENCODING: Final = "tetra-mapcodec"
"""MCAP message encoding of the raw map channel (the bytes of common/mapcodec.py)."""
IMAGE_ENCODING: Final = "tetra-image"
"""MCAP message encoding of the raw camera-image channel (the bytes of common/imagemsg.py)."""
_BINARY_KINDS: Final = {KIND_MAP: MAP_ENCODING, KIND_IMAGE: IMAGE_ENCODING}
"""Kinds kept as their exact wire bytes, with their MCAP message encoding."""
_HEADER_KINDS: Final = (KIND_MAP_HEADER, KIND_IMAGE_HEADER)
_WELL_KNOWN_KINDS: Final = {KIND_DEPTH: "foxglove.RawImage", KIND_COMPRESSED: "foxglove.CompressedImage"}
"""Kinds derived from a wire message in one of Foxglove's well-known (protobuf) schemas -> the schema name."""
NOT_WIRE_KINDS: Final = (KIND_LIVELINESS, *_HEADER_KINDS, *_WELL_KNOWN_KINDS)
"""Kinds that record something about the traffic rather than a message that was on the wire."""


class RecordingError(RuntimeError):
    """A recording cannot be started (path exists, not writable, bad option) or a file cannot be read."""


# ---------------------------------------------------------------------------------------------------
# JSON Schemas


def _infer_schema(values: Sequence[Any]) -> dict[str, Any]:
    """A JSON Schema that accepts every one of ``values`` (examples of the same field)."""
    types: list[str] = []
    objects = [v for v in values if isinstance(v, dict)]
    arrays = [v for v in values if isinstance(v, list)]
    for v in values:
        name = ("null" if v is None else "boolean" if isinstance(v, bool) else "integer" if isinstance(v, int)
                else "number" if isinstance(v, float) else "string" if isinstance(v, str)
                else "array" if isinstance(v, list) else "object")  # fmt: skip
        if name not in types:
            types.append(name)
    if "integer" in types and "number" in types:
        types.remove("integer")
    schema: dict[str, Any] = {"type": types[0] if len(types) == 1 else types}
    if objects:
        names: list[str] = []
        for obj in objects:
            names += [k for k in obj if k not in names]
        props = {k: _infer_schema([o[k] for o in objects if k in o]) for k in names}
        fixed = all(set(o) == set(objects[0]) for o in objects)
        schema["properties"] = props
        if fixed and names and len(objects) == len(values) - values.count(None) and props:
            schema["required"] = names
    if arrays:
        items = [x for a in arrays for x in a]
        if items:
            schema["items"] = _infer_schema(items)
    return schema


def _protocol_examples() -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Wire maps of intents and states covering every optional field both empty and filled."""
    bare_intent = protocol.Intent(seq=0, sent=0.0, console_id="c", epoch=0)
    full_intent = dataclasses.replace(bare_intent, manoeuvre="lift", sigma_x=0.5, controllers=("yaw_rate",))
    bare_state = protocol.RobotState(robot_id="r", seq=0, time=0.0, pressures=(0.5,) * 12)
    full_state = dataclasses.replace(
        bare_state,
        pose=protocol.PoseStatus(top_limb=1, suggested_orientation=0),
        safety=protocol.SafetyStatus(intent_age=0.1, estop_source="edge", lease_holder="c", notice="n"),
        intent=protocol.IntentEcho(seq=1, epoch=2, sent=3.0, console_id="c"),
        rejected={"stale": 1},
        devices=protocol.DeviceStatus(regulator="sim", camera={"fps": 60.0}, vision={"fps": 60.0}),
        errors=("e",),
    )
    intents = [protocol.intent_to_dict(bare_intent), protocol.intent_to_dict(full_intent)]
    states = [protocol.state_to_dict(bare_state), protocol.state_to_dict(full_state)]
    return intents, states


def _titled(schema: dict[str, Any], title: str, description: str) -> bytes:
    body = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        **schema,
    }
    return json.dumps(body, indent=1).encode()


def json_schemas() -> dict[str, bytes]:
    """Schema name -> JSON Schema document (bytes) for every channel kind this module writes.

    The protocol schemas are inferred from the wire maps that common/protocol.py itself produces, so
    they cannot drift from it; field meanings and units are in docs/protocol.md.
    """
    intents, states = _protocol_examples()
    b64 = {"type": "string", "contentEncoding": "base64"}
    header_schema = {"type": ["object", "null"], "description": "common/mapcodec.py MapHeader; NaN as null"}
    return {
        "tetra.Intent": _titled(
            _infer_schema(intents),
            "tetra.Intent",
            "Operator intent, console -> edge (common/protocol.py Intent; docs/protocol.md)",
        ),
        "tetra.RobotState": _titled(
            _infer_schema(states), "tetra.RobotState", "Robot state, edge -> consoles (common/protocol.py RobotState)"
        ),
        "tetra.MapHeader": _titled(
            {
                "type": "object",
                "required": ["header", "header_error", "size"],
                "properties": {
                    "header": header_schema,
                    "header_error": {"type": ["string", "null"]},
                    "size": {"type": "integer"},
                },
            },
            "tetra.MapHeader",
            "The codec header of a disparity map on <key> (size in bytes); error if unreadable",
        ),
        "tetra.ImageHeader": _titled(
            {
                "type": "object",
                "required": ["header", "header_error", "size"],
                "properties": {
                    "header": {"type": ["object", "null"], "description": "common/imagemsg.py ImageHeader"},
                    "header_error": {"type": ["string", "null"]},
                    "size": {"type": "integer"},
                },
            },
            "tetra.ImageHeader",
            "The header of a camera image on <key> (size in bytes); error if unreadable",
        ),
        "tetra.SimPose": json.dumps(SIM_POSE_SCHEMA, indent=1).encode(),
        "tetra.Message": _titled(
            {"type": "object"}, "tetra.Message", "A msgpack map on a robot key without a published schema, as JSON"
        ),
        "tetra.RawMessage": _titled(
            {
                "type": "object",
                "required": ["reason", "size", "payload"],
                "properties": {
                    "reason": {"type": "string"},
                    "error": {"type": ["string", "null"]},
                    "size": {"type": "integer"},
                    "payload": b64,
                },
            },
            "tetra.RawMessage",
            "A message kept byte for byte because it failed validation or JSON conversion",
        ),
        "tetra.Liveliness": _titled(
            {"type": "object", "required": ["alive"], "properties": {"alive": {"type": "boolean"}}},
            "tetra.Liveliness",
            "A liveliness token appeared (true) or went away (false)",
        ),
    }


_SCHEMA_OF_KIND: Final = {
    KIND_INTENT: "tetra.Intent",
    KIND_STATE: "tetra.RobotState",
    KIND_MAP_HEADER: "tetra.MapHeader",
    KIND_IMAGE_HEADER: "tetra.ImageHeader",
    KIND_MSGPACK: "tetra.Message",
    KIND_RAW: "tetra.RawMessage",
    KIND_LIVELINESS: "tetra.Liveliness",
    KIND_SIM_POSE: "tetra.SimPose",
    **_WELL_KNOWN_KINDS,
}


_TOPIC_SUFFIX: Final = {
    KIND_RAW: "#raw",
    KIND_MAP_HEADER: "#header",
    KIND_IMAGE_HEADER: "#header",
    KIND_DEPTH: "#depth",
    KIND_COMPRESSED: "#compressed",
}


def channel_of(kind: str, key: str) -> tuple[str, str, str | None]:
    """(MCAP topic, message encoding, schema name or None) of the channel that records ``kind`` messages of ``key``."""
    if kind in _BINARY_KINDS:
        return key, _BINARY_KINDS[kind], None
    encoding = "protobuf" if kind in _WELL_KNOWN_KINDS else "json"
    return key + _TOPIC_SUFFIX.get(kind, ""), encoding, _SCHEMA_OF_KIND[kind]


# ---------------------------------------------------------------------------------------------------
# conversion of one sample


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


@functools.cache
def _orjson() -> Any:
    """The orjson module (the ``record`` extra), imported on first use so the edge starts without it."""
    try:
        import orjson
    except ImportError as exc:
        raise RecordingError("recording needs the 'record' extra: pip install 'tetra-teleop[record]'") from exc
    return orjson


def _dumps(obj: Any, *, non_str_keys: bool = False) -> bytes:
    """Compact JSON (orjson: about 14x faster than the standard library on a state).

    orjson writes NaN and infinities as null instead of refusing them, and floats in its own shortest
    round-trip form: :func:`_convert_one` therefore checks a message's exactness on the JSON it will store.
    Raises TypeError for what JSON cannot carry (bytes, integers beyond 64 bits, non-str keys unless
    ``non_str_keys``).
    """
    orjson = _orjson()
    return bytes(orjson.dumps(obj, option=orjson.OPT_NON_STR_KEYS if non_str_keys else 0))


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def map_header_json(payload: bytes) -> dict[str, Any]:
    """The codec header of a disparity-map message as a JSON-ready dict (NaN -> None).

    Reads only the header (common/mapcodec.py ``read_header``: magic, version, the header's and the payload's
    CRC-32 and length); it does not decompress the pixels (the console's decoder validates those). Raises
    ValueError for a message that is not a complete map.
    """
    from common import mapcodec

    h = mapcodec.read_header(payload)  # MapCodecError is a ValueError
    return {
        "sequence": h.sequence, "capture_time": _finite_or_none(h.capture_time), "height": h.height,
        "width": h.width, "codec": h.codec.name, "scale": h.scale, "downsample": h.downsample, "flags": h.flags,
        "focal_px": _finite_or_none(h.focal_px), "baseline_m": _finite_or_none(h.baseline_m),
        "min_disparity": h.min_disparity, "num_disparities": h.num_disparities,
        "nearest_m": _finite_or_none(h.nearest_m), "nearest_x": _finite_or_none(h.nearest_x),
        "nearest_y": _finite_or_none(h.nearest_y), "valid_fraction": _finite_or_none(h.valid_fraction),
        "payload_bytes": len(payload) - mapcodec.header_size(len(h.obstacles)),
        "obstacles": [dataclasses.asdict(o) for o in h.obstacles], "ahead_index": h.ahead_index,
        "ledge_m": _finite_or_none(h.ledge_m), "camera_height_m": _finite_or_none(h.camera_height_m),
    }  # fmt: skip


def image_header_json(payload: bytes) -> dict[str, Any]:
    """The header of a camera-image message as a JSON-ready dict; ValueError if it is malformed (common/imagemsg.py
    checks the fields, the length and the payload's CRC; the image itself is not decoded)."""
    import dataclasses

    from common.imagemsg import unpack_image

    header, _ = unpack_image(payload)
    return {**dataclasses.asdict(header), "codec": header.codec_name, "layout": header.layout_name}


def kind_of_key(key: str, robot_id: str) -> str:
    """The message kind recorded for a Zenoh key under ``tetra/<robot_id>/``."""
    if keys.console_of_key(key, robot_id, "intent") is not None:
        return KIND_INTENT
    if key == keys.state(robot_id):
        return KIND_STATE
    if key == keys.disparity(robot_id):
        return KIND_MAP
    if key == keys.image(robot_id):
        return KIND_IMAGE
    if key == keys.sim_pose(robot_id):
        return KIND_SIM_POSE
    return KIND_MSGPACK


def _raw(reason: str, error: str | None, payload: bytes) -> tuple[str, bytes]:
    return KIND_RAW, _dumps({"reason": reason, "error": error, "size": len(payload), "payload": _b64(payload)})


def convert(kind: str, payload: bytes, *, well_known: bool = False, log_time: int = 0) -> list[tuple[str, bytes]]:
    """One sample -> the (kind, data) messages to write. Never raises for bad payloads: they become raw.

    A map or a camera image gives two: its wire bytes as they are, and its header as JSON; with ``well_known``
    a third in a Foxglove schema (recording/wellknown.py, stamped ``log_time``): the map's depth image
    (``foxglove.RawImage``) or the image's picture (``foxglove.CompressedImage``); a message that does not
    decode gets none. Anything else gives one JSON message: the wire map, or a raw record of a payload that is
    invalid or not exactly JSON-convertible.
    """
    if kind == KIND_IMAGE:
        try:
            image: dict[str, Any] | None = image_header_json(payload)
            problem = None
        except ValueError as exc:
            image, problem = None, str(exc)
        out = [
            (KIND_IMAGE, payload),
            (KIND_IMAGE_HEADER, _dumps({"header": image, "header_error": problem, "size": len(payload)})),
        ]
        if well_known and image is not None:
            from recording.wellknown import compressed_image_message

            _add(out, KIND_COMPRESSED, compressed_image_message(payload, log_time))
        return out
    if kind == KIND_MAP:
        try:
            header: dict[str, Any] | None = map_header_json(payload)
            error = None
        except (ValueError, struct.error) as exc:
            header, error = None, str(exc)
        out = [
            (KIND_MAP, payload),
            (KIND_MAP_HEADER, _dumps({"header": header, "header_error": error, "size": len(payload)})),
        ]
        if well_known and header is not None:
            from recording.wellknown import depth_image_message

            _add(out, KIND_DEPTH, depth_image_message(payload, log_time))
        return out
    return [_convert_one(kind, payload)]


def _add(out: list[tuple[str, bytes]], kind: str, data: bytes | None) -> None:
    if data is not None:
        out.append((kind, data))


_STATE_SHAPE: dict[str, type] = {}
"""Top-level field -> type of a state's wire map (filled from common/protocol.py on first use)."""


def _state_shape() -> dict[str, type]:
    if not _STATE_SHAPE:
        example = protocol.state_to_dict(
            protocol.RobotState(
                robot_id="r", seq=0, time=0.0, pressures=(0.0,) * 12, intent=protocol.IntentEcho(0, 0, 0.0, "c")
            )
        )
        _STATE_SHAPE.update({k: dict if isinstance(v, dict) else list if isinstance(v, list)
                             else object for k, v in example.items()})  # fmt: skip
    return _STATE_SHAPE


def _check_state_shape(obj: dict[str, Any]) -> str | None:
    """Why a state's wire map does not have the protocol's shape (fields, nested maps, 12 pressures), or None.

    States are checked for shape only: the edge already validates every state it publishes
    (protocol.encode_state decodes its own output), and the full decoder would cost the robot about a
    third of the recorder's time. Intents, which come from outside, are validated in full.
    """
    shape = _state_shape()
    if obj.get("schema") != protocol.SCHEMA_VERSION:
        return f"schema = {obj.get('schema')!r}: expected {protocol.SCHEMA_VERSION}"
    if set(obj) != set(shape):
        return f"fields {sorted(set(obj) ^ set(shape))} differ from the protocol's"
    for key, kind in shape.items():
        value = obj[key]
        if kind is not object and not isinstance(value, kind) and not (key == "intent" and value is None):
            return f"{key}: expected a {kind.__name__}"
    if len(obj["pressures"]) != protocol.PRESSURE_COUNT:
        return f"pressures: {len(obj['pressures'])} items, expected {protocol.PRESSURE_COUNT}"
    return None


def _convert_one(kind: str, payload: bytes) -> tuple[str, bytes]:
    if kind == KIND_INTENT:
        try:
            protocol.decode_intent(payload)
        except protocol.ProtocolError as exc:
            return _raw(exc.reason.value, exc.detail, payload)
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types; all mean "not msgpack"
        return _raw("undecodable", f"{type(exc).__name__}: {exc}", payload)
    if not isinstance(obj, dict):
        return _raw("not_a_map", f"top level is {type(obj).__name__}", payload)
    if kind == KIND_SIM_POSE:  # only a valid SimPose goes on the channel whose schema says so
        try:
            decode_sim_pose(payload)
        except SimPoseError:
            kind = KIND_MSGPACK  # another form of pose (an older or foreign publisher): the generic channel
    if kind == KIND_STATE:
        problem = _check_state_shape(obj)
        if problem is not None:
            return _raw("shape", problem, payload)
    try:
        text = _dumps(obj)  # raises for bytes and integers beyond 64 bits, which JSON cannot carry
    except (TypeError, ValueError) as exc:
        return _raw("not_json", str(exc), payload)
    # The replay parses the JSON and msgpack-encodes it again: the message is kept as JSON only if that
    # gives the wire bytes back. This catches NaN and infinities (stored as null), float32 and non-minimal
    # integers from another language's encoder, and anything else that JSON does not carry exactly.
    if msgpack.packb(_orjson().loads(text), use_bin_type=True) != payload:
        return _raw("inexact", "msgpack re-encoding of the JSON differs from the wire bytes", payload)
    return kind, text


def restore_payload(kind: str, data: bytes) -> bytes:
    """The wire bytes of a recorded message from its JSON (inverse of :func:`convert`)."""
    if kind in _BINARY_KINDS:
        return data
    obj = json.loads(data)
    if kind in _JSON_KINDS:
        return bytes(msgpack.packb(obj, use_bin_type=True))
    if kind in _B64_KINDS:
        return base64.b64decode(obj["payload"], validate=True)
    raise RecordingError(f"a {kind!r} record describes traffic; it has no wire payload")
