"""The gait core (common/gait.py): eq. (9) through eqs. (5), (1) to pressures; modes, blends, remapping.

Oracles used here, independent of the code under test:
- hand-derived pressures (derivation in the docstring) with eq. (5b) solved by scipy's brentq;
- the robot's forward kinematics (eqs. 2, 4, 6 in common/kinematics) applied to the *pressures* the
  core outputs, which turns the pressure vector back into limb-tip paths in {O_R}: the direction of the
  stance-phase tip push (thrust) and its moment about Z (yaw) are then read off the geometry;
- common.remap.remap_configuration for every orientation;
- a Lipschitz bound on the pressures, derived from the configuration, for continuity.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.optimize import brentq

from common.config import DEFAULT_CONFIG, GaitConfig, RobotConfig
from common.gait import (
    MODES,
    GaitCommand,
    GaitCore,
    GaitMode,
    GaitOutput,
    GaitState,
    bound_ratio,
    phi_of_ratio,
    rest_pressures,
    tip_circle,
    tip_circle_as_printed,
)
from common.joystick import decide
from common.kinematics.mass import centre_of_gravity, limb_centroids
from common.kinematics.module import (
    G_MAX,
    PHI_MAX,
    configuration_from_lengths,
    g,
    g_inverse,
    g_prime,
    lengths_from_pressures,
    pma_lengths,
)
from common.kinematics.robot import tip_positions
from common.remap import ORIENTATIONS, remap_configuration

CFG = DEFAULT_CONFIG
PERIOD = CFG.gait.period
MIRROR_XZ = np.diag([1.0, -1.0, 1.0])
"""Reflection across the XZ plane of {O_R} (y -> -y): the robot's left-right mirror."""
PRINTED_CFG = RobotConfig(gait=GaitConfig(limb3_sense=-1, limb4_sense=-1, limb3_phase=math.pi, limb4_phase=0.0))
"""Eq. (9) exactly as printed, in the core's parameters: theta = pi - w t - beta, i.e. sense -1 and
offset pi - beta, with beta3 = 0 and beta4 = pi (Sec. IV-B). test_printed_config_is_eq9_as_printed
checks this equivalence against tip_circle_as_printed."""

Array = NDArray[np.float64]


def phi_oracle(s: float) -> float:
    """Eq. (5b) by scipy root finding: phi in [0, PHI_MAX] with (1 - cos phi) / phi = s.

    Below s = 1e-6 the Taylor inversion phi = 2 s (1 + s^2 / 3) (from g(phi) = phi/2 - phi^3/24 + ...)
    is exact to rounding and avoids root finding among subnormal numbers. Above it, brentq on
    2 sin^2(phi/2) / phi (no cancellation) with the bracket [1.998 s, 4 s] (g(phi) < phi / 2, and
    g(4 s) > s while s < 0.4) or [1.998 s, PHI_MAX], to a relative 1e-15.
    """
    if s < 1e-6:
        return 2.0 * s * (1.0 + s * s / 3.0)
    hi = 4.0 * s if s < 0.4 else PHI_MAX
    return float(brentq(lambda p: 2.0 * math.sin(0.5 * p) ** 2 / p - s, 1.998 * s, hi, xtol=1e-300, rtol=1e-15))


def settle(
    core: GaitCore, command: GaitCommand, seconds: float = 2.0, dt: float = 0.01, state: GaitState | None = None
) -> tuple[GaitState, GaitOutput]:
    """Run ``command`` long enough for radii, blends and the CoG shift to reach their targets."""
    state = core.initial_state() if state is None else state
    out = None
    for _ in range(round(seconds / dt)):
        state, out = core.step(state, command, dt)
    assert out is not None
    return state, out


def one_cycle(core: GaitCore, command: GaitCommand, samples: int = 400) -> list[GaitOutput]:
    """Settle, then sample one full gait period at ``samples`` evenly spaced phases, starting at phase 0."""
    state, _ = settle(core, command)
    state = state._replace(phase=0.0)
    outputs = []
    for _ in range(samples):
        state, out = core.step(state, command, PERIOD / samples)
        outputs.append(out)
    return outputs


def fk_tips(config: RobotConfig, out: GaitOutput) -> Array:
    """Limb tips in {O_R} (4, 3) from the output *pressures*: inverse pressure map, eq. (2), eqs. (4, 6)."""
    assert not out.any_saturated, "the pressure -> shape oracle needs unclipped pressures"
    lengths = lengths_from_pressures(np.reshape(out.pressures, (4, 3)), config.pressure.gain, config.pressure.offset)
    theta, phi = configuration_from_lengths(lengths, config.module.radius)
    return tip_positions(config, theta, phi)


def stance_push(config: RobotConfig, outputs: list[GaitOutput], limbs: tuple[int, ...]) -> tuple[Array, float]:
    """Net tip displacement (m, in {O_R}) and its moment about Z (m^2) over the stance phases of ``limbs``
    (0-based), from one sampled period. Stance: the tip below its mean height (it carries the robot).

    With the tip stuck to the ground, the body moves opposite to this displacement and yaws opposite to
    this moment (rigid-contact kinematics).
    """
    tips = np.array([fk_tips(config, out) for out in outputs])  # (n, 4, 3)
    dt = PERIOD / len(outputs)
    velocity = (np.roll(tips, -1, axis=0) - np.roll(tips, 1, axis=0)) / (2.0 * dt)  # periodic central difference
    push = np.zeros(3)
    moment = 0.0
    for j in limbs:
        stance = tips[:, j, 2] < tips[:, j, 2].mean()
        push += velocity[stance, j].sum(axis=0) * dt
        moment += float(np.cross(tips[stance, j], velocity[stance, j])[:, 2].sum() * dt)
    return push, moment


