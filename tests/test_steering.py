"""The edge's closed-loop controllers (robot_edge.steering) and the gait core's trims they drive, tick by tick."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from common.config import ConfigError, GaitConfig, RobotConfig
from common.gait import GaitCommand, GaitCore, GaitMode
from robot_edge.imu.base import ImuSample, make_sample
from robot_edge.steering import RollStabiliser, Steering, SteeringConfig, YawRateController

ROBOT = RobotConfig()
DZ, SMAX, PERIOD, DT = ROBOT.joystick.dead_zone, ROBOT.joystick.sigma_max, 2.0, 0.02


def _yaw_sample(t: float, heading: float, rate: float) -> ImuSample:
    return make_sample(t, [math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)], [0.0, 0.0, rate], [0, 0, 9.81])


def _roll_sample(t: float, roll: float) -> ImuSample:
    # Limb1 (+Z) leaning to the left (+Y) by `roll`: a rotation about +X by -roll
    return make_sample(t, [math.cos(-roll / 2), math.sin(-roll / 2), 0.0, 0.0], [0.0, 0.0, 0.0], [0, 0, 9.81])


def _run(
    controller: YawRateController,
    command: GaitCommand,
    rate: float,
    seconds: float,
    heading0: float = 0.0,
    t0: float = 0.0,
) -> GaitCommand:
    out = command
    for k in range(round(seconds / DT)):
        t = t0 + k * DT
        controller.observe(_yaw_sample(t, heading0 + rate * t, rate), 0, PERIOD)
        out = controller.command(command, DT, PERIOD)
    return out


def test_stick_x_becomes_a_yaw_rate_command_trimmed_the_right_way() -> None:
    cfg = SteeringConfig(yaw_rate=True)
    # forward, stick right, robot not turning: it must turn clockwise, i.e. more Limb3 (+ trim)
    c = YawRateController(cfg, DZ, SMAX)
    out = _run(c, GaitCommand(sigma_x=SMAX, sigma_y=0.08), 0.0, 4.0)
    assert out.sigma_x == 0.0 and out.sigma_y == 0.08 and out.turn_trim > 0.0
    assert c.command_rate == pytest.approx(-cfg.yaw_rate_max)
    # reversing, stick right: anti-clockwise wanted, and more Limb3 (+ trim) turns a backward crawl anti-clockwise
    c = YawRateController(cfg, DZ, SMAX)
    assert _run(c, GaitCommand(sigma_x=SMAX, sigma_y=-0.08), 0.0, 4.0).turn_trim > 0.0
    assert c.command_rate == pytest.approx(cfg.yaw_rate_max)
    # reversing, stick left: clockwise, less Limb3
    c = YawRateController(cfg, DZ, SMAX)
    assert _run(c, GaitCommand(sigma_x=-SMAX, sigma_y=-0.08), 0.0, 4.0).turn_trim < 0.0
    # forward, already turning clockwise at exactly the command: no heading error builds up, the trim is the
    # feedforward alone
    c = YawRateController(cfg, DZ, SMAX)
    out = _run(c, GaitCommand(sigma_x=SMAX, sigma_y=0.08), -cfg.yaw_rate_max, 8.0)
    assert c.error == pytest.approx(0.0, abs=1e-9)
    assert out.turn_trim == pytest.approx(cfg.yaw_feedforward * cfg.yaw_rate_max * PERIOD)


def test_heading_hold_pulls_a_drifting_straight_crawl_back() -> None:
    c = YawRateController(SteeringConfig(yaw_rate=True), DZ, SMAX)
    # the robot drifts anti-clockwise at 1 deg/s while the stick is straight: trim towards clockwise (+)
    out = _run(c, GaitCommand(sigma_y=0.1), math.radians(1.0), 6.0)
    assert out.turn_trim > 0.0 and c.hold is not None
    assert c.command_rate == 0.0 and c.error < 0.0  # ahead of the held heading, anti-clockwise: turn back


def test_the_trim_is_bounded_and_the_integral_does_not_wind_up() -> None:
    cfg = SteeringConfig(yaw_rate=True, trim_max=0.02)
    c = YawRateController(cfg, DZ, SMAX)
    out = _run(c, GaitCommand(sigma_x=SMAX, sigma_y=0.08), 0.0, 60.0)  # a robot that never turns
    assert out.turn_trim == pytest.approx(0.02)
    assert abs(cfg.yaw_ki * c.integral / PERIOD) <= 0.02 + 1e-12
    # the robot now turns too fast: the trim comes off within three cycles instead of after a minute of unwinding
    # (nor does the reference make it catch up the minute's lost heading: heading_error_max)
    later = _run(
        c,
        GaitCommand(sigma_x=SMAX, sigma_y=0.08),
        -5 * cfg.yaw_rate_max,
        3 * PERIOD,
        heading0=5 * cfg.yaw_rate_max * 60.0,
        t0=60.0,
    )  # the heading goes on from where it was
    assert later.turn_trim < 0.02


def test_the_trim_never_drops_the_weaker_radius_below_half_the_stronger() -> None:
    # at half stick both rear radii are 0.05 m: a trim beyond 0.05 / 3 would turn the robot the wrong way
    c = YawRateController(SteeringConfig(yaw_rate=True), DZ, SMAX)
    out = _run(c, GaitCommand(sigma_x=SMAX, sigma_y=0.06), 0.0, 30.0)  # a robot that never turns
    strong, weak = 0.05 + out.turn_trim, 0.05 - out.turn_trim
    assert out.turn_trim == pytest.approx(c.trim_limit(0.06)) and weak / strong == pytest.approx(0.5)


def test_heading_hold_re_anchors_when_the_stick_comes_straight() -> None:
    c = YawRateController(SteeringConfig(yaw_rate=True), DZ, SMAX)
    # a robot that turns only half as fast as asked lags the reference ...
    rate = -0.5 * c.config.yaw_rate_max
    _run(c, GaitCommand(sigma_x=SMAX, sigma_y=0.1), rate, 10.0)
    assert c.error < 0.0 and c.hold is None
    # ... and when the stick comes straight it holds where it is instead of catching up
    out = _run(c, GaitCommand(sigma_y=0.1), 0.0, 0.02, heading0=rate * 10.0, t0=10.0)
    assert c.hold is not None and abs(c.error) < 1e-9 and c.integral == 0.0
    assert out.turn_trim == pytest.approx(0.0, abs=1e-9)  # no push to make up the turn's lag


def test_in_place_turns_and_manoeuvres_pass_through_and_reset() -> None:
    c = YawRateController(SteeringConfig(yaw_rate=True), DZ, SMAX)
    _run(c, GaitCommand(sigma_x=SMAX, sigma_y=0.08), 0.0, 4.0)
    turn = GaitCommand(sigma_x=0.1)
    assert c.command(turn, DT, PERIOD) is turn and c.integral == 0.0
    lift = GaitCommand(sigma_y=0.1, manoeuvre="lift")
    assert c.command(lift, DT, PERIOD) is lift


def test_roll_stabiliser_bends_limb1_towards_the_low_side() -> None:
    r = RollStabiliser(SteeringConfig(roll=True))
    r.observe(_roll_sample(0.0, math.radians(10.0)), 0)
    r.observe(_roll_sample(0.02, math.radians(12.0)), 0)
    assert r.roll == pytest.approx(math.radians(12.0))
    assert r.roll_rate == pytest.approx(math.radians(2.0) / 0.02)
    out = r.command(GaitCommand(sigma_y=0.1))
    assert out.roll_bend < 0.0 and out.roll_bend >= -0.10  # leaning left: bend right, within the reach


def test_roll_stabiliser_switches_a_rolling_crawl_to_in_phase_rear_limbs_until_it_stops() -> None:
    r = RollStabiliser(SteeringConfig(roll=True, roll_limit=math.radians(8.0)), DZ)
    crawl = GaitCommand(sigma_y=0.12)
    r.observe(_roll_sample(0.0, math.radians(5.0)), 0)
    assert r.command(crawl).in_phase == 0.0  # below the limit: the paper's crawl
    r.observe(_roll_sample(0.02, math.radians(-9.0)), 0)  # either side
    out = r.command(crawl)
    assert out.in_phase == 1.0 and out.cog_shift == "off" and r.switches == 1
    r.observe(_roll_sample(0.04, 0.0), 0)
    assert r.command(crawl).in_phase == 1.0  # it stays in phase while the crawl lasts, however little it rolls
    assert r.command(replace(crawl, cog_shift="on")).cog_shift == "on"  # the operator's own choice stands
    assert r.command(GaitCommand()).in_phase == 0.0  # the crawl stopped ...
    assert r.command(crawl).in_phase == 0.0 and r.switches == 1  # ... and the next one starts as the paper's
    assert RollStabiliser(SteeringConfig(roll=True, roll_limit=0.0), DZ).command(crawl) is not None


def test_the_in_phase_crawl_runs_only_with_the_stick_straight_and_suspends_the_yaw_trim() -> None:
    s = Steering(SteeringConfig(yaw_rate=True, roll=True), DZ, SMAX, PERIOD)
    straight, turning = GaitCommand(sigma_y=0.12), GaitCommand(sigma_x=SMAX, sigma_y=0.12)
    t = 0.0
    for _ in range(round(3 * PERIOD / DT)):  # a crawl that rolls 15 degrees: past the limit
        t += DT
        out = s.command(turning, _roll_sample(t, math.radians(15.0)), 0.0, DT, 0)
    # turning: the yaw controller's straight, trimmed crawl, the paper's phases (the in-phase crawl hardly steers)
    assert s.active == ("yaw_rate", "roll") and out.in_phase == 0.0 and out.turn_trim != 0.0
    out = s.command(straight, _roll_sample(t + DT, math.radians(15.0)), 0.0, DT, 0)
    assert s.active == ("roll",) and out.in_phase == 1.0 and out.turn_trim == 0.0


def test_steering_is_open_loop_without_a_fresh_sample() -> None:
    s = Steering(SteeringConfig(yaw_rate=True, roll=True), DZ, SMAX, PERIOD)
    assert s.configured == ("yaw_rate", "roll")
    cmd = GaitCommand(sigma_x=0.05, sigma_y=0.1)
    assert s.command(cmd, None, None, DT, 0) is cmd and s.active == ()
    assert s.command(cmd, _yaw_sample(0.0, 0.0, 0.0), 0.5, DT, 0) is cmd and s.active == ()
    out = s.command(cmd, _yaw_sample(0.02, 0.0, 0.0), 0.0, DT, 0)
    assert s.active == ("yaw_rate", "roll") and out.sigma_x == 0.0


def test_steering_config_validates() -> None:
    assert SteeringConfig.from_mapping({"yaw_rate": True}).yaw_rate
    with pytest.raises(ConfigError, match=r"steering\.trim_max"):
        SteeringConfig(trim_max=0.5)
    with pytest.raises(ConfigError, match=r"unknown key 'steering\.gain'"):
        SteeringConfig.from_mapping({"gain": 1.0})
    with pytest.raises(ConfigError, match=r"steering\.roll"):
        SteeringConfig(roll=1)  # type: ignore[arg-type]


# --- the gait core's side ---------------------------------------------------------------------------


def _settle(core: GaitCore, command: GaitCommand, seconds: float = 2.0) -> tuple[object, object]:
    state = core.initial_state()
    out = None
    for _ in range(round(seconds / DT)):
        state, out = core.step(state, command, DT)
    return state, out


def test_turn_trim_moves_the_rear_radii_apart_slewed_and_bounded() -> None:
    core = GaitCore(ROBOT)
    _, plain = _settle(core, GaitCommand(sigma_y=0.08))
    _, trimmed = _settle(core, GaitCommand(sigma_y=0.08, turn_trim=0.02))
    assert trimmed.rho3 == pytest.approx(plain.rho3 + 0.02) and trimmed.rho4 == pytest.approx(plain.rho4 - 0.02)
    _, big = _settle(core, GaitCommand(sigma_y=0.08, turn_trim=0.2))
    assert big.rho3 == ROBOT.gait.rho_max and big.rho4 == 0.0
    # slewed at rho_rate: one tick moves the trim by at most rho_rate dt
    state, _ = _settle(core, GaitCommand(sigma_y=0.08))
    state, out = core.step(state, GaitCommand(sigma_y=0.08, turn_trim=0.04), DT)
    assert state.trim == pytest.approx(ROBOT.gait.rho_rate * DT)
    # not while turning in place or at rest
    state, out = _settle(core, GaitCommand(sigma_x=0.08, turn_trim=0.02))
    assert state.trim == 0.0 and out.mode is GaitMode.TURN_RIGHT


def test_roll_bend_bends_limb1_sideways_and_adds_to_the_cog_shift() -> None:
    core = GaitCore(ROBOT)
    _, out = _settle(core, GaitCommand(sigma_y=0.06, cog_shift="off", roll_bend=0.03))
    assert out.theta[0] == pytest.approx(math.pi / 2) and out.phi[0] > 0.0
    _, right = _settle(core, GaitCommand(sigma_y=0.06, cog_shift="off", roll_bend=-0.03))
    assert right.theta[0] == pytest.approx(-math.pi / 2) and right.phi[0] == pytest.approx(out.phi[0])
    _, both = _settle(core, GaitCommand(sigma_y=0.12, cog_shift="on", roll_bend=0.03))
    assert 0.0 < both.theta[0] < math.pi / 2  # forward (CoG shift) and to the left
    _, rest = _settle(core, GaitCommand(roll_bend=0.03))
    assert rest.at_rest


def test_in_phase_moves_limb4_onto_limb3_s_mirror_image_over_half_a_period_while_crawling() -> None:
    core = GaitCore(ROBOT)
    # the reference: a gait with Limb4's phase on Limb3's (each other's mirror image at every instant)
    mirrored = GaitCore(RobotConfig(gait=GaitConfig(limb4_phase=ROBOT.gait.limb3_phase)))
    crawl = GaitCommand(sigma_y=0.12, cog_shift="off")
    state, out = _settle(core, crawl)
    ref_state, reference = _settle(mirrored, crawl)
    assert out.theta[3] != pytest.approx(reference.theta[3], abs=0.1)  # half a cycle apart from Limb3
    state, out = core.step(state, replace(crawl, in_phase=1.0), DT)
    ref_state, reference = mirrored.step(ref_state, crawl, DT)
    assert state.in_phase == pytest.approx(2 * DT / ROBOT.gait.period)  # slewed
    for _ in range(round(0.5 * ROBOT.gait.period / DT)):
        state, out = core.step(state, replace(crawl, in_phase=1.0), DT)
        ref_state, reference = mirrored.step(ref_state, crawl, DT)
    assert state.in_phase == 1.0
    assert out.phi == pytest.approx(reference.phi) and out.theta == pytest.approx(reference.theta)
    _, turning = _settle(core, GaitCommand(sigma_x=0.1, in_phase=1.0))
    assert turning.mode is GaitMode.TURN_RIGHT
    with pytest.raises(ValueError, match="in_phase"):
        GaitCommand(sigma_y=0.1, in_phase=1.5)


@pytest.mark.parametrize("field", ["turn_trim", "roll_bend"])
@pytest.mark.parametrize("value", [math.nan, math.inf, 0.6, True])
def test_bad_trims_are_refused(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        GaitCommand(sigma_y=0.1, **{field: value})  # type: ignore[arg-type]


def test_trims_never_make_a_pressure_jump() -> None:
    core = GaitCore(ROBOT)
    state, out = _settle(core, GaitCommand(sigma_y=0.1))
    jump = GaitCommand(sigma_y=0.1, turn_trim=0.5, roll_bend=-0.5)
    prev = np.array(out.pressures)
    worst = 0.0
    for _ in range(100):
        state, out = core.step(state, jump, DT)
        p = np.array(out.pressures)
        worst = max(worst, float(np.max(np.abs(p - prev))))
        prev = p
    # the same bound as a radius slewing at rho_rate (tests/test_gait.py); a step would be ~1 bar
    assert worst < 0.25
