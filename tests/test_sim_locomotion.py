"""Gaits emerge from the physics: stick commands through the gait core, pressures into the MuJoCo model.

Each claim is checked at a few points spread over the ranges the issue names (gait period 1.5-3 s,
friction and limb stiffness +-25 %); bench/sim_locomotion.py runs the full grid and docs/benchmarks.md has
its table. Where the physics disagrees with the paper's kinematic reasoning the test says so as a strict
xfail carrying the measured numbers (see docs/simulation.md), rather than being tuned until it agrees.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import GaitConfig, RobotConfig
from common.gait import GaitCommand, GaitCore
from robot_edge.sim.config import SimConfig
from robot_edge.sim.locomotion import Trial, run_gait
from robot_edge.sim.simulation import Simulation

pytestmark = [pytest.mark.sim, pytest.mark.slow]

# (period s, friction scale, stiffness scale): corners and centre of the ranges, not one tuned point.
SPREAD = [(1.5, 0.75, 1.25), (2.0, 1.0, 1.0), (3.0, 1.25, 0.75)]
SPEED_BAND = (5e-3, 50e-3)
"""m/s. Pneumatic soft crawlers in the literature (issue 5: about 5-50 mm/s)."""


def _trial(
    period: float, friction: float, stiffness: float, command: GaitCommand, seconds: float = 20.0, sample_every: int = 5
) -> Trial:
    base = SimConfig()
    sim_cfg = base.replace(
        ground_friction=base.ground_friction * friction,
        tip_friction=base.tip_friction * friction,
        limb_stiffness=stiffness,
    )
    robot = RobotConfig(gait=GaitConfig(period=period))
    return run_gait(Simulation(robot, sim_cfg, threaded=False), command, seconds, sample_every=sample_every)


@pytest.mark.parametrize(("period", "friction", "stiffness"), SPREAD)
def test_forward_stick_crawls_forward_with_little_heading_change(
    period: float, friction: float, stiffness: float
) -> None:
    t = _trial(period, friction, stiffness, GaitCommand(sigma_y=0.12), sample_every=1)  # contacts every 20 ms
    assert SPEED_BAND[0] <= t.forward_speed <= SPEED_BAND[1], t.summary()
    # heading and drift from the poses averaged over whole cycles (the body swings +-13 deg and +-46 mm every
    # cycle, so the instant at the end says mostly where in its swing the run ended)
    assert abs(t.cycle.heading_change) < math.radians(15.0), t.summary()
    assert abs(t.cycle.lateral) < 0.25 * t.cycle.forward, t.summary()
    assert SPEED_BAND[0] <= t.cycle.forward_speed <= SPEED_BAND[1], t.summary()
    assert t.tipping_events == 0 and t.final_upright > 0.9
    # The body's tilt is a roll to the sides (the tip circles against the tripod), not a pitch: nothing for a
    # forward CoG shift to counter (docs/simulation.md). Each lean is a component of the tilt.
    assert t.max_pitch <= t.max_tilt + 1e-12 and t.max_roll <= t.max_tilt + 1e-12
    assert t.max_pitch < 0.3 * t.max_roll, t.summary()
    # The rear limbs' taped end caps leave the floor in the swing (about a third of the time at these points:
    # the body rolls onto the curled-up limb, which then touches with its shell, docs/simulation.md); the
    # straight front limb stays on its tape.
    assert np.all(t.lift_fraction[2:] > 0.04) and t.lift_fraction[1] < 0.03, t.lift_fraction


@pytest.mark.parametrize(
    ("period", "friction", "stiffness"),
    [
        pytest.param(
            *SPREAD[0],
            marks=pytest.mark.xfail(
                strict=True,
                reason=(
                    "faster than the band: at a 1.5 s period the backward crawl runs 40.6-52.7 mm/s over friction "
                    "and stiffness (above 50 in 5 of 9; 50.9 here), just above the 50 mm/s end of the band of "
                    "pneumatic soft crawlers; docs/simulation.md"
                ),
            ),
        ),
        *SPREAD[1:],
    ],
)
def test_backward_stick_crawls_backward(period: float, friction: float, stiffness: float) -> None:
    t = _trial(period, friction, stiffness, GaitCommand(sigma_y=-0.12))
    assert SPEED_BAND[0] <= -t.forward_speed <= SPEED_BAND[1], t.summary()
    assert abs(t.cycle.heading_change) < math.radians(25.0), t.summary()
    assert abs(t.cycle.lateral) < 0.5 * abs(t.cycle.forward), t.summary()


@pytest.mark.parametrize(("period", "friction", "stiffness"), [SPREAD[0], SPREAD[2]])
@pytest.mark.parametrize("sense", [1, -1])
def test_in_place_turning_turns_with_little_translation(
    period: float, friction: float, stiffness: float, sense: int
) -> None:
    t = _trial(period, friction, stiffness, GaitCommand(sigma_x=0.12 * sense), seconds=10.0)
    # stick right (+x) -> clockwise (negative heading change), left -> anti-clockwise
    assert -sense * t.cycle.heading_change > math.radians(30.0), t.summary()
    assert math.hypot(t.forward, t.lateral) < 0.02, t.summary()


@pytest.mark.parametrize("sense", [1, -1])
def test_turning_while_moving_turns_the_way_the_stick_points(sense: int) -> None:
    # Sec. IV-B: stick right -> rho3 > rho4 -> clockwise (negative heading change); left mirrors it.
    t = _trial(2.0, 1.0, 1.0, GaitCommand(sigma_x=0.06 * sense, sigma_y=0.10), seconds=10.0)
    assert t.cycle.forward > 0.0
    # the cycle-mean yaw rate (three steps between cycle means in 10 s): 1.6 deg/s here
    assert -sense * t.cycle.yaw_rate > math.radians(0.5), t.summary()


@pytest.mark.parametrize(("period", "friction", "stiffness"), SPREAD)
@pytest.mark.parametrize("sense", [1, -1])
def test_turning_while_moving_holds_across_the_spread(
    period: float, friction: float, stiffness: float, sense: int
) -> None:
    # The 20 s of stick at the corners and centre of the spread (bench/sim_locomotion.py: all 27).
    t = _trial(period, friction, stiffness, GaitCommand(sigma_x=0.06 * sense, sigma_y=0.10))
    assert t.cycle.forward_speed > 0.0, t.summary()
    assert -sense * t.cycle.yaw_rate > math.radians(0.5), t.summary()


@pytest.mark.parametrize(("period", "friction", "stiffness"), [SPREAD[0], SPREAD[2]])
@pytest.mark.parametrize("sense", [1, -1])
def test_stick_hard_to_one_side_half_forward_advances_and_turns_the_sticks_way(
    period: float, friction: float, stiffness: float, sense: int
) -> None:
    # Stick (+-0.12, 0.06): eq. (10) gives 0.120 / 0.014 m, a strong rear limb with a nearly idle partner, which
    # turned the robot towards the strong limb's side (docs/simulation.md "Steering"); the bounded radius ratio
    # (common.gait.bound_ratio) makes it 0.089 / 0.045 m. Stick right must turn clockwise, left anti-clockwise.
    t = _trial(period, friction, stiffness, GaitCommand(sigma_x=0.12 * sense, sigma_y=0.06), seconds=5 * period)
    assert t.cycle.forward_speed > 2e-3, t.summary()
    assert -sense * t.cycle.yaw_rate > math.radians(0.2), t.summary()


@pytest.mark.parametrize("phase", [0.25, 0.5])
def test_full_stick_at_45_degrees_turns_the_sticks_way_from_any_start_phase(phase: float) -> None:
    # Issue 14: stick (0.085, 0.085) turned the wrong way from start phases 0.25 and 0.5 (+28.5 and +43.4 degrees in
    # 20 s, cycle means, with the paper's radii 0.110 / 0.035 m); with the bounded ratio it turns clockwise.
    robot = RobotConfig(gait=GaitConfig(period=2.0))
    core = GaitCore(robot)
    t = run_gait(
        Simulation(robot, SimConfig(), threaded=False),
        GaitCommand(sigma_x=0.085, sigma_y=0.085),
        10.0,
        core=core,
        state=core.initial_state(phase=phase),
    )
    assert t.cycle.yaw_rate < -math.radians(0.3), t.summary()
    assert t.cycle.forward_speed > 2e-3, t.summary()


@pytest.mark.parametrize("seed", [0, 1])
def test_forward_stick_crawls_forward_over_uneven_ground(seed: int) -> None:
    # The rough world (30 mm bumps about 80 mm across): the crawl still advances and nothing tips.
    sim = Simulation(
        RobotConfig(gait=GaitConfig(period=2.0)), SimConfig(world="rough", terrain_seed=seed), threaded=False
    )
    t = run_gait(sim, GaitCommand(sigma_y=0.12), 20.0)
    assert t.forward > 0.1 and abs(t.lateral) < t.forward, t.summary()
    assert t.tipping_events == 0 and t.final_upright > 0.9, t.summary()


def test_cog_shift_moves_the_centre_of_mass_forward_during_a_fast_crawl() -> None:
    # The mechanism of Sec. IV-D, measured on the physics: Limb1 bends forward and the CoM follows.
    def mean_com_x(policy: str) -> float:
        robot = RobotConfig(gait=GaitConfig(period=1.5))
        sim = Simulation(robot, threaded=False)
        core = GaitCore(robot)
        state = core.initial_state()
        command = GaitCommand(sigma_y=0.12, cog_shift=policy)
        xs = []
        for tick in range(250):
            state, out = core.step(state, command, 0.02)
            sim.set_pressures(out.pressures)
            sim.step(20)
            if tick >= 100:
                pose = sim.pose()
                xs.append(float((pose.rotation.T @ (sim.centre_of_mass() - pose.position))[0]))
        return float(np.mean(xs))

    assert mean_com_x("on") - mean_com_x("off") > 3e-3


@pytest.mark.xfail(
    strict=True,
    reason=(
        "not reproduced: with and without the CoG shift a fast crawl (1.5 s period) has the same 23 deg peak tilt, "
        "no tipping events, and a 1-2 mm smaller static margin with the shift; nothing tips, flat, on slopes or over "
        "rough "
        "ground (bench/sim_cog_rough.py: 0 tips in 72 runs); the side edges of the support triangle set the margin "
        "and the shift moves the CoM towards its apex; see docs/simulation.md"
    ),
)
def test_fast_crawl_is_more_stable_with_the_cog_shift() -> None:
    off = _trial(1.5, 1.0, 1.0, GaitCommand(sigma_y=0.12, cog_shift="off"), seconds=10.0)
    on = _trial(1.5, 1.0, 1.0, GaitCommand(sigma_y=0.12, cog_shift="on"), seconds=10.0)
    assert on.tipping_events < off.tipping_events or on.max_tilt < off.max_tilt - math.radians(2.0)
