"""One soft module (Sec. III-A, eqs. 1-5): hand-derived values, independent oracles (literal printed formulas,
the matrix product of eq. 3, numerical derivatives, scipy brentq and a 50-digit oracle for eq. 5b), round
trips, the singular cases (phi -> 0, theta wrap-around, the rim of the workspace) and the scalar fast paths."""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from common.kinematics.module import (
    G_MAX,
    PHI_MAX,
    UnreachableError,
    centre_line_point,
    configuration_from_lengths,
    g,
    g_inverse,
    g_inverse_scalar,
    g_prime,
    g_scalar,
    lengths_from_pressures,
    pma_lengths,
    pma_lengths_scalar,
    pressures_from_lengths,
    project_to_backbone,
    tip_inverse,
    transform,
)

R = 0.0125  # m, module radius (ModuleConfig default)
L = 0.240  # m, module length (Sec. II)
EPS = float(np.finfo(float).eps)

angles = st.floats(-math.pi, math.pi)
bends = st.floats(0.0, PHI_MAX)


def _wrap(a: np.ndarray | float) -> np.ndarray:
    """Angle difference folded into [-pi, pi)."""
    return np.remainder(np.asarray(a) + np.pi, 2 * np.pi) - np.pi


# --------------------------------------------------------------------------------------------------
# eq. (1), (2): joint <-> configuration space


def test_eq1_hand_values() -> None:
    """theta = 0 bends toward PMA1 (at angle 0): l1 = -r phi cos(0) = -r phi (it shortens), and
    l2 = l3 = -r phi cos(2 pi / 3) = r phi / 2. theta = pi/2: l1 = -r phi cos(-pi/2) = 0,
    l2 = -r phi cos(pi/6) = -r phi sqrt(3)/2, l3 = -r phi cos(5 pi / 6) = +r phi sqrt(3)/2."""
    phi = 0.8
    ulp = float(np.spacing(R * phi))  # cos(pi/2) is 6e-17, not 0, cos(2 pi/3) is not -1/2: a few ulp of r phi
    np.testing.assert_allclose(pma_lengths(0.0, phi, R), [-R * phi, R * phi / 2, R * phi / 2], rtol=0, atol=4 * ulp)
    s3 = math.sqrt(3) / 2
    np.testing.assert_allclose(
        pma_lengths(math.pi / 2, phi, R), [0.0, -R * phi * s3, R * phi * s3], rtol=0, atol=4 * ulp
    )


def test_eq1_matches_the_printed_formula_and_holds_the_backbone_constraint() -> None:
    rng = np.random.default_rng(1)
    theta = rng.uniform(-math.pi, math.pi, 1000)
    phi = rng.uniform(0.0, math.pi, 1000)
    lengths = pma_lengths(theta, phi, R)
    assert lengths.shape == (1000, 3)
    for i in (1, 2, 3):  # l_ji = -r phi cos(2 pi (i - 1) / 3 - theta), literally
        printed = -R * phi * np.cos(2 * np.pi * (i - 1) / 3 - theta)
        np.testing.assert_allclose(lengths[:, i - 1], printed, rtol=0, atol=4 * EPS * R * math.pi)
    # l1 + l2 + l3 = 0 to one rounding of the largest length
    assert np.all(np.abs(lengths.sum(axis=-1)) <= EPS * np.abs(lengths).max(axis=-1))


def test_eq1_broadcasts() -> None:
    assert pma_lengths(np.zeros((2, 5)), 0.3, R).shape == (2, 5, 3)
    assert pma_lengths(0.1, np.ones((4,)), R).shape == (4, 3)


def test_eq2_hand_values() -> None:
    """(2a) with l2 = l3 = r phi / 2: (2/r) sqrt((3 r^2 phi^2 / 4) / 3) = phi. (2b): atan2(0, sqrt(3) r phi)
    = 0. A straight module (all zero) gives theta = 0, phi = 0."""
    theta, phi = configuration_from_lengths([-R * 0.8, R * 0.4, R * 0.4], R)
    assert float(phi) == pytest.approx(0.8, abs=1e-15)
    assert float(theta) == 0.0
    theta, phi = configuration_from_lengths([0.0, 0.0, 0.0], R)
    assert float(theta) == 0.0 and float(phi) == 0.0


