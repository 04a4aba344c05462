"""The whole robot (Sec. III-B, eqs. 6-8): the limb frames form a regular tetrahedron (erratum E1 for the
printed order), how much the paper's rounded 1.91 rad misses it, the floating base and world points."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import BodyConfig, RobotConfig
from common.kinematics.module import PHI_MAX, transform
from common.kinematics.robot import (
    base_transform,
    limb_base_transforms,
    limb_rotations,
    limb_rotations_as_printed,
    limb_transforms,
    rot_x,
    rot_y,
    rot_z,
    tip_positions,
    world_limb_transforms,
)

EXACT = math.acos(-1.0 / 3.0)  # rad, 1.9106332362490186
CONFIG = RobotConfig()
L = CONFIG.module.length


def _pair_angles(axes: np.ndarray) -> np.ndarray:
    """The six angles (rad) between pairs of limb axes, in the order (1,2) (1,3) (1,4) (2,3) (2,4) (3,4)."""
    pairs = itertools.combinations(range(4), 2)
    return np.array([math.acos(float(np.clip(axes[i] @ axes[j], -1, 1))) for i, j in pairs])


# --------------------------------------------------------------------------------------------------
# eq. (6): limb frames


def test_eq6_limb_axes_are_the_four_directions_of_a_regular_tetrahedron() -> None:
    """With pi/2 + delta = arccos(-1/3) (BodyConfig.exact_tetrahedral_angle, the default) every pair of
    limb axes has dot product -1/3, the axes sum to zero, and the frames are proper rotations."""
    rotations = limb_rotations(CONFIG.body.limb_angle)
    assert CONFIG.body.limb_angle == EXACT
    axes = rotations[:, :, 2]
    for i, j in itertools.combinations(range(4), 2):
        assert axes[i] @ axes[j] == pytest.approx(-1.0 / 3.0, abs=4e-16)
    np.testing.assert_allclose(axes.sum(axis=0), 0.0, atol=4e-16)
    for r in rotations:
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=4e-16)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=4e-16)


def test_eq6_paper_rounded_angle_misses_the_tetrahedron_by_0_63_mrad() -> None:
    """delta = 1.91 - pi/2 as printed: pi/2 + delta = 1.91 rad, 0.633 mrad short of arccos(-1/3).

    Limb1-to-ground-limb angles are 1.91 exactly (0.633 mrad short). Between ground limbs,
    cos(gamma) = cos^2 A + sin^2 A cos(120 deg) = (3 cos^2 A - 1) / 2; at the exact angle
    d(gamma)/dA = 3 cos A sin A / sin(gamma) = -1, so they are 0.633 mrad too wide. Dot products miss
    -1/3 by about 6e-4 (sin(A) * 0.633e-3)."""
    assert BodyConfig(exact_tetrahedral_angle=False).limb_angle == 1.91
    miss = EXACT - 1.91
    assert miss == pytest.approx(6.3324e-4, abs=1e-8)
    angles = _pair_angles(limb_rotations(1.91)[:, :, 2])
    np.testing.assert_allclose(angles[:3], 1.91, atol=1e-15)
    np.testing.assert_allclose(angles[3:] - EXACT, miss, rtol=1e-3)
    dots = limb_rotations(1.91)[:, :, 2] @ limb_rotations(1.91)[:, :, 2].T
    np.testing.assert_allclose(dots[0, 1:] + 1 / 3, math.sin(EXACT) * miss, rtol=2e-3)
    # the exact angle meets every pair to rounding
    np.testing.assert_allclose(_pair_angles(limb_rotations(EXACT)[:, :, 2]), EXACT, atol=1e-15)


def test_erratum_e1_printed_eq6_puts_limb3_and_limb4_on_limb2() -> None:
    """Erratum E1 (docs/paper-errata.md). Printed: T_Limb3 = R_Y(pi/2 + delta) R_Z(2 pi / 3) T_Limb1.
    R_Z turns Limb1's frame about its own Z axis first, which leaves that axis where it was; R_Y then
    tilts it exactly as for Limb2. So the printed Limbs 3 and 4 lie on Limb2's axis (only their X and Y
    axes turn), and the four limbs would span no tetrahedron. The corrected order
    R_Z(2 pi k / 3) R_Y(pi/2 + delta) turns the tilted Limb2 about the robot's Z by 120 and 240 degrees."""
    printed = limb_rotations_as_printed(EXACT)
    np.testing.assert_allclose(printed[2][:, 2], printed[1][:, 2], atol=1e-15)
    np.testing.assert_allclose(printed[3][:, 2], printed[1][:, 2], atol=1e-15)
    assert not np.allclose(printed[2], printed[1])  # the frames differ only by a twist about that axis
    corrected = limb_rotations(EXACT)
    np.testing.assert_allclose(corrected[1], printed[1], atol=0)  # Limb1 and Limb2 are as printed
    np.testing.assert_allclose(corrected[0], printed[0], atol=0)
    for k in (1, 2):
        np.testing.assert_allclose(corrected[k + 1], rot_z(2 * math.pi * k / 3) @ rot_y(EXACT), atol=1e-15)
    # the printed axes are far from a tetrahedron: Limb2-Limb3 angle 0 instead of 109.47 degrees
    assert _pair_angles(printed[:, :, 2])[3] == pytest.approx(0.0, abs=1e-7)