def pressure_bound_per_second(config: RobotConfig) -> float:
    """A bound (bar/s) on how fast any commanded pressure can change, derived from the configuration.

    Tip target of a role limb: sum_m w_m rho (cos theta_m, sin theta_m). Its speed is at most
    rho_max 2 pi / tau (phase) + rho_rate (radius slew) + 2 rho_max / blend_time (the weights: the active
    one rises at 1/blend_time and the others fall by as much in total); Limb1's CoG target moves at most
    reach / blend_time. Eq. (1) in Cartesian form, l_i = -r (phi(rho)/rho) (x cos a_i + y sin a_i), has a
    gradient of at most r max(phi', phi/rho) = r phi'(rho) (phi(rho) is convex: g is concave), largest at
    the largest radius, phi' = 1 / (L g'(phi)). The pressure map multiplies by the gain; clipping only
    shrinks differences.
    """
    gait = config.gait
    blend_rate = 1.0 / gait.blend_time
    speed = max(
        gait.rho_max * 2 * math.pi / gait.period + gait.rho_rate + 2 * gait.rho_max * blend_rate,
        gait.cog_shift_reach * blend_rate,
    )
    r_max = max(gait.rho_max, gait.cog_shift_reach)
    phi = float(g_inverse(r_max / config.module.length))
    dphi_dr = 1.0 / (config.module.length * float(g_prime(phi)))
    return config.pressure.gain * config.module.radius * dphi_dr * speed


# ---------------------------------------------------------------------------------------------------
# rest, hand-derived values, the solver


def test_rest_pressures_and_zero_stick() -> None:
    core = GaitCore(CFG)
    assert rest_pressures(CFG) == (0.5,) * 12
    state = core.initial_state()
    for _ in range(50):
        state, out = core.step(state, GaitCommand(), 0.02)
        assert out.pressures == rest_pressures(CFG)
        assert out.mode is GaitMode.REST and not out.any_saturated
        assert out.rho3 == out.rho4 == 0.0


def test_forward_gait_hand_derived_pressures() -> None:
    """Stick (0, 0.05): forward, rho3 = rho4 = v - D = 0.04 m (eq. 10). s = rho / L = 1/6; phi = g^-1(1/6).

    Phase 0: Limb3 at theta = s3 0 + b3 = 0 (its stance point), Limb4 at theta = pi. Eq. (1),
    l_i = -r phi cos(2 pi (i-1)/3 - theta):
      theta = 0:  l = (-r phi, r phi / 2, r phi / 2)      -> P = 0.5 + 80 l
      theta = pi: l = (r phi, -r phi / 2, -r phi / 2)
    Phase 1/4: Limb3 at theta = pi/2 (anti-clockwise), Limb4 at -pi/2 + pi = pi/2 (clockwise from pi):
      theta = pi/2: l = (0, -r phi sqrt(3)/2, r phi sqrt(3)/2).
    Limbs 1 and 2 stay straight (0.5 bar); with the default threshold there is no CoG shift at 0.04 m.
    """
    core = GaitCore(CFG)
    state, _ = settle(core, GaitCommand(0.0, 0.05))
    r, phi = CFG.module.radius, phi_oracle(0.04 / 0.24)
    a = r * phi
    _, out = core.step(state._replace(phase=0.0), GaitCommand(0.0, 0.05), 0.0)
    expected = [0.5] * 6 + [0.5 + 80 * v for v in (-a, a / 2, a / 2)] + [0.5 + 80 * v for v in (a, -a / 2, -a / 2)]
    assert out.pressures == pytest.approx(expected, abs=1e-12)
    assert out.mode is GaitMode.FORWARD and out.rho3 == out.rho4 == pytest.approx(0.04, abs=1e-15)
    _, out = core.step(state._replace(phase=0.25), GaitCommand(0.0, 0.05), 0.0)
    h = math.sqrt(3) / 2
    quarter = [0.5 + 80 * v for v in (0.0, -a * h, a * h)]
    assert out.pressures == pytest.approx([0.5] * 6 + quarter + quarter, abs=1e-12)
    assert out.phi[2] == pytest.approx(phi, abs=1e-12) and out.theta[2] == pytest.approx(math.pi / 2, abs=1e-12)


def test_scipy_solver_gives_the_same_pressures() -> None:
    """The fixed-cost solver with its per-limb cache against an optimiser-free scipy oracle on every tick,
    through ramps, blends and manoeuvres."""
    fast, oracle = GaitCore(CFG), GaitCore(CFG, phi_solver=phi_oracle)
    s_fast = s_oracle = fast.initial_state()
    commands = (
        [GaitCommand(0.03, 0.08)] * 60
        + [GaitCommand(-0.07, 0.0)] * 40
        + [GaitCommand(manoeuvre="correct_right")] * 30
        + [GaitCommand(0.0, -0.12, cog_shift="on")] * 80
    )
    for command in commands:
        s_fast, out_fast = fast.step(s_fast, command, 0.013)
        s_oracle, out_oracle = oracle.step(s_oracle, command, 0.013)
        assert out_fast.pressures == pytest.approx(out_oracle.pressures, abs=1e-11)
        assert out_fast.saturated == out_oracle.saturated
    assert s_fast == s_oracle


