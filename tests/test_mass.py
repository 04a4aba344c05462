"""Mass properties and static stability (Sec. II, IV-D): limb centroids against their closed form and dense
sampling, the CoG, lowest arc points against sampling, the support polygon against scipy's hull, the signed
margin against hand values, and the Sec. IV-D effect of bending Limb1 toward the direction of travel."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.spatial import ConvexHull

from common.config import BodyConfig, ModuleConfig, RobotConfig
from common.kinematics.mass import (
    centre_of_gravity,
    centre_of_gravity_world,
    limb_centroids,
    lowest_points,
    nearest_edge_normal,
    stability_margin,
    static_stability,
    support_polygon,
)
from common.kinematics.module import PHI_MAX
from common.kinematics.robot import base_transform, limb_rotations, limb_transforms, rot_z

CONFIG = RobotConfig()
L = CONFIG.module.length
FRAMES = limb_rotations(CONFIG.body.limb_angle)
ZERO_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _closed_form_centroid_local(theta: float, phi: float) -> np.ndarray:
    """Mean of eq. (4) over xi in [0, 1], integrated by hand:
    int (L/phi)(1 - cos(xi phi)) dxi = L (phi - sin phi) / phi^2 (times cos, sin theta), and
    int (L/phi) sin(xi phi) dxi = L (1 - cos phi) / phi^2 (phi well away from 0: cancellation)."""
    radial = L * (phi - math.sin(phi)) / phi**2
    return np.array([radial * math.cos(theta), radial * math.sin(theta), L * (1.0 - math.cos(phi)) / phi**2])


def _sampled_centre_lines(config: RobotConfig, theta: np.ndarray, phi: np.ndarray, n: int) -> np.ndarray:
    """(n, 4, 3) points on every centre line in {O_R}, xi uniformly spaced (an oracle independent of mass.py)."""
    xi = np.linspace(0.0, 1.0, n)[:, None]
    return limb_transforms(config, theta[None, :], phi[None, :], xi)[..., :3, 3]


# --------------------------------------------------------------------------------------------------
# centroids and CoG


def test_straight_robot_has_its_cog_at_the_centre() -> None:
    """Sec. IV-D: "At rest, the CoG is at the center (origin of {O_R})": straight limbs have centroids
    (L/2) a_j and the four tetrahedral axes sum to zero; the hub sits at the origin."""
    for hub_radius in (0.0, 0.04):
        config = RobotConfig(body=BodyConfig(hub_radius=hub_radius))
        np.testing.assert_allclose(centre_of_gravity(config, np.zeros(4), np.zeros(4)), 0.0, atol=1e-17)
        np.testing.assert_allclose(
            limb_centroids(config, np.zeros(4), np.zeros(4)), (hub_radius + L / 2) * FRAMES[:, :, 2], atol=1e-16
        )


@pytest.mark.parametrize("phi", [1e-300, 1e-12, 1e-6, 0.0])
def test_centroid_is_finite_and_exact_for_a_nearly_straight_limb(phi: float) -> None:
    centroids = limb_centroids(CONFIG, np.full(4, 0.7), np.full(4, phi))
    np.testing.assert_allclose(centroids, (L / 2) * FRAMES[:, :, 2], atol=L * max(phi, 1e-300))


def test_centroids_match_the_closed_form_integral() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        theta = rng.uniform(-math.pi, math.pi, 4)
        phi = rng.uniform(1e-2, PHI_MAX, 4)
        expected = np.stack([FRAMES[j] @ _closed_form_centroid_local(theta[j], phi[j]) for j in range(4)])
        # the oracle, not the quadrature, limits the agreement: phi - sin(phi) and 1 - cos(phi) cancel
        # and lose about eps / phi^2 relative
        tolerance = 4 * L * np.finfo(float).eps * (1.0 + 1.0 / phi**2)
        error = np.max(np.abs(limb_centroids(CONFIG, theta, phi) - expected), axis=-1)
        assert np.all(error <= tolerance)


def test_quadrature_is_converged_at_eight_nodes() -> None:
    """Eight Gauss-Legendre nodes agree with twenty to rounding over the whole bending range, while two
    nodes visibly do not: the integration matters and the default resolves it."""
    phi = np.linspace(0.0, PHI_MAX, 41)[:, None] * np.ones(4)
    theta = np.linspace(-3.0, 3.0, 41)[:, None] * np.ones(4)
    eight = limb_centroids(CONFIG, theta, phi)
    # 8 and 20 terms round differently: a few ulp of L (ulp(0.24) = 2.8e-17)
    np.testing.assert_allclose(eight, limb_centroids(CONFIG, theta, phi, nodes=20), rtol=0, atol=4e-16)
    assert np.max(np.abs(limb_centroids(CONFIG, theta, phi, nodes=2) - eight)) > 1e-6


def test_centroids_match_dense_simpson_sampling() -> None:
    rng = np.random.default_rng(8)
    theta = rng.uniform(-math.pi, math.pi, 4)
    phi = rng.uniform(0.0, PHI_MAX, 4)
    points = _sampled_centre_lines(CONFIG, theta, phi, 2001)
    weights = np.ones(2001)
    weights[1:-1:2], weights[2:-1:2] = 4.0, 2.0  # composite Simpson
    simpson = np.einsum("n,nlk->lk", weights / weights.sum(), points)
    np.testing.assert_allclose(limb_centroids(CONFIG, theta, phi), simpson, rtol=0, atol=1e-13)


def test_cog_of_a_bent_body_limb_by_hand() -> None:
    """Limb1 bent by phi = pi/2 toward +X (theta = 0), the others straight.

    The straight ground limbs' centroids sum to (L/2)(a2 + a3 + a4) = -(L/2) e_z, and Limb1's is, from the
    closed form, L ((pi/2 - 1) / (pi/2)^2, 0, 1 / (pi/2)^2) = L (0.231335, 0, 0.405285). With
    m = 0.15 kg per module and M = 0.65 kg in all:
    CoG = (m / M) L (0.231335, 0, 0.405285 - 0.5) = (0.0128124, 0, -0.0052458) m.
    """
    q = math.pi / 2
    expected = (0.15 / 0.65) * L * np.array([(q - 1) / q**2, 0.0, 1 / q**2 - 0.5])
    np.testing.assert_allclose(expected, [0.0128124, 0.0, -0.0052458], atol=5e-8)
    cog = centre_of_gravity(CONFIG, np.zeros(4), np.array([q, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(cog, expected, atol=1e-16)


def test_hub_mass_weights_the_cog_toward_the_centre() -> None:
    """The hub (total - 4 m) is at the origin: a heavier hub scales every CoG offset by M / M'."""
    theta, phi = np.array([0.3, -1.0, 2.0, 0.1]), np.array([1.2, 0.4, 2.0, 0.9])
    light = centre_of_gravity(CONFIG, theta, phi)
    heavy = centre_of_gravity(RobotConfig(body=BodyConfig(total_mass=1.3)), theta, phi)
    np.testing.assert_allclose(heavy, light * 0.65 / 1.3, atol=1e-17)
    lengthy = centre_of_gravity(RobotConfig(module=ModuleConfig(mass=0.16)), theta, phi)
    np.testing.assert_allclose(lengthy, light * 0.16 / 0.15, atol=1e-17)