def test_eq6_frame_conventions() -> None:
    """{O_R}: Limb1 up; Limb2 forward (+X) and 19.47 degrees (arcsin(1/3)) below the horizontal;
    Limb3 on the left (+Y), Limb4 on the right (-Y), mirror images in the XZ plane; each ground frame's
    X axis points down the limb's outside (its bending direction theta = 0 is away from Limb1)."""
    rotations = limb_rotations(EXACT)
    axes = rotations[:, :, 2]
    np.testing.assert_allclose(axes[0], [0, 0, 1], atol=0)
    np.testing.assert_allclose(axes[1], [2 * math.sqrt(2) / 3, 0, -1 / 3], atol=1e-15)
    assert math.degrees(math.asin(-axes[1][2])) == pytest.approx(19.4712206, abs=1e-7)
    assert axes[2][1] > 0 > axes[3][1]
    mirror = np.diag([1.0, -1.0, 1.0])
    np.testing.assert_allclose(mirror @ axes[2], axes[3], atol=1e-15)
    # mirrored frames: R_4 = M R_3 M, so a bend at theta in {O_3} mirrors a bend at -theta in {O_4}
    np.testing.assert_allclose(rotations[3], mirror @ rotations[2] @ mirror, atol=1e-15)
    np.testing.assert_allclose(rotations[1][:, 0], [-1 / 3, 0, -2 * math.sqrt(2) / 3], atol=1e-15)


def test_turning_the_robot_by_120_degrees_about_limb1_permutes_the_ground_frames() -> None:
    rotations = limb_rotations(EXACT)
    turn = rot_z(2 * math.pi / 3)
    np.testing.assert_allclose(turn @ rotations[1], rotations[2], atol=1e-15)
    np.testing.assert_allclose(turn @ rotations[2], rotations[3], atol=1e-15)
    np.testing.assert_allclose(turn @ rotations[3], rotations[1], atol=1e-15)


def test_limb_base_transforms_place_bases_along_the_axes() -> None:
    for hub in (0.0, 0.03):
        config = RobotConfig(body=BodyConfig(hub_radius=hub))
        bases = limb_base_transforms(config)
        assert bases.shape == (4, 4, 4)
        np.testing.assert_allclose(bases[:, :3, 3], hub * limb_rotations(EXACT)[:, :, 2], atol=1e-17)
        np.testing.assert_array_equal(bases[:, 3], np.broadcast_to([0, 0, 0, 1.0], (4, 4)))


def test_limb_transforms_equal_the_per_limb_product() -> None:
    """Eq. (6): T_Limb_j(q, xi) = (base_j) T(q_j, xi), vectorised over a batch and over xi."""
    config = RobotConfig(body=BodyConfig(hub_radius=0.02))
    rng = np.random.default_rng(5)
    theta = rng.uniform(-math.pi, math.pi, (6, 4))
    phi = rng.uniform(0.0, PHI_MAX, (6, 4))
    xi = rng.uniform(0.0, 1.0, (6, 1))
    frames = limb_transforms(config, theta, phi, xi)
    assert frames.shape == (6, 4, 4, 4)
    bases = limb_base_transforms(config)
    for n in range(6):
        for j in range(4):
            expected = bases[j] @ transform(theta[n, j], phi[n, j], xi[n, 0], L)
            np.testing.assert_allclose(frames[n, j], expected, atol=1e-16)


