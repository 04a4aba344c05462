"""The gait-joystick map (common/joystick.py): trimpot volts, eq. (10) and the modes of Fig. 5.

Oracles: hand-derived values; the piecewise form of eq. (10) derived by hand from the smooth steps
(independent of the tanh implementation); hypothesis properties (mirror symmetry, ranges, continuity).
"""

from __future__ import annotations

import math
import warnings

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import DEFAULT_CONFIG, JoystickConfig
from common.joystick import (
    VOLTS_TOLERANCE,
    AxisStatus,
    GaitMode,
    crawl_radii,
    crawl_radii_as_printed,
    decide,
    sigma_from_volts,
    smooth_step,
    stick_from_volts,
)

JOY = DEFAULT_CONFIG.joystick
DZ = JOY.dead_zone
RHO_MAX = DEFAULT_CONFIG.gait.rho_max
SIGMA = st.floats(-JOY.sigma_max, JOY.sigma_max, allow_nan=False)

# Margin from a step edge beyond which tanh(1e6 * margin) == 1.0 exactly in floating point
# (tanh(x) rounds to 1 for x > ~19.1; 1e6 * 1e-4 = 100).
EDGE_MARGIN = 1e-4


def away_from_edges(sx: float, sy: float) -> bool:
    """True when every smooth step of eq. (10) is saturated to exactly 0 or 1 at (sx, sy)."""
    v = math.hypot(sx, sy)
    return all(abs(a) > EDGE_MARGIN for a in (sx - DZ, sx + DZ, sx + v, v - sx))


def piecewise_radii(sx: float, sy: float) -> tuple[float, float]:
    """Eq. (10b, corrected) and (10c) with every step replaced by its limit (derived by hand):

    f(sx, v) = f(-sx, v) = 1 (v >= |sx|); f(-sx, -D) = [sx < -D]; f(sx, D) = [sx > -D];
    f(sx, -D) = [sx > D]; f(-sx, D) = [sx < D]. Hence
    rho3 = v + sx if sx < -D else v - D;   rho4 = v - sx if sx > D else v - D.
    """
    v = math.hypot(sx, sy)
    rho3 = v + sx if sx < -DZ else v - DZ
    rho4 = v - sx if sx > DZ else v - DZ
    return rho3, rho4


# ---------------------------------------------------------------------------------------------------
# volts -> sigma (Sec. V-A)


@pytest.mark.parametrize(
    ("volts", "sigma"),
    [(1.0, -0.12), (3.0, 0.0), (5.0, 0.12), (2.0, -0.06), (4.5, 0.09), (3.5, 0.03)],
)
def test_volts_hand_values(volts: float, sigma: float) -> None:
    """sigma = 0.12 (2 (V - 1) / 4 - 1): 1 V and 5 V are the end stops, 3 V the centre, 0.06 per volt."""
    reading = sigma_from_volts(volts, JOY)
    assert reading.sigma == pytest.approx(sigma, abs=1e-15)
    assert reading.status is AxisStatus.OK
    assert reading.volts == volts


@given(st.floats(1.0, 5.0), st.floats(1.0, 5.0))
def test_volts_linear_and_monotonic(a: float, b: float) -> None:
    lo, hi = sorted((a, b))
    s_lo, s_hi = sigma_from_volts(lo, JOY).sigma, sigma_from_volts(hi, JOY).sigma
    assert -0.12 <= s_lo <= s_hi <= 0.12
    assert s_hi - s_lo == pytest.approx(0.06 * (hi - lo), abs=1e-12)


@pytest.mark.parametrize(
    ("volts", "sigma", "status"),
    [
        (5.1, 0.12, AxisStatus.CLAMPED),
        (0.9, -0.12, AxisStatus.CLAMPED),
        (5.0 + VOLTS_TOLERANCE, 0.12, AxisStatus.CLAMPED),
        (1.0 - VOLTS_TOLERANCE, -0.12, AxisStatus.CLAMPED),
        (0.0, 0.0, AxisStatus.FAULT),  # broken wire: centred, never full deflection
        (0.5, 0.0, AxisStatus.FAULT),
        (6.0, 0.0, AxisStatus.FAULT),
        (-3.0, 0.0, AxisStatus.FAULT),
    ],
)
def test_volts_out_of_range_policy(volts: float, sigma: float, status: AxisStatus) -> None:
    reading = sigma_from_volts(volts, JOY)
    assert reading.sigma == pytest.approx(sigma, abs=1e-15)
    assert reading.status is status


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "3.0", None, True])
def test_volts_rejects_non_finite_and_non_numbers(bad: object) -> None:
    with pytest.raises(ValueError, match="trimpot reading"):
        sigma_from_volts(bad, JOY)  # type: ignore[arg-type]


