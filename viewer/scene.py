"""What a viewer draws, computed from what the robot publishes (pure: numpy and common/ only).

- :func:`robot_shape`: the commanded shape of the robot from the 12 pressures of a state: pressure map
  inverted and projected on the backbone (Sec. III-A), eq. (2) for each limb's ``(theta, phi)``, the arcs of
  eqs. (3)-(4) placed by eq. (6); the centre of gravity, ground contacts and support polygon of
  common/kinematics/mass.py for the body held in a given rotation (Sec. IV-D).
- :func:`nearest_in_camera`: the nearest obstacle of a map's header as a point in the left eye's optical frame
  (the map's depth image in mm is common/mapcodec.py :func:`~common.mapcodec.depth_image_mm`).
- :func:`camera_mount`: where the left eye sits on Limb1's tip (the camera rides on physical Limb1).

Frames (names used by the bridge and the recording): ``world`` (z up), ``robot`` ({O_R}, the hub), ``limb1_tip``
(eq. (3) at xi = 1 on physical Limb1), ``camera`` (left eye, optical convention: x right, y down, z ahead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from common.config import RobotConfig
from common.kinematics.mass import static_stability
from common.kinematics.module import (
    PHI_MAX,
    configuration_from_lengths,
    lengths_from_pressures,
    project_to_backbone,
)
from common.kinematics.robot import limb_base_transforms, limb_transforms
from common.mapcodec import MapHeader
from common.remap import ORIENTATIONS

FloatArray = NDArray[np.float64]

ARC_POINTS: Final = 17
"""Points sampled along each limb's centre line (xi = 0, 1/16, ..., 1): a 0.24 m limb bent to PHI_MAX is
then drawn with chords of 15 mm, within 1.3 mm of the true arc."""

# Where the stereo camera sits on Limb1's tip (the paper's rig and the simulated one alike; see
# robot_edge/sim/config.py SimCameraConfig, which the simulation renders with): its optical centres
# MOUNT_HEIGHT above the tip along the limb's axis, BASELINE apart across it, pitched TILT down.
CAMERA_TILT_DEG: Final = 10.0
CAMERA_MOUNT_HEIGHT: Final = 0.025
CAMERA_BASELINE: Final = 0.060


@dataclass(frozen=True, slots=True)
class RobotShape:
    """The commanded shape of the robot for one state, in {O_R} (m, rad)."""

    theta: FloatArray
    """(4,) rad. Bending direction of each physical limb, eq. (2b)."""
    phi: FloatArray
    """(4,) rad. Bending angle of each physical limb, eq. (2a), at most PHI_MAX."""
    arcs: FloatArray
    """(4, ARC_POINTS, 3) m. Points of each limb's centre line, base to tip, eqs. (3), (4), (6)."""
    bases: FloatArray
    """(4, 3) m. Limb bases on the hub."""
    limb1_tip: FloatArray
    """(4, 4) homogeneous transform {O_R} -> Limb1's tip frame (the camera's mount)."""
    cog: FloatArray
    """(3,) m. Centre of gravity in {O_R}."""
    rotation: FloatArray
    """(3, 3) R_world_robot the stability picture below assumes (true pose, or the commanded orientation's)."""
    ground_z: float
    """m. Height of the ground plane below the hub, in the world-aligned frame at the hub (the lowest point)."""
    contacts: NDArray[np.bool_]
    """(4,) limbs whose lowest point touches the ground."""
    lowest: FloatArray
    """(4, 3) m. Lowest point of each limb, in {O_R}."""
    polygon: FloatArray
    """(k, 3) m. Support polygon vertices on the ground (anti-clockwise seen from above), in {O_R}."""
    cog_ground: FloatArray
    """(3,) m. The CoG's vertical projection on the ground, in {O_R}."""
    margin: float
    """m. Signed distance of the CoG projection to the polygon's edge (positive inside, Sec. IV-D)."""


def configuration_from_pressures(config: RobotConfig, pressures: object) -> tuple[FloatArray, FloatArray]:
    """Per-limb ``(theta, phi)`` (rad, shape (4,)) realised by 12 pressures (bar, L1P1..L4P3).

    The inverse pressure map gives the PMA length changes, the inextensible backbone keeps their zero-sum part
    (a clipped pressure cannot lengthen the limb), eq. (2) gives the configuration; phi is limited to PHI_MAX
    (the farthest the module bends, as in the simulation).
    """
    p = np.asarray(pressures, dtype=np.float64)
    if p.shape != (12,) or not np.all(np.isfinite(p)):
        raise ValueError(f"pressures: expected 12 finite values (bar), got shape {p.shape}")
    lengths = project_to_backbone(lengths_from_pressures(p.reshape(4, 3), config.pressure.gain, config.pressure.offset))
    theta, phi = configuration_from_lengths(lengths, config.module.radius)
    return theta, np.minimum(phi, PHI_MAX)


def orientation_rotation(orientation: int) -> FloatArray:
    """R_world_robot of a body standing in remap orientation ``orientation`` (0..11) with heading zero.

    The gaits of orientation o run the body as the as-built robot turned by ``g = ORIENTATIONS[o].rotation``
    (``g a_k = a_roles[k]``), so the body stands with its top limb up when ``R g = I``: ``R = g^T``.
    """
    rotation: FloatArray = np.asarray(ORIENTATIONS[int(orientation)].rotation, dtype=np.float64).T
    return rotation