def test_step_is_pure() -> None:
    """Same state, command and dt give the same output, whatever was stepped in between (the phi
    cache is a memo, never state)."""
    core = GaitCore(CFG)
    state, _ = settle(core, GaitCommand(0.02, 0.09))
    command = GaitCommand(0.02, 0.09)
    first = core.step(state, command, 0.01)
    settle(core, GaitCommand(-0.1, 0.0), seconds=0.5)
    assert core.step(state, command, 0.01) == first


def test_saturation_is_reported_and_clipped() -> None:
    """At full stick the PMAs need more than the 0-3 bar range allows: clipped pressures sit exactly at
    the bound and are flagged; the others are exactly 0.5 + 80 l with l from eq. (1) at the output's
    (theta, phi)."""
    core = GaitCore(CFG)
    _, out = settle(core, GaitCommand(0.0, 0.12))
    assert out.any_saturated
    lengths = pma_lengths(np.array(out.theta), np.array(out.phi), CFG.module.radius).ravel()
    for p, flag, length in zip(out.pressures, out.saturated, lengths, strict=True):
        raw = 80.0 * length + 0.5
        if flag:
            assert p == (0.0 if raw < 0.0 else 3.0)
        else:
            assert p == pytest.approx(raw, abs=1e-12)
            assert 0.0 <= p <= 3.0


# ---------------------------------------------------------------------------------------------------
# eq. (9): senses, mirror images and errata E2, E3


@settings(max_examples=200)
@given(st.floats(0.001, 0.12), st.floats(0.0, 1.0), st.floats(-2 * math.pi, 2 * math.pi))
def test_printed_eq9_is_clockwise_form(rho: float, phase: float, beta: float) -> None:
    """Eq. (9) as printed equals tip_circle(rho, phase, sense=-1, offset=pi - beta)."""
    ours = tip_circle(rho, phase, -1, math.pi - beta)
    assert tip_circle_as_printed(rho, phase, beta) == pytest.approx(ours, abs=1e-12)


@settings(max_examples=100)
@given(st.floats(0.001, 0.12), st.floats(0.0, 1.0), st.floats(-2 * math.pi, 2 * math.pi))
def test_e2_printed_eq9_turns_clockwise_about_z(rho: float, phase: float, beta: float) -> None:
    """Erratum E2. Sec. IV-B: Limb3 turns anti-clockwise about +Z of {O3}. The printed (9),
    x = -rho cos(wt + b), y = rho sin(wt + b), has angular momentum x y' - y x' = -rho^2 w < 0 for every
    beta: clockwise. The core's default for Limb3 (sense +1) is anti-clockwise."""
    h = 1e-6
    for form, sign in (
        (lambda p: tip_circle_as_printed(rho, p, beta), -1.0),
        (lambda p: tip_circle(rho, p, CFG.gait.limb3_sense, CFG.gait.limb3_phase), 1.0),
    ):
        (x0, y0), (x1, y1) = form(phase), form(phase + h)
        assert sign * (x0 * (y1 - y0) - y0 * (x1 - x0)) > 0.0