def test_cog_in_the_world_follows_the_base_pose() -> None:
    rng = np.random.default_rng(9)
    theta, phi = rng.uniform(-3, 3, 4), rng.uniform(0, 2.3, 4)
    q_b = (0.3, -0.2, 1.1, 0.5, -0.25, 0.1)
    pose = base_transform(q_b)
    world = centre_of_gravity_world(CONFIG, q_b, theta, phi)
    np.testing.assert_allclose(world, pose[:3, :3] @ centre_of_gravity(CONFIG, theta, phi) + pose[:3, 3], atol=1e-16)
    # vectorised over configurations
    batch = centre_of_gravity_world(CONFIG, q_b, np.stack([theta, theta]), np.stack([phi, phi * 0.5]))
    assert batch.shape == (2, 3)
    np.testing.assert_allclose(batch[0], world, atol=1e-17)


def test_centroids_reject_bad_shapes_and_node_counts() -> None:
    with pytest.raises(ValueError, match="trailing axis of 4"):
        limb_centroids(CONFIG, np.zeros(3), np.zeros(3))
    for nodes in (0, 65, 2.0, True):
        with pytest.raises(ValueError, match="nodes"):
            limb_centroids(CONFIG, np.zeros(4), np.zeros(4), nodes=nodes)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------------
# lowest points