@settings(max_examples=300, deadline=None)
@given(theta=angles, phi=st.floats(1e-9, math.pi))
def test_eq1_then_eq2_round_trip(theta: float, phi: float) -> None:
    back_theta, back_phi = configuration_from_lengths(pma_lengths(theta, phi, R), R)
    assert float(back_phi) == pytest.approx(phi, rel=8 * EPS, abs=1e-300)
    # theta is recovered modulo 2 pi, to the angular resolution eps / phi of the length differences
    assert abs(float(_wrap(back_theta - theta))) <= 8 * EPS * (1 + 1 / phi)


def test_eq2_theta_wraps_at_plus_minus_pi() -> None:
    """theta = pi and -pi are the same bending plane; eq. (2b) reports (-pi, pi] and is continuous across."""
    np.testing.assert_allclose(pma_lengths(math.pi, 0.5, R), pma_lengths(-math.pi, 0.5, R), atol=1e-18)
    for delta in (1e-9, 1e-6, 1e-3):
        above, _ = configuration_from_lengths(pma_lengths(math.pi + delta, 0.5, R), R)
        below, _ = configuration_from_lengths(pma_lengths(math.pi - delta, 0.5, R), R)
        assert float(above) == pytest.approx(-math.pi + delta, abs=1e-12)
        assert float(below) == pytest.approx(math.pi - delta, abs=1e-12)
    theta, _ = configuration_from_lengths(pma_lengths(math.pi, 0.5, R), R)
    assert abs(abs(float(theta)) - math.pi) < 1e-15


def test_backbone_projection() -> None:
    rng = np.random.default_rng(2)
    raw = rng.normal(size=(50, 3)) * 0.01
    projected = project_to_backbone(raw)
    np.testing.assert_allclose(projected.sum(axis=-1), 0.0, atol=1e-17)
    np.testing.assert_allclose(project_to_backbone(projected), projected, atol=1e-18)  # idempotent
    np.testing.assert_allclose(raw - projected, np.repeat(raw.mean(axis=-1, keepdims=True), 3, -1), atol=1e-18)
    valid = pma_lengths(0.3, 1.0, R)
    np.testing.assert_allclose(project_to_backbone(valid), valid, atol=1e-18)


def test_pressure_map_hand_values_limits_and_inverse() -> None:
    """P = 80 l + 0.5 bar (Sec. III-A): l = 0 -> 0.5, l = 10 mm -> 1.3, 50 mm -> 4.5 limited to 3,
    -10 mm -> -0.3 limited to 0."""
    lengths = np.array([0.0, 0.01, 0.05, -0.01])
    np.testing.assert_allclose(pressures_from_lengths(lengths, 80.0, 0.5, 0.0, 3.0), [0.5, 1.3, 3.0, 0.0])
    inside = np.linspace(-0.5 / 80, 2.5 / 80, 101)
    back = lengths_from_pressures(pressures_from_lengths(inside, 80.0, 0.5, 0.0, 3.0), 80.0, 0.5)
    np.testing.assert_allclose(back, inside, rtol=0, atol=1e-17)


# --------------------------------------------------------------------------------------------------
# eq. (3), (4): configuration -> task space


def _homogeneous_rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _homogeneous_ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def _homogeneous_px(d: float) -> np.ndarray:
    out = np.eye(4)
    out[0, 3] = d
    return out


@settings(max_examples=300, deadline=None)
@given(theta=angles, phi=st.floats(0.05, PHI_MAX), xi=st.floats(0.0, 1.0))
def test_eq3_closed_form_equals_the_product_of_its_five_factors(theta: float, phi: float, xi: float) -> None:
    """T = R_Z(theta) P_X(L/phi) R_Y(xi phi) P_X(-L/phi) R_Z(-theta), multiplied out literally. The product
    carries L/phi through a cancellation, so it is good to about eps L / phi (the closed form is exact)."""
    product = (
        _homogeneous_rz(theta)
        @ _homogeneous_px(L / phi)
        @ _homogeneous_ry(xi * phi)
        @ _homogeneous_px(-L / phi)
        @ _homogeneous_rz(-theta)
    )
    closed = transform(theta, phi, xi, L)
    np.testing.assert_allclose(closed[:3, :3], product[:3, :3], rtol=0, atol=8 * EPS)
    np.testing.assert_allclose(closed[:3, 3], product[:3, 3], rtol=0, atol=16 * EPS * L / phi)
    np.testing.assert_array_equal(closed[3], [0.0, 0.0, 0.0, 1.0])


