"""Speed of the simulated robot: simulated seconds per wall second, without and with stereo rendering.

Figures (medians of ``--repeats`` runs, each ``--seconds`` simulated seconds of forward crawling driven by
the gait core at 50 Hz, one process, one core):

- physics only: MuJoCo steps plus the regulator update, for the "servo" and the "compliant" limbs in turn
  (interleaved in one run, so both see the same machine load; goal: >= 5x real time);
- physics + stereo rendering at the camera rate (``--fps``, default 15 frames per simulated second):
  simulated seconds per wall second and rendered stereo frames per wall second (goal: >= 10 frames/s);
- rendering alone: stereo frames per second rendered back to back;
- the real-time thread: simulated seconds it advanced per wall second over ``--seconds`` of wall time
  (should be 1.00) and its overruns.

    MUJOCO_GL=egl .venv/bin/python bench/bench_sim.py
    MUJOCO_GL=egl .venv/bin/python bench/bench_sim.py --world rough   # the heightfield's contacts cost more

The rendering figures are for both limb models as well (the render does not depend on how the limbs are
driven; the physics share of the frame does).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import RobotConfig
from common.gait import GaitCommand, GaitCore
from robot_edge.sim.camera import StereoRenderer
from robot_edge.sim.config import LIMB_MODELS, WORLD_NAMES, SimCameraConfig, SimConfig
from robot_edge.sim.simulation import Simulation


def crawl(sim: Simulation, seconds: float, renderer: StereoRenderer | None, fps: float) -> tuple[float, int]:
    """Forward crawl for ``seconds`` simulated; returns (wall seconds, frames rendered).

    The process's CPU seconds for the last call are left in ``crawl.cpu`` (on a loaded machine the wall time
    measures the load as much as the physics; the CPU time is this process's own cost)."""
    core = GaitCore(sim.robot)
    state = core.initial_state()
    command = GaitCommand(sigma_y=0.12)
    dt = 0.02
    steps = round(dt / sim.config.timestep)
    next_frame, frames = sim.time, 0
    start = time.perf_counter()
    cpu0 = time.process_time()
    for _ in range(round(seconds / dt)):
        state, out = core.step(state, command, dt)
        sim.set_pressures(out.pressures)
        sim.step(steps)
        if renderer is not None and sim.time >= next_frame:
            renderer.merged_bgr()
            frames += 1
            next_frame += 1.0 / fps
    crawl.cpu = time.process_time() - cpu0  # type: ignore[attr-defined]
    return time.perf_counter() - start, frames


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run (default 10)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (default 3)")
    parser.add_argument("--fps", type=float, default=15.0, help="camera rate, frames per simulated second")
    parser.add_argument("--world", choices=WORLD_NAMES, default="carpet", help="simulated world (default carpet)")
    parser.add_argument("--physics-only", action="store_true", help="skip the rendering and real-time thread runs")
    args = parser.parse_args(argv)
    robot = RobotConfig()
    physics = SimConfig(world=args.world)
    import mujoco

    print(
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '(unset)')}, MuJoCo {mujoco.__version__}, "
        f"world {args.world}, {args.repeats} runs of {args.seconds:g} s, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} at start"
    )

    rtf: dict[str, list[float]] = {m: [] for m in LIMB_MODELS}
    cpu_rtf: dict[str, list[float]] = {m: [] for m in LIMB_MODELS}
    for _ in range(args.repeats):
        for model in LIMB_MODELS:
            sim = Simulation(robot, physics.replace(limb_model=model), threaded=False)
            wall, _ = crawl(sim, args.seconds, None, args.fps)
            rtf[model].append(args.seconds / wall)
            cpu_rtf[model].append(args.seconds / crawl.cpu)  # type: ignore[attr-defined]
    for model in LIMB_MODELS:
        print(
            f"physics only, {model:9s}: {statistics.median(rtf[model]):6.1f} x real time "
            f"(min {min(rtf[model]):.1f}, max {max(rtf[model]):.1f}; goal >= 5); per CPU second "
            f"{statistics.median(cpu_rtf[model]):.1f} x (min {min(cpu_rtf[model]):.1f})"
        )
    ratios = [c / s for c, s in zip(rtf["compliant"], rtf["servo"], strict=True)]
    cpu_ratios = [c / s for c, s in zip(cpu_rtf["compliant"], cpu_rtf["servo"], strict=True)]
    print(
        f"compliant / servo:       {statistics.median(ratios):6.2f} wall, {statistics.median(cpu_ratios):.2f} CPU "
        "(medians of the paired runs)"
    )
    if args.physics_only:
        print(f"load average {os.getloadavg()[0]:.1f} at the end")
        print(f"reproduce: MUJOCO_GL=egl .venv/bin/python bench/bench_sim.py --world {args.world} --physics-only")
        return 0

    cam = SimCameraConfig(fps=args.fps)
    for model in LIMB_MODELS:
        rtf_r, fps_r, render_only = [], [], []
        for _ in range(args.repeats):
            sim = Simulation(robot, physics.replace(limb_model=model), camera=cam, threaded=False)
            renderer = StereoRenderer(sim)
            try:
                renderer.merged_bgr()  # first frame uploads textures; not part of the steady state
                wall, frames = crawl(sim, args.seconds, renderer, args.fps)
                rtf_r.append(args.seconds / wall)
                fps_r.append(frames / wall)
                n = 20
                t0 = time.perf_counter()
                for _ in range(n):
                    renderer.merged_bgr()
                render_only.append(n / (time.perf_counter() - t0))
            finally:
                renderer.close()
        print(
            f"{model:9s} physics + stereo @ {args.fps:g} fps: {statistics.median(rtf_r):6.2f} x real time, "
            f"{statistics.median(fps_r):.1f} stereo frames per wall second (goal >= 10)"
        )
        print(
            f"{model:9s} stereo rendering alone: {statistics.median(render_only):6.1f} stereo frames/s "
            f"({1000 / statistics.median(render_only):.0f} ms per 2 x {cam.width}x{cam.height})"
        )

    sim = Simulation(robot, physics, threaded=True)
    sim.set_pressures(sim.rest_pressures)
    t0 = time.monotonic()
    with sim:
        time.sleep(args.seconds)
    wall = time.monotonic() - t0
    print(f"real-time thread:        {sim.time / wall:6.3f} simulated s per wall s, {sim.overruns} overruns")
    print(f"load average {os.getloadavg()[0]:.1f} at the end")
    print(f"reproduce: MUJOCO_GL=egl .venv/bin/python bench/bench_sim.py --world {args.world}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
