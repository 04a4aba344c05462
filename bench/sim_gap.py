"""The obstacle course's narrow gap (Fig. 10): does the simulated robot squeeze through it?

The gap between the two walls of the ``obstacle_course`` world (robot_edge/sim/worlds.py) is 0.30 m wide, narrower
than the robot's 0.43 m footprint; the walls span x = 0.75-1.05 m. The robot starts at x = 0.45 m, centred on
the gap, and crawls into it for 60 simulated seconds, backward (facing away, as the paper's robot backs into it)
and forward; the script prints the hub's x every 10 s.

    MUJOCO_GL=egl .venv/bin/python bench/sim_gap.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import RobotConfig
from common.gait import GaitCommand
from robot_edge.sim.config import SimConfig
from robot_edge.sim.locomotion import run_gait
from robot_edge.sim.simulation import Simulation


def main() -> int:
    print("# the 0.30 m gap of the obstacle course (walls at x = 0.75-1.05 m), 60 s of full stick")
    print()
    print("| crawl | hub x (m) every 10 s | through |")
    print("| --- | --- | --- |")
    for name, command, yaw in (("backward", GaitCommand(sigma_y=-0.12), math.pi),
                               ("forward", GaitCommand(sigma_y=0.12), 0.0)):
        sim = Simulation(RobotConfig(), SimConfig(world="obstacle_course"), threaded=False)
        sim.place(0.45, 0.0, yaw)  # facing -X for the backward crawl, so both go +X into the gap
        xs = []
        for k in range(6):
            run_gait(sim, command, 10.0, settle=0.5 if k == 0 else 0.0)
            xs.append(float(sim.pose().position[0]))
        print(f"| {name} | {' '.join(f'{x:.2f}' for x in xs)} | {'yes' if xs[-1] > 1.05 else 'no'} |", flush=True)
    print()
    print("reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_gap.py")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