def test_stick_fault_on_one_axis_centres_both() -> None:
    """A dead Y wire must not leave the X axis turning the robot in place on its own."""
    stick = stick_from_volts(5.0, 0.0, JOY)
    assert (stick.sigma_x, stick.sigma_y) == (0.0, 0.0)
    assert stick.fault
    assert stick.x.status is AxisStatus.OK and stick.y.status is AxisStatus.FAULT
    assert stick.describe_faults() == ["y axis: 0.000 V is fault"]
    ok = stick_from_volts(4.0, 2.0, JOY)
    assert not ok.fault and ok.describe_faults() == []
    assert (ok.sigma_x, ok.sigma_y) == pytest.approx((0.06, -0.06), abs=1e-15)


def test_volts_custom_range() -> None:
    """The map follows the configured range: 0-10 V onto +-0.2."""
    config = JoystickConfig(volts_min=0.0, volts_max=10.0, sigma_max=0.2, dead_zone=0.01)
    assert sigma_from_volts(7.5, config).sigma == pytest.approx(0.1, abs=1e-15)


# ---------------------------------------------------------------------------------------------------
# eq. (10): the smooth step and the radii


def test_smooth_step_values_and_no_overflow() -> None:
    assert smooth_step(0.3, -0.3, 1e6) == 0.5
    assert smooth_step(1e-3, 0.0, 1e6) == 1.0
    assert smooth_step(-1e-3, 0.0, 1e6) == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an exp-based form would overflow here
        assert smooth_step(-1.0, 0.0, 1e12) == 0.0
        assert smooth_step(1.0, 0.0, 1e12) == 1.0
    # it is a smooth step, not a hard one: 1 / (1 + e^-2) at k (a + b) = 1
    assert smooth_step(1e-6, 0.0, 1e6) == pytest.approx(1.0 / (1.0 + math.exp(-2.0)), rel=1e-12)


@settings(max_examples=300)
@given(SIGMA, SIGMA)
def test_eq10_matches_hand_derived_piecewise_form(sx: float, sy: float) -> None:
    if not away_from_edges(sx, sy):
        return
    assert crawl_radii(sx, sy, JOY) == pytest.approx(piecewise_radii(sx, sy), abs=1e-15)


@settings(max_examples=300)
@given(SIGMA, SIGMA)
def test_eq10_left_stick_mirrors_right(sx: float, sy: float) -> None:
    """rho3(sx, sy) = rho4(-sx, sy): Limb3 does for a left stick what Limb4 does for a right one."""
    rho3, rho4 = crawl_radii(sx, sy, JOY)
    m3, m4 = crawl_radii(-sx, sy, JOY)
    assert rho3 == pytest.approx(m4, abs=1e-15)
    assert rho4 == pytest.approx(m3, abs=1e-15)


@pytest.mark.parametrize("sy", [0.02, 0.05, 0.12, -0.07])
@pytest.mark.parametrize("edge", [-DZ, DZ])
def test_eq10_continuous_at_the_dead_zone_edges(edge: float, sy: float) -> None:
    """Across sx = +-D the radii move by at most |sx - edge| (both branches equal v - D there), even
    where the step switches: sampled at 1e-8 across the 1e-6-wide tanh step."""
    for i in range(-1000, 1001):
        sx = edge + i * 1e-8
        v = math.hypot(sx, sy)
        for rho in crawl_radii(sx, sy, JOY):
            assert abs(rho - (v - DZ)) <= abs(sx - edge) + 1e-15


def test_e4_printed_eq10b_turns_in_the_dead_zone() -> None:
    """Erratum E4. In the dead zone along Y (|sx| < D) the text says the robot goes straight, so
    rho3 must equal rho4. The printed (10b) gives rho3 = 2 v + sx - D there (hand-derived: f(sx, v) =
    f(-sx, D) = f(sx, D) = 1), but (10c) gives rho4 = v - D. With f(-sx, -D) both are v - D."""
    sx, sy = 0.004, 0.08
    v = math.hypot(sx, sy)
    printed3, printed4 = crawl_radii_as_printed(sx, sy, JOY)
    assert printed3 == pytest.approx(2 * v + sx - DZ, abs=1e-15)
    assert printed4 == pytest.approx(v - DZ, abs=1e-15)
    assert printed3 - printed4 > 0.05  # the printed robot turns hard while "going straight"
    assert crawl_radii(sx, sy, JOY) == pytest.approx((v - DZ, v - DZ), abs=1e-15)


def test_e4_printed_eq10b_is_discontinuous_and_not_mirrored() -> None:
    """The printed (10b) jumps by v - D at sx = -D and by v + D at sx = +D, and is not (10c) mirrored."""
    sy = 0.06
    h = 1e-4  # 100 step widths: the steps are saturated
    for edge, jump in ((-DZ, math.hypot(DZ, sy) - DZ), (DZ, math.hypot(DZ, sy) + DZ)):
        below, _ = crawl_radii_as_printed(edge - h, sy, JOY)
        above, _ = crawl_radii_as_printed(edge + h, sy, JOY)
        assert abs(above - below) == pytest.approx(jump, abs=3 * h)
        fixed_below, _ = crawl_radii(edge - h, sy, JOY)
        fixed_above, _ = crawl_radii(edge + h, sy, JOY)
        assert abs(fixed_above - fixed_below) <= 2 * h
    p3, _ = crawl_radii_as_printed(0.0, sy, JOY)
    _, p4 = crawl_radii_as_printed(0.0, sy, JOY)
    assert p3 != pytest.approx(p4)


