"""Foxglove's well-known messages (foxglove-sdk, extra ``foxglove``) for what viewer.scene computes.

Every function returns an SDK message object (``.encode()`` gives its protobuf bytes, ``get_schema()`` its
schema) or, for the plots, a JSON-able dict with its JSON Schema (:data:`STATE_SCHEMA`, :data:`STICK_SCHEMA`).
Times are integer nanoseconds since the epoch (the bridge's receive time: the edge's clock is monotonic and
another machine's).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Final

import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    CompressedImage,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    RawImage,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)
from numpy.typing import NDArray

from common.joystick import GaitMode
from common.mapcodec import MapHeader
from common.protocol import SAFETY_STATES, RobotState
from recording.wellknown import CAMERA_FRAME, raw_depth_image
from recording.wellknown import compressed_image as wellknown_compressed_image
from viewer.scene import RobotShape, map_intrinsics, quaternion_xyzw

WORLD: Final = "world"
ROBOT: Final = "robot"
LIMB1_TIP: Final = "limb1_tip"
CAMERA: Final = CAMERA_FRAME

LIMB_COLOURS: Final = ((0.85, 0.33, 0.10), (0.00, 0.45, 0.74), (0.47, 0.67, 0.19), (0.49, 0.18, 0.56))
"""RGB of physical Limbs 1-4 (the same in every panel and in the layout's plots)."""
GAIT_MODES: Final = tuple(m.value for m in GaitMode)
"""``gait.mode_index`` is the position of ``gait.mode`` here (plottable)."""

_IDENTITY: Final = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def timestamp(ns: int) -> Timestamp:
    """An SDK timestamp from integer ns since the epoch."""
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _colour(rgb: Sequence[float], a: float = 1.0) -> Color:
    return Color(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=a)


def _points(xyz: NDArray[np.float64]) -> list[Point3]:
    return [Point3(x=x, y=y, z=z) for x, y, z in xyz.tolist()]


def _pose(xyz: Iterable[float], rotation: Quaternion = _IDENTITY) -> Pose:
    x, y, z = (float(v) for v in xyz)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=rotation)


def _sphere(xyz: Iterable[float], diameter: float, rgb: Sequence[float], a: float = 1.0) -> SpherePrimitive:
    d = float(diameter)
    return SpherePrimitive(pose=_pose(xyz), size=Vector3(x=d, y=d, z=d), color=_colour(rgb, a))


def _text(xyz: Iterable[float], text: str, rgb: Sequence[float] = (1.0, 1.0, 1.0)) -> TextPrimitive:
    return TextPrimitive(
        pose=_pose(xyz), billboard=True, font_size=14.0, scale_invariant=True, color=_colour(rgb), text=text
    )


def robot_scene(
    shape: RobotShape, ns: int, *, limb_diameter: float, roles: Sequence[int] = (1, 2, 3, 4)
) -> SceneUpdate:
    """The commanded robot in {O_R} (frame ``robot``): entities ``limbs``, ``body``, ``support``, ``cog``.

    ``limbs``: each physical limb's centre line (eqs. (3)-(4)) as a line as thick as the module, its tip
    labelled "L<j>" and the role it plays ("L2 (role 3)"); ``body``: the hub; ``support``: the support polygon
    on the ground (green when the CoG projects inside it, red otherwise) and a dot on each contact; ``cog``:
    the centre of gravity and its vertical projection on the ground.
    """
    t = timestamp(ns)
    role_of = {int(limb): k + 1 for k, limb in enumerate(roles)}
    lines, texts = [], []
    for j in range(4):
        lines.append(
            LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=_pose((0, 0, 0)),
                thickness=limb_diameter,
                points=_points(shape.arcs[j]),
                color=_colour(LIMB_COLOURS[j]),
            )
        )
        role = role_of.get(j + 1, j + 1)
        label = f"L{j + 1}" if role == j + 1 else f"L{j + 1} (role {role})"
        texts.append(_text(shape.arcs[j, -1], label, LIMB_COLOURS[j]))
    stable = shape.margin > 0.0
    support_rgb = (0.2, 0.8, 0.2) if stable else (0.9, 0.1, 0.1)
    support_lines = []
    if len(shape.polygon) >= 2:
        kind = LinePrimitiveLineType.LineLoop if len(shape.polygon) >= 3 else LinePrimitiveLineType.LineStrip
        support_lines.append(
            LinePrimitive(
                type=kind,
                pose=_pose((0, 0, 0)),
                thickness=0.004,
                points=_points(shape.polygon),
                color=_colour(support_rgb),
            )
        )
    contacts = [_sphere(shape.lowest[j], 0.02, support_rgb) for j in range(4) if bool(shape.contacts[j])]
    cog_line = LinePrimitive(
        type=LinePrimitiveLineType.LineStrip,
        pose=_pose((0, 0, 0)),
        thickness=0.002,
        points=_points(np.stack([shape.cog, shape.cog_ground])),
        color=_colour((1.0, 0.8, 0.0)),
    )
    hub = max(limb_diameter * 1.5, float(np.max(np.linalg.norm(shape.bases, axis=1))) * 2.0)
    return SceneUpdate(
        entities=[
            SceneEntity(timestamp=t, frame_id=ROBOT, id="limbs", lines=lines, texts=texts),
            SceneEntity(timestamp=t, frame_id=ROBOT, id="body", spheres=[_sphere((0, 0, 0), hub, (0.6, 0.6, 0.6))]),
            SceneEntity(
                timestamp=t,
                frame_id=ROBOT,
                id="support",
                lines=support_lines,
                spheres=contacts,
                texts=[_text(shape.cog_ground, f"margin {shape.margin * 1000:.0f} mm", support_rgb)],
            ),
            SceneEntity(
                timestamp=t,
                frame_id=ROBOT,
                id="cog",
                lines=[cog_line],
                spheres=[_sphere(shape.cog, 0.025, (1.0, 0.8, 0.0)), _sphere(shape.cog_ground, 0.015, (1.0, 0.8, 0.0))],
            ),
        ]
    )