def test_printed_config_is_eq9_as_printed() -> None:
    """The core under PRINTED_CFG commands exactly the printed eq. (9) with beta3 = 0 and beta4 = pi."""
    core = GaitCore(PRINTED_CFG)
    state, _ = settle(core, GaitCommand(0.0, 0.06))
    rho = 0.05
    for phase in (0.0, 0.1, 0.37, 0.5, 0.81):
        _, out = core.step(state._replace(phase=phase), GaitCommand(0.0, 0.06), 0.0)
        for limb, beta in ((2, 0.0), (3, math.pi)):
            x, y = tip_circle_as_printed(rho, phase, beta)
            assert math.remainder(out.theta[limb] - math.atan2(y, x), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_forward_gait_thrusts_forward_without_yaw() -> None:
    """Limb3 anti-clockwise, Limb4 clockwise, stance at x = +rho: over its stance half each tip sweeps a
    chord of 2 rho along +-Y_j, whose X component is -cos(30 deg): the net tip push is -2 sqrt(3) rho in X
    (body forward), 0 in Y, and the two moments cancel (mirror images). From FK of the output pressures."""
    rho = 0.05
    push, moment = stance_push(CFG, one_cycle(GaitCore(CFG), GaitCommand(0.0, 0.06)), (2, 3))
    assert push[0] == pytest.approx(-2 * math.sqrt(3) * rho, rel=1e-2)
    assert abs(push[1]) < 1e-12 and abs(moment) < 1e-12


def test_backward_gait_thrusts_backward_without_yaw() -> None:
    rho = 0.05
    push, moment = stance_push(CFG, one_cycle(GaitCore(CFG), GaitCommand(0.0, -0.06)), (2, 3))
    assert push[0] == pytest.approx(2 * math.sqrt(3) * rho, rel=1e-2)
    assert abs(push[1]) < 1e-12 and abs(moment) < 1e-12


def test_e3_forward_limb4_is_the_mirror_of_limb3_half_a_cycle_later() -> None:
    """Erratum E3. With the default senses Limb4's tip path (FK of the pressures, {O_R}) is Limb3's
    mirrored across the XZ plane, shifted by half a period. Under the printed (9) (beta4 = pi, same
    sense) no phase shift makes it a mirror image."""
    n = 400
    tips = np.array([fk_tips(CFG, o) for o in one_cycle(GaitCore(CFG), GaitCommand(0.0, 0.06), n)])
    mirrored3 = tips[:, 2] @ MIRROR_XZ.T
    np.testing.assert_allclose(tips[:, 3], np.roll(mirrored3, -n // 2, axis=0), atol=1e-12)
    printed = np.array([fk_tips(PRINTED_CFG, o) for o in one_cycle(GaitCore(PRINTED_CFG), GaitCommand(0.0, 0.06), n)])
    mirrored3 = printed[:, 2] @ MIRROR_XZ.T
    best = min(float(np.max(np.abs(printed[:, 3] - np.roll(mirrored3, k, axis=0)))) for k in range(n))
    assert best > 0.01  # m: the closest any shift gets is a centimetre-scale miss


def test_e3_printed_forward_gait_pushes_sideways_and_yaws() -> None:
    """Erratum E3, its consequence: under the printed (9) both tips circle clockwise, so the stance pushes
    are along -Y3 and -Y4: no X thrust (the X components cancel), a net +Y push of 2 rho and a net yaw
    moment. The simulated prototype (issue 5) spun instead of crawling."""
    rho = 0.05
    push, moment = stance_push(PRINTED_CFG, one_cycle(GaitCore(PRINTED_CFG), GaitCommand(0.0, 0.06)), (2, 3))
    assert abs(push[0]) < 1e-2 * rho  # sampling of the stance ends; the forward gait gives 2 sqrt(3) rho
    assert push[1] == pytest.approx(2 * rho, rel=1e-2)
    assert abs(moment) > 0.01


def test_left_stick_mirrors_right_stick() -> None:
    """Stick (sx, sy) and (-sx, sy): each limb's tip path is the XZ mirror of the other limb's path
    under the mirrored stick, half a cycle apart (FK of the pressures)."""
    n = 200
    right = np.array([fk_tips(CFG, o) for o in one_cycle(GaitCore(CFG), GaitCommand(0.03, 0.05), n)])
    left = np.array([fk_tips(CFG, o) for o in one_cycle(GaitCore(CFG), GaitCommand(-0.03, 0.05), n)])
    np.testing.assert_allclose(right[:, 2], np.roll(left[:, 3] @ MIRROR_XZ.T, n // 2, axis=0), atol=1e-12)
    np.testing.assert_allclose(right[:, 3], np.roll(left[:, 2] @ MIRROR_XZ.T, n // 2, axis=0), atol=1e-12)


@pytest.mark.parametrize(("sx", "sign"), [(0.03, 1.0), (-0.03, -1.0)])
def test_turn_while_moving_yaws_towards_the_stick(sx: float, sign: float) -> None:
    """Right stick: rho3 > rho4, the left limb pushes back harder, the tip moment is positive and the
    body yaws clockwise (right, Sec. IV-B). Still a forward thrust."""
    outputs = one_cycle(GaitCore(CFG), GaitCommand(sx, 0.05))
    assert (outputs[-1].rho3 - outputs[-1].rho4) * sign > 0.01
    push, moment = stance_push(CFG, outputs, (2, 3))
    assert push[0] < -0.05
    assert moment * sign > 1e-3


@pytest.mark.parametrize(("sx", "mode", "sign"), [(-0.05, GaitMode.TURN_LEFT, -1.0), (0.05, GaitMode.TURN_RIGHT, 1.0)])
def test_in_place_turning(sx: float, mode: GaitMode, sign: float) -> None:
    """Sec. IV-C: Limbs 2-4 circle in phase; left: clockwise about each +Z (x = rho cos wt,
    y = rho sin(wt + pi)). The three stance chords 2 rho (-Y_j) are 120 deg apart: no net push; the tip
    moment is negative, so the body yaws anti-clockwise (left). Right is the opposite."""
    outputs = one_cycle(GaitCore(CFG), GaitCommand(sx, 0.0))
    assert outputs[-1].mode is mode
    push, moment = stance_push(CFG, outputs, (1, 2, 3))
    assert np.max(np.abs(push[:2])) < 1e-12  # horizontal push; z is the sampled stance ends' height
    assert moment * sign > 1e-3
    assert outputs[-1].pressures[:3] == (0.5, 0.5, 0.5)


def test_in_place_turns_follow_sec_ivc() -> None:
    """Sec. IV-C prints the left turn as x = rho cos(wt), y = rho sin(wt + pi) on Limbs 2-4: the core's
    targets are exactly that (compared through theta = atan2(y, x)). The right turn is printed with -rho
    in x: x = -rho cos(wt), y = rho sin(wt + pi), i.e. theta = wt + pi, the opposite sense; the core uses
    that sense starting from the stance point (theta = wt), which only moves where a fresh right turn
    starts on the circle (the phase runs on across modes and changes of mode cross-fade)."""
    core = GaitCore(CFG)
    left, right = GaitCommand(-0.05, 0.0), GaitCommand(0.05, 0.0)
    left_state, _ = settle(core, left)
    right_state, _ = settle(core, right)
    for phase in (0.0, 0.2, 0.45, 0.7, 0.93):
        wt = 2 * math.pi * phase
        _, out_left = core.step(left_state._replace(phase=phase), left, 0.0)
        _, out_right = core.step(right_state._replace(phase=phase), right, 0.0)
        printed_left = math.atan2(0.05 * math.sin(wt + math.pi), 0.05 * math.cos(wt))
        printed_right = math.atan2(0.05 * math.sin(wt + math.pi), -0.05 * math.cos(wt))
        for limb in (1, 2, 3):
            assert math.remainder(out_left.theta[limb] - printed_left, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
            assert math.remainder(out_right.theta[limb] - (printed_right - math.pi), 2 * math.pi) == pytest.approx(
                0.0, abs=1e-12
            )


# ---------------------------------------------------------------------------------------------------
# continuity: radii slew, mode cross-fades, CoG fade


COMMANDS = st.builds(
    GaitCommand,
    sigma_x=st.floats(-0.15, 0.15),
    sigma_y=st.floats(-0.15, 0.15),
    cog_shift=st.sampled_from(["auto", "on", "off"]),
    manoeuvre=st.sampled_from([None, None, None, "correct_left", "correct_right", "lift"]),
    orientation=st.sampled_from([0, 0, 0, 4, 7]),
)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(COMMANDS, st.integers(1, 60)), min_size=2, max_size=8), st.sampled_from([0.005, 0.01, 0.02]))
def test_pressures_never_jump(program: list[tuple[GaitCommand, int]], dt: float) -> None:
    """Any sequence of stick jumps, mode changes, manoeuvres and remaps: no pressure moves faster than the
    configuration's bound, and the blend weights stay a partition of one."""
    core = GaitCore(CFG)
    limit = pressure_bound_per_second(CFG) * dt * 1.01  # 1 %: second-order terms of one discrete tick
    state = core.initial_state()
    previous = rest_pressures(CFG)
    for command, ticks in program:
        for _ in range(ticks):
            state, out = core.step(state, command, dt)
            assert max(abs(a - b) for a, b in zip(out.pressures, previous, strict=True)) <= limit
            assert all(0.0 <= w <= 1.0 for w in state.weights)
            assert sum(state.weights) == pytest.approx(1.0, abs=1e-9)
            assert 0.0 <= out.phase < 1.0
            previous = out.pressures


def test_bound_is_not_vacuous() -> None:
    """The continuity bound is far below the pressure change from rest to a full gait, so it is the slew
    and the cross-fade that keep the pressures continuous, not a loose bound."""
    _, out = settle(GaitCore(CFG), GaitCommand(0.0, 0.12))
    gap = max(abs(p - 0.5) for p in out.pressures)
    assert pressure_bound_per_second(CFG) * 0.01 < gap / 5


def test_mode_change_cross_fades_over_blend_time() -> None:
    core = GaitCore(CFG)
    state, _ = settle(core, GaitCommand(0.0, 0.08))
    forward, turn = MODES.index(GaitMode.FORWARD), MODES.index(GaitMode.TURN_LEFT)
    dt = 0.01
    steps = round(CFG.gait.blend_time / dt)
    for k in range(1, steps + 1):
        state, out = core.step(state, GaitCommand(-0.08, 0.0), dt)
        assert out.mode is GaitMode.TURN_LEFT
        assert out.blend == pytest.approx(min(1.0, k * dt / CFG.gait.blend_time), abs=1e-9)
        assert state.weights[forward] == pytest.approx(1.0 - out.blend, abs=1e-9)
    assert state.weights[turn] == 1.0 and state.weights[forward] == 0.0


def test_radii_slew_at_rho_rate() -> None:
    core = GaitCore(CFG)
    state = core.initial_state()
    dt = 0.01
    for k in range(1, 80):
        state, out = core.step(state, GaitCommand(0.0, 0.12), dt)
        assert out.rho3 == pytest.approx(min(0.11, k * dt * CFG.gait.rho_rate), abs=1e-12)


def test_back_to_rest_exactly() -> None:
    """A centred stick brings every PMA back to exactly the rest pressure (radii and weights reach their
    targets exactly, not asymptotically); ``at_rest`` says so only once every limb is straight."""
    core = GaitCore(CFG)
    for moving in (GaitCommand(0.05, 0.1, cog_shift="on"), GaitCommand(-0.1, 0.0), GaitCommand(manoeuvre="lift")):
        state, out = settle(core, moving)
        assert not out.at_rest
        flags = []
        for _ in range(100):
            state, out = core.step(state, GaitCommand(), 0.01)
            assert out.at_rest == (out.pressures == rest_pressures(CFG))
            flags.append(out.at_rest)
        assert flags[-1] and not flags[0]
        assert flags == sorted(flags)  # once at rest, it stays at rest
        assert out.mode is GaitMode.REST and out.cog_shift == 0.0


@settings(max_examples=50)
@given(st.lists(st.floats(0.0, 0.3), min_size=1, max_size=50))
def test_phase_advances_by_dt_over_period(steps: list[float]) -> None:
    core = GaitCore(CFG)
    state = core.initial_state()
    for dt in steps:
        state, out = core.step(state, GaitCommand(0.0, 0.05), dt)
        assert 0.0 <= out.phase < 1.0
    expected = math.fsum(steps) / PERIOD
    assert math.remainder(out.phase - expected, 1.0) == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------------
# CoG shift (Sec. IV-D)


def limb1_tip_x(out: GaitOutput) -> float:
    """x (m, {O_R}) of Limb1's tip from the output's (theta, phi) (eq. 4; Limb1's frame is {O_R})."""
    return float(tip_positions(CFG, np.array(out.theta), np.array(out.phi))[0, 0])


def test_cog_shift_auto_only_for_a_fast_crawl() -> None:
    """auto: off below gait.cog_shift_threshold (0.09 m), fully on at threshold + ramp (0.11 m), where
    Limb1's tip leans reach = 0.06 m forward (x = L g(phi) with phi = g^-1(0.06 / L))."""
    core = GaitCore(CFG)
    _, slow = settle(core, GaitCommand(0.0, 0.08))  # rho = 0.07
    assert slow.cog_shift == 0.0 and slow.pressures[:3] == (0.5, 0.5, 0.5)
    _, fast = settle(core, GaitCommand(0.0, 0.12))  # rho = 0.11
    assert fast.cog_shift == 1.0
    assert limb1_tip_x(fast) == pytest.approx(CFG.gait.cog_shift_reach, abs=1e-12)
    assert float(g(fast.phi[0])) * CFG.module.length == pytest.approx(0.06, abs=1e-12)
    _, middle = settle(core, GaitCommand(0.0, 0.11))  # rho = 0.10: halfway up the ramp
    assert middle.cog_shift == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize(("sy", "cog", "sign"), [(0.05, "on", 1.0), (-0.05, "on", -1.0), (-0.12, "auto", -1.0)])
def test_cog_shift_leans_towards_the_direction_of_travel(sy: float, cog: str, sign: float) -> None:
    _, out = settle(GaitCore(CFG), GaitCommand(0.0, sy, cog_shift=cog))  # type: ignore[arg-type]
    assert out.cog_shift == 1.0
    assert limb1_tip_x(out) == pytest.approx(sign * CFG.gait.cog_shift_reach, abs=1e-12)


@pytest.mark.parametrize(("sy", "sign"), [(0.1, 1.0), (-0.1, -1.0)])
def test_cog_shift_moves_the_centre_of_gravity_towards_travel(sy: float, sign: float) -> None:
    """Sec. IV-D: bending Limb1 shifts the robot's CoG towards the direction of travel. Oracle:
    common.kinematics.mass.centre_of_gravity of the commanded limb shapes over one cycle, with the
    shift on and off: the ground limbs move identically, so the whole difference is Limb1's centroid
    moving by its arc's centroid offset, weighted by m_module / m_total."""
    n = 50
    on = one_cycle(GaitCore(CFG), GaitCommand(0.0, sy, cog_shift="on"), n)
    off = one_cycle(GaitCore(CFG), GaitCommand(0.0, sy, cog_shift="off"), n)
    cog_on = np.array([centre_of_gravity(CFG, np.array(o.theta), np.array(o.phi)) for o in on])
    cog_off = np.array([centre_of_gravity(CFG, np.array(o.theta), np.array(o.phi)) for o in off])
    shift = cog_on - cog_off
    np.testing.assert_allclose(shift, np.broadcast_to(shift[0], shift.shape), atol=1e-12)  # constant
    assert sign * shift[0, 0] > 0.004  # m (4.7 mm: a 0.15 kg limb of a 0.65 kg robot, tip 60 mm over)
    assert abs(shift[0, 1]) < 1e-12
    centroid = limb_centroids(CFG, np.array(on[0].theta), np.array(on[0].phi))[0]
    straight = limb_centroids(CFG, np.zeros(4), np.zeros(4))[0]
    np.testing.assert_allclose(shift[0], (centroid - straight) * CFG.module.mass / CFG.body.total_mass, atol=1e-12)


@pytest.mark.parametrize(
    "command",
    [
        GaitCommand(0.0, 0.12, cog_shift="off"),
        GaitCommand(0.1, 0.0, cog_shift="on"),
        GaitCommand(manoeuvre="lift", cog_shift="on"),
    ],
)
def test_no_cog_shift_when_off_or_not_crawling(command: GaitCommand) -> None:
    _, out = settle(GaitCore(CFG), command)
    assert out.cog_shift == 0.0 and out.pressures[:3] == (0.5, 0.5, 0.5)


def test_cog_shift_fades_in() -> None:
    core = GaitCore(CFG)
    state, _ = settle(core, GaitCommand(0.0, 0.05, cog_shift="off"))
    dt, previous = 0.01, 0.0
    for _ in range(100):
        state, out = core.step(state, GaitCommand(0.0, 0.05, cog_shift="on"), dt)
        assert 0.0 <= out.cog_shift - previous <= dt / CFG.gait.blend_time + 1e-12
        previous = out.cog_shift
    assert previous == 1.0


# ---------------------------------------------------------------------------------------------------
# Sec. V-F manoeuvres


def thetas_over(core: GaitCore, command: GaitCommand, limb: int, ticks: int = 60) -> list[float]:
    state, _ = settle(core, command)
    values = []
    for _ in range(ticks):
        state, out = core.step(state, command, 0.01)
        values.append(out.theta[limb])
        assert not any(p != 0.5 for j, p in enumerate(out.pressures) if j // 3 != limb)
        assert out.mode.value == command.manoeuvre
    return values


@pytest.mark.parametrize(("manoeuvre", "limb", "sense"), [("correct_right", 2, -1.0), ("correct_left", 3, 1.0)])
def test_correction_circles_one_limb(manoeuvre: str, limb: int, sense: float) -> None:
    """correct_right: Limb3 counter-clockwise about -Z (clockwise about +Z: theta falls at 2 pi / tau);
    correct_left: Limb4 the mirror image (theta rises). All other limbs stay straight."""
    core = GaitCore(CFG)
    values = thetas_over(core, GaitCommand(manoeuvre=manoeuvre), limb)  # type: ignore[arg-type]
    steps = [math.remainder(b - a, 2 * math.pi) for a, b in itertools.pairwise(values)]
    assert steps == pytest.approx([sense * 2 * math.pi * 0.01 / PERIOD] * len(steps), abs=1e-9)


def test_lift_pushes_limb2_down() -> None:
    """lift: Limb2 bent to its stance point (theta = 0) at gait.correction_rho, held: its tip is lower in
    {O_R} than a straight limb's, by the X_2 component of the bend."""
    core = GaitCore(CFG)
    values = thetas_over(core, GaitCommand(manoeuvre="lift"), 1)
    assert values == [0.0] * len(values)
    _, out = settle(core, GaitCommand(manoeuvre="lift"))
    straight = tip_positions(CFG, np.zeros(4), np.zeros(4))[1]
    bent = tip_positions(CFG, np.array(out.theta), np.array(out.phi))[1]
    assert bent[2] < straight[2] - 0.05
    assert out.phi[1] == pytest.approx(phi_oracle(CFG.gait.correction_rho / CFG.module.length), abs=1e-12)


# ---------------------------------------------------------------------------------------------------
# remapping (Sec. V-E)


@pytest.mark.parametrize("index", range(len(ORIENTATIONS)))
def test_remapped_gait_is_the_role_gait_moved_to_the_physical_limbs(index: int) -> None:
    """In every orientation, each physical limb gets its role's (theta - twist, phi) (oracle:
    common.remap.remap_configuration of the as-built run) and the pressures of eq. (1) for that."""
    orientation = ORIENTATIONS[index]
    base_core, core = GaitCore(CFG), GaitCore(CFG)
    s0, s = base_core.initial_state(), core.initial_state(orientation=index)
    program = (
        [GaitCommand(0.03, 0.07, cog_shift="on")] * 70
        + [GaitCommand(-0.06, 0.0)] * 30
        + [GaitCommand(manoeuvre="correct_left", orientation=index)] * 10
    )
    for command in program:
        s0, base = base_core.step(
            s0, GaitCommand(command.sigma_x, command.sigma_y, command.cog_shift, command.manoeuvre, 0), 0.01
        )
        s, out = core.step(
            s, GaitCommand(command.sigma_x, command.sigma_y, command.cog_shift, command.manoeuvre, index), 0.01
        )
        assert out.roles == orientation.roles
        theta, phi = remap_configuration(orientation, np.array(base.theta), np.array(base.phi))
        np.testing.assert_allclose(out.phi, phi, atol=1e-12)
        bent = phi > 1e-9
        miss = np.remainder(np.array(out.theta)[bent] - theta[bent] + math.pi, 2 * math.pi) - math.pi
        np.testing.assert_allclose(miss, 0.0, atol=1e-12)
        expected = np.clip(80.0 * pma_lengths(theta, phi, CFG.module.radius) + 0.5, 0.0, 3.0).ravel()
        np.testing.assert_allclose(out.pressures, expected, atol=1e-12)


def test_orientation_change_goes_through_rest() -> None:
    """A remap during a gait first brings the limbs straight (mode rest, old roles), then switches the
    roles; pressures stay continuous and the gait resumes in the new orientation."""
    core = GaitCore(CFG)
    state, before = settle(core, GaitCommand(0.0, 0.08))
    target = 5
    limit = pressure_bound_per_second(CFG) * 0.01 * 1.01
    previous, switched_at = before.pressures, None
    for k in range(300):
        state, out = core.step(state, GaitCommand(0.0, 0.08, orientation=target), 0.01)
        assert max(abs(a - b) for a, b in zip(out.pressures, previous, strict=True)) <= limit
        previous = out.pressures
        if out.roles == ORIENTATIONS[target].roles and switched_at is None:
            switched_at = k
            assert out.pressures == rest_pressures(CFG)
        if switched_at is None:
            assert out.mode is GaitMode.REST and out.roles == ORIENTATIONS[0].roles
    assert switched_at is not None and switched_at >= round(CFG.gait.blend_time / 0.01) - 1
    assert out.mode is GaitMode.FORWARD and state.orientation == target and out.rho3 > 0.05


# ---------------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("dt", [-0.01, math.nan, math.inf])
def test_bad_dt_is_rejected(dt: float) -> None:
    core = GaitCore(CFG)
    with pytest.raises(ValueError, match="dt"):
        core.step(core.initial_state(), GaitCommand(), dt)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sigma_x": math.nan},
        {"sigma_y": math.inf},
        {"sigma_x": "0.1"},
        {"cog_shift": "maybe"},
        {"manoeuvre": "backflip"},
        {"orientation": 12},
        {"orientation": -1},
        {"orientation": 1.0},
        {"orientation": True},
    ],
)
def test_bad_command_is_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="GaitCommand"):
        GaitCommand(**kwargs)  # type: ignore[arg-type]


def test_out_of_range_stick_is_clamped() -> None:
    core = GaitCore(CFG)
    state = core.initial_state()
    a = core.step(state, GaitCommand(3.0, -7.0), 0.3)
    b = core.step(state, GaitCommand(0.12, -0.12), 0.3)
    assert a == b


def test_bad_initial_state_arguments() -> None:
    core = GaitCore(CFG)
    with pytest.raises(ValueError, match="orientation"):
        core.initial_state(orientation=12)
    with pytest.raises(ValueError, match="phase"):
        core.initial_state(phase=1.0)


# ---------------------------------------------------------------------------------------------------
# eq. (5b) on the control path


@settings(max_examples=500)
@given(st.one_of(st.just(0.0), st.floats(1e-300, 0.7246113537767085)))  # G_MAX; no subnormals
def test_phi_of_ratio_matches_root_finding(s: float) -> None:
    """The Hermite table (and its fallback near the rim) against scipy's brentq. Tolerance: 1e-12 rad on
    the table; near the rim phi is only determined to ~sqrt(eps) by s (g is flat at the fold), so there
    the check is on the residual g(phi) - s instead."""
    phi = phi_of_ratio(s)
    assert 0.0 <= phi <= PHI_MAX
    if s < 0.99 * G_MAX:
        assert phi == pytest.approx(phi_oracle(s), abs=1e-12)
    else:
        assert float(g(phi)) == pytest.approx(s, abs=1e-14)


def test_phi_of_ratio_edges() -> None:
    assert phi_of_ratio(0.0) == 0.0
    assert phi_of_ratio(1e-30) == pytest.approx(2e-30, rel=1e-9)  # g(phi) = phi / 2 near 0
    assert phi_of_ratio(G_MAX) == pytest.approx(PHI_MAX, abs=1e-6)
    assert phi_of_ratio(10.0) == PHI_MAX  # past the rim: saturates, never raises on the control path


# --- the bounded radius ratio of the turning crawl (issue 14, beyond the paper) ---------------------------


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 0.12), st.floats(0.0, 0.12), st.floats(0.1, 0.9))
def test_bound_ratio_keeps_the_mean_bounds_the_ratio_and_never_grows_the_strong_limb(
    a: float, b: float, ratio: float
) -> None:
    r3, r4 = bound_ratio(a, b, ratio)
    assert r3 + r4 == pytest.approx(a + b, abs=1e-15)
    assert min(r3, r4) >= ratio * max(r3, r4) - 1e-15
    assert max(r3, r4) <= max(a, b) + 1e-15 and min(r3, r4) >= min(a, b) - 1e-15
    if abs(a - b) > 1e-9:
        assert (r3 > r4) == (a > b)  # the stronger side stays the stronger side
    if min(a, b) >= ratio * max(a, b):
        assert (r3, r4) == (a, b)  # where eq. (10) keeps the ratio, nothing changes


def test_the_core_bounds_the_crawl_ratio_but_leaves_the_paper_map_where_it_holds() -> None:
    core = GaitCore(DEFAULT_CONFIG)
    joystick = DEFAULT_CONFIG.joystick

    def radii(sx: float, sy: float) -> tuple[float, float]:
        state = core.initial_state()
        out = None
        for _ in range(100):
            state, out = core.step(state, GaitCommand(sx, sy), 0.02)
        assert out is not None
        return out.rho3, out.rho4

    # stick (0.06, 0.10): eq. (10) 0.107 / 0.057, ratio above 1/2: the paper's radii
    d = decide(0.06, 0.10, joystick, 0.12)
    assert radii(0.06, 0.10) == pytest.approx((d.rho3, d.rho4), abs=1e-12)
    # full stick at 45 degrees: eq. (10) 0.110 / 0.035 m becomes 0.097 / 0.048 (same mean)
    r3, r4 = radii(0.085, 0.085)
    d = decide(0.085, 0.085, joystick, 0.12)
    assert r4 == pytest.approx(0.5 * r3) and r3 + r4 == pytest.approx(d.rho3 + d.rho4)
    # mirror image and reversing alike
    assert radii(-0.085, 0.085) == pytest.approx((r4, r3))
    assert radii(0.085, -0.085) == pytest.approx((r3, r4))
    # the mean radius (and so the crawl's drive) still rises with the stick's y in the outer column
    means = [sum(radii(0.12, sy)) for sy in (0.011, 0.03, 0.06, 0.09, 0.12)]
    assert all(b > a for a, b in itertools.pairwise(means))
    # in-place turns are not crawls: all three limbs at v
    state = core.initial_state()
    for _ in range(100):
        state, _ = core.step(state, GaitCommand(0.1, 0.0), 0.02)
    assert state.radii == pytest.approx((0.1, 0.1, 0.1))