# ---------------------------------------------------------------------------------------------------
# the modes of Fig. 5


@pytest.mark.parametrize(
    ("sx", "sy", "mode", "radii"),
    [
        (0.0, 0.0, GaitMode.REST, (0.0, 0.0, 0.0)),
        (DZ, 0.0, GaitMode.REST, (0.0, 0.0, 0.0)),  # v = D: still at rest
        (0.006, 0.008, GaitMode.REST, (0.0, 0.0, 0.0)),  # v = 0.01 = D
        (0.0, DZ, GaitMode.REST, (0.0, 0.0, 0.0)),
        (0.05, 0.0, GaitMode.TURN_RIGHT, (0.05, 0.05, 0.05)),  # eq. (10a): rho = v
        (-0.05, 0.0, GaitMode.TURN_LEFT, (0.05, 0.05, 0.05)),
        (0.05, DZ, GaitMode.TURN_RIGHT, (math.hypot(0.05, DZ),) * 3),  # |sy| = D: still turning
        (-0.12, 0.0, GaitMode.TURN_LEFT, (0.12, 0.12, 0.12)),
        (0.12, -DZ, GaitMode.TURN_RIGHT, (0.12, 0.12, 0.12)),  # v > rho_max: limited
        (0.0, 0.05, GaitMode.FORWARD, (0.0, 0.04, 0.04)),  # v - D
        (0.0, -0.05, GaitMode.BACKWARD, (0.0, 0.04, 0.04)),
        (0.005, 0.05, GaitMode.FORWARD, (0.0, math.hypot(0.005, 0.05) - DZ, math.hypot(0.005, 0.05) - DZ)),
        # right stick: rho4 = v - sx < rho3 = v - D (turn right, Sec. IV-B)
        (0.03, 0.04, GaitMode.FORWARD, (0.0, 0.04, 0.02)),
        (-0.03, 0.04, GaitMode.FORWARD, (0.0, 0.02, 0.04)),
        (0.03, -0.04, GaitMode.BACKWARD, (0.0, 0.04, 0.02)),
        # full deflection: v = 0.1697 > rho_max limits rho3; rho4 = v - 0.12
        (0.12, 0.12, GaitMode.FORWARD, (0.0, 0.12, math.hypot(0.12, 0.12) - 0.12)),
    ],
)
def test_modes_and_radii(sx: float, sy: float, mode: GaitMode, radii: tuple[float, float, float]) -> None:
    decision = decide(sx, sy, JOY, RHO_MAX)
    assert decision.mode is mode
    assert (decision.rho2, decision.rho3, decision.rho4) == pytest.approx(radii, abs=1e-12)


def test_modes_just_past_the_dead_zone_edges() -> None:
    eps = 1e-9
    assert decide(DZ + eps, 0.0, JOY, RHO_MAX).mode is GaitMode.TURN_RIGHT
    assert decide(0.0, DZ + eps, JOY, RHO_MAX).mode is GaitMode.FORWARD
    assert decide(0.0, -DZ - eps, JOY, RHO_MAX).mode is GaitMode.BACKWARD
    assert decide(0.05, DZ + eps, JOY, RHO_MAX).mode is GaitMode.FORWARD
    assert decide(-0.05, -DZ - eps, JOY, RHO_MAX).mode is GaitMode.BACKWARD


def test_stick_values_are_clamped_and_nan_rejected() -> None:
    assert decide(0.5, 9.0, JOY, RHO_MAX) == decide(0.12, 0.12, JOY, RHO_MAX)
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match="finite"):
            decide(bad, 0.0, JOY, RHO_MAX)
        with pytest.raises(ValueError, match="finite"):
            decide(0.0, bad, JOY, RHO_MAX)


_MIRROR = {
    GaitMode.TURN_LEFT: GaitMode.TURN_RIGHT,
    GaitMode.TURN_RIGHT: GaitMode.TURN_LEFT,
}


@settings(max_examples=300)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_decision_properties(sx: float, sy: float) -> None:
    """Radii in [0, rho_max]; left mirrors right; a right stick while crawling gives rho3 >= rho4."""
    d = decide(sx, sy, JOY, RHO_MAX)
    assert all(0.0 <= r <= RHO_MAX for r in (d.rho2, d.rho3, d.rho4))
    if sx == 0.0:
        return  # the turn direction of an exactly centred X is a convention
    m = decide(-sx, sy, JOY, RHO_MAX)
    assert m.mode is _MIRROR.get(d.mode, d.mode)
    assert (m.rho2, m.rho3, m.rho4) == pytest.approx((d.rho2, d.rho4, d.rho3), abs=1e-15)
    if d.mode in (GaitMode.FORWARD, GaitMode.BACKWARD):
        assert d.rho2 == 0.0
        assert (d.rho3 >= d.rho4) == (sx > 0.0) or d.rho3 == d.rho4