def test_eq3_is_a_rigid_transform_whose_z_axis_is_the_centre_line_tangent() -> None:
    """The rotation of T(q, xi) is in SO(3) and its third column is the unit tangent, i.e. dp/dxi / L
    (checked by a central difference, error O(h^2) = 1e-12)."""
    rng = np.random.default_rng(3)
    theta, phi, xi = rng.uniform(-3, 3, 200), rng.uniform(0, PHI_MAX, 200), rng.uniform(0.01, 0.99, 200)
    frames = transform(theta, phi, xi, L)
    rot = frames[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nji,njk->nik", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=4e-16)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-15)
    h = 1e-6
    tangent = (centre_line_point(theta, phi, xi + h, L) - centre_line_point(theta, phi, xi - h, L)) / (2 * h * L)
    np.testing.assert_allclose(rot[:, :, 2], tangent, rtol=0, atol=1e-9)


def test_eq4_matches_the_printed_formula() -> None:
    rng = np.random.default_rng(4)
    theta, phi, xi = rng.uniform(-3, 3, 500), rng.uniform(0.01, PHI_MAX, 500), rng.uniform(0, 1, 500)
    printed = np.stack(
        [
            L / phi * np.cos(theta) * (1 - np.cos(xi * phi)),  # (4a)
            L / phi * np.sin(theta) * (1 - np.cos(xi * phi)),  # (4b)
            L / phi * np.sin(xi * phi),  # (4c)
        ],
        axis=-1,
    )
    # the printed (1 - cos) cancels: it is the less accurate side, by about eps L / (xi phi)^2 relative
    np.testing.assert_allclose(centre_line_point(theta, phi, xi, L), printed, rtol=0, atol=1e-15)


def test_eq4_hand_values() -> None:
    """phi = pi/2, theta = 0: the tip is at (L/(pi/2)) (1 - cos(pi/2), 0, sin(pi/2)) = (2L/pi, 0, 2L/pi); a
    quarter circle of radius 2L/pi. theta = pi/2 puts the same tip on +Y. phi = pi: a half circle,
    tip at (2L/pi, 0, 0)."""
    np.testing.assert_allclose(centre_line_point(0.0, math.pi / 2, 1.0, L), [2 * L / math.pi, 0, 2 * L / math.pi])
    np.testing.assert_allclose(
        centre_line_point(math.pi / 2, math.pi / 2, 1.0, L), [0, 2 * L / math.pi, 2 * L / math.pi], atol=1e-17
    )
    np.testing.assert_allclose(centre_line_point(0.0, math.pi, 1.0, L), [2 * L / math.pi, 0, 0], atol=1e-17)


def test_eq4_centre_line_has_arc_length_l_xi_and_constant_curvature() -> None:
    """The backbone is inextensible: |dp/dxi| = L everywhere (central differences), the summed chords
    of a fine partition give L xi, and |d^2p/dxi^2| = L phi (curvature phi / L)."""
    for phi in (0.0, 1e-5, 0.4, 1.5, PHI_MAX):
        xi = np.linspace(0.0, 1.0, 20001)
        points = centre_line_point(0.7, phi, xi, L)
        chords = np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=-1))
        # a chord of angle d is shorter than its arc by (phi d)^2 / 24 relative
        np.testing.assert_allclose(chords, L * xi[1:], rtol=1e-9, atol=0)
        h = 1e-5
        mid = np.linspace(0.1, 0.9, 9)
        step = centre_line_point(0.7, phi, mid + h, L) - centre_line_point(0.7, phi, mid - h, L)
        speed = np.linalg.norm(step, axis=-1)
        np.testing.assert_allclose(speed / (2 * h), L, rtol=1e-9)
        second = (
            centre_line_point(0.7, phi, mid + 1e-4, L)
            - 2 * centre_line_point(0.7, phi, mid, L)
            + centre_line_point(0.7, phi, mid - 1e-4, L)
        ) / 1e-8
        np.testing.assert_allclose(np.linalg.norm(second, axis=-1), L * phi, rtol=0, atol=1e-6)


