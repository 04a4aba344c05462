"""The ledge fall of Fig. 9: fall, remap, push away from the obstacle, move on.

The robot crawls forward off the ``ledge`` world's 0.25 m platform (edge at x = 0.16 m), the operator lets go
of the stick once it has fallen, the topple monitor's suggested remap is applied once it has come to rest, and
then the forward stick is held for ``--seconds``. Printed for each limb model: the limb on top after the fall,
where the robot came to rest relative to the platform's face, how long its limbs kept touching the face
once it crawled again, the impulse the face gave it along +X (N s: > 0 means the robot pushed itself away
from the obstacle, the paper's step (4)), and the hub's distance from the face every 5 s.

    MUJOCO_GL=egl .venv/bin/python bench/sim_ledge.py
    MUJOCO_GL=egl .venv/bin/python bench/sim_ledge.py --models compliant --frames docs/img/ledge_compliant.png
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import RobotConfig
from common.gait import GaitCommand, GaitCore
from common.remap import ORIENTATIONS
from robot_edge.sim.config import SimConfig
from robot_edge.sim.simulation import Simulation
from robot_edge.sim.topple import ToppleMonitor

EDGE_X = 0.16
"""m. x of the platform's face (robot_edge.sim.worlds.ledge)."""


def face_force(sim: Simulation, platform: int, robot_geoms: set[int]) -> tuple[float, bool]:
    """(N, touching): the +X force the platform's geom exerts on the robot now, and whether it touches it."""
    import mujoco

    total = 0.0
    touching = False
    wrench = np.zeros(6)
    for i in range(sim.data.ncon):
        c = sim.data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if platform not in (g1, g2) or not ({g1, g2} & robot_geoms):
            continue
        touching = True
        mujoco.mj_contactForce(sim.model, sim.data, i, wrench)
        frame = c.frame.reshape(3, 3)  # rows: contact normal (from geom1 to geom2) and tangents
        force = frame.T @ wrench[:3]  # force geom1 exerts on geom2 ... in world coordinates
        total += float(force[0]) if g2 in robot_geoms else -float(force[0])
    return total, touching


def run(model: str, seconds: float, frames: Path | None, strip: int) -> str:
    import mujoco

    robot = RobotConfig()
    sim = Simulation(robot, SimConfig(world="ledge", limb_model=model), threaded=False)
    platform = int(mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "platform"))
    if platform < 0:
        raise RuntimeError("the ledge world has no geom named 'platform'")
    robot_geoms = {int(g) for g in sim.layout.robot_geoms}
    renderer = mujoco.Renderer(sim.model, 240, 320) if frames is not None else None
    shots: list[np.ndarray] = []

    def shot() -> None:
        if renderer is None:
            return
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = (0.35, 0.0, 0.05)
        cam.distance, cam.azimuth, cam.elevation = 1.2, 90.0, -20.0  # from the side (-Y), the ledge on the left
        with sim.lock:
            renderer.update_scene(sim.data, camera=cam)
            shots.append(renderer.render().copy())

    sim.run_for(1.0)
    core = GaitCore(robot)
    state = core.initial_state()
    monitor = ToppleMonitor(auto_remap=True)
    orientation, fallen, applied = 0, False, None
    shot()
    fall_shot = False
    for _ in range(50 * 40):
        command = GaitCommand(sigma_y=0.0 if fallen else 0.12, orientation=orientation)
        state, out = core.step(state, command, 0.02)
        sim.set_pressures(out.pressures)
        sim.step(20)
        imu = sim.imu()
        status = monitor.update(imu.time, imu.rotation, imu.gyro, orientation)
        if not fall_shot and sim.pose().position[2] < sim.world.floor_height * 0.6:
            shot()  # falling
            fall_shot = True
        fallen = fallen or status.top_limb != 1
        if status.apply:
            applied = status
            break
    if applied is None:
        return f"| {model} | never fell and came to rest | | | | |"
    shot()  # at rest after the fall
    orientation = applied.suggested
    top = ORIENTATIONS[orientation].top_limb
    tips = sim.tip_positions()
    below = tips[tips[:, 2] < 0.8 * sim.world.floor_height]  # the tips down on the lower floor
    rest_gap = float(below[:, 0].min() - EDGE_X) if len(below) else math.nan
    dt = 0.02
    impulse, touching_time = 0.0, 0.0
    distances = []
    every = seconds / max(1, strip - 3)
    next_shot = every
    for tick in range(round(seconds / dt)):
        state, out = core.step(state, GaitCommand(sigma_y=0.12, orientation=orientation), dt)
        sim.set_pressures(out.pressures)
        for _ in range(20):
            sim.step(1)
            force, touching = face_force(sim, platform, robot_geoms)
            impulse += force * sim.config.timestep
            touching_time += sim.config.timestep if touching else 0.0
        t = (tick + 1) * dt
        if abs(t / 5.0 - round(t / 5.0)) < 1e-6:
            distances.append(float(sim.pose().position[0] - EDGE_X))
        if t >= next_shot - 1e-6:
            shot()
            next_shot += every
    if renderer is not None and frames is not None:
        import cv2

        renderer.close()
        frames.parent.mkdir(parents=True, exist_ok=True)
        strip = cv2.cvtColor(np.concatenate(shots, axis=1), cv2.COLOR_RGB2BGR)
        cv2.imwrite(str(frames), strip, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return (
        f"| {model} | Limb{applied.top_limb} (orientation {orientation}, Limb{top}) | {rest_gap * 1000:+.0f} | "
        f"{touching_time:.1f} | {impulse:+.3f} | {' '.join(f'{d:.2f}' for d in distances)} |"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default="servo,compliant", help="limb models, comma-separated")
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds of crawling after the remap")
    parser.add_argument("--frames", type=Path, default=None, help="write a strip of frames of the (last) run")
    parser.add_argument("--strip", type=int, default=7, help="frames in the strip (default 7)")
    args = parser.parse_args(argv)
    print(f"# the ledge fall (Fig. 9): forward stick until the fall, remap at rest, then {args.seconds:g} s forward")
    print()
    print(
        "| limbs | on top after the fall (remap) | nearest tip from the face at rest, mm | s touching the face "
        "| impulse from the face along +X, N s | hub x from the face (m) every 5 s |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for model in args.models.split(","):
        print(run(model, args.seconds, args.frames, args.strip), flush=True)
    print()
    print("reproduce: MUJOCO_GL=egl .venv/bin/python bench/sim_ledge.py " + " ".join(argv or sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
