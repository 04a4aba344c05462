"""Limb-role remapping after a topple (paper Sec. V-E).

The tetrahedral robot can come to rest with any of its four limbs on top. Because the body is a regular
tetrahedron, every such pose is, up to a turn about the world's vertical, the as-built pose with the limbs
relabelled: the gaits keep running if each *role* (Limb1 = body limb on top, Limb2 = forward limb,
Limb3 = left, Limb4 = right, as in {O_R}) is handed to the physical limb that now sits where that role's
limb sat.

The rotations that map the tetrahedron onto itself form the tetrahedral group (12 proper rotations,
the alternating group A4 acting on the four limbs). One rotation is fixed by choosing which physical limb
is now on top (4 ways) and which of the other three now plays Limb2 (3 ways). For each, this module
computes, from the limb frames of eq. (6) (:func:`common.kinematics.robot.limb_rotations`) and never
from typed-in tables:

- ``rotation`` g (3x3, in {O_R}): maps the axis of role k onto the axis of the physical limb playing it,
  ``g a_k = a_roles[k]``. A robot whose body has world rotation ``R`` then behaves like an as-built
  robot with body rotation ``R g`` (its "role robot").
- ``roles``: the physical limb (1..4) playing role 1..4.
- ``twists`` (rad): g carries the axis of role k onto the physical limb's axis, but not its X axis onto
  the physical limb's X axis; the two base frames differ by a turn about the common Z,
  ``R_phys = g R_role R_Z(twist)``. These are the paper's R_z,3-4 ("computed and predefined in the
  system"), one per role. A target at orientation angle theta in the role's frame is therefore commanded
  to the physical limb at ``theta - twist``, with the same bending angle phi (eq. 4: the centre line
  depends on theta only through R_Z(theta)).

With those, :func:`remap_configuration` turns per-role (theta, phi) into per-physical-limb (theta, phi);
the limb shapes in the world are then exactly those of the role robot (tests/test_remap.py proves it for
all 12 orientations), so the same stick input drives the robot the same way relative to its new pose.

Pure functions on NumPy arrays; no I/O. The orientations are built once, at import, for the exact
tetrahedral angle arccos(-1/3): the symmetry group only exists for a regular tetrahedron (with the
paper's rounded 1.91 rad the limb axes miss it by 0.6 mrad, see ``BodyConfig.exact_tetrahedral_angle``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.kinematics.robot import LIMB_COUNT, limb_rotations

FloatArray = NDArray[np.float64]

TETRAHEDRAL_ANGLE: Final = math.acos(-1.0 / 3.0)
"""rad. Angle between any two limb axes of a regular tetrahedron (pi/2 + delta of eq. 6, exactly)."""

_AXIS_MATCH_TOLERANCE: Final = 1e-9
"""Largest |g a_k - a_p| accepted when identifying which limb axis a rotation lands on. The exact
geometry gives ~1e-16; anything near this bound means the limb axes are not a regular tetrahedron."""

_ORTHONORMAL_TOLERANCE: Final = 1e-6
"""Largest deviation of ``R^T R`` from the identity accepted for a measured body rotation (an IMU
quaternion in single precision is good to ~1e-7)."""


@dataclass(frozen=True)
class Orientation:
    """One of the 12 ways the robot can stand: which physical limb plays which role (Sec. V-E).

    Attributes:
        index: 0..11, position in :data:`ORIENTATIONS`; 0 is the robot as built.
        top_limb: physical limb (1..4) on top, playing role 1 (the body limb).
        roles: ``roles[k - 1]`` is the physical limb (1..4) that plays role k (Limb_k of the gaits).
        twists: rad, one per role, in (-pi, pi]: the physical limb's base frame is the role's base frame
            turned by ``twists[k - 1]`` about their common Z. A role-frame target at angle theta goes to
            the physical limb as ``theta - twist``.
        rotation: 3x3 rotation g in {O_R} with ``g a_k = a_roles[k]`` (a_j: limb j's axis). A body with
            world rotation R runs the gaits as an as-built body with world rotation ``R @ g``.
    """

    index: int
    top_limb: int
    roles: tuple[int, int, int, int]
    twists: tuple[float, float, float, float]
    rotation: FloatArray = field(compare=False, repr=False)

    @property
    def front_limb(self) -> int:
        """The physical limb (1..4) playing role 2 (the forward limb, +X of the role robot)."""
        return self.roles[1]

    @property
    def role_of_limb(self) -> tuple[int, int, int, int]:
        """``role_of_limb[p - 1]``: the role (1..4) that physical limb p plays (inverse of ``roles``)."""
        inverse = [0, 0, 0, 0]
        for role, limb in enumerate(self.roles, start=1):
            inverse[limb - 1] = role
        return (inverse[0], inverse[1], inverse[2], inverse[3])


def _limb_axes(limb_angle: float) -> FloatArray:
    """Unit axes (+Z of each limb's base frame) in {O_R}, shape (4, 3), from eq. (6)."""
    axes: FloatArray = limb_rotations(limb_angle)[:, :, 2]
    return axes


def _frame(first: FloatArray, second: FloatArray) -> FloatArray:
    """Right-handed orthonormal frame (columns) with X along ``first`` and ``second`` in the XY plane."""
    x = first / np.linalg.norm(first)
    y = second - (second @ x) * x
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def _wrap(angle: float) -> float:
    """Angle in (-pi, pi]."""
    wrapped = math.atan2(math.sin(angle), math.cos(angle))
    return math.pi if wrapped == -math.pi else wrapped


def build_orientations(limb_angle: float = TETRAHEDRAL_ANGLE) -> tuple[Orientation, ...]:
    """Compute the 12 proper rotations of the tetrahedron onto itself from the limb frames of eq. (6).

    Ordered by (top limb, front limb) lexicographically, so index 0 is (1, 2): the robot as built.
    ``limb_angle`` (rad) must describe a regular tetrahedron (arccos(-1/3)); otherwise the axis set has
    no such symmetry and a ``ValueError`` says by how much it misses.
    """
    frames = limb_rotations(limb_angle)
    axes = frames[:, :, 2]
    source = _frame(axes[0], axes[1])
    result: list[Orientation] = []
    for top in range(LIMB_COUNT):
        for front in range(LIMB_COUNT):
            if front == top:
                continue
            rotation = _frame(axes[top], axes[front]) @ source.T
            mapped = axes @ rotation.T  # row k: g a_k
            distance = np.linalg.norm(mapped[:, None, :] - axes[None, :, :], axis=-1)  # (role, limb)
            limbs = np.argmin(distance, axis=1)
            worst = float(np.max(distance[np.arange(LIMB_COUNT), limbs]))
            if worst > _AXIS_MATCH_TOLERANCE or len(set(limbs.tolist())) != LIMB_COUNT:
                raise ValueError(
                    f"limb_angle = {limb_angle!r} rad: the limb axes are not a regular tetrahedron "
                    f"(a symmetry misses an axis by {worst:.3g}); use arccos(-1/3) = {TETRAHEDRAL_ANGLE!r}"
                )
            twists = []
            for role in range(LIMB_COUNT):
                # R_phys = g R_role R_Z(twist)  =>  R_Z(twist) = (g R_role)^T R_phys
                turn = (rotation @ frames[role]).T @ frames[limbs[role]]
                twists.append(_wrap(math.atan2(turn[1, 0], turn[0, 0])))
            rotation.setflags(write=False)
            roles = tuple(int(p) + 1 for p in limbs)
            result.append(
                Orientation(
                    index=len(result),
                    top_limb=top + 1,
                    roles=(roles[0], roles[1], roles[2], roles[3]),
                    twists=(twists[0], twists[1], twists[2], twists[3]),
                    rotation=rotation,
                )
            )
    return tuple(result)


ORIENTATIONS: Final[tuple[Orientation, ...]] = build_orientations()
"""The 12 orientations, computed once; index 0 is the robot as built (roles (1, 2, 3, 4), no twists)."""

_LIMB_AXES: Final = _limb_axes(TETRAHEDRAL_ANGLE)
_BY_TOP_FRONT: Final = {(o.top_limb, o.front_limb): o for o in ORIENTATIONS}
_PHYSICAL_ORDER: Final = tuple(np.array([r - 1 for r in o.role_of_limb]) for o in ORIENTATIONS)
_TWISTS: Final = tuple(np.array(o.twists) for o in ORIENTATIONS)


def orientation_for(top_limb: int, front_limb: int) -> Orientation:
    """The orientation with physical limb ``top_limb`` on top and ``front_limb`` playing Limb2 (1..4 each)."""
    for name, value in (("top_limb", top_limb), ("front_limb", front_limb)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 1 <= value <= LIMB_COUNT:
            raise ValueError(f"{name} = {value!r}: expected a limb number 1..4")
    if top_limb == front_limb:
        raise ValueError(f"top_limb = front_limb = {top_limb}: the forward limb must be one of the other three")
    return _BY_TOP_FRONT[(int(top_limb), int(front_limb))]


def remap_configuration(
    orientation: Orientation, theta_roles: ArrayLike, phi_roles: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Per-role configurations to per-physical-limb configurations (Sec. V-E), vectorised.

    Args:
        orientation: one of :data:`ORIENTATIONS`.
        theta_roles: rad, shape ``(..., 4)``: orientation angle of role 1..4 in the role's own frame.
        phi_roles: rad, shape ``(..., 4)`` (broadcast against ``theta_roles``): bending angles.

    Returns:
        ``(theta, phi)``, each ``(..., 4)`` in physical-limb order 1..4: ``theta`` wrapped to [-pi, pi),
        ``theta_p = theta_role - twist_role`` and ``phi_p = phi_role`` for the role that limb p plays.
    """
    theta = np.asarray(theta_roles, dtype=np.float64)
    phi = np.asarray(phi_roles, dtype=np.float64)
    theta, phi = np.broadcast_arrays(theta, phi)
    if theta.ndim == 0 or theta.shape[-1] != LIMB_COUNT:
        raise ValueError(f"remap_configuration: expected a trailing axis of 4 limbs, got shape {theta.shape}")
    order = _PHYSICAL_ORDER[orientation.index]
    shifted = theta[..., order] - _TWISTS[orientation.index][order]
    theta_physical: FloatArray = np.remainder(shifted + np.pi, 2.0 * np.pi) - np.pi
    phi_physical: FloatArray = phi[..., order]
    return theta_physical, phi_physical


def _checked_rotation(rotation: ArrayLike) -> FloatArray:
    """The body rotation as a float (3, 3) array, or a ``ValueError`` if it is not a proper rotation."""
    matrix = np.asarray(rotation, dtype=np.float64)
    if matrix.shape != (3, 3):
        raise ValueError(f"R_world_robot: expected a 3x3 rotation matrix, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ValueError("R_world_robot: contains NaN or infinity")
    error = float(np.max(np.abs(matrix.T @ matrix - np.eye(3))))
    if error > _ORTHONORMAL_TOLERANCE or np.linalg.det(matrix) < 0.0:
        raise ValueError(
            f"R_world_robot: not a proper rotation (|R^T R - I| = {error:.3g}, det = {np.linalg.det(matrix):.6g})"
        )
    return matrix


def detect_top_limb(R_world_robot: ArrayLike) -> int:
    """The physical limb (1..4) whose axis points closest to world up (+Z), for a body rotation in the world.

    ``R_world_robot`` maps {O_R} coordinates to world coordinates (eq. 7's rotation, e.g. from an IMU).
    Exact ties (an edge pointing straight up) go to the lower limb number.
    """
    matrix = _checked_rotation(R_world_robot)
    heights = _LIMB_AXES @ matrix[2, :]  # world z of each limb axis
    return int(np.argmax(heights)) + 1


def suggest_orientation(R_world_robot: ArrayLike, heading_hint: ArrayLike | None = None) -> Orientation:
    """The orientation to run the gaits in after a topple: top limb detected, Limb2 chosen by heading.

    The role of Limb2 (the forward limb) goes to the ground limb whose horizontal direction (world XY of
    its axis) is closest in angle to ``heading_hint`` (a world vector, 2 or 3 components, only its XY part
    is used; default world +X), so the robot keeps crawling roughly the way the operator was heading.
    """
    matrix = _checked_rotation(R_world_robot)
    hint = np.array([1.0, 0.0]) if heading_hint is None else np.asarray(heading_hint, dtype=np.float64).ravel()
    if hint.shape not in ((2,), (3,)) or not np.all(np.isfinite(hint)) or math.hypot(hint[0], hint[1]) == 0.0:
        raise ValueError(f"heading_hint = {heading_hint!r}: expected a finite vector with a non-zero XY part")
    top = detect_top_limb(matrix)
    world_axes = _LIMB_AXES @ matrix.T  # row p: R a_p
    bearing = np.arctan2(world_axes[:, 1], world_axes[:, 0])
    # angular distance to the hint's bearing, in [0, pi]
    miss = np.abs(np.remainder(bearing - math.atan2(hint[1], hint[0]) + np.pi, 2.0 * np.pi) - np.pi)
    miss[top - 1] = np.inf
    return orientation_for(top, int(np.argmin(miss)) + 1)