@pytest.mark.parametrize("phi", [0.0, 1e-300, 5e-324, 1e-30, 1e-12])
def test_eq3_eq4_are_finite_and_exact_for_a_straight_module(phi: float) -> None:
    """No branch at phi = 0: the sinc forms give the straight module (0, 0, xi L) with identity rotation,
    and to first order x = L xi^2 phi / 2 (the Taylor expansion of (L/phi)(1 - cos(xi phi)))."""
    xi = np.linspace(0.0, 1.0, 11)
    points = centre_line_point(0.3, phi, xi, L)
    assert np.all(np.isfinite(points))
    np.testing.assert_allclose(points[:, 2], L * xi, rtol=1e-15, atol=0)
    radial = np.hypot(points[:, 0], points[:, 1])
    np.testing.assert_allclose(radial, L * xi**2 * phi / 2, rtol=1e-12, atol=0)
    frames = transform(0.3, phi, xi, L)
    assert np.all(np.isfinite(frames))
    np.testing.assert_allclose(frames[:, :3, :3], np.broadcast_to(np.eye(3), (11, 3, 3)), atol=max(phi, 1e-300))


def test_eq3_broadcasting() -> None:
    frames = transform(np.zeros((3, 1)), np.full((1, 4), 0.5), np.linspace(0, 1, 4), L)
    assert frames.shape == (3, 4, 4, 4)
    np.testing.assert_allclose(frames[2, 3], transform(0.0, 0.5, 1.0, L))


# --------------------------------------------------------------------------------------------------
# eq. (5): g, g', and its inverse


def _g_exact(phi: float) -> float:
    """(1 - cos phi) / phi written as 2 sin^2(phi/2) / phi: no cancellation, independent of np.sinc."""
    return 2.0 * math.sin(phi / 2) ** 2 / phi if phi != 0.0 else 0.0


def test_constants_are_the_fold_of_g() -> None:
    """PHI_MAX solves g'(phi) = 0, i.e. phi sin phi = 1 - cos phi; to 50 digits it is
    2.33112237041442261366783595591712..., G_MAX = g(PHI_MAX) = 0.72461135377670850..."""
    root, top = _decimal_fold()
    assert float(root) == PHI_MAX
    assert float(top) == G_MAX
    assert abs(float(g_prime(PHI_MAX))) < 1e-15
    assert np.all(g(np.linspace(0, PHI_MAX, 1001)) <= G_MAX)
    assert float(g(PHI_MAX + 0.01)) < G_MAX  # beyond the fold g falls again


def test_g_and_g_prime_against_literal_forms_and_numerical_derivatives() -> None:
    phi = np.linspace(1e-3, math.pi, 2000)
    np.testing.assert_allclose(g(phi), [_g_exact(p) for p in phi], rtol=4 * EPS, atol=0)
    small = np.array([0.0, 1e-300, 1e-10, 1e-5])
    np.testing.assert_allclose(g(small), small / 2 - small**3 / 24, rtol=1e-15, atol=0)
    assert float(g_prime(0.0)) == 0.5
    # Richardson-extrapolated central difference: error O(h^4) ~ 1e-13
    h = 1e-3
    d1 = (g(phi + h) - g(phi - h)) / (2 * h)
    d2 = (g(phi + h / 2) - g(phi - h / 2)) / h
    np.testing.assert_allclose(g_prime(phi), (4 * d2 - d1) / 3, rtol=0, atol=1e-11)
    for p in (0.0, 0.3, 1.7, 2.3, PHI_MAX, 3.0):
        assert g_scalar(p) == pytest.approx(float(g(p)), rel=2 * EPS, abs=0)