@settings(max_examples=60, deadline=None)
@given(
    theta=st.lists(st.floats(-math.pi, math.pi), min_size=4, max_size=4),
    phi=st.lists(st.floats(0.0, PHI_MAX), min_size=4, max_size=4),
    attitude=st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi)),
)
def test_lowest_points_are_the_minimum_of_densely_sampled_centre_lines(
    theta: list[float], phi: list[float], attitude: tuple[float, float, float]
) -> None:
    q_b = (*attitude, 0.1, -0.2, 0.3)
    t, p = np.array(theta), np.array(phi)
    lowest = lowest_points(CONFIG, q_b, t, p)
    pose = base_transform(q_b)
    samples = _sampled_centre_lines(CONFIG, t, p, 4001) @ pose[:3, :3].T + pose[:3, 3]  # (n, 4, 3)
    sampled_min = samples[..., 2].min(axis=0)
    # the closed form is never above any sample, and the 4001-point grid gets within (L/4000)^2 / (2 R_bend)
    assert np.all(lowest[:, 2] <= sampled_min + 1e-15)
    assert np.all(lowest[:, 2] >= sampled_min - 1e-8)
    # and the point really lies on the centre line: its distance to the nearest sample is grid-sized
    gap = np.min(np.linalg.norm(samples - lowest[None], axis=-1), axis=0)
    assert np.all(gap <= L / 4000)


def test_a_straight_robot_stands_on_its_three_ground_tips() -> None:
    lowest = lowest_points(CONFIG, ZERO_POSE, np.zeros(4), np.zeros(4))
    np.testing.assert_allclose(lowest[1:], L * FRAMES[1:, :, 2], atol=1e-16)  # tips, z = -L/3
    np.testing.assert_allclose(lowest[1:, 2], -L / 3, atol=1e-16)
    np.testing.assert_allclose(lowest[0], 0.0, atol=1e-17)  # Limb1 points up: its base is lowest


def test_a_limb_curling_up_is_lowest_inside_its_arc() -> None:
    """Limb2 bent up (toward world +Z): its centre line leaves the hub heading 19.47 degrees down and turns
    up, so it dips to a minimum inside the arc where its tangent is level, at a = arctan(1/(3 sin A)) =
    arctan(1/(2 sqrt 2)) = 0.3398 rad of bend (A = arccos(-1/3)); neither end is that low."""
    frame = FRAMES[1]
    up = frame.T @ np.array([0.0, 0.0, 1.0])
    theta = np.array([0.0, math.atan2(up[1], up[0]), 0.0, 0.0])
    phi = np.array([0.0, 1.5, 0.0, 0.0])
    lowest = lowest_points(CONFIG, ZERO_POSE, theta, phi)[1]
    a_star = math.atan(1.0 / (2.0 * math.sqrt(2.0)))
    expected = limb_transforms(CONFIG, theta, phi, a_star / 1.5)[1, :3, 3]
    np.testing.assert_allclose(lowest, expected, atol=1e-15)
    ends = limb_transforms(CONFIG, theta, phi, np.array([[0.0], [1.0]]))[:, 1, :3, 3]
    assert lowest[2] < ends[:, 2].min() - 1e-3


# --------------------------------------------------------------------------------------------------
# support polygon and margin


def test_support_polygon_of_a_square_with_inner_and_collinear_points() -> None:
    points = [(0, 0), (1, 0), (1, 1), (0, 1), (0.5, 0.5), (0.5, 0.0), (1, 1)]
    hull = support_polygon(points)
    assert {tuple(v) for v in hull} == {(0, 0), (1, 0), (1, 1), (0, 1)}
    area = 0.5 * np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
    assert area == pytest.approx(1.0)  # positive: anti-clockwise


def test_degenerate_supports() -> None:
    assert support_polygon(np.zeros((0, 2))).shape == (0, 2)
    assert support_polygon([(1, 2), (1, 2)]).tolist() == [[1, 2]]
    assert len(support_polygon([(0, 0), (1, 1), (2, 2)])) == 2  # collinear: a segment
    with pytest.raises(ValueError, match="NaN"):
        support_polygon([(0, 0), (np.nan, 1)])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-20, 20), st.integers(-20, 20)), min_size=3, max_size=12))
def test_support_polygon_matches_scipy_convex_hull(grid: list[tuple[int, int]]) -> None:
    """Points on an integer grid: cross products are exact, so collinear points are exactly collinear and
    a hull is either degenerate or of area >= 1/2 (Qhull gives up on slivers, which our monotone chain
    handles as segments, tested above)."""
    pts = np.array(grid, dtype=float)
    hull = support_polygon(pts)
    if len(hull) < 3:
        assert np.linalg.matrix_rank(pts - pts[0]) <= 1  # degenerate only when really collinear
        return
    reference = ConvexHull(pts)
    assert hull.shape[0] <= len(reference.vertices)
    assert reference.volume == pytest.approx(
        0.5 * np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1]), abs=1e-12
    )
    # every input point is inside or on the hull
    assert np.all(stability_margin(pts, hull) >= -1e-12)