def test_tip_positions_by_hand() -> None:
    """Straight limbs: tips at L a_j, e.g. Limb2 at L (2 sqrt(2)/3, 0, -1/3) = (0.226274, 0, -0.08) m.
    Limb1 bent by pi/2 toward +X: its tip at (2L/pi, 0, 2L/pi) (a quarter circle)."""
    tips = tip_positions(CONFIG, np.zeros(4), np.zeros(4))
    np.testing.assert_allclose(tips[1], [0.2262741699796952, 0.0, -0.08], atol=1e-16)
    np.testing.assert_allclose(tips, L * limb_rotations(EXACT)[:, :, 2], atol=1e-16)
    bent = tip_positions(CONFIG, np.zeros(4), np.array([math.pi / 2, 0, 0, 0]))
    np.testing.assert_allclose(bent[0], [2 * L / math.pi, 0, 2 * L / math.pi], atol=1e-16)
    assert tip_positions(CONFIG, np.zeros((3, 4)), np.zeros((3, 4))).shape == (3, 4, 3)


# --------------------------------------------------------------------------------------------------
# eq. (7), (8): floating base and the world


def test_eq7_base_transform_by_hand() -> None:
    """R_b = R_Z(gamma) R_Y(beta) R_X(alpha) (roll-pitch-yaw about fixed axes). Hand values: a roll of
    pi/2 takes +Y to +Z; a yaw of pi/2 takes +X to +Y; roll then pitch (both pi/2) takes +Y to +Z and then
    to +X, whereas the other order would leave it at +Z."""
    e_x, e_y, e_z = np.eye(3)
    np.testing.assert_allclose(base_transform((math.pi / 2, 0, 0, 0, 0, 0))[:3, :3] @ e_y, e_z, atol=1e-16)
    np.testing.assert_allclose(base_transform((0, 0, math.pi / 2, 0, 0, 0))[:3, :3] @ e_x, e_y, atol=1e-16)
    np.testing.assert_allclose(base_transform((math.pi / 2, math.pi / 2, 0, 0, 0, 0))[:3, :3] @ e_y, e_x, atol=1e-16)
    pose = base_transform((0.1, -0.4, 2.0, 1.0, 2.0, 3.0))
    np.testing.assert_allclose(pose[:3, :3], rot_z(2.0) @ rot_y(-0.4) @ rot_x(0.1), atol=0)
    np.testing.assert_array_equal(pose[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(pose[3], [0, 0, 0, 1.0])
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=4e-16)


def test_eq8_world_tip_by_hand() -> None:
    """Yaw pi/2 and translation (1, 2, 3): straight Limb2's tip L (2 sqrt(2)/3, 0, -1/3) turns onto +Y:
    (1, 2 + 0.226274, 3 - 0.08)."""
    world = world_limb_transforms(CONFIG, (0, 0, math.pi / 2, 1, 2, 3), np.zeros(4), np.zeros(4), 1.0)
    np.testing.assert_allclose(world[1, :3, 3], [1.0, 2.0 + L * 2 * math.sqrt(2) / 3, 3.0 - L / 3], atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(
    q_b=st.tuples(*(st.floats(-math.pi, math.pi) for _ in range(3)), *(st.floats(-5, 5) for _ in range(3))),
    theta=st.lists(st.floats(-math.pi, math.pi), min_size=4, max_size=4),
    phi=st.lists(st.floats(0.0, PHI_MAX), min_size=4, max_size=4),
)
def test_eq8_is_a_rigid_motion_of_the_robot_frame_picture(
    q_b: tuple[float, ...], theta: list[float], phi: list[float]
) -> None:
    """World frames are T_b T_Limb: inverting T_b recovers the {O_R} frames, and every distance between
    points of the robot is unchanged by the base pose."""
    xi = np.linspace(0.0, 1.0, 5)[:, None]
    local = limb_transforms(CONFIG, np.array(theta), np.array(phi), xi)
    world = world_limb_transforms(CONFIG, q_b, np.array(theta), np.array(phi), xi)
    pose = base_transform(q_b)
    np.testing.assert_allclose(np.linalg.inv(pose) @ world, local, atol=1e-13)
    p_local = local[..., :3, 3].reshape(-1, 3)
    p_world = world[..., :3, 3].reshape(-1, 3)
    d_local = np.linalg.norm(p_local[:, None] - p_local[None], axis=-1)
    d_world = np.linalg.norm(p_world[:, None] - p_world[None], axis=-1)
    np.testing.assert_allclose(d_world, d_local, atol=1e-13)