def test_g_inverse_against_scipy_brentq() -> None:
    """The issue's oracle: brentq with xtol = 1e-15 on the exact g. 1e-12 rad up to 1e-3 rad before the
    fold; beyond that both solvers are limited by the conditioning (see the next test)."""
    phi_true = np.concatenate([np.linspace(0.0, PHI_MAX - 1e-3, 400), PHI_MAX - np.logspace(-3, -6, 20)])
    s = np.array([_g_exact(p) for p in phi_true])
    ours = g_inverse(s)
    oracle = np.array(
        [brentq(lambda p, t=t: _g_exact(p) - t, 0.0, PHI_MAX, xtol=1e-15, rtol=4 * EPS) if t > 0 else 0.0 for t in s]
    )
    near = phi_true > PHI_MAX - 1e-3
    assert np.max(np.abs(ours[~near] - oracle[~near])) <= 1e-12
    # near the fold both sit within the conditioning limit of the same s, so within twice of each other
    bound = 8 * EPS * s[near] / g_prime(phi_true[near])
    assert np.all(np.abs(ours[near] - oracle[near]) <= 2 * bound + 1e-15)


def _decimal_cos_sin(x: Decimal) -> tuple[Decimal, Decimal]:
    """cos and sin by their Taylor series in the current decimal context (|x| < 3: ~40 terms)."""
    term_c, term_s, cos, sin, k = Decimal(1), x, Decimal(1), x, 0
    x2 = x * x
    tiny = Decimal(10) ** -70
    while abs(term_c) > tiny or abs(term_s) > tiny:
        k += 2
        term_c = -term_c * x2 / (k * (k - 1))
        term_s = -term_s * x2 / ((k + 1) * k)
        cos += term_c
        sin += term_s
    return cos, sin


def _decimal_g(p: Decimal) -> tuple[Decimal, Decimal]:
    """g and g' at p, to the decimal context's precision."""
    cos, sin = _decimal_cos_sin(p)
    return (1 - cos) / p, sin / p - (1 - cos) / (p * p)


def _decimal_fold() -> tuple[Decimal, Decimal]:
    with localcontext() as ctx:
        ctx.prec = 50
        p = Decimal("2.3311")
        for _ in range(8):  # Newton on h(p) = p sin p - (1 - cos p), h'(p) = p cos p
            cos, sin = _decimal_cos_sin(p)
            p -= (p * sin - (1 - cos)) / (p * cos)
        return p, _decimal_g(p)[0]


def _decimal_g_inverse(s: float) -> Decimal:
    """The exact solution of g(phi) = s for the double s, to ~45 digits: Newton from a double start."""
    with localcontext() as ctx:
        ctx.prec = 50
        target = Decimal(s)  # the exact binary value of s
        p = Decimal(brentq(lambda q: _g_exact(q) - s, 1e-300, PHI_MAX, xtol=1e-15))
        for _ in range(6):
            value, slope = _decimal_g(p)
            p -= (value - target) / slope
        return p


def test_g_inverse_against_a_50_digit_oracle_and_the_conditioning_limit() -> None:
    """Accuracy of eq. (5b) against the exact solution for each double s (decimal arithmetic, 50 digits).

    - Over the reachable range up to 1e-3 rad before the fold: better than 1e-12 rad (the issue's goal);
      up to phi = 1 it is a few ulp.
    - Near the fold, g'(phi) -> 0 and one ulp of s moves the exact solution by ulp(s) / g'(phi): no
      double-precision method can do better than that. The solver stays within 8 eps s / g'(phi) of the
      exact value all the way to PHI_MAX (where the bound is about 1e-9 rad at 1e-7 rad from the fold).
    """
    phi = np.concatenate(
        [np.linspace(1e-6, 2.0, 40), np.linspace(2.0, PHI_MAX - 1e-3, 30), PHI_MAX - np.logspace(-3, -7, 30)]
    )
    s = g(phi)
    ours = g_inverse(s)
    exact = np.array([float(_decimal_g_inverse(float(t))) for t in s])  # rounded to double: 1/2 ulp
    error = np.abs(ours - exact)
    ulp = np.spacing(exact)
    assert np.all(error[phi <= 1.0] <= 4 * ulp[phi <= 1.0])
    assert np.all(error[phi <= PHI_MAX - 1e-3] <= 1e-12)
    limit = 8 * EPS * s / g_prime(exact)
    assert np.all(error <= limit + 2 * ulp)
    # the limit is real: at 1e-7 rad from the fold it is ~1e-9 rad, not 1e-12
    assert limit[-1] > 1e-9


