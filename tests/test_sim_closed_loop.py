"""The edge's closed-loop controllers (robot_edge/steering.py) on the simulated robot, fed by its hub IMU: each test
runs the same short crawl open loop and closed loop, and checks that the controller turns the result the way it is
meant to where the open loop does not (bench/sim_closed_loop.py measures the issue's goals over the spread)."""

from __future__ import annotations

import math

import pytest

from common.config import GaitConfig, ModuleConfig, RobotConfig
from common.gait import GaitCommand
from robot_edge.sim.locomotion import Trial, run_gait
from robot_edge.sim.simulation import Simulation
from robot_edge.steering import Steering, SteeringConfig

pytestmark = [pytest.mark.sim, pytest.mark.slow]


def _run(
    robot: RobotConfig, command: GaitCommand, seconds: float, warmup: float, steering: SteeringConfig | None
) -> Trial:
    j = robot.joystick
    controllers = None if steering is None else Steering(steering, j.dead_zone, j.sigma_max, robot.gait.period)
    return run_gait(Simulation(robot, threaded=False), command, seconds, warmup=warmup, steering=controllers)


def test_yaw_rate_tracking_turns_the_robot_at_the_commanded_rate_the_stick_s_way() -> None:
    # full stick right while crawling forward asks for 0.75 deg/s clockwise; the open-loop map turns it about
    # twice as fast there (docs/simulation.md "Steering"), so only the controller can give the rate asked for
    robot = RobotConfig()
    cfg = SteeringConfig(yaw_rate=True, yaw_rate_max=math.radians(0.75))
    command = GaitCommand(sigma_x=0.12, sigma_y=0.12)
    closed = _run(robot, command, 20.0, 6.0, cfg).cycle.yaw_rate
    open_loop = _run(robot, command, 20.0, 6.0, None).cycle.yaw_rate
    wanted = -cfg.yaw_rate_max
    assert closed == pytest.approx(wanted, rel=0.35), math.degrees(closed)
    assert open_loop != pytest.approx(wanted, rel=0.35), math.degrees(open_loop)


def test_roll_stabilisation_halves_the_crawl_s_roll() -> None:
    robot = RobotConfig()
    command = GaitCommand(sigma_y=0.12)
    closed = _run(robot, command, 12.0, 4.0, SteeringConfig(roll=True))
    open_loop = _run(robot, command, 12.0, 4.0, None)
    assert math.degrees(closed.max_roll_after_warmup) <= 12.0
    assert math.degrees(open_loop.max_roll_after_warmup) > 20.0
    assert closed.cycle.forward_speed > 0.85 * open_loop.cycle.forward_speed


def test_roll_stabilisation_keeps_a_robot_from_tipping_that_tips_open_loop() -> None:
    # the unclipped module radius (5.5 mm: the whole stick range bends the limbs fully) at a 3 s period rolls past
    # the 30 degree tipping threshold again and again (docs/simulation.md "Closed loop")
    robot = RobotConfig(module=ModuleConfig(radius=0.0055), gait=GaitConfig(period=3.0))
    command = GaitCommand(sigma_y=0.12)
    assert _run(robot, command, 12.0, 3.0, None).tipping_events > 0
    assert _run(robot, command, 12.0, 3.0, SteeringConfig(roll=True)).tipping_events == 0
