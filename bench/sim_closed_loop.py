"""The edge's closed-loop controllers (robot_edge/steering.py, issue 14) in the simulation, against the issue's goals.

Each run drives the simulated robot from rest through the gait core with the controllers of ``[steering]`` fed by
the simulated hub IMU once per control tick (robot_edge/sim/locomotion.py ``run_gait(..., steering=...)``), and
measures from the true body pose: cycle means (whole gait cycles after the warm-up, Trial.cycle) for speeds, yaw
rate and heading drift; the peak roll (largest lean of Limb1's axis across the heading) and the tipping events
(tilt above 30 degrees) over the whole run. The usual spread is the one of tests/test_sim_locomotion.py and
bench/stick_response.py: the nominal point (period 2 s, friction and stiffness x1) and the two corners (1.5 s,
friction x0.75, stiffness x1.25; 3 s, x1.25, x0.75).

Modes (``--mode``, repeatable; all by default):

- ``drift``: the straight crawl (full forward stick) open loop and with heading hold (``yaw_rate``): heading drift in
  deg/min (goal: below 2 with the controller);
- ``yaw``: the turning crawl (full forward stick, stick x at a quarter, half, three quarters and all of its range
  right, and all of it left) with yaw-rate tracking: measured yaw rate against the command (goal: within 20 %);
- ``roll``: the straight crawl open loop and with roll stabilisation: peak roll (goal: halved, 24 -> <= 12 deg) and
  the forward speed lost (goal: at most 15 %);
- ``tip``: a case that tips open loop (``--tip-*`` options), open loop and with roll stabilisation (goal: no tipping
  event with it).

    nice -n 10 MUJOCO_GL=egl .venv/bin/python bench/sim_closed_loop.py                  # every mode, the spread
    nice -n 10 MUJOCO_GL=egl .venv/bin/python bench/sim_closed_loop.py --mode yaw --spread nominal
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from common.config import GaitConfig, RobotConfig
from common.gait import GaitCommand
from robot_edge.imu.base import ImuSample
from robot_edge.sim.config import SimConfig
from robot_edge.sim.locomotion import Trial, run_gait
from robot_edge.sim.simulation import Simulation
from robot_edge.steering import Steering, SteeringConfig

SPREAD = {
    "nominal": ((2.0, 1.0, 1.0),),
    "corners": ((2.0, 1.0, 1.0), (1.5, 0.75, 1.25), (3.0, 1.25, 0.75)),
    "slow-corner": ((3.0, 1.25, 0.75),),
}
"""(period s, friction x, stiffness x) of the runs."""
FULL = 0.12
"""Full stick (joystick.sigma_max)."""


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} CPUs"


def _setup(
    point: tuple[float, float, float],
    sim_changes: dict[str, object],
    gravity: np.ndarray | None,
    module_radius: float | None = None,
) -> tuple[RobotConfig, Simulation]:
    period, friction, stiffness = point
    robot = RobotConfig(gait=GaitConfig(period=period))
    if module_radius is not None:
        robot = robot.replace(module=robot.module.replace(radius=module_radius))
    base = SimConfig()
    sim_cfg = base.replace(
        ground_friction=base.ground_friction * friction,
        tip_friction=base.tip_friction * friction,
        limb_stiffness=stiffness,
        **sim_changes,
    )
    sim = Simulation(robot, sim_cfg, threaded=False)
    if gravity is not None:
        sim.model.opt.gravity[:] = 9.81 * gravity
    return robot, sim


class _GravityImu:
    """The controllers as a real IMU would feed them when gravity is tilted (a slope): the simulation's orientation
    is against the floor's normal, a fusion filter's against gravity, so the sample is rotated onto gravity."""

    def __init__(self, steering: Steering, gravity: np.ndarray) -> None:
        self.steering = steering
        down = gravity / np.linalg.norm(gravity)
        # the rotation taking the world's -z onto the gravity direction, as a quaternion (w, x, y, z), inverted:
        # orientations measured against gravity are this rotation's inverse times the world's
        axis = np.cross(down, (0.0, 0.0, -1.0))
        s, c = float(np.linalg.norm(axis)), float(np.dot(down, (0.0, 0.0, -1.0)))
        angle = math.atan2(s, c)
        axis = axis / s if s > 0 else np.array([1.0, 0.0, 0.0])
        self.q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])

    def command(self, command: GaitCommand, sample: ImuSample, age: float, dt: float, orientation: int) -> GaitCommand:
        w1, x1, y1, z1 = self.q
        w2, x2, y2, z2 = sample.quaternion
        q = np.array(
            [
                w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            ]
        )
        tilted = ImuSample(sample.time, q, sample.gyro, sample.accel)
        return self.steering.command(command, tilted, age, dt, orientation)


def run(
    point: tuple[float, float, float],
    command: GaitCommand,
    seconds: float,
    warmup: float,
    steering: SteeringConfig | None,
    *,
    sim_changes: dict[str, object] | None = None,
    gravity: np.ndarray | None = None,
    module_radius: float | None = None,
) -> Trial:
    robot, sim = _setup(point, sim_changes or {}, gravity, module_radius)
    controllers: object = None
    if steering is not None:
        j = robot.joystick
        controllers = Steering(steering, j.dead_zone, j.sigma_max, robot.gait.period)
        if gravity is not None:
            controllers = _GravityImu(controllers, gravity)  # type: ignore[arg-type]
    return run_gait(sim, command, seconds, warmup=warmup, steering=controllers)  # type: ignore[arg-type]


def _name(point: tuple[float, float, float]) -> str:
    return f"{point[0]:g} s, friction x{point[1]:g}, stiffness x{point[2]:g}"


def drift(points: tuple[tuple[float, float, float], ...], seconds: float, warmup: float) -> None:
    print(f"\n## drift: straight crawl (stick (0, {FULL})), {seconds:g} s, cycle means after {warmup:g} s")
    print("| point | loop | drift deg/min | heading change deg | forward mm/s | peak roll deg |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for point in points:
        for label, cfg in (
            ("open", None),
            ("heading hold", SteeringConfig(yaw_rate=True)),
            ("heading hold + roll", SteeringConfig(yaw_rate=True, roll=True)),
        ):
            t = run(point, GaitCommand(sigma_y=FULL), seconds, warmup, cfg)
            c = t.cycle
            print(
                f"| {_name(point)} | {label} | {math.degrees(c.yaw_rate) * 60:+.2f} | "
                f"{math.degrees(c.heading_change):+.1f} | {c.forward_speed * 1000:.1f} | "
                f"{math.degrees(t.max_roll_after_warmup):.1f} |",
                flush=True,
            )


def yaw(points: tuple[tuple[float, float, float], ...], seconds: float, warmup: float, forward: float) -> None:
    cfg = SteeringConfig(yaw_rate=True)
    dz = RobotConfig().joystick.dead_zone
    print(
        f"\n## yaw: turning crawl (stick y {forward:g}), yaw-rate tracking, yaw_rate_max "
        f"{math.degrees(cfg.yaw_rate_max):.2f} deg/s, {seconds:g} s, cycle means after {warmup:g} s"
    )
    print("| point | stick x | command deg/s | measured deg/s | error | forward mm/s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for point in points:
        for level in (0.25, 0.5, 0.75, 1.0, -1.0):
            sx = math.copysign(dz + abs(level) * (FULL - dz), level)
            wanted = -math.copysign(abs(level) * cfg.yaw_rate_max, sx) * (1.0 if forward > 0 else -1.0)
            t = run(point, GaitCommand(sigma_x=sx, sigma_y=forward), seconds, warmup, cfg)
            c = t.cycle
            print(
                f"| {_name(point)} | {sx:+.3f} | {math.degrees(wanted):+.2f} | {math.degrees(c.yaw_rate):+.2f} | "
                f"{(c.yaw_rate - wanted) / abs(wanted):+.0%} | {c.forward_speed * 1000:.1f} |",
                flush=True,
            )


def _roll_cfg(cfg: SteeringConfig) -> str:
    return (
        f"roll_limit {math.degrees(cfg.roll_limit):g} deg, roll_gain {cfg.roll_gain:g} m/rad, roll_rate_gain "
        f"{cfg.roll_rate_gain:g} m s/rad, roll_reach {cfg.roll_reach:g} m"
    )


def roll(points: tuple[tuple[float, float, float], ...], seconds: float, warmup: float, cfg: SteeringConfig) -> None:
    print(
        f"\n## roll: straight crawl (stick (0, {FULL})), roll stabilisation ({_roll_cfg(cfg)}), {seconds:g} s, "
        f"cycle means and peak roll after {warmup:g} s (peak over the whole run in brackets)"
    )
    print(
        "| point | loop | peak roll deg | peak pitch deg | forward mm/s | speed change | drift deg/min "
        "| tipping events |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for point in points:
        base = None
        for label, c in (("open", None), ("roll", cfg)):
            t = run(point, GaitCommand(sigma_y=FULL), seconds, warmup, c)
            v = t.cycle.forward_speed
            base = v if base is None else base
            print(
                f"| {_name(point)} | {label} | {math.degrees(t.max_roll_after_warmup):.1f} "
                f"({math.degrees(t.max_roll):.1f}) | {math.degrees(t.max_pitch):.1f} | {v * 1000:.1f} | "
                f"{(v - base) / base:+.0%} | {math.degrees(t.cycle.yaw_rate) * 60:+.2f} | {t.tipping_events} |",
                flush=True,
            )


def tip(args: argparse.Namespace, cfg: SteeringConfig) -> None:
    a = math.radians(args.tip_slope)
    gravity = np.array((0.0, -math.sin(a), -math.cos(a))) if a else None  # across the slope: right side down
    changes: dict[str, object] = {"payload_mass": args.tip_payload} if args.tip_payload else {}
    point = (args.tip_period, 1.0, 1.0)
    print(
        f"\n## tip: straight crawl (stick (0, {FULL})), period {args.tip_period:g} s, cross slope "
        f"{args.tip_slope:g} deg (right side down), payload {args.tip_payload:g} kg on Limb1, module radius "
        f"{args.tip_module_radius * 1000:g} mm, {args.seconds:g} s; roll stabilisation: {_roll_cfg(cfg)}"
    )
    print("| loop | tipping events | peak tilt deg | peak roll deg | forward mm/s | upright at the end |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for label, c in (("open", None), ("roll", cfg)):
        t = run(
            point,
            GaitCommand(sigma_y=FULL),
            args.seconds,
            args.tip_period,
            c,
            sim_changes=changes,
            gravity=gravity,
            module_radius=args.tip_module_radius,
        )
        print(
            f"| {label} | {t.tipping_events} | {math.degrees(t.max_tilt):.1f} | {math.degrees(t.max_roll):.1f} | "
            f"{t.cycle.forward_speed * 1000:.1f} | {t.final_upright:+.2f} |",
            flush=True,
        )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mode", action="append", choices=["drift", "yaw", "roll", "tip"])
    parser.add_argument("--spread", choices=sorted(SPREAD), default="corners")
    parser.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per run")
    parser.add_argument("--warmup", type=float, default=10.0, help="s skipped before the cycle means")
    parser.add_argument("--forward", type=float, default=FULL, help="stick y of the turning crawl")
    parser.add_argument("--roll-gain", type=float, default=SteeringConfig().roll_gain)
    parser.add_argument("--roll-rate-gain", type=float, default=SteeringConfig().roll_rate_gain)
    parser.add_argument("--roll-reach", type=float, default=SteeringConfig().roll_reach)
    parser.add_argument("--tip-period", type=float, default=1.5)
    parser.add_argument("--tip-slope", type=float, default=0.0, help="deg, across (right side down)")
    parser.add_argument("--tip-payload", type=float, default=0.0, help="kg on Limb1's tip")
    parser.add_argument(
        "--tip-module-radius",
        type=float,
        default=RobotConfig().module.radius,
        help="m; the PMAs' distance from the limb's centre line (0.0055: nothing clips)",
    )
    parser.add_argument("--roll-limit", type=float, default=math.degrees(SteeringConfig().roll_limit), help="deg")
    args = parser.parse_args()
    modes = args.mode or ["drift", "yaw", "roll", "tip"]
    points = SPREAD[args.spread]
    roll_cfg = SteeringConfig(
        roll=True,
        roll_gain=args.roll_gain,
        roll_rate_gain=args.roll_rate_gain,
        roll_reach=args.roll_reach,
        roll_limit=math.radians(args.roll_limit),
    )
    started = time.monotonic()
    print(f"# closed loop in the simulation; {_load()} at the start")
    if "drift" in modes:
        drift(points, args.seconds, args.warmup)
    if "yaw" in modes:
        yaw(points, args.seconds, args.warmup, args.forward)
    if "roll" in modes:
        roll(points, args.seconds, args.warmup, roll_cfg)
    if "tip" in modes:
        tip(args, roll_cfg)
    argv = " ".join(sys.argv[1:])
    print(
        f"\n{time.monotonic() - started:.0f} s wall; {_load()} at the end; reproduce: "
        f"nice -n 10 MUJOCO_GL=egl .venv/bin/python bench/sim_closed_loop.py {argv}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