def test_g_inverse_is_monotonic_and_spans_the_workspace() -> None:
    s = np.linspace(0.0, G_MAX, 200001)
    phi = g_inverse(s)
    assert phi[0] == 0.0
    assert phi[-1] == pytest.approx(PHI_MAX, abs=1e-15)
    assert np.all(np.diff(phi) >= 0.0)
    assert np.all((phi >= 0.0) & (phi <= PHI_MAX))


def test_g_inverse_unreachable_and_saturation() -> None:
    beyond = float(np.nextafter(G_MAX, 1.0))
    with pytest.raises(UnreachableError, match="workspace ends at"):
        g_inverse(beyond)
    with pytest.raises(UnreachableError):
        g_inverse(np.array([0.1, 0.2, 0.9]))  # one bad entry fails the whole call, loudly
    with pytest.raises(UnreachableError):
        g_inverse_scalar(beyond)
    with pytest.raises(UnreachableError):
        g_inverse(np.inf)
    np.testing.assert_allclose(g_inverse(np.array([0.1, 0.9, np.inf]), saturate=True)[1:], PHI_MAX, atol=0)
    assert g_inverse_scalar(0.9, saturate=True) == pytest.approx(PHI_MAX, abs=1e-15)
    assert float(g_inverse(np.array([0.1, 0.9]), saturate=True)[0]) == pytest.approx(float(g_inverse(0.1)))


@pytest.mark.parametrize("bad", [-1e-300, -0.1, math.nan, -math.inf])
def test_g_inverse_rejects_negative_and_nan(bad: float) -> None:
    with pytest.raises(ValueError, match="must be >= 0"):
        g_inverse(bad)
    with pytest.raises(ValueError, match="must be >= 0"):
        g_inverse(bad, saturate=True)
    with pytest.raises(ValueError, match="must be >= 0"):
        g_inverse_scalar(bad, saturate=True)


def test_g_inverse_near_zero() -> None:
    """g(phi) = phi/2 - phi^3/24 + phi^5/720 - ..., inverted by hand: with phi = 2s + a s^3 + b s^5,
    g = s + (a/2 - 1/3) s^3 + (b/2 - a/2 + 2/45) s^5, so a = 2/3, b = 26/45. Exactly 0 at 0, and tiny bends
    keep their relative accuracy (1e-300 does not come back as 0); the series and the Newton-polished
    interpolant agree where they meet (s = 1e-3)."""
    s = np.array([0.0, 5e-324, 1e-300, 1e-200, 1e-20, 1e-10, 1e-6, 1e-4])
    expected = 2 * s + (2 / 3) * s**3 + (26 / 45) * s**5
    np.testing.assert_allclose(g_inverse(s), expected, rtol=2 * EPS, atol=0)
    for t, e in zip(s, expected, strict=True):
        assert g_inverse_scalar(float(t)) == pytest.approx(e, rel=2 * EPS, abs=0)
    edge = np.array([np.nextafter(1e-3, 0.0), 1e-3])
    assert abs(float(np.diff(g_inverse(edge))[0])) < 4 * EPS * 2e-3
    np.testing.assert_allclose(g(g_inverse(edge)), edge, rtol=2 * EPS)


# --------------------------------------------------------------------------------------------------
# scalar fast paths


@settings(max_examples=500, deadline=None)
@given(s=st.floats(0.0, G_MAX))
def test_g_inverse_scalar_equals_the_vectorised_solver(s: float) -> None:
    vector = float(g_inverse(s))
    scalar = g_inverse_scalar(s)
    # the same algorithm; Clenshaw and NumPy's chebval round differently, by a few ulp (more where the
    # Newton step amplifies by 1/g', near the fold)
    assert scalar == pytest.approx(vector, rel=8 * EPS, abs=8 * EPS * s / max(float(g_prime(vector)), 1e-7))