def clear_scene(ns: int) -> SceneUpdate:
    """Delete every entity (the robot went away: an old shape must not look live)."""
    return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=timestamp(ns), type=SceneEntityDeletionType.All)])


def _transform(ns: int, parent: str, child: str, matrix: NDArray[np.float64]) -> FrameTransform:
    x, y, z = (float(v) for v in matrix[:3, 3])
    qx, qy, qz, qw = quaternion_xyzw(matrix[:3, :3])
    return FrameTransform(
        timestamp=timestamp(ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw),
    )


def body_transforms(ns: int, limb1_tip: NDArray[np.float64], camera_mount: NDArray[np.float64]) -> FrameTransforms:
    """``robot`` -> ``limb1_tip`` (the commanded shape) -> ``camera`` (the fixed mount)."""
    return FrameTransforms(
        transforms=[_transform(ns, ROBOT, LIMB1_TIP, limb1_tip), _transform(ns, LIMB1_TIP, CAMERA, camera_mount)]
    )


def world_transform(
    ns: int, rotation: NDArray[np.float64], position: Sequence[float] | NDArray[np.float64]
) -> FrameTransforms:
    """``world`` -> ``robot``: R_world_robot and the hub's position (m)."""
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = position
    return FrameTransforms(transforms=[_transform(ns, WORLD, ROBOT, m)])


def depth_image(header: MapHeader, depth_mm: NDArray[np.uint16], ns: int) -> RawImage:
    """The depth map as a 16UC1 image in mm (0 = no data) in the ``camera`` frame: the same message a recording
    stores per map (recording/depth.py)."""
    image: RawImage = raw_depth_image(header, depth_mm, ns)
    return image


def camera_calibration(header: MapHeader, ns: int) -> CameraCalibration:
    """Pinhole intrinsics of the carried map (rectified, no distortion), so the 3D panel can project it."""
    f, cx, cy = map_intrinsics(header)
    return CameraCalibration(
        timestamp=timestamp(ns),
        frame_id=CAMERA,
        width=header.width,
        height=header.height,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def nearest_scene(point: NDArray[np.float64] | None, ns: int) -> SceneUpdate:
    """The nearest obstacle as a red sphere with its distance, in the ``camera`` frame (deleted when none)."""
    if point is None:
        return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=timestamp(ns), id="nearest")])
    label = f"{float(np.linalg.norm(point)):.2f} m"
    return SceneUpdate(
        entities=[
            SceneEntity(
                timestamp=timestamp(ns),
                frame_id=CAMERA,
                id="nearest",
                spheres=[_sphere(point, 0.05, (1.0, 0.1, 0.1), 0.8)],
                texts=[_text(point, label, (1.0, 0.3, 0.3))],
                lines=[
                    LinePrimitive(
                        type=LinePrimitiveLineType.LineStrip,
                        pose=_pose((0, 0, 0)),
                        thickness=0.003,
                        points=_points(np.stack([np.zeros(3), point])),
                        color=_colour((1.0, 0.1, 0.1), 0.6),
                    )
                ],
            )
        ]
    )