def euler_zyx(rotation: FloatArray) -> tuple[float, float, float]:
    """``(alpha, beta, gamma)`` of eq. (7) (R = R_Z(gamma) R_Y(beta) R_X(alpha)) for a rotation matrix."""
    r = np.asarray(rotation, dtype=np.float64)
    s = -float(r[2, 0])
    if abs(s) < 1.0 - 1e-12:
        beta = math.asin(s)
        alpha = math.atan2(float(r[2, 1]), float(r[2, 2]))
        gamma = math.atan2(float(r[1, 0]), float(r[0, 0]))
    else:  # gimbal lock: only alpha -/+ gamma is defined; put it all in alpha
        beta = math.copysign(math.pi / 2.0, s)
        gamma = 0.0
        alpha = math.atan2(math.copysign(1.0, s) * float(r[0, 1]), float(r[1, 1]))
    return alpha, beta, gamma


def robot_shape(config: RobotConfig, pressures: object, rotation: FloatArray) -> RobotShape:
    """The commanded shape, CoG, contacts and support polygon for 12 pressures (bar).

    ``rotation`` is R_world_robot (3x3): the simulation's true one, or :func:`orientation_rotation` of the
    commanded orientation. The stability picture is the rigid one of common.kinematics.mass.static_stability:
    the body held in ``rotation`` and the ground under its lowest point.
    """
    theta, phi = configuration_from_pressures(config, pressures)
    xi = np.linspace(0.0, 1.0, ARC_POINTS)[:, None]  # (N, 1) against the 4 limbs
    frames = limb_transforms(config, theta, phi, xi)  # (N, 4, 4, 4)
    arcs = np.ascontiguousarray(frames[..., :3, 3].transpose(1, 0, 2))  # (4, N, 3)
    r = np.asarray(rotation, dtype=np.float64)
    alpha, beta, gamma = euler_zyx(r)
    stability = static_stability(config, theta, phi, (alpha, beta, gamma, 0.0, 0.0, 0.0))
    ground = float(np.min(stability.lowest[:, 2]))
    rt = r.T  # world-aligned at the hub -> {O_R}
    polygon = stability.polygon
    polygon_world = np.column_stack([polygon, np.full(len(polygon), ground)]) if len(polygon) else np.zeros((0, 3))
    cog_ground = np.array([stability.cog[0], stability.cog[1], ground]) @ rt.T
    return RobotShape(
        theta=theta,
        phi=phi,
        arcs=arcs,
        bases=limb_base_transforms(config)[:, :3, 3].copy(),
        limb1_tip=frames[-1, 0].copy(),
        cog=stability.cog @ rt.T,  # q_b has no translation: cog_world = R cog_body
        rotation=r,
        ground_z=ground,
        contacts=stability.contacts,
        lowest=stability.lowest @ rt.T,
        polygon=polygon_world @ rt.T,
        cog_ground=cog_ground,
        margin=float(stability.margin),
    )


def camera_mount(
    tilt_deg: float = CAMERA_TILT_DEG, mount_height: float = CAMERA_MOUNT_HEIGHT, baseline: float = CAMERA_BASELINE
) -> FloatArray:
    """(4, 4) transform Limb1's tip frame -> the left eye's optical frame (x right, y down, z along the view).

    The pair looks along the tip frame's +X (the robot's forward when Limb1 is straight and up), pitched
    ``tilt_deg`` down; the left eye sits at +Y (the robot's left), ``baseline / 2`` off the axis.
    """
    t = math.radians(tilt_deg)
    forward = np.array([math.cos(t), 0.0, -math.sin(t)])
    down = -np.array([math.sin(t), 0.0, math.cos(t)])
    right = np.cross(down, forward)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2] = right, down, forward
    out[:3, 3] = (0.0, baseline / 2.0, mount_height)
    return out


def map_intrinsics(header: MapHeader) -> tuple[float, float, float]:
    """``(f, cx, cy)`` in px of the carried (possibly downsampled) map, principal point at its centre.

    The header carries the rectified focal length of the full-resolution eye; a k-times downsampled map has
    f / k. The rectified principal point is not on the wire: the image centre is the ideal (and the
    simulated) camera's, within a few pixels of a calibrated one.
    """
    k = float(header.downsample)
    return header.focal_px / k, (header.width - 1) / 2.0, (header.height - 1) / 2.0


def nearest_in_camera(header: MapHeader) -> FloatArray | None:
    """The header's nearest obstacle as (x, y, z) m in the left eye's optical frame, or None if there is none.

    ``nearest_x``, ``nearest_y`` are full-resolution pixels and ``nearest_m`` its depth Z; x = (u - cx) Z / f.
    """
    z, u, v = header.nearest_m, header.nearest_x, header.nearest_y
    if not (math.isfinite(z) and math.isfinite(u) and math.isfinite(v)) or z <= 0.0:
        return None
    k = float(header.downsample)
    f, cx, cy = map_intrinsics(header)
    return np.array([(u / k - cx) * z / f, (v / k - cy) * z / f, z])


def quaternion_xyzw(rotation: FloatArray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method: stable for every rotation)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = float(m[0, 0] + m[1, 1] + m[2, 2])
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    return float(x) / norm, float(y) / norm, float(z) / norm, float(w) / norm
