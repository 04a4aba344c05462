"""The locomotion spread study of the simulated robot (issue 5): every gait across periods, friction, stiffness.

For each gait period (1.5, 2, 3 s), friction scale (0.75, 1, 1.25: floor and taped tips together) and limb
stiffness scale (0.75, 1, 1.25), it runs each stick command for 20 simulated seconds through the gait core
and the MuJoCo model, and prints the displacement along the starting heading, the lateral drift, the
heading change, the forward speed and the largest body tilt. Then the CoG-shift comparison of a fast crawl
and the forward speed against the stick.

    MUJOCO_GL=egl .venv/bin/python bench/sim_locomotion.py            # the full spread (27 x 8 runs)
    MUJOCO_GL=egl .venv/bin/python bench/sim_locomotion.py --quick    # nominal point only
    MUJOCO_GL=egl .venv/bin/python bench/sim_locomotion.py --quick --timestep 0.00025   # convergence in the step

Results go into docs/benchmarks.md ("Simulated robot").
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import GaitConfig, RobotConfig
from common.gait import GaitCommand
from robot_edge.sim.config import SimConfig
from robot_edge.sim.locomotion import Trial, run_gait
from robot_edge.sim.simulation import Simulation

COMMANDS = {
    "forward": GaitCommand(sigma_y=0.12),
    "backward": GaitCommand(sigma_y=-0.12),
    "fwd+right": GaitCommand(sigma_x=0.06, sigma_y=0.10),
    "fwd+left": GaitCommand(sigma_x=-0.06, sigma_y=0.10),
    "turn right": GaitCommand(sigma_x=0.12),
    "turn left": GaitCommand(sigma_x=-0.12),
    # Stick hard to one side, barely forward: eq. (10) gives rho3 = 0.071 m, rho4 = 0.0008 m (Limb3 alone) and
    # the mirror image (Limb4 alone): one rear thruster should push forward and turn the robot away from its side.
    # Since issue 14 the gait core's bounded radius ratio makes these 0.048 / 0.024 m (no longer a lone limb).
    "Limb3 alone": GaitCommand(sigma_x=0.08, sigma_y=0.011),
    "Limb4 alone": GaitCommand(sigma_x=-0.08, sigma_y=0.011),
}


BASE = SimConfig()
"""The simulation configuration every trial starts from (``--timestep`` and ``--links`` change it)."""


def trial(period: float, friction: float, stiffness: float, command: GaitCommand, seconds: float) -> Trial:
    robot = RobotConfig(gait=GaitConfig(period=period))
    base = BASE
    sim_cfg = base.replace(
        ground_friction=base.ground_friction * friction,
        tip_friction=base.tip_friction * friction,
        limb_stiffness=stiffness,
    )
    return run_gait(Simulation(robot, sim_cfg, threaded=False), command, seconds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="nominal configuration only")
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run (default 20)")
    parser.add_argument("--timestep", type=float, default=None, help="s; MuJoCo step (default: SimConfig's)")
    parser.add_argument("--links", type=int, default=None, help="capsule links per limb (default: SimConfig's)")
    parser.add_argument(
        "--limb-model",
        choices=("servo", "compliant"),
        default=None,
        help="how the limbs are driven (default: SimConfig's)",
    )
    args = parser.parse_args(argv)
    global BASE
    if args.limb_model is not None:
        BASE = BASE.replace(limb_model=args.limb_model)
    if args.timestep is not None:
        BASE = BASE.replace(timestep=args.timestep)
    if args.links is not None:
        BASE = BASE.replace(links_per_limb=args.links)
    grid = (
        [(2.0, 1.0, 1.0)]
        if args.quick
        else list(itertools.product((1.5, 2.0, 3.0), (0.75, 1.0, 1.25), (0.75, 1.0, 1.25)))
    )
    print(
        f"# {len(grid)} configurations x {len(COMMANDS)} commands, {args.seconds:g} s each, "
        f"time step {BASE.timestep * 1000:g} ms, {BASE.links_per_limb} links per limb, {BASE.limb_model} limbs"
    )
    print(
        "| period s | friction x | stiffness x | command | forward mm | lateral mm | heading deg | v mm/s "
        "| max tilt deg |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    results: dict[str, list[Trial]] = {name: [] for name in COMMANDS}
    wall = time.perf_counter()
    for period, friction, stiffness in grid:
        for name, command in COMMANDS.items():
            t = trial(period, friction, stiffness, command, args.seconds)
            results[name].append(t)
            print(
                f"| {period:g} | {friction:g} | {stiffness:g} | {name} | {t.forward * 1000:+.0f} | "
                f"{t.lateral * 1000:+.0f} | {math.degrees(t.heading_change):+.0f} | {t.forward_speed * 1000:+.1f} | "
                f"{math.degrees(t.max_tilt):.0f} |",
                flush=True,
            )
    print("\n## spread over the grid (min / median / max)")
    print("| command | forward speed mm/s | heading change deg | lateral mm | planar speed mm/s |")
    print("|---|---|---|---|---|")
    for name, trials in results.items():

        def stats(values: list[float]) -> str:
            return f"{min(values):+.1f} / {statistics.median(values):+.1f} / {max(values):+.1f}"

        print(
            f"| {name} | {stats([t.forward_speed * 1000 for t in trials])} | "
            f"{stats([math.degrees(t.heading_change) for t in trials])} | "
            f"{stats([t.lateral * 1000 for t in trials])} | {stats([t.speed * 1000 for t in trials])} |"
        )
    print("\n## CoG shift (Sec. IV-D) on a fast crawl: forward stick, period 1.5 s, 20 s")
    print(
        "| CoG shift | forward mm | max tilt deg | mean tilt deg | tipping events | min margin mm | mean margin mm | "
        "nearest edge at min, deg | rear edge nearest |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for policy in ("off", "on"):
        for friction in (0.75, 1.0, 1.25):
            t = trial(1.5, friction, 1.0, GaitCommand(sigma_y=0.12, cog_shift=policy), args.seconds)
            print(
                f"| {policy} (friction x{friction:g}) | {t.forward * 1000:+.0f} | {math.degrees(t.max_tilt):.1f} | "
                f"{math.degrees(t.mean_tilt):.1f} | {t.tipping_events} | {t.min_margin * 1000:.1f} | "
                f"{t.mean_margin * 1000:.1f} | {math.degrees(t.min_margin_edge):+.0f} | {t.rear_edge_fraction:.0%} |",
                flush=True,
            )
    print("\n## forward speed against stick (period 2 s, nominal friction and stiffness, 20 s)")
    print("| sigma_y | forward mm | lateral mm | heading deg | v mm/s |")
    print("|---|---|---|---|---|")
    for sigma in (0.04, 0.068, 0.09, 0.105, 0.12):
        t = trial(2.0, 1.0, 1.0, GaitCommand(sigma_y=sigma), args.seconds)
        print(
            f"| {sigma:g} | {t.forward * 1000:+.0f} | {t.lateral * 1000:+.0f} | "
            f"{math.degrees(t.heading_change):+.0f} | {t.forward_speed * 1000:+.1f} |",
            flush=True,
        )
    print(f"\nwall time {time.perf_counter() - wall:.0f} s")
    print("reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_locomotion.py" + (" --quick" if args.quick else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