def test_margin_hand_values_for_the_unit_square() -> None:
    square = support_polygon([(0, 0), (1, 0), (1, 1), (0, 1)])
    cases = {(0.5, 0.5): 0.5, (0.9, 0.5): 0.1, (2.0, 0.5): -1.0, (2.0, 2.0): -math.sqrt(2), (1.0, 0.3): 0.0}
    points = np.array(list(cases))
    np.testing.assert_allclose(stability_margin(points, square), list(cases.values()), atol=1e-15)
    assert stability_margin((0.25, 0.5), square).shape == ()


def test_margin_on_point_segment_and_empty_supports() -> None:
    assert float(stability_margin((3.0, 4.0), [(0.0, 0.0)])) == pytest.approx(-5.0)
    segment = [(0.0, 0.0), (2.0, 0.0)]
    np.testing.assert_allclose(stability_margin([(1.0, 0.0), (1.0, -0.5), (3.0, 0.0)], segment), [0.0, -0.5, -1.0])
    assert float(stability_margin((0.0, 0.0), np.zeros((0, 2)))) == -math.inf
    with pytest.raises(ValueError, match="trailing axis of 2"):
        stability_margin((1.0, 2.0, 3.0), segment)


# --------------------------------------------------------------------------------------------------
# Sec. IV-D: the CoG shift


def test_as_built_margin_is_the_inradius_of_the_tip_triangle() -> None:
    """Straight limbs: the tips of Limbs 2-4 lie L sin(A) = L 2 sqrt(2)/3 from the axis, an equilateral
    triangle centred on the CoG whose inradius is half that: L sqrt(2)/3 = 0.113137 m."""
    result = static_stability(CONFIG, np.zeros(4), np.zeros(4))
    assert result.contacts.tolist() == [False, True, True, True]
    assert result.margin == pytest.approx(L * math.sqrt(2) / 3, abs=1e-15)
    assert result.stable


def test_bending_limb1_forward_moves_the_cog_forward_and_the_margin_as_the_triangle_says() -> None:
    """On the as-built stance, bending Limb1 toward +X by phi moves the CoG to
    x = (m/M) L (phi - sin phi) / phi^2 (closed form above). Limb2's tip is the triangle's front vertex, so
    the nearest edges are the two front ones, whose inward normals point 60 degrees off -X: the margin is
    R/2 - x/2 (R = circumradius); bending backward (theta = pi) faces the rear edge: R/2 - |x|."""
    R = L * 2 * math.sqrt(2) / 3
    for phi in (0.3, 1.0, 2.0, PHI_MAX):
        x = (0.15 / 0.65) * L * (phi - math.sin(phi)) / phi**2
        forward = static_stability(CONFIG, np.zeros(4), np.array([phi, 0.0, 0.0, 0.0]))
        assert forward.cog[0] == pytest.approx(x, abs=1e-16)
        assert forward.margin == pytest.approx(R / 2 - x / 2, abs=1e-15)
        backward = static_stability(CONFIG, np.array([math.pi, 0.0, 0.0, 0.0]), np.array([phi, 0.0, 0.0, 0.0]))
        assert backward.cog[0] == pytest.approx(-x, abs=1e-16)
        assert backward.margin == pytest.approx(R / 2 - x, abs=1e-15)


def _crawl_stance(reach: float) -> tuple[np.ndarray, np.ndarray]:
    """A stance of the forward crawl: Limbs 3 and 4 bent by ``reach`` rad toward the direction of travel
    (+X, projected on the plane normal to each axis), Limb2 bent down just enough to keep touching the
    ground (solved with brentq so that the three lowest points are level)."""

    def toward(j: int, direction: np.ndarray) -> float:
        axis = FRAMES[j][:, 2]
        local = FRAMES[j].T @ (direction - (direction @ axis) * axis)
        return math.atan2(local[1], local[0])

    theta = np.array([0.0, toward(1, np.array([0.0, 0.0, -1.0])), toward(2, np.array([1.0, 0, 0])), 0.0])
    theta[3] = -theta[2]  # mirror image of Limb3 (its frame is Limb3's reflected in the XZ plane)

    def level(phi2: float) -> float:
        low = lowest_points(CONFIG, ZERO_POSE, theta, np.array([0.0, phi2, reach, reach]))
        return float(low[1, 2] - low[2, 2])

    phi2 = brentq(level, 0.0, PHI_MAX, xtol=1e-15)
    return theta, np.array([0.0, phi2, reach, reach])


