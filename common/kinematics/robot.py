"""Kinematics of the whole tetrahedral robot (paper Sec. III-B, eqs. 6-8).

Frames. {O_R} is the robot frame at the centre of the tetrahedral joint, aligned with Limb1's base
frame (+Z along Limb1, pointing up when the robot stands as built). Each limb j has a base frame {O_j}
whose +Z is the limb's axis; a limb's centre line is given in {O_j} by eq. (4).

Eq. (6) as printed composes the rotations for Limb3 and Limb4 in the wrong order:
``R_Y(pi/2 + delta) R_Z(2 pi / 3)`` turns Limb1's frame about its own Z first, which leaves the Z axis
where it was, so Limb3's and Limb4's axes would coincide with Limb2's. The tetrahedral geometry needs the
ground limbs 120 degrees apart about the robot's Z: ``R_Z(2 pi k / 3) R_Y(pi/2 + delta)`` (erratum E1 in
docs/paper-errata.md). With that order the frames of Limbs 2-4 are copies of each other turned about
the robot's Z, and Limb2 points along +X (forward) and 19.5 degrees down.

Floating base (eq. 7): ``q_b = (alpha, beta, gamma, x_b, y_b, z_b)``; the paper names them Euler-angle
offsets without fixing the convention. We use roll-pitch-yaw about fixed axes:
``R_b = R_Z(gamma) R_Y(beta) R_X(alpha)``.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.config import RobotConfig
from common.kinematics.module import transform

FloatArray = NDArray[np.float64]

LIMB_COUNT: Final = 4


def rot_x(a: float) -> FloatArray:
    """Rotation matrix about X by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    """Rotation matrix about Y by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> FloatArray:
    """Rotation matrix about Z by ``a`` rad."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def limb_rotations(limb_angle: float) -> FloatArray:
    """Eq. (6), corrected (erratum E1): the rotations of the limb base frames in {O_R}, shape ``(4, 3, 3)``.

    ``limb_angle`` is pi/2 + delta (rad), the angle between Limb1's axis and each ground limb's axis:
    arccos(-1/3) for a regular tetrahedron (see ``BodyConfig.limb_angle``). Index 0 is Limb1.
    """
    tilt = rot_y(limb_angle)
    return np.stack([np.eye(3), tilt, rot_z(2.0 * math.pi / 3.0) @ tilt, rot_z(4.0 * math.pi / 3.0) @ tilt])


def limb_rotations_as_printed(limb_angle: float) -> FloatArray:
    """Eq. (6) exactly as printed, kept only so that erratum E1 can be demonstrated by a test."""
    tilt = rot_y(limb_angle)
    return np.stack([np.eye(3), tilt, tilt @ rot_z(2.0 * math.pi / 3.0), tilt @ rot_z(4.0 * math.pi / 3.0)])


def limb_base_transforms(config: RobotConfig) -> FloatArray:
    """Homogeneous transforms {O_R} -> {O_j} of the four limb bases, shape ``(4, 4, 4)``.

    The bases sit ``body.hub_radius`` out along each limb's axis (0 in the paper's model).
    """
    rotations = limb_rotations(config.body.limb_angle)
    out = np.zeros((LIMB_COUNT, 4, 4))
    out[:, :3, :3] = rotations
    out[:, :3, 3] = config.body.hub_radius * rotations[:, :, 2]
    out[:, 3, 3] = 1.0
    return out


def limb_transforms(config: RobotConfig, theta: ArrayLike, phi: ArrayLike, xi: ArrayLike) -> FloatArray:
    """Eq. (6): ``T_Limb_j(q_j, xi)`` in {O_R} for every limb, shape ``(..., 4, 4, 4)``.

    ``theta`` and ``phi`` have a trailing axis of 4 (one per limb); ``xi`` broadcasts against them.
    """
    local = transform(theta, phi, xi, config.module.length)
    result: FloatArray = limb_base_transforms(config) @ local
    return result


def base_transform(q_b: ArrayLike) -> FloatArray:
    """Eq. (7): ``T_b(q_b)`` world {O} -> robot {O_R} for ``q_b = (alpha, beta, gamma, x, y, z)``."""
    alpha, beta, gamma, x, y, z = (float(v) for v in np.asarray(q_b, dtype=np.float64))
    out = np.eye(4)
    out[:3, :3] = rot_z(gamma) @ rot_y(beta) @ rot_x(alpha)
    out[:3, 3] = (x, y, z)
    return out


def world_limb_transforms(
    config: RobotConfig, q_b: ArrayLike, theta: ArrayLike, phi: ArrayLike, xi: ArrayLike
) -> FloatArray:
    """Eq. (8): ``T_b(q_b) T_Limb_j(q_j, xi)``, every limb's point frames in the world, ``(..., 4, 4, 4)``."""
    result: FloatArray = base_transform(q_b) @ limb_transforms(config, theta, phi, xi)
    return result


def tip_positions(config: RobotConfig, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """Tip (xi = 1) of every limb in {O_R}, shape ``(..., 4, 3)`` m."""
    return limb_transforms(config, theta, phi, 1.0)[..., :3, 3]
