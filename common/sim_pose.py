"""The simulated robot's ground-truth pose (``tetra/<id>/sim/pose``, docs/protocol.md "SimPose"): a validating
decoder and the message's JSON Schema (for the bridge's plots and the recordings). Pure: msgpack, numpy (imported
when decoding, so that the recorder, which needs only the schema at start-up, stays light)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import msgpack

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

SCHEMA_VERSION: Final = 1
MAX_BYTES: Final = 4096
"""A pose message is ~250 bytes; anything far larger is not one."""

SIM_POSE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tetra.SimPose",
    "description": "Ground truth of the simulated robot (docs/protocol.md SimPose). Units: m, rad, s.",
    "type": "object",
    "properties": {
        "schema": {"const": SCHEMA_VERSION},
        "time": {"type": "number", "description": "s, simulated time of the sample"},
        "position": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 3,
            "maxItems": 3,
            "description": "m, the hub (origin of {O_R}) in the world, z up",
        },
        "rotation": {
            "type": "array",
            "minItems": 3,
            "maxItems": 3,
            "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
            "description": "R_world_robot, rows",
        },
        "quaternion": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 4,
            "maxItems": 4,
            "description": "w, x, y, z of the same rotation",
        },
        "heading": {
            "type": "number",
            "minimum": -math.pi - 1e-9,
            "maximum": math.pi + 1e-9,
            "description": "rad, yaw of {O_R}'s X axis on the floor from world +X",
        },
        "top_limb": {"type": "integer", "minimum": 1, "maximum": 4},
    },
    "required": ["schema", "time", "position", "rotation", "quaternion", "heading", "top_limb"],
    "additionalProperties": False,
}
"""JSON Schema of a SimPose as JSON (the msgpack map's fields, unchanged)."""


class SimPoseError(ValueError):
    """A ``sim/pose`` payload that is not a valid SimPose."""


@dataclass(frozen=True, slots=True)
class SimPose:
    time: float
    """s, simulated."""
    position: NDArray[np.float64]
    """(3,) m."""
    rotation: NDArray[np.float64]
    """(3, 3) R_world_robot."""
    quaternion: tuple[float, float, float, float]
    """w, x, y, z."""
    heading: float
    """rad."""
    top_limb: int

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (:data:`SIM_POSE_SCHEMA`)."""
        return {
            "schema": SCHEMA_VERSION,
            "time": self.time,
            "position": self.position.tolist(),
            "rotation": self.rotation.tolist(),
            "quaternion": list(self.quaternion),
            "heading": self.heading,
            "top_limb": self.top_limb,
        }


def _numbers(obj: Any, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    import numpy as np

    try:
        values = np.array(obj, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SimPoseError(f"sim pose {name}: expected numbers of shape {shape}") from exc
    if values.shape != shape or not np.all(np.isfinite(values)):
        raise SimPoseError(f"sim pose {name}: expected finite numbers of shape {shape}, got {values.shape}")
    return values


def _number(obj: Any, name: str) -> float:
    if isinstance(obj, bool) or not isinstance(obj, int | float) or not math.isfinite(obj):
        raise SimPoseError(f"sim pose {name}: expected a finite number, got {obj!r}")
    return float(obj)


def decode_sim_pose(payload: bytes) -> SimPose:
    """Decode and validate a SimPose; :class:`SimPoseError` on anything malformed."""
    if len(payload) > MAX_BYTES:
        raise SimPoseError(f"sim pose of {len(payload)} bytes (at most {MAX_BYTES})")
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, msgpack.UnpackException) as exc:
        raise SimPoseError(f"sim pose is not msgpack: {exc}") from exc
    if not isinstance(obj, dict):
        raise SimPoseError("sim pose is not a map")
    fields = set(SIM_POSE_SCHEMA["properties"])
    if set(obj) != fields:
        raise SimPoseError(f"sim pose fields {sorted(obj)}: expected {sorted(fields)}")
    if obj["schema"] != SCHEMA_VERSION:
        raise SimPoseError(f"sim pose schema {obj['schema']!r}: expected {SCHEMA_VERSION}")
    import numpy as np

    rotation = _numbers(obj["rotation"], (3, 3), "rotation")
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0.0:
        raise SimPoseError("sim pose rotation is not a rotation matrix")
    quaternion = _numbers(obj["quaternion"], (4,), "quaternion")
    top = obj["top_limb"]
    if isinstance(top, bool) or not isinstance(top, int) or not 1 <= top <= 4:
        raise SimPoseError(f"sim pose top_limb {top!r}: expected 1..4")
    w, x, y, z = (float(v) for v in quaternion)
    return SimPose(
        time=_number(obj["time"], "time"),
        position=_numbers(obj["position"], (3,), "position"),
        rotation=rotation,
        quaternion=(w, x, y, z),
        heading=_number(obj["heading"], "heading"),
        top_limb=top,
    )