def test_g_inverse_scalar_dense_grid() -> None:
    s = np.linspace(0.0, G_MAX, 5001)
    scalar = np.array([g_inverse_scalar(float(t)) for t in s])
    vector = g_inverse(s)
    # a few ulp, amplified by 1 / g' through the Newton step near the fold
    bound = 8 * EPS * (vector + s / np.maximum(g_prime(vector), 1e-7))
    assert np.all(np.abs(scalar - vector) <= bound)


@settings(max_examples=300, deadline=None)
@given(theta=st.floats(-4 * math.pi, 4 * math.pi), phi=bends)
def test_pma_lengths_scalar_equals_the_vectorised_eq1(theta: float, phi: float) -> None:
    scalar = pma_lengths_scalar(theta, phi, R)
    np.testing.assert_allclose(scalar, pma_lengths(theta, phi, R), rtol=0, atol=8 * EPS * R * PHI_MAX)
    assert abs(sum(scalar)) <= EPS * max(abs(v) for v in scalar)


# --------------------------------------------------------------------------------------------------
# eq. (5) for a tip target: FK then IK


@settings(max_examples=500, deadline=None)
@given(theta=angles, phi=st.floats(0.0, PHI_MAX - 1e-3))
def test_fk_then_ik_round_trip(theta: float, phi: float) -> None:
    tip = centre_line_point(theta, phi, 1.0, L)
    back_theta, back_phi = tip_inverse(tip[0], tip[1], L)
    # phi to 1e-12 rad up to 3e-3 rad before the fold. Closer, the rounding of the tip's x and y (a few
    # eps of L) is amplified by 1 / g'(phi) like any rounding of s: allow the conditioning limit there.
    s = math.hypot(tip[0], tip[1]) / L
    tolerance = 1e-12 if phi <= PHI_MAX - 3e-3 else 16 * EPS * s / float(g_prime(phi))
    assert float(back_phi) == pytest.approx(phi, abs=tolerance)
    if phi > 1e-9:  # theta of a straight module is undefined (reported as 0 on the axis)
        assert abs(float(_wrap(back_theta - theta))) <= 4 * EPS / phi + 1e-15


def test_ik_at_the_rim_of_the_workspace() -> None:
    """At PHI_MAX the tip is L G_MAX off the axis; there g' = 0 and the inverse is only determined to
    about sqrt(eps * G_MAX / |g''|) = 2e-8 rad by a rounded target. Beyond the rim: an error, or the rim
    itself with ``saturate``."""
    for theta in (-math.pi, -1.0, 0.0, 2.5, math.pi):
        tip = centre_line_point(theta, PHI_MAX, 1.0, L)
        back_theta, back_phi = tip_inverse(tip[0], tip[1], L)
        assert float(back_phi) == pytest.approx(PHI_MAX, abs=5e-8)
        assert abs(float(_wrap(back_theta - theta))) < 1e-15
        far = 1.001 * L * G_MAX
        with pytest.raises(UnreachableError):
            tip_inverse(far * math.cos(theta), far * math.sin(theta), L)
        sat_theta, sat_phi = tip_inverse(far * math.cos(theta), far * math.sin(theta), L, saturate=True)
        assert float(sat_phi) == PHI_MAX
        assert abs(float(_wrap(sat_theta - theta))) < 1e-15


def test_ik_vectorised_targets_and_the_axis() -> None:
    x = np.linspace(-0.12, 0.12, 31)[:, None]  # corners 0.17 m off the axis, inside L G_MAX = 0.1739 m
    y = np.linspace(-0.12, 0.12, 31)[None, :]
    theta, phi = tip_inverse(x, y, L)
    assert theta.shape == phi.shape == (31, 31)
    tips = centre_line_point(theta, phi, 1.0, L)
    np.testing.assert_allclose(tips[..., 0], np.broadcast_to(x, (31, 31)), atol=1e-15)
    np.testing.assert_allclose(tips[..., 1], np.broadcast_to(y, (31, 31)), atol=1e-15)
    theta0, phi0 = tip_inverse(0.0, 0.0, L)
    assert float(theta0) == 0.0 and float(phi0) == 0.0
    with pytest.raises(ValueError):
        tip_inverse(math.nan, 0.0, L)