def test_limb1_bend_recovers_a_crawl_stance_whose_cog_fell_behind_the_support() -> None:
    """Sec. IV-D: with the rear limbs reaching far forward the support triangle slides ahead of the CoG
    (negative margin: the robot would tip backward). Bending Limb1 toward the direction of travel moves
    the CoG forward by dx and, the nearest edge being the rear one (perpendicular to X, by symmetry),
    raises the margin by exactly dx; far enough, it makes the stance stable again."""
    theta, phi = _crawl_stance(1.3)
    before = static_stability(CONFIG, theta, phi)
    assert before.contacts.tolist() == [False, True, True, True]
    rear_x = before.lowest[2, 0]
    assert before.lowest[3, 0] == pytest.approx(rear_x, abs=1e-15)
    assert before.margin == pytest.approx(before.cog[0] - rear_x, abs=1e-15)
    assert before.margin < 0.0
    margins = []
    for bend in np.linspace(0.0, PHI_MAX, 8):
        after = static_stability(CONFIG, theta, phi + np.array([bend, 0.0, 0.0, 0.0]))
        assert after.contacts.tolist() == [False, True, True, True]
        np.testing.assert_allclose(after.polygon, before.polygon, atol=0)  # Limb1 never touches the ground
        dx = after.cog[0] - before.cog[0]
        assert dx >= 0.0
        assert after.margin == pytest.approx(before.margin + dx, abs=1e-15)
        margins.append(after.margin)
    assert np.all(np.diff(margins) > 0.0)
    assert margins[-1] > 0.0  # fully bent, Limb1 brings the CoG back over the support


def test_nearest_edge_normal_points_over_the_edge_the_margin_measures() -> None:
    triangle = support_polygon([(0.2, 0.0), (-0.1, 0.15), (-0.1, -0.15)])  # apex ahead, base behind
    np.testing.assert_allclose(nearest_edge_normal((-0.05, 0.0), triangle), (-1.0, 0.0), atol=1e-15)  # rear
    side = nearest_edge_normal((0.0, 0.08), triangle)  # near the left edge: its normal points left and ahead
    assert side[1] > 0.0 and side[0] > 0.0 and np.linalg.norm(side) == pytest.approx(1.0, abs=1e-15)
    # moving the point against the normal by d raises the margin by d while that edge stays the nearest
    m0 = float(stability_margin((0.0, 0.08), triangle))
    assert float(stability_margin(np.array((0.0, 0.08)) - 0.01 * side, triangle)) == pytest.approx(m0 + 0.01, abs=1e-15)
    with pytest.raises(ValueError, match="outside"):
        nearest_edge_normal((1.0, 0.0), triangle)
    with pytest.raises(ValueError, match=">= 3"):
        nearest_edge_normal((0.0, 0.0), triangle[:2])


def test_static_stability_input_checks() -> None:
    with pytest.raises(ValueError, match="one configuration"):
        static_stability(CONFIG, np.zeros((2, 4)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="finite"):
        static_stability(CONFIG, np.zeros(4), np.array([np.nan, 0, 0, 0]))
    with pytest.raises(ValueError, match="tolerance"):
        static_stability(CONFIG, np.zeros(4), np.zeros(4), tolerance=-1.0)
    for bad_pose in [(0.0,) * 5, (0.0, 0.0, np.nan, 0.0, 0.0, 0.0)]:
        with pytest.raises(ValueError, match="q_b"):
            static_stability(CONFIG, np.zeros(4), np.zeros(4), bad_pose)


def test_ground_height_and_tolerance_select_the_contacts() -> None:
    """Lifting Limb3's tip by bending it: with a tight tolerance it leaves the support (a segment, margin
    <= 0); with a tolerance above its lift it is back in. A yawed base turns the polygon with it."""
    theta = np.array([0.0, 0.0, math.pi, 0.0])  # Limb3 bends toward its own -X: up, toward the body
    phi = np.array([0.0, 0.0, 0.5, 0.0])
    lifted = static_stability(CONFIG, theta, phi)
    lift = float(lifted.lowest[2, 2] - lifted.lowest[1, 2])
    assert lift > 0.01
    assert lifted.contacts.tolist() == [False, True, False, True]
    assert lifted.margin <= 0.0 and not lifted.stable
    tolerant = static_stability(CONFIG, theta, phi, tolerance=lift + 1e-6)
    assert tolerant.contacts.tolist() == [False, True, True, True]
    yawed = static_stability(CONFIG, theta, phi, (0.0, 0.0, 0.8, 0.0, 0.0, 0.0), tolerance=lift + 1e-6)
    assert yawed.margin == pytest.approx(tolerant.margin, abs=1e-15)
    np.testing.assert_allclose(yawed.cog, rot_z(0.8) @ tolerant.cog, atol=1e-17)
    below = static_stability(CONFIG, np.zeros(4), np.zeros(4), ground_height=-1.0)
    assert not below.contacts.any() and below.margin == -math.inf