def path_scene(positions: NDArray[np.float64], ns: int) -> SceneUpdate:
    """The simulated hub's true path in the ``world`` frame (the last few hundred poses)."""
    lines = []
    if len(positions) >= 2:
        lines.append(
            LinePrimitive(
                type=LinePrimitiveLineType.LineStrip,
                pose=_pose((0, 0, 0)),
                thickness=0.005,
                points=_points(positions),
                color=_colour((0.3, 0.7, 1.0)),
            )
        )
    return SceneUpdate(entities=[SceneEntity(timestamp=timestamp(ns), frame_id=WORLD, id="path", lines=lines)])


def compressed_image(data: bytes, fmt: str, ns: int) -> CompressedImage:
    """An encoded camera picture as it came (``fmt`` jpeg, png or webp) in the ``camera`` frame: the same message
    a recording stores per image (recording/wellknown.py)."""
    image: CompressedImage = wellknown_compressed_image(data, fmt, ns)
    return image


# --- plottable state ---------------------------------------------------------------------------------

_NUMBER: Final = {"type": "number"}
_INTEGER: Final = {"type": "integer"}
_NUMBER_OR_NULL: Final = {"type": ["number", "null"]}
_INTEGER_OR_NULL: Final = {"type": ["integer", "null"]}
_STRING_OR_NULL: Final = {"type": ["string", "null"]}


def _object(properties: Mapping[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {
        "type": "object",
        "properties": dict(properties),
        "required": list(properties),
        "additionalProperties": False,
    }
    if description:
        out["description"] = description
    return out


_LIMB: Final = _object({"P1": _NUMBER, "P2": _NUMBER, "P3": _NUMBER}, "bar, PMAs 1-3 of this physical limb")
_SHAPE: Final = _object({"theta": _NUMBER_OR_NULL, "phi": _NUMBER_OR_NULL}, "rad, eq. (2) of the commanded pressures")
STATE_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tetra.State",
    "description": "Every numeric field of the robot's state (docs/protocol.md RobotState), grouped for plotting.",
    **_object(
        {
            "robot": {"type": "string"},
            "seq": _INTEGER,
            "time": {"type": "number", "description": "s, the edge's monotonic clock"},
            "pressures": _object({f"L{j}": _LIMB for j in range(1, 5)}),
            "limbs": _object({f"L{j}": _SHAPE for j in range(1, 5)}),
            "gait": _object(
                {
                    "mode": {"type": "string", "enum": list(GAIT_MODES)},
                    "mode_index": {"type": "integer", "description": "position of mode in " + ", ".join(GAIT_MODES)},
                    "rho3": _NUMBER,
                    "rho4": _NUMBER,
                    "phase": _NUMBER,
                    "cog_shift": _NUMBER,
                    "orientation": _INTEGER,
                    "roles": {"type": "array", "items": _INTEGER, "minItems": 4, "maxItems": 4},
                }
            ),
            "pose": _object({"top_limb": _INTEGER_OR_NULL, "suggested_orientation": _INTEGER_OR_NULL}),
            "safety": _object(
                {
                    "state": {"type": "string", "enum": list(SAFETY_STATES)},
                    "state_index": {
                        "type": "integer",
                        "description": "position of state in " + ", ".join(SAFETY_STATES),
                    },
                    "watchdog_tripped": _INTEGER,
                    "estop_latched": _INTEGER,
                    "intent_age": {
                        "type": ["number", "null"],
                        "description": "s, edge clock (the link's latency + age)",
                    },
                    "watchdog_timeout": _NUMBER,
                    "lease_holder": _STRING_OR_NULL,
                    "estop_source": _STRING_OR_NULL,
                    "notice": _STRING_OR_NULL,
                }
            ),
            "intent": _object(
                {
                    "seq": _INTEGER_OR_NULL,
                    "epoch": _INTEGER_OR_NULL,
                    "sent": _NUMBER_OR_NULL,
                    "console": _STRING_OR_NULL,
                }
            ),
            "loop": _object(
                {k: _NUMBER for k in ("rate", "period_mean", "jitter_p50", "jitter_p99", "jitter_max", "work_p99")}
                | {k: _INTEGER for k in ("ticks", "window", "overruns")}
            ),
            "rejected": {"type": "object", "additionalProperties": _INTEGER},
            "stability": _object(
                {
                    "margin": {"type": ["number", "null"], "description": "m, positive when statically stable"},
                    "stable": _INTEGER,
                    "contacts": _INTEGER,
                    "cog": _object({"x": _NUMBER_OR_NULL, "y": _NUMBER_OR_NULL, "z": _NUMBER_OR_NULL}),
                }
            ),
            "bridge": _object({"age": {"type": "number", "description": "s from Zenoh receive to this message"}}),
        }
    ),
}
"""JSON Schema of the ``/tetra/state`` plot messages."""

STICK_SCHEMA: Final[dict[str, Any]] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tetra.Stick",
    "description": "The stick each console sends (its intents, watched, never answered).",
    **_object(
        {
            "console": {"type": "string"},
            "seq": _INTEGER,
            "sigma_x": _NUMBER,
            "sigma_y": _NUMBER,
            "estop": _INTEGER,
            "orientation": _INTEGER,
        }
    ),
}
"""JSON Schema of the ``/tetra/stick`` plot messages."""


