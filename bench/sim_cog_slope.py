"""The CoG shift of Sec. IV-D on inclined ground: a fast forward crawl with and without it, uphill and across.

Sec. IV-D says uneven ground and fast crawling may shift the CoG beyond the support region and tip the robot,
and that bending Limb1 forward prevents it. On flat carpet nothing tips (docs/simulation.md), so this script
tilts gravity instead of the floor (exactly equivalent for a plane: the robot crawls up a slope of the given
angle, or across one) and runs the forward stick for 20 simulated seconds at the given period with the shift
off and on. It prints the distance crawled along the robot's heading, the tipping events and the largest
tilt from the floor's normal (the tipping criterion of robot_edge/sim/locomotion.py), and the smallest static
stability margin along gravity (CoM over the pads touching the floor, both projected on the plane normal to
gravity, while three pads touch).

    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py                       # uphill and across, 0-25 deg
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py --angles 0,10,20 --period 1.0
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py --angles 0,15 --rho 0.15   # the paper's rho > 0.12
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from common.config import GaitConfig, JoystickConfig, RobotConfig
from common.gait import GaitCommand, GaitCore
from common.kinematics.mass import stability_margin, support_polygon
from robot_edge.sim.locomotion import run_gait
from robot_edge.sim.simulation import Simulation


def trial(angle_deg: float, across: bool, period: float, policy: str, seconds: float, rho: float) -> str:
    # rho > 0.12 m (the paper's case in Sec. IV-D) lies beyond the stick's range: widen both for it
    robot = RobotConfig(
        gait=GaitConfig(period=period, rho_max=max(rho, 0.12)), joystick=JoystickConfig(sigma_max=max(rho, 0.12))
    )
    sim = Simulation(robot, threaded=False)
    a = math.radians(angle_deg)
    # The robot heads +X: uphill means gravity pulls towards -X; across, towards -Y (its right side down).
    down = np.array((0.0, -math.sin(a), -math.cos(a)) if across else (-math.sin(a), 0.0, -math.cos(a)))
    sim.model.opt.gravity[:] = 9.81 * down
    t = run_gait(sim, GaitCommand(sigma_y=rho, cog_shift=policy), seconds)
    # The static margin that matters on a slope is along gravity: CoM and pads projected on the plane normal
    # to it. run_gait's own margin projects vertically in the world, so it is computed again here, on a second
    # run sampled the same way (every 0.1 s while three pads touch).
    sim = Simulation(robot, threaded=False)
    sim.model.opt.gravity[:] = 9.81 * down
    e1 = np.cross(down, (0.0, 1.0, 0.0) if not across else (1.0, 0.0, 0.0))
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(down, e1)
    core = GaitCore(robot)
    state = core.initial_state()
    command = GaitCommand(sigma_y=rho, cog_shift=policy)
    sim.set_pressures(sim.rest_pressures)
    sim.run_for(0.5)
    margins = []
    for tick in range(round(seconds * 50)):
        state, out = core.step(state, command, 0.02)
        sim.set_pressures(out.pressures)
        sim.step(round(0.02 / sim.config.timestep))
        contacts = sim.tip_contacts()
        if tick % 5 == 0 and int(contacts.sum()) >= 3:
            tips, com = sim.tip_positions()[contacts], sim.centre_of_mass()
            polygon = support_polygon(np.stack([tips @ e1, tips @ e2], axis=1))
            margins.append(float(stability_margin(np.array([com @ e1, com @ e2]), polygon)))
    margin = f"{min(margins) * 1000:.1f}" if margins else "-"
    return (
        f"{t.forward * 1000:+6.0f} mm, {t.lateral * 1000:+6.0f} mm lateral, {t.tipping_events} tips, "
        f"tilt max {math.degrees(t.max_tilt):4.1f} deg, margin min {margin} mm"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--angles", default="0,10,15,20,25", help="slope angles, degrees")
    parser.add_argument("--period", type=float, default=1.5, help="gait period, s (1.5: the fast crawl)")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument(
        "--rho",
        type=float,
        default=0.12,
        help="m; gait radius of the forward stick (0.12 = full stick; up to 0.17, the limb's reach)",
    )
    args = parser.parse_args()
    angles = [float(a) for a in args.angles.split(",")]
    started = time.monotonic()
    print(
        f"# CoG shift on a slope: forward stick (rho {args.rho:g} m), period {args.period:g} s, "
        f"{args.seconds:g} s per run"
    )
    print()
    print("| slope | direction | shift off | shift on |")
    print("| ---: | --- | --- | --- |")
    for across in (False, True):
        for angle in angles:
            if across and angle == 0.0:
                continue
            off = trial(angle, across, args.period, "off", args.seconds, args.rho)
            on = trial(angle, across, args.period, "on", args.seconds, args.rho)
            print(
                f"| {angle:g} deg | {'across (right side down)' if across else 'uphill'} | {off} | {on} |", flush=True
            )
    print()
    print(
        f"{time.monotonic() - started:.0f} s; reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_cog_slope.py "
        f"--angles {args.angles} --period {args.period:g} --seconds {args.seconds:g} --rho {args.rho:g}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
