"""The CoG shift of Sec. IV-D on uneven ground: a fast crawl with and without it, over many random terrains.

Sec. IV-D: "uneven ground conditions may cause the robot to become unstable", and bending Limb1 forward
(the CoG shift) increases its static stability. This script crawls the ``rough`` world (robot_edge/sim/worlds.py:
smooth random bumps about 80 mm across) for ``--seconds`` of simulated time per run, each terrain seed with the
shift off and on (the same terrain, start and stick, so every pair differs only in the shift), for every bump
height and camera payload asked for. Per run it measures what robot_edge/sim/locomotion.py measures: tipping
events (Limb1's axis more than 30 degrees from the vertical), the largest tilt and how much of it is a lean
forward or backward (pitch; the rest is roll, to the sides), and the smallest static margin
(CoM over the taped tips touching the ground, while three touch) and how often the support edge nearest to the
CoM is the rear one (only then can moving the CoM forward raise the margin); per condition it prints their totals
and medians, and how many pairs the shift made better, worse or left alone.

    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py                          # 8 terrains, 30 and 60 mm
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py --seeds 4 --heights 0.06 --payloads 0,0.1 --jobs 2
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py --stick 0.06,0.10         # turning right while moving
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py --stick=-0.06,0.10        # left (= for a leading minus)
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py --world carpet --seeds 1 --stick 0,-0.12   # flat, backward
    MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py --world carpet --seeds 1 --radius 0.0055   # no clipping

``--world carpet`` runs the flat floor instead (the seed then names nothing: use ``--seeds 1``); ``--radius`` sets
the module radius r of eq. (1) (default 12.5 mm; at 5.5 mm the whole stick range fits the pressure map, so the
gait's arcs are realised without clipping, docs/simulation.md).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import GaitConfig, ModuleConfig, RobotConfig
from common.gait import GaitCommand
from robot_edge.sim.config import SimConfig
from robot_edge.sim.locomotion import run_gait
from robot_edge.sim.simulation import Simulation

Run = tuple[int, float, float, float, float]
"""(tipping events, largest tilt in degrees, smallest static margin in mm, share of samples in which the support
edge nearest to the CoM is the rear one, largest forward or backward lean in degrees)."""


def run(
    world: str,
    radius: float,
    height: float,
    payload: float,
    seed: int,
    policy: str,
    period: float,
    stick: tuple[float, float],
    seconds: float,
) -> Run:
    sim = Simulation(
        RobotConfig(module=ModuleConfig(radius=radius), gait=GaitConfig(period=period)),
        SimConfig(world=world, terrain_height=height, terrain_seed=seed, payload_mass=payload),
        threaded=False,
    )
    t = run_gait(sim, GaitCommand(sigma_x=stick[0], sigma_y=stick[1], cog_shift=policy), seconds)
    return (
        t.tipping_events,
        math.degrees(t.max_tilt),
        t.min_margin * 1000.0,
        t.rear_edge_fraction,
        math.degrees(t.max_pitch),
    )


def _pairs(off: list[Run], on: list[Run], index: int, better_if_lower: bool, tie: float) -> str:
    better = worse = 0
    for a, b in zip(off, on, strict=True):
        d = b[index] - a[index]
        if abs(d) <= tie:
            continue
        if (d < 0) == better_if_lower:
            better += 1
        else:
            worse += 1
    return f"{better}/{worse}/{len(off) - better - worse}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", choices=("rough", "carpet"), default="rough")
    parser.add_argument("--radius", type=float, default=ModuleConfig().radius, help="module radius r, m")
    parser.add_argument("--seeds", type=int, default=8, help="random terrains per condition")
    parser.add_argument("--heights", default="0.03,0.06", help="bump heights peak to peak, m")
    parser.add_argument("--payloads", default="0", help="camera masses on Limb1's tip, kg")
    parser.add_argument("--period", type=float, default=1.5, help="gait period, s (1.5: the fast crawl)")
    parser.add_argument("--stick", default="0,0.12", help="sigma_x,sigma_y of the stick (default full forward)")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    args = parser.parse_args()
    heights = [float(h) for h in args.heights.split(",")]
    if args.world != "rough":
        heights = heights[:1]  # a flat world has no bumps to vary
    payloads = [float(p) for p in args.payloads.split(",")]
    sx, sy = (float(v) for v in args.stick.split(","))
    started = time.monotonic()
    print(
        f"# CoG shift, {args.world} world, r = {args.radius * 1000:g} mm: stick ({sx:g}, {sy:g}), period "
        f"{args.period:g} s, {args.seconds:g} s per run, {args.seeds} terrains per row, shift off | on"
    )
    print()
    print(
        "| bumps | payload | tipping events | tilt max, median (deg) | of it pitch (deg) | margin min, median (mm) | "
        "rear edge nearest | pairs better/worse/same: tips, tilt (>0.5 deg), margin (>1 mm) |"
    )
    print("| ---: | ---: | --- | --- | --- | --- | --- | --- |")
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for height in heights:
            for payload in payloads:
                futures = {
                    (seed, policy): pool.submit(
                        run, args.world, args.radius, height, payload, seed, policy, args.period, (sx, sy), args.seconds
                    )
                    for seed in range(args.seeds)
                    for policy in ("off", "on")
                }
                off = [futures[(s, "off")].result() for s in range(args.seeds)]
                on = [futures[(s, "on")].result() for s in range(args.seeds)]
                tips = f"{sum(r[0] for r in off)} / {sum(r[0] for r in on)}"
                tilt = f"{statistics.median(r[1] for r in off):.1f} / {statistics.median(r[1] for r in on):.1f}"
                pitch = f"{statistics.median(r[4] for r in off):.1f} / {statistics.median(r[4] for r in on):.1f}"
                margin = f"{statistics.median(r[2] for r in off):.1f} / {statistics.median(r[2] for r in on):.1f}"
                rear = f"{statistics.median(r[3] for r in off):.0%} / {statistics.median(r[3] for r in on):.0%}"
                pairs = ", ".join(
                    (_pairs(off, on, 0, True, 0), _pairs(off, on, 1, True, 0.5), _pairs(off, on, 2, False, 1.0))
                )
                bumps = f"{height * 1000:.0f} mm" if args.world == "rough" else "flat"
                print(
                    f"| {bumps} | {payload * 1000:.0f} g | {tips} | {tilt} | {pitch} | {margin} | {rear} | {pairs} |",
                    flush=True,
                )
    print()
    print(
        f"{time.monotonic() - started:.0f} s; reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_cog_rough.py "
        f"--world {args.world} --radius {args.radius:g} --seeds {args.seeds} --heights {args.heights} "
        f"--payloads {args.payloads} --period {args.period:g} --stick={args.stick} --seconds {args.seconds:g} "
        f"--jobs {args.jobs}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