def state_plot(state: RobotState, shape: RobotShape | None, age: float) -> dict[str, Any]:
    """The plot message of a state (see :data:`STATE_SCHEMA`); booleans as 0/1 so they plot as steps."""
    p = [float(v) for v in state.pressures]
    g, s, lp = state.gait, state.safety, state.loop
    echo = state.intent
    if shape is None:
        limbs: dict[str, dict[str, float | None]] = {f"L{j + 1}": {"theta": None, "phi": None} for j in range(4)}
        stability: dict[str, Any] = {
            "margin": None,
            "stable": 0,
            "contacts": 0,
            "cog": {"x": None, "y": None, "z": None},
        }
    else:
        limbs = {f"L{j + 1}": {"theta": float(shape.theta[j]), "phi": float(shape.phi[j])} for j in range(4)}
        cx, cy, cz = (float(v) for v in shape.cog)
        stability = {
            "margin": shape.margin,
            "stable": int(shape.margin > 0.0),
            "contacts": int(shape.contacts.sum()),
            "cog": {"x": cx, "y": cy, "z": cz},
        }
    return {
        "robot": state.robot_id,
        "seq": state.seq,
        "time": float(state.time),
        "pressures": {f"L{j + 1}": {"P1": p[3 * j], "P2": p[3 * j + 1], "P3": p[3 * j + 2]} for j in range(4)},
        "limbs": limbs,
        "gait": {
            "mode": g.mode,
            "mode_index": GAIT_MODES.index(g.mode) if g.mode in GAIT_MODES else -1,
            "rho3": float(g.rho3),
            "rho4": float(g.rho4),
            "phase": float(g.phase),
            "cog_shift": float(g.cog_shift),
            "orientation": g.orientation,
            "roles": list(g.roles),
        },
        "pose": {"top_limb": state.pose.top_limb, "suggested_orientation": state.pose.suggested_orientation},
        "safety": {
            "state": s.state,
            "state_index": SAFETY_STATES.index(s.state) if s.state in SAFETY_STATES else -1,
            "watchdog_tripped": int(s.watchdog_tripped),
            "estop_latched": int(s.estop_latched),
            "intent_age": None if s.intent_age is None else float(s.intent_age),
            "watchdog_timeout": float(s.watchdog_timeout),
            "lease_holder": s.lease_holder,
            "estop_source": s.estop_source,
            "notice": s.notice,
        },
        "intent": {
            "seq": None if echo is None else echo.seq,
            "epoch": None if echo is None else echo.epoch,
            "sent": None if echo is None else float(echo.sent),
            "console": None if echo is None else echo.console_id,
        },
        "loop": {
            "rate": float(lp.rate),
            "period_mean": float(lp.period_mean),
            "jitter_p50": float(lp.jitter_p50),
            "jitter_p99": float(lp.jitter_p99),
            "jitter_max": float(lp.jitter_max),
            "work_p99": float(lp.work_p99),
            "ticks": lp.ticks,
            "window": lp.window,
            "overruns": lp.overruns,
        },
        "rejected": {str(k): int(v) for k, v in state.rejected.items()},
        "stability": stability,
        "bridge": {"age": float(age)},
    }
