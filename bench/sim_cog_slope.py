"""The CoG shift of Sec. IV-D on inclined ground: a fast forward crawl with and without it, uphill and across.

Sec. IV-D says uneven ground and fast crawling may shift the CoG beyond the support region and tip the robot,
and that bending Limb1 forward prevents it. On flat carpet nothing tips (docs/simulation.md), so this script
tilts gravity instead of the floor (exactly equivalent for a plane: the robot crawls up a slope of the given
angle, or across one) and runs the forward stick for 20 simulated seconds at the given period with the shift
off and on. It prints the distance crawled along the robot's heading, the tipping events and the largest
tilt from the floor's normal (the tipping criterion of robot_edge/sim/locomotion.py).

    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py                       # uphill and across, 0-25 deg
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py --angles 0,10,20 --period 1.0
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import GaitConfig, RobotConfig
from common.gait import GaitCommand
from robot_edge.sim.locomotion import run_gait
from robot_edge.sim.simulation import Simulation


def trial(angle_deg: float, across: bool, period: float, policy: str, seconds: float) -> str:
    robot = RobotConfig(gait=GaitConfig(period=period))
    sim = Simulation(robot, threaded=False)
    a = math.radians(angle_deg)
    g = 9.81
    # The robot heads +X: uphill means gravity pulls towards -X; across, towards -Y (its right side down).
    sim.model.opt.gravity[:] = (0.0, -g * math.sin(a), -g * math.cos(a)) if across else (
        -g * math.sin(a), 0.0, -g * math.cos(a))
    t = run_gait(sim, GaitCommand(sigma_y=0.12, cog_shift=policy), seconds)
    return (f"{t.forward * 1000:+7.0f} mm, {t.lateral * 1000:+6.0f} mm lateral, {t.tipping_events} tips, "
            f"tilt max {math.degrees(t.max_tilt):4.1f} deg")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--angles", default="0,10,15,20,25", help="slope angles, degrees")
    parser.add_argument("--period", type=float, default=1.5, help="gait period, s (1.5: the fast crawl)")
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    angles = [float(a) for a in args.angles.split(",")]
    started = time.monotonic()
    print(f"# CoG shift on a slope: forward stick, period {args.period:g} s, {args.seconds:g} s per run")
    print()
    print("| slope | direction | shift off | shift on |")
    print("| ---: | --- | --- | --- |")
    for across in (False, True):
        for angle in angles:
            if across and angle == 0.0:
                continue
            off = trial(angle, across, args.period, "off", args.seconds)
            on = trial(angle, across, args.period, "on", args.seconds)
            print(f"| {angle:g} deg | {'across (right side down)' if across else 'uphill'} | {off} | {on} |",
                  flush=True)
    print()
    print(f"{time.monotonic() - started:.0f} s; reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py "
          f"--angles {args.angles} --period {args.period:g} --seconds {args.seconds:g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
