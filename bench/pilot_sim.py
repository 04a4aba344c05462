"""The pilot and the speed guard measured in the simulation (issue 19; docs/autonomy.md, docs/benchmarks.md).

One process, faster than real time, no Zenoh: the MuJoCo robot (threaded=False, stepped), the edge's own
control loop (robot_edge/control_loop.py: the intent inbox, the speed and ledge guards, the gait core, the
safety filter) on the simulation's clock, the edge's real vision pipeline (robot_edge/vision/pipeline.py:
StereoBM, the floor, the obstacles, the map codec) on both eyes rendered by MuJoCo at ``--vision-hz`` (reduced from
the camera's 15 Hz to fit the CPU; the pipeline and the guards run on every rendered frame, and the vision's own
latency is not simulated: a map is ready at the instant its frame is rendered), the edge's topple monitor on the
simulated IMU, and the pilot's decisions (pilot/brain.py, pilot/planner.py) fed the map headers as they come off
the wire (common.mapcodec.read_header of the encoded map). Localisation is the simulation's true pose (what
``tetra pilot`` uses when the simulated robot publishes ``sim/pose``); dead reckoning is not measured here.

Sub-commands (each bounded; the runs' seeds are printed and kept in ``--json``):

- ``pilot``: ``--runs`` runs per world of the pilot to a goal (``obstacle_course``: heading 0, 2.1 m, past the
  gap's walls and the three crates; ``rough``: heading 0, 1.2 m) and of the scripted teleoperation track on the
  same world and start (bench/sim_gap.py's ``wiggle`` track into the gap; straight forward in the rough world),
  each run with its start pose (+-5 cm, +-10 degrees), ground friction (0.3 +-30 %) and limb stiffness (x
  0.75-1.25) drawn from its seed: success (hub within 0.15 m of the goal), collisions (contact episodes of a robot
  geom other than the limbs' tip pads with an obstacle; tip contacts counted apart), topples (top limb changes
  that last 1 s), time to goal; ``--plot DIR`` draws every run's path per world from above.
- ``guard``: the speed guard's stopping distance towards the crate ``obstacle2`` from 1 m away over approach
  sticks, and the same approach without the guard.
- ``carpet``: forward crawls on empty carpet with the guard on: how often it slows or stops the robot.

    MUJOCO_GL=egl nice -n 10 .venv/bin/python bench/pilot_sim.py pilot --runs 20 --plot docs/img   # the full set
    MUJOCO_GL=egl nice -n 10 .venv/bin/python bench/pilot_sim.py guard
    MUJOCO_GL=egl nice -n 10 .venv/bin/python bench/pilot_sim.py carpet --runs 2 --seconds 120
    .venv/bin/python bench/pilot_sim.py report runs1.json runs2.json --plot docs/img   # table and pictures again
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from common.config import RobotConfig  # noqa: E402
from common.gait import GaitCommand  # noqa: E402
from common.mapcodec import read_header  # noqa: E402
from common.protocol import Intent, PoseStatus, encode_intent  # noqa: E402
from common.remap import ORIENTATIONS, detect_top_limb  # noqa: E402
from pilot.brain import PilotBrain, goal_point  # noqa: E402
from pilot.planner import PlannerConfig, Pose  # noqa: E402
from robot_edge.assist import AssistGuard, HazardHolder  # noqa: E402
from robot_edge.camera.base import Frame  # noqa: E402
from robot_edge.config import EdgeConfig  # noqa: E402
from robot_edge.control_loop import ControlLoop, Inbox  # noqa: E402
from robot_edge.regulators.base import FloatArray, RegulatorDriver  # noqa: E402
from robot_edge.safety import RejectCounters, SequenceGate  # noqa: E402
from robot_edge.sim.camera import StereoRenderer, ideal_calibration  # noqa: E402
from robot_edge.sim.config import SimConfig  # noqa: E402
from robot_edge.sim.simulation import Simulation  # noqa: E402
from robot_edge.sim.topple import ToppleMonitor  # noqa: E402
from robot_edge.vision.floor import ShapeHolder  # noqa: E402
from robot_edge.vision.pipeline import VisionWorker  # noqa: E402

OBSTACLES = ("obstacle1", "obstacle2", "obstacle3", "gap_left", "gap_right")
GOALS = {"obstacle_course": (0.0, 2.1), "rough": (0.0, 1.2)}
"""world -> (heading deg, distance m) of the goal from the start pose."""
LIMITS = {"obstacle_course": 480.0, "rough": 240.0}
"""world -> s of simulated time a pilot run may take."""
SCRIPTED_LIMITS = {"obstacle_course": 240.0, "rough": 150.0}
"""world -> s of the scripted track: the gap stops it within about 60 s (docs/simulation.md); 1.2 m straight
ahead takes about 70 s at the median forward speed."""
CONTROL_HZ = 50.0
PILOT_HZ = 10.0
CONSOLE = "pilot"


class SimWriter(RegulatorDriver):
    """The control loop's writes go to the simulation's regulators (their lag is the simulation's)."""

    name = "sim-bench"

    def __init__(self, sim: Simulation, robot: RobotConfig) -> None:
        super().__init__({}, robot, {})
        self.sim = sim

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def _send(self, pressures: FloatArray) -> None:
        self.sim.set_pressures(pressures)


class _SimCameraStub:
    """What the vision worker asks of a camera (its calibration); frames are handed to ``process`` directly."""

    driver = "sim"

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim

    def calibration(self) -> Any:
        return ideal_calibration(self.sim.camera_config)

    def status(self) -> dict[str, Any]:
        return {}


@dataclass
class RunResult:
    world: str
    kind: str
    seed: int
    start: tuple[float, float, float]
    friction: float
    stiffness: float
    goal: tuple[float, float]
    success: bool = False
    time_to_goal: float | None = None
    collisions: int = 0
    tip_contacts: int = 0
    topples: int = 0
    backoffs: int = 0
    remaps: int = 0
    guard_stops: int = 0
    final_distance: float = math.nan
    wall_s: float = 0.0
    path: list[tuple[float, float]] = field(default_factory=list)


class Rig:
    """The simulated robot under the edge's control loop and vision, on the simulation's clock."""

    def __init__(self, world: str, start: tuple[float, float, float], *, friction: float = 0.3,
                 stiffness: float = 1.0, assist: bool = True, vision_hz: float = 1.0,
                 assist_table: dict[str, Any] | None = None) -> None:  # fmt: skip
        self.robot = RobotConfig()
        sim_config = SimConfig(world=world, ground_friction=friction, limb_stiffness=stiffness)  # type: ignore[arg-type]
        self.sim = Simulation(self.robot, sim_config, threaded=False)
        self.sim.place(*start)
        # the map's age at the guard is at most one vision period: the timeout allows for the reduced rate
        table: dict[str, Any] = {"enabled": assist, **(assist_table or {})}
        if assist:
            table.setdefault("vision_timeout_s", 1.5 / vision_hz + 0.1)
        self.config = EdgeConfig.from_mapping({
            "edge": {"control_rate": CONTROL_HZ, "state_rate": 10.0, "watchdog": 0.5, "lease_timeout": 1.0,
                     "max_intent_delay": 0.0},
            "regulator": {"driver": "lag"}, "assist": table,
        })  # fmt: skip
        self.driver = SimWriter(self.sim, self.robot)
        self.driver.connect()
        e = self.config.edge
        gate = SequenceGate(e.watchdog, e.max_intent_delay)
        self.inbox = Inbox(RejectCounters(), gate, self.robot.joystick.sigma_max)
        self.loop = ControlLoop(self.config, self.driver, self.inbox, clock=lambda: self.sim.time)
        self.shapes = ShapeHolder(self.robot)
        self.loop.shapes = self.shapes
        self.hazards = HazardHolder()
        if assist:
            self.loop.assist = AssistGuard(self.config.assist, self.hazards, self.robot.joystick.dead_zone)
        self.worker = VisionWorker(_SimCameraStub(self.sim), None, lambda _b: None, robot=self.robot,  # type: ignore[arg-type]
                                   shapes=self.shapes, hazards=self.hazards)  # fmt: skip
        self.renderer = StereoRenderer(self.sim)
        self.vision_period = 1.0 / vision_hz
        self.next_frame = 0.0
        self.frames = 0
        self.header: Any = None
        self.header_time: float | None = None
        self.monitor = ToppleMonitor()
        self.pose_status = PoseStatus()
        self.seq = 0
        self.steps = max(1, round(1.0 / CONTROL_HZ / self.sim.config.timestep))
        self.sim.set_pressures(self.sim.rest_pressures)
        self.sim.run_for(0.5)
        self.t0 = self.sim.time
        self.inbox.liveliness(CONSOLE, True, self.sim.time)
        lay = self.sim.layout
        import mujoco

        ids = {mujoco.mj_name2id(self.sim.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in OBSTACLES}
        self.obstacle_geoms = {int(i) for i in ids if i >= 0}
        self.tip_geoms = {int(g) for g in lay.tip_geoms}
        self.robot_geoms = {int(g) for g in lay.robot_geoms}
        self._touching = (False, False)
        self.collisions = 0
        self.tip_contacts = 0

    def close(self) -> None:
        self.renderer.close()

    @property
    def now(self) -> float:
        return self.sim.time

    def tick(self, sigma_x: float, sigma_y: float, orientation: int) -> None:
        """One control period: the intent, the loop's tick, the physics; a frame through the vision when due."""
        intent = Intent(seq=self.seq, sent=self.now, console_id=CONSOLE, epoch=1, sigma_x=float(sigma_x),
                        sigma_y=float(sigma_y), orientation=orientation, control="take", assist=True)  # fmt: skip
        self.seq += 1
        self.inbox.offer(encode_intent(intent), self.now)
        self.loop.tick(self.now)
        self.sim.step(self.steps)
        self._contacts()
        if self.now >= self.next_frame:
            self.next_frame = self.now + self.vision_period
            _, qpos = self.sim.snapshot()
            frame = Frame(self.renderer.merged_bgr(qpos), self.now, self.frames, 0)
            self.frames += 1
            message = self.worker.process(frame)
            if message is not None:
                self.header, self.header_time = read_header(message), self.now

    def _contacts(self) -> None:
        body = tip = False
        with self.sim.lock:
            data = self.sim.data
            for c in data.contact[: data.ncon]:
                g1, g2 = int(c.geom1), int(c.geom2)
                for mine, other in ((g1, g2), (g2, g1)):
                    if other in self.obstacle_geoms and mine in self.robot_geoms:
                        if mine in self.tip_geoms:
                            tip = True
                        else:
                            body = True
        if body and not self._touching[0]:
            self.collisions += 1
        if tip and not self._touching[1]:
            self.tip_contacts += 1
        self._touching = (body, tip)

    def state(self) -> Any:
        """The robot state a console would receive now (the loop's snapshot, the topple monitor's pose)."""
        imu = self.sim.imu()
        rotation = _rotation(imu.quaternion)
        status = self.monitor.update(self.now, rotation, imu.gyro, self.loop.gait_state.orientation)
        if status.settled:
            self.pose_status = PoseStatus(top_limb=status.top_limb, suggested_orientation=status.suggested)
        from dataclasses import replace

        return replace(self.loop.snapshot(self.now, 0.0), pose=self.pose_status)

    def pose(self) -> Pose:
        """The true pose of the gaits' role frame on the floor."""
        p = self.sim.pose()
        r = p.rotation @ ORIENTATIONS[self.loop.gait_state.orientation].rotation
        return Pose(float(p.position[0]), float(p.position[1]), math.atan2(float(r[1, 0]), float(r[0, 0])))


def _rotation(q: Any) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip


def draw(seed: int) -> tuple[tuple[float, float, float], float, float]:
    """The run's start pose (x, y, yaw), ground friction and limb stiffness scale, from its seed."""
    rng = random.Random(seed)
    start = (rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), math.radians(rng.uniform(-10.0, 10.0)))
    return start, 0.3 * rng.uniform(0.7, 1.3), rng.uniform(0.75, 1.25)


class _Topples:
    """Top-limb changes of the true pose that last 1 s."""

    def __init__(self, first: int) -> None:
        self.top, self.candidate, self.since, self.count = first, first, 0.0, 0

    def update(self, t: float, top: int) -> None:
        if top != self.candidate:
            self.candidate, self.since = top, t
        elif top != self.top and t - self.since >= 1.0:
            self.top = top
            self.count += 1


def run_pilot(world: str, seed: int, vision_hz: float) -> RunResult:
    start, friction, stiffness = draw(seed)
    rig = Rig(world, start, friction=friction, stiffness=stiffness, vision_hz=vision_hz)
    heading_deg, distance = GOALS[world]
    pose0 = rig.pose()
    goal = goal_point(pose0, heading_deg, distance)
    result = RunResult(world, "pilot", seed, start, friction, stiffness, goal)
    # the reduced vision rate: a map is up to one vision period old when the next comes (the pilot's default
    # staleness limit, 1 s, assumes the camera's 15 Hz)
    brain = PilotBrain(PlannerConfig(map_timeout_s=1.5 / vision_hz + 0.1), goal, CONSOLE)
    topples = _Topples(detect_top_limb(rig.sim.pose().rotation))
    wall = time.perf_counter()
    sx = sy = 0.0
    orientation = 0
    next_pilot = rig.now
    last_action = "none"
    try:
        while rig.now - rig.t0 < LIMITS[world]:
            if rig.now >= next_pilot:
                next_pilot += 1.0 / PILOT_HZ
                state = rig.state()
                pose = rig.pose()
                age = None if rig.header_time is None else rig.now - rig.header_time
                step = brain.step(rig.now, state, 0.0, rig.header, age, pose)
                sx, sy = step.sigma_x, step.sigma_y
                orientation = step.orientation if step.orientation is not None else state.gait.orientation
                topples.update(rig.now, detect_top_limb(rig.sim.pose().rotation))
                action = state.assist.action if state.assist is not None else "none"
                if action == "stop" and last_action != "stop":
                    result.guard_stops += 1
                last_action = action
                if len(result.path) == 0 or rig.now - rig.t0 >= 0.5 * len(result.path):
                    result.path.append((round(pose.x, 4), round(pose.y, 4)))
                if step.finished == "arrived":
                    result.success = True
                    result.time_to_goal = rig.now - rig.t0
                    break
            rig.tick(sx, sy, orientation)
    finally:
        rig.close()
    p = rig.sim.pose().position
    result.final_distance = math.hypot(goal[0] - float(p[0]), goal[1] - float(p[1]))
    result.collisions, result.tip_contacts, result.topples = rig.collisions, rig.tip_contacts, topples.count
    result.backoffs, result.remaps = brain.planner.backoffs, brain.remaps
    result.wall_s = time.perf_counter() - wall
    return result


def scripted_track(world: str, seconds: float) -> list[tuple[float, GaitCommand]]:
    """The scripted teleoperation track of the world (module docstring)."""
    if world == "obstacle_course":
        sys.path.insert(0, str(ROOT / "bench"))
        from sim_gap import track  # the operator working the robot into the gap

        return track("wiggle", seconds)
    return [(seconds, GaitCommand(sigma_y=0.12))]


def run_scripted(world: str, seed: int) -> RunResult:
    """The scripted track through the same control loop, guards off (a person at the stick, no assistance)."""
    start, friction, stiffness = draw(seed)
    rig = Rig(world, start, friction=friction, stiffness=stiffness, assist=False, vision_hz=1e-3)
    rig.next_frame = math.inf  # nothing looks at the maps: no rendering
    heading_deg, distance = GOALS[world]
    goal = goal_point(rig.pose(), heading_deg, distance)
    result = RunResult(world, "scripted", seed, start, friction, stiffness, goal)
    topples = _Topples(detect_top_limb(rig.sim.pose().rotation))
    wall = time.perf_counter()
    limit = SCRIPTED_LIMITS[world]
    segments = scripted_track(world, limit)
    next_sample = rig.now
    try:
        for seconds, command in segments:
            for _ in range(round(seconds * CONTROL_HZ)):
                if rig.now - rig.t0 >= limit:
                    break
                rig.tick(command.sigma_x, command.sigma_y, 0)
                if rig.now >= next_sample:
                    next_sample += 0.5
                    pose = rig.pose()
                    topples.update(rig.now, detect_top_limb(rig.sim.pose().rotation))
                    result.path.append((round(pose.x, 4), round(pose.y, 4)))
                    if not result.success and math.hypot(goal[0] - pose.x, goal[1] - pose.y) <= 0.15:
                        result.success, result.time_to_goal = True, rig.now - rig.t0
    finally:
        rig.close()
    p = rig.sim.pose().position
    result.final_distance = math.hypot(goal[0] - float(p[0]), goal[1] - float(p[1]))
    result.collisions, result.tip_contacts, result.topples = rig.collisions, rig.tip_contacts, topples.count
    result.wall_s = time.perf_counter() - wall
    return result


def summarise(results: list[RunResult]) -> None:
    print()
    print(
        "| world | driver | runs | success | collisions (runs with one) | tip contacts | topples | "
        "time to goal s (median, max) | final distance m (median) | backoffs | remaps |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for world in GOALS:
        for kind in ("pilot", "scripted"):
            rs = [r for r in results if r.world == world and r.kind == kind]
            if not rs:
                continue
            ok = [r.time_to_goal for r in rs if r.time_to_goal is not None]
            times = f"{np.median(ok):.0f}, {max(ok):.0f}" if ok else "-"
            print(
                f"| {world} | {kind} | {len(rs)} | {sum(r.success for r in rs)}/{len(rs)} | "
                f"{sum(r.collisions for r in rs)} ({sum(r.collisions > 0 for r in rs)}) | "
                f"{sum(r.tip_contacts for r in rs)} | {sum(r.topples for r in rs)} | {times} | "
                f"{np.median([r.final_distance for r in rs]):.2f} | {sum(r.backoffs for r in rs)} | "
                f"{sum(r.remaps for r in rs)} |"
            )


def plot(results: list[RunResult], out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    out_dir.mkdir(parents=True, exist_ok=True)
    for world in GOALS:
        rs = [r for r in results if r.world == world]
        if not rs:
            continue
        fig, ax = plt.subplots(figsize=(7, 5.5), dpi=110)
        sim = Simulation(RobotConfig(), SimConfig(world=world), threaded=False)  # type: ignore[arg-type]
        import mujoco

        for name in OBSTACLES:
            g = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if g < 0:
                continue
            (cx, cy, _), (hx, hy, _) = sim.model.geom_pos[g], sim.model.geom_size[g]
            ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, color="0.55"))
            ax.text(cx, cy, name, ha="center", va="center", fontsize=6, color="white")
        if world == "rough":
            from robot_edge.sim.worlds import ROUGH_HALF_SIZE, rough_elevation

            z = rough_elevation(sim.config.terrain_height, sim.config.terrain_seed)
            h = ROUGH_HALF_SIZE
            im = ax.imshow(z * 1000, extent=(-h, h, -h, h), origin="lower", cmap="terrain", alpha=0.6)
            fig.colorbar(im, ax=ax, label="terrain height (mm)", shrink=0.7)
        from console.trail import cycle_means

        for r in rs:  # cycle-averaged (the hub sways about 5 cm within each 2 s crawl cycle)
            means = (
                [r.path[0], *cycle_means([(0.5 * i, x, y) for i, (x, y) in enumerate(r.path)], 2.0), r.path[-1]]
                if r.path
                else []
            )
            xs, ys = zip(*means, strict=True) if means else ((), ())
            colour = ("tab:blue" if r.success else "tab:red") if r.kind == "pilot" else "tab:orange"
            ax.plot(xs, ys, color=colour, lw=1.0, alpha=0.8, ls="-" if r.kind == "pilot" else "--")
        for r in rs:  # each run's goal: its heading and distance from its own start pose
            ax.plot([r.goal[0]], [r.goal[1]], marker="*", ms=11, color="gold", mec="k")
        ax.plot([], [], color="tab:blue", label="pilot, reached the goal")
        ax.plot([], [], color="tab:red", label="pilot, did not")
        ax.plot([], [], color="tab:orange", ls="--", label="scripted teleoperation track")
        ax.set_aspect("equal")
        ax.set_xlim(-0.4, 2.5) if world == "obstacle_course" else ax.set_xlim(-0.4, 1.6)
        ax.set_ylim(-1.7, 1.0) if world == "obstacle_course" else ax.set_ylim(-0.8, 0.8)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        n_p = sum(r.kind == "pilot" for r in rs)
        n_s = sum(r.kind == "scripted" for r in rs)
        ax.set_title(f"{world}: hub paths (cycle means) of {n_p} pilot and {n_s} scripted runs; goal *", fontsize=9)
        ax.legend(loc="lower left", fontsize=7)
        fig.tight_layout()
        path = out_dir / f"pilot_{world}.png"
        fig.savefig(path)
        plt.close(fig)
        print(f"wrote {path}")


def cmd_pilot(args: argparse.Namespace) -> None:
    results: list[RunResult] = []
    worlds = args.worlds.split(",")
    if args.limit is not None:
        LIMITS.update(dict.fromkeys(worlds, args.limit))
    print(f"# pilot and scripted track, {args.runs} runs per world, seeds {args.seed0}..{args.seed0 + args.runs - 1}, "
          f"vision {args.vision_hz:g} Hz")  # fmt: skip
    for world in worlds:
        for i in range(args.runs):
            seed = args.seed0 + i
            for kind in args.kinds.split(","):
                r = run_pilot(world, seed, args.vision_hz) if kind == "pilot" else run_scripted(world, seed)
                results.append(r)
                print(
                    f"{world} {kind} seed {seed}: start ({r.start[0]:+.3f}, {r.start[1]:+.3f}, "
                    f"{math.degrees(r.start[2]):+.1f} deg) friction {r.friction:.3f} stiffness {r.stiffness:.2f}: "
                    f"{'reached' if r.success else 'not reached'}"
                    f"{f' in {r.time_to_goal:.0f} s' if r.time_to_goal else ''}, final {r.final_distance:.2f} m, "
                    f"collisions {r.collisions}, tip contacts {r.tip_contacts}, topples {r.topples}, "
                    f"backoffs {r.backoffs}, guard stops {r.guard_stops}, wall {r.wall_s:.0f} s",
                    flush=True,
                )
                if args.json:
                    Path(args.json).write_text(json.dumps([r.__dict__ for r in results], indent=0))
    summarise(results)
    if args.plot:
        plot(results, Path(args.plot))


def cmd_guard(args: argparse.Namespace) -> None:
    """Stopping distance towards obstacle2 (near face at x = 1.28 m) from 1 m away, over approach sticks."""
    face = 1.40 - 0.12
    print(f"# speed guard: approach to the crate obstacle2 (face at x = {face} m) from hub x = {face - 1.0:.2f} m, "
          f"{args.seconds:g} s each, vision {args.vision_hz:g} Hz")  # fmt: skip
    print(
        "| stick y | guard | stopped | hub to face at rest (m) | foremost tip to face (m) | guard's distance (m) | "
        "contacts with the crate |"
    )
    print("| ---: | --- | --- | ---: | ---: | ---: | ---: |")
    for stick, assist in [*((s, True) for s in args.sticks), (0.12, False)]:
        # y = -0.55: the crate (y -0.57..-0.33) is in the robot's corridor (half width 0.22 m), the gap's right
        # wall (y up to -0.25) is not
        rig = Rig("obstacle_course", (face - 1.0, -0.55, 0.0), assist=assist, vision_hz=args.vision_hz)
        contact = 0
        try:
            while rig.now - rig.t0 < args.seconds:
                rig.tick(0.0, stick, 0)
            stopped = rig.loop.last_output is not None and rig.loop.last_output.mode.value == "rest"
            hub = float(rig.sim.pose().position[0])
            tip = float(rig.sim.tip_positions()[:, 0].max())
            status = rig.loop.assist.status(rig.now) if rig.loop.assist is not None else None
            contact = rig.collisions + rig.tip_contacts
            guard_m = f"{status.obstacle_m:.3f}" if status is not None and status.obstacle_m is not None else "-"
            print(
                f"| {stick:.3f} | {'on' if assist else 'off'} | {'yes' if stopped else 'no'} | {face - hub:.3f} | "
                f"{face - tip:.3f} | {guard_m} | {contact} |",
                flush=True,
            )
        finally:
            rig.close()


def cmd_carpet(args: argparse.Namespace) -> None:
    print(f"# empty carpet, guard on, forward stick 0.12, {args.seconds:g} s per run, vision {args.vision_hz:g} Hz")
    for i in range(args.runs):
        rng = random.Random(args.seed0 + i)
        start = (0.0, 0.0, rng.uniform(-math.pi, math.pi))
        rig = Rig("carpet", start, vision_hz=args.vision_hz)
        slowed = stops = 0
        ticks = 0
        last = "none"
        try:
            while rig.now - rig.t0 < args.seconds:
                rig.tick(0.0, 0.12, 0)
                ticks += 1
                assert rig.loop.assist is not None
                action = rig.loop.assist.status(rig.now).action
                if action in ("slow", "stop"):
                    slowed += 1
                if action == "stop" and last != "stop":
                    stops += 1
                last = action
            p = rig.sim.pose().position
            print(
                f"seed {args.seed0 + i} (heading {math.degrees(start[2]):+.0f} deg): {rig.frames} maps, "
                f"stops {stops}, "
                f"ticks slowed or stopped {slowed}/{ticks}, crawled {math.hypot(p[0], p[1]):.2f} m",
                flush=True,
            )
        finally:
            rig.close()


def cmd_report(args: argparse.Namespace) -> None:
    """The table and the pictures again from the JSON files of earlier runs (``pilot --json``)."""
    results = []
    for path in args.files:
        for item in json.loads(Path(path).read_text()):
            item["start"], item["goal"] = tuple(item["start"]), tuple(item["goal"])
            item["path"] = [tuple(p) for p in item["path"]]
            results.append(RunResult(**item))
    summarise(results)
    if args.plot:
        plot(results, Path(args.plot))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pilot")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--seed0", type=int, default=1)
    p.add_argument("--worlds", default="obstacle_course,rough")
    p.add_argument("--kinds", default="pilot,scripted")
    p.add_argument("--vision-hz", type=float, default=1.0)
    p.add_argument("--limit", type=float, default=None, help="s of simulated time per run (default: per world)")
    p.add_argument("--json", default=None, help="write every run (seeds, paths) to this JSON file")
    p.add_argument("--plot", default=None, help="folder for the top-down pictures (pilot_<world>.png)")
    g = sub.add_parser("guard")
    g.add_argument("--sticks", type=lambda s: [float(v) for v in s.split(",")], default=[0.07, 0.09, 0.105, 0.12])
    g.add_argument("--seconds", type=float, default=90.0)
    g.add_argument("--vision-hz", type=float, default=2.0)
    c = sub.add_parser("carpet")
    c.add_argument("--runs", type=int, default=2)
    c.add_argument("--seed0", type=int, default=1)
    c.add_argument("--seconds", type=float, default=120.0)
    c.add_argument("--vision-hz", type=float, default=2.0)
    r = sub.add_parser("report")
    r.add_argument("files", nargs="+", help="JSON files written by pilot --json")
    r.add_argument("--plot", default=None)
    args = parser.parse_args(argv)
    started = time.perf_counter()
    {"pilot": cmd_pilot, "guard": cmd_guard, "carpet": cmd_carpet, "report": cmd_report}[args.cmd](args)
    print(f"\n# {time.perf_counter() - started:.0f} s wall, load average {os.getloadavg()[0]:.1f} at the end")
    print("reproduce: MUJOCO_GL=egl nice -n 10 .venv/bin/python bench/pilot_sim.py " + " ".join(argv or sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
