"""Obstacles above the floor against the simulation's ground truth, over driven runs (docs/vision.md table).

The simulated robot is driven by the gait core (stick forward, as the edge would: the 12 pressures are the
only input to the physics) through the ``obstacle_course``, the ``ledge`` and the empty ``carpet`` worlds from
a few start poses. Every ``--every`` s of simulated time both eyes are rendered (robot_edge/sim/camera.py), the
map is computed by the edge's matcher (StereoBM, block 21) and analysed by robot_edge/vision/floor.py with the
limb shape in force at that instant: the gait core's pressures through a ShapeHolder (the limbs' 0.15 s lag),
exactly as the control loop feeds the edge's vision worker.

Ground truth per frame (``StereoRenderer.ground_truth``): which geom every left-eye pixel shows (MuJoCo's
segmentation render) and its true depth; each obstacle's visible pixels give its true ground distance (5th
percentile of their horizontal distances from the point below the left camera: the same statistic the
detector reports). An obstacle counts where it shows at least ``obstacle_min_pixels`` px within
``obstacle_max_range_m``; it is detected when a reported box holds at least 30 % of those pixels. A reported
obstacle that holds no visible obstacle's pixels is a false alarm. The ledge's truth is the distance from the
camera's foot to the platform's edge along the heading.

    nice -n 10 .venv/bin/python bench/vision_obstacles.py            # about 2-4 min on 2 busy cores
    nice -n 10 .venv/bin/python bench/vision_obstacles.py --seconds 4 --every 0.25

Bounded: at most ``--seconds`` of simulated driving per run (a few runs per world) and ``--max-frames``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from common.config import RobotConfig  # noqa: E402
from common.gait import GaitCommand, GaitCore  # noqa: E402
from robot_edge.sim.camera import StereoRenderer  # noqa: E402
from robot_edge.sim.config import SimConfig  # noqa: E402
from robot_edge.sim.simulation import Simulation  # noqa: E402
from robot_edge.vision.config import VisionConfig  # noqa: E402
from robot_edge.vision.floor import (  # noqa: E402
    CameraMount,
    FloorResult,
    FloorSettings,
    ShapeHolder,
    analyse,
    camera_pose,
    travel_from_stick,
)
from robot_edge.vision.stereo import DisparityMatcher, to_grey  # noqa: E402

OBSTACLES = ("obstacle1", "obstacle2", "obstacle3", "gap_left", "gap_right")
BINS = ((0.0, 0.5), (0.5, 1.0), (1.0, 1.5))
LEDGE_EDGE_X = 0.16
"""m. Where the ``ledge`` world's platform ends (robot_edge/sim/worlds.py ``ledge()``'s default)."""


@dataclass
class Tally:
    seen: dict[tuple[str, int], int] = field(default_factory=dict)
    found: dict[tuple[str, int], int] = field(default_factory=dict)
    errors: list[tuple[str, float, float]] = field(default_factory=list)  # name, truth, estimate
    frames: int = 0
    false_alarms: int = 0
    frames_with_false_alarm: int = 0
    ledge: list[tuple[float, float, float]] = field(default_factory=list)  # truth, estimate, nearest floor seen


def bin_of(distance: float) -> int:
    for i, (lo, hi) in enumerate(BINS):
        if lo <= distance < hi:
            return i
    return -1


def drive(world: str, start: tuple[float, float, float], args: argparse.Namespace, tally: Tally,
          config: VisionConfig, matcher: DisparityMatcher) -> None:  # fmt: skip
    robot = RobotConfig()
    sim = Simulation(robot, SimConfig(world=world), threaded=False)
    sim.place(*start)
    core = GaitCore(robot)
    state = core.initial_state()
    sim.set_pressures(sim.rest_pressures)
    sim.run_for(0.5)
    renderer = StereoRenderer(sim)
    cam = sim.camera_config
    settings = FloorSettings(
        min_height_m=config.obstacle_min_height_m, min_range_m=config.obstacle_min_range_m,
        max_range_m=config.obstacle_max_range_m,
        min_pixels=config.obstacle_min_pixels, corridor_half_width_m=config.corridor_half_width_m,
        ledge_drop_m=config.ledge_drop_m, ledge_lookahead_m=config.ledge_lookahead_m, max_obstacles=8,
    )  # fmt: skip
    mount = CameraMount(math.radians(config.camera_tilt_deg), config.camera_mount_height_m, cam.baseline)
    command = GaitCommand(sigma_y=args.stick)
    dt = 1.0 / 50.0
    steps = max(1, round(dt / sim.config.timestep))
    every = max(1, round(args.every / dt))
    holder = ShapeHolder(robot)  # as the edge: the written pressures, followed with the limbs' lag
    try:
        for tick in range(round(args.seconds / dt)):
            state, out = core.step(state, command, dt)
            holder.publish_pressures(sim.time, out.pressures, out.roles, travel_from_stick(0.0, args.stick))
            sim.set_pressures(out.pressures)
            sim.step(steps)
            if tick % every or tally.frames >= args.max_frames:
                continue
            truth = renderer.ground_truth()
            left, right = renderer.render()
            disparity = matcher.compute(to_grey(left[:, :, ::-1].copy()), to_grey(right[:, :, ::-1].copy()))
            shape = holder.at(sim.time)
            prior = camera_pose(robot, shape, mount) if shape is not None else None
            if prior is None:
                continue
            result = analyse(disparity, cam.focal_px, cam.baseline, (cam.width - 1) / 2, (cam.height - 1) / 2,
                             prior, settings)  # fmt: skip
            tally.frames += 1
            score(world, truth, result, settings, tally, sim)
    finally:
        renderer.close()


def score(world: str, truth: dict, result: FloorResult, settings: FloorSettings, tally: Tally, sim: Simulation) -> None:
    geom_ids: np.ndarray = truth["geom"]
    ground: np.ndarray = truth["ground_m"]
    names: dict[str, int] = truth["ids"]
    matched = [False] * len(result.obstacles)
    for name in OBSTACLES:
        gid = names.get(name)
        if gid is None:
            continue
        pixels = (geom_ids == gid) & (ground < settings.max_range_m)
        count = int(pixels.sum())
        if count < settings.min_pixels:
            continue
        true_distance = float(np.percentile(ground[pixels], 5))
        k = bin_of(true_distance)
        if k < 0:
            continue
        tally.seen[(name, k)] = tally.seen.get((name, k), 0) + 1
        best, best_share = -1, 0.0
        for i, o in enumerate(result.obstacles):
            share = float(pixels[o.y0 : o.y1, o.x0 : o.x1].sum()) / count
            if share > best_share:
                best, best_share = i, share
        if best >= 0 and best_share >= 0.3:
            matched[best] = True
            tally.found[(name, k)] = tally.found.get((name, k), 0) + 1
            tally.errors.append((name, true_distance, result.obstacles[best].distance_m))
    # a reported obstacle that holds no pixels of any obstacle (nor of the platform's edge) is a false alarm
    solid = np.isin(geom_ids, [names[n] for n in (*OBSTACLES, "platform") if n in names])
    false = 0
    for i, o in enumerate(result.obstacles):
        if not matched[i] and not solid[o.y0 : o.y1, o.x0 : o.x1].any():
            false += 1
    tally.false_alarms += false
    tally.frames_with_false_alarm += int(false > 0)
    if world == "ledge":
        edge_x = LEDGE_EDGE_X
        heading = truth["heading"]
        foot = truth["camera"][:2]
        along = (edge_x - foot[0]) / max(1e-6, math.cos(heading))
        floor_seen = truth["nearest_floor_m"]
        tally.ledge.append((along, result.ledge_m, floor_seen))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="simulated driving per run")
    parser.add_argument("--every", type=float, default=0.4, help="s of simulated time between analysed frames")
    parser.add_argument("--stick", type=float, default=0.12, help="forward stick (sigma_y)")
    parser.add_argument("--max-frames", type=int, default=400)
    args = parser.parse_args()
    config = VisionConfig()
    matcher = DisparityMatcher(VisionConfig(match_bands=1))
    runs = {
        "obstacle_course": [(0.0, 0.0, 0.0), (-0.3, 0.25, 0.0), (0.2, -0.3, -0.15), (0.6, -0.1, 0.0)],
        "carpet": [(0.0, 0.0, 0.0), (1.0, 1.0, 1.2)],
        "ledge": [(-0.9, 0.0, 0.0), (-0.6, 0.1, 0.0), (-0.35, 0.0, 0.1)],
    }
    t0 = time.monotonic()
    tallies = {}
    for world, starts in runs.items():
        tally = Tally()
        for start in starts:
            drive(world, start, args, tally, config, matcher)
        tallies[world] = tally
    matcher.close()
    wall = time.monotonic() - t0

    course = tallies["obstacle_course"]
    print(
        f"# obstacles above the floor vs the simulation's ground truth ({wall:.0f} s wall, load "
        f"{os.getloadavg()[0]:.1f})"
    )
    print(
        f"defaults: min height {config.obstacle_min_height_m} m, range {config.obstacle_max_range_m} m, "
        f"min {config.obstacle_min_pixels} px; StereoBM block {config.block_size}; gait stick forward "
        f"{args.stick}, a frame every {args.every} s over {args.seconds} s per run\n"
    )
    bins = " | ".join(f"{lo:.1f}-{hi:.1f} m" for lo, hi in BINS)
    print(f"| obstacle | {bins} | distance error (median, p90 of the absolute error) |")
    print("| --- | " + " | ".join("---:" for _ in BINS) + " | ---: |")
    for name in OBSTACLES:
        cells = []
        for k in range(len(BINS)):
            seen = course.seen.get((name, k), 0)
            found = course.found.get((name, k), 0)
            cells.append(f"{found}/{seen} ({100 * found / seen:.0f} %)" if seen else "-")
        errs = [est - tru for n, tru, est in course.errors if n == name]
        err = (f"{1000 * float(np.median(errs)):+.0f} mm, {1000 * float(np.percentile(np.abs(errs), 90)):.0f} mm"
               if errs else "-")  # fmt: skip
        print(f"| {name} | " + " | ".join(cells) + f" | {err} |")
    rel = [(est - tru) / tru for _n, tru, est in course.errors]
    if rel:
        print(
            f"\nall detections: {len(rel)}, relative distance error median {100 * float(np.median(rel)):+.1f} %, "
            f"p90 |error| {100 * float(np.percentile(np.abs(rel), 90)):.1f} %"
        )
    for world in ("obstacle_course", "carpet", "ledge"):
        t = tallies[world]
        print(f"{world}: {t.frames} frames, false alarms {t.false_alarms} in {t.frames_with_false_alarm} frames")
    ledge = tallies["ledge"].ledge
    if ledge:
        within = [(tru, est, seen) for tru, est, seen in ledge if tru < config.ledge_lookahead_m]
        flagged = [(tru, est, seen) for tru, est, seen in within if math.isfinite(est)]
        print(f"ledge within the {config.ledge_lookahead_m} m look-ahead in {len(within)} frames: flagged in "
              f"{len(flagged)}; estimate - max(true edge, nearest floor seen): "
              + ", ".join(f"{100 * (est - max(tru, seen)):+.0f} cm" for tru, est, seen in flagged[:12]))  # fmt: skip
        beyond = [est for tru, est, _ in ledge if tru >= config.ledge_lookahead_m + 0.1 and math.isfinite(est)]
        print(f"ledge flagged while the edge was beyond the look-ahead + 0.1 m: {len(beyond)} frames")
    print(
        f"\nreproduce: nice -n 10 .venv/bin/python bench/vision_obstacles.py --seconds {args.seconds:g} "
        f"--every {args.every:g} --stick {args.stick:g}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
