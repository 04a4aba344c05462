"""The obstacle course's narrow gap (Fig. 10): does the simulated robot squeeze through it?

The gap between the two walls of the ``obstacle_course`` world (robot_edge/sim/worlds.py) is 0.30 m wide, narrower
than the robot's 0.43 m footprint; the walls span x = 0.75-1.05 m. The robot starts at x = 0.45 m, centred on
the gap, and is driven by a scripted track of stick commands (what an operator could give, in-place turns
allowed) through the gait core, for each limb model and stiffness:

- ``backward``: backward stick (the robot faces away from the gap, as the paper's robot backs into it);
- ``forward``: forward stick;
- ``wiggle``: forward stick to the walls, then forward crawling alternated with in-place turns of about
  +-20 degrees either way (a person working the robot into a gap by yawing it).

It prints the hub's x every 10 s and whether the whole robot (every tip) got past the walls' far end.
``--frames PATH`` also renders a strip of top-down frames of one run (``--frames-run``) to a PNG.

    MUJOCO_GL=egl .venv/bin/python bench/sim_gap.py                      # the table (about 10 min on one core)
    MUJOCO_GL=egl .venv/bin/python bench/sim_gap.py --models compliant --stiffness 0.25 --tracks wiggle \\
        --frames docs/img/gap_compliant.png
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import RobotConfig
from common.gait import GaitCommand, GaitCore
from robot_edge.sim.config import SimConfig
from robot_edge.sim.model import tip_lateral_stiffness
from robot_edge.sim.simulation import Simulation

WALL_END = 1.05
"""m. x of the walls' far end."""

Segment = tuple[float, GaitCommand]
"""(seconds, stick command)."""

FORWARD = GaitCommand(sigma_y=0.12)
BACKWARD = GaitCommand(sigma_y=-0.12)
TURN_LEFT = GaitCommand(sigma_x=-0.12)
TURN_RIGHT = GaitCommand(sigma_x=0.12)


def track(name: str, seconds: float) -> list[Segment]:
    """The stick commands of one track, ``seconds`` long in all."""
    if name == "forward":
        return [(seconds, FORWARD)]
    if name == "backward":
        return [(seconds, BACKWARD)]
    if name == "wiggle":
        # 16 s to reach the walls, then cycles of: 2 s left (~ +25 deg), 6 s forward, 4 s right, 6 s forward,
        # 2 s left (back to straight) ...; in-place turns run at about 10 deg/s
        out: list[Segment] = [(16.0, FORWARD)]
        cycle = [(2.0, TURN_LEFT), (6.0, FORWARD), (4.0, TURN_RIGHT), (6.0, FORWARD), (2.0, TURN_LEFT)]
        while sum(s for s, _ in out) < seconds:
            out.extend(cycle)
        return out
    raise ValueError(f"unknown track {name!r}")


def drive(sim: Simulation, segments: list[Segment], sample: float = 10.0) -> Iterator[float]:
    """Run the track through the gait core at 50 Hz; yields the simulated time every ``sample`` seconds."""
    core = GaitCore(sim.robot)
    state = core.initial_state()
    dt = 0.02
    steps = round(dt / sim.config.timestep)
    sim.set_pressures(sim.rest_pressures)
    sim.run_for(0.5)
    t0 = sim.time
    next_sample = t0
    for seconds, command in segments:
        for _ in range(round(seconds / dt)):
            if sim.time >= next_sample - 1e-9:
                yield sim.time - t0
                next_sample += sample
            state, out = core.step(state, command, dt)
            sim.set_pressures(out.pressures)
            sim.step(steps)
    yield sim.time - t0


def render_strip(sim: Simulation, frames: list[np.ndarray], path: Path) -> None:
    """Save the frames side by side as one PNG."""
    import cv2

    strip = np.concatenate(frames, axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def top_view(sim: Simulation, renderer: object, lookat: tuple[float, float, float]) -> np.ndarray:
    """An RGB frame looking down at ``lookat`` from above and behind (a fixed camera, like a lab's)."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = 1.0, 0.0, -55.0
    with sim.lock:
        renderer.update_scene(sim.data, camera=cam)  # type: ignore[attr-defined]
        image: np.ndarray = renderer.render()  # type: ignore[attr-defined]
    return image.copy()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default="servo,compliant", help="limb models, comma-separated")
    parser.add_argument("--stiffness", default="1", help="limb_stiffness scales, comma-separated (default 1)")
    parser.add_argument("--tracks", default="backward,forward,wiggle", help="tracks, comma-separated")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run (default 60)")
    parser.add_argument("--frames", type=Path, default=None, help="write a strip of frames of the (last) run")
    parser.add_argument("--strip", type=int, default=6, help="frames in the strip (default 6)")
    args = parser.parse_args(argv)
    robot = RobotConfig()
    print(f"# the 0.30 m gap of the obstacle course (walls at x = 0.75-{WALL_END} m), {args.seconds:g} s per run")
    print()
    print("| limbs | stiffness x (tip N/mm) | track | hub x (m) every 10 s | rearmost ground tip x (m) | through |")
    print("| --- | --- | --- | --- | --- | --- |")
    for model in args.models.split(","):
        for scale in (float(s) for s in args.stiffness.split(",")):
            cfg = SimConfig(world="obstacle_course", limb_model=model, limb_stiffness=scale)
            for name in args.tracks.split(","):
                sim = Simulation(robot, cfg, threaded=False)
                yaw = math.pi if name == "backward" else 0.0  # both go +X into the gap
                sim.place(0.45, 0.0, yaw)
                renderer = None
                shots: list[np.ndarray] = []
                if args.frames is not None:
                    import mujoco

                    renderer = mujoco.Renderer(sim.model, 240, 320)
                every = args.seconds / max(1, args.strip - 1)
                next_shot = 0.0
                xs = []
                for t in drive(sim, track(name, args.seconds), sample=2.0):
                    if abs(t / 10.0 - round(t / 10.0)) < 1e-6:
                        xs.append(float(sim.pose().position[0]))
                    if renderer is not None and t >= next_shot - 1e-6:
                        shots.append(top_view(sim, renderer, (0.8, 0.0, 0.0)))
                        next_shot += every
                    if t >= args.seconds - 1e-6:
                        break
                behind = float(sim.tip_positions()[1:, 0].min())  # the ground tips (Limb1 is up)
                through = behind > WALL_END
                k = tip_lateral_stiffness(robot, cfg) / 1000.0
                print(
                    f"| {model} | {scale:g} ({k:.2f}) | {name} | {' '.join(f'{x:.2f}' for x in xs)} | "
                    f"{behind:.2f} | {'yes' if through else 'no'} |",
                    flush=True,
                )
                if renderer is not None:
                    renderer.close()
                    render_strip(sim, shots, args.frames)
    print()
    print("reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_gap.py " + " ".join(argv or sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
