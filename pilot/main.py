"""``tetra pilot --robot <id> --goal HEADING_DEG,DISTANCE_M``: drive the robot to a goal by itself (issue 19).

A separate process that speaks the protocol like a console (docs/autonomy.md): the console's link
(console/link.py: one Zenoh session, the intent heartbeat at 50 Hz, the liveliness token, the control lease, the
e-stop key) with the planner in place of the stick. The goal is ``DISTANCE_M`` m away at ``HEADING_DEG`` degrees
anticlockwise from the robot's heading when the pilot starts. Every intent asks for the edge's guards
(``assist: true``: robot_edge/assist.py), so the robot's own speed and ledge guards stand behind the planner.

Localisation: the robot's pose comes from the trail (console/trail.py): the simulated robot's ground truth when it
publishes one (``sim/pose``, as a lab's motion capture would), else dead reckoning from the gait the robot reports
(an estimate: docs/autonomy.md says how far off it gets). ``--localisation estimate`` ignores ``sim/pose``.

Stopping: the robot's e-stop (any console's) ends the pilot at once and gives the lease back; another console that
asks for control (the operator's ``t``) gets it at once; Enter, q or Ctrl-C in the pilot's terminal stops it and gives
the lease back; stale state or maps stop the robot (zero stick) until they are fresh again; a pilot that dies takes
its liveliness token with it, and the edge stops the robot at once (docs/safety.md sections 4, 5).

Exit status: 0 arrived or handed over, 3 stopped by an e-stop, 4 ``--timeout`` reached, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import math
import select
import sys
import threading
import time
from collections import deque
from dataclasses import replace
from typing import Any

from common import keys
from common.mapcodec import MapHeader
from common.protocol import Intent, ProtocolError, RobotState, decode_intent
from common.remap import ORIENTATIONS
from console.controls import OperatorControls
from console.input.base import StickInput, StickSample
from console.link import ZenohLink
from console.trail import Trail
from kit.process import stop_on_signals
from pilot.brain import PilotBrain, Step, goal_point
from pilot.planner import PlannerConfig, Pose

STEP_HZ = 10.0
"""Hz. Planner steps per second (the maps come at the camera's rate, 15 Hz by default)."""
STICK_TIMEOUT = 0.5
"""s. A planner command older than this is not sent: the stick centres (a stalled pilot stops the robot)."""


class PlannerStick(StickInput):
    """The planner's newest command as a stick, read by the link's sender thread at 50 Hz."""

    name = "pilot"

    def __init__(self, joystick: Any, clock: Any = time.monotonic) -> None:
        super().__init__(joystick)
        self.clock = clock
        self._command: tuple[float, float, float] | None = None  # (sigma_x, sigma_y, time set)

    def set(self, sigma_x: float, sigma_y: float) -> None:
        self._command = (sigma_x, sigma_y, self.clock())

    def read(self, now: float) -> StickSample:
        command = self._command
        if command is None or now - command[2] > STICK_TIMEOUT:
            return StickSample(ok=False, status="planner silent: stick centred")
        limit = self.joystick.sigma_max
        return StickSample(min(max(command[0], -limit), limit), min(max(command[1], -limit), limit))


class PilotControls(OperatorControls):
    """The console's controls, asking for the edge's guards in every intent."""

    def build(self, **kwargs: Any) -> Intent:
        return replace(super().build(**kwargs), assist=True)


class PilotLink(ZenohLink):
    """The console's link, plus what the pilot needs beyond a console: other consoles' requests for control and the
    simulated robot's full rotation (for the role frame's heading after a remap)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._others: deque[tuple[str, bytes]] = deque(maxlen=64)

    def _open_session(self) -> None:
        super()._open_session()
        self._subscribers.append(self._session.declare_subscriber(keys.intent_all(self.robot_id), self._on_intent))

    def _on_intent(self, sample: Any) -> None:
        try:  # store only (never decode in a callback)
            self._others.append((str(sample.key_expr), sample.payload.to_bytes()))
        except Exception:
            self._counters["callback_errors"] += 1

    def other_takes(self) -> str | None:
        """The id of another console whose intents asked for control since the last call, or None."""
        found = None
        while self._others:
            key, payload = self._others.popleft()
            console = keys.console_of_key(key, self.robot_id, "intent")
            if console is None or console == self.console_id:
                continue
            try:
                if decode_intent(payload).control == "take":
                    found = console
            except ProtocolError:
                continue
        return found

    def pose_rotation(self) -> Any:
        """R_world_robot (3x3 rows) of the newest ``sim/pose``, or None."""
        import msgpack

        raw = self._pose_raw
        if raw is None:
            return None
        try:
            return msgpack.unpackb(raw, raw=False)["rotation"]
        except Exception:
            return None


def role_heading(rotation: Any, orientation: int) -> float:
    """rad. Heading of the gaits' forward direction: the role frame's X (R g e_x, common/remap.py) on the floor."""
    g = ORIENTATIONS[orientation].rotation
    fx = sum(rotation[0][k] * g[k][0] for k in range(3))
    fy = sum(rotation[1][k] * g[k][0] for k in range(3))
    return math.atan2(fy, fx)


class Localiser:
    """The robot's pose (role frame): ``sim/pose`` when allowed and fresh, else dead reckoning (console/trail.py)."""

    def __init__(self, use_truth: bool) -> None:
        self.use_truth = use_truth
        self.trail = Trail()
        self._last_state_seq: int | None = None

    def update(self, link: PilotLink, state: RobotState | None) -> Pose | None:
        status_pose = link.status().pose if self.use_truth else None
        orientation = state.gait.orientation if state is not None else 0
        if status_pose is not None:
            rotation = link.pose_rotation()
            heading = role_heading(rotation, orientation) if rotation is not None else status_pose[3]
            self.trail.add_pose(status_pose[0], status_pose[1], status_pose[2], heading)
        if state is not None and state.seq != self._last_state_seq:
            self._last_state_seq = state.seq
            self.trail.add_gait(state.time, state.gait.mode, state.gait.rho3, state.gait.rho4)
        if not self.trail.points:
            return None
        p = self.trail.points[-1]
        return Pose(p.x, p.y, p.heading)

    @property
    def source(self) -> str:
        return self.trail.source


def _keys_pressed() -> bool:
    """Enter (or q then Enter) typed in the pilot's terminal since the last call; never blocks."""
    try:
        if not sys.stdin.isatty():
            return False
        ready, _, _ = select.select([sys.stdin], [], [], 0.0)
        if ready:
            sys.stdin.readline()
            return True
    except (OSError, ValueError):
        return False
    return False


def parse_goal(text: str) -> tuple[float, float]:
    """``HEADING_DEG,DISTANCE_M`` -> (deg, m); ValueError with the reason."""
    parts = text.split(",")
    if len(parts) != 2:
        raise ValueError(f"--goal {text!r}: expected HEADING_DEG,DISTANCE_M (e.g. 0,2.0)")
    heading, distance = float(parts[0]), float(parts[1])
    if not (math.isfinite(heading) and math.isfinite(distance)) or not 0.0 < distance <= 100.0:
        raise ValueError(f"--goal {text!r}: the distance must be in (0, 100] m and both numbers finite")
    return heading, distance


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tetra pilot", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--robot", required=True, help="robot id")
    p.add_argument("--goal", required=True, help="HEADING_DEG,DISTANCE_M from the robot's start pose (anticlockwise)")
    p.add_argument("--config", help="a console TOML file (its [zenoh] table: endpoints, TLS, passwords)")
    p.add_argument("--connect", action="append", help="Zenoh endpoint to connect to (repeatable)")
    p.add_argument("--console-id", default="pilot", help="the pilot's console id (default: pilot)")
    p.add_argument("--timeout", type=float, default=900.0, help="s, give up after this long (default 900)")
    p.add_argument("--localisation", choices=("auto", "estimate"), default="auto",
                   help="auto: the simulation's true pose when published, else dead reckoning; estimate: always "
                        "dead reckoning")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no status line every second")
    return p


def main(argv: list[str]) -> int:
    """Entry point of ``tetra pilot``."""
    from console.config import ConsoleConfig, ConsoleConfigError

    args = _parser().parse_args(argv)
    try:
        heading_deg, distance = parse_goal(args.goal)
        keys.check_robot_id(args.robot)
        keys.check_robot_id(args.console_id)
        config = ConsoleConfig.load(args.config) if args.config else ConsoleConfig()
        zenoh_settings = config.zenoh
        if args.connect:
            zenoh_settings = zenoh_settings.replace(connect=tuple(args.connect))
    except (ValueError, OSError, ConsoleConfigError) as exc:
        print(f"tetra pilot: {exc}", file=sys.stderr)
        return 2
    from common.config import RobotConfig

    stick = PlannerStick(RobotConfig().joystick)
    link = PilotLink(args.robot, args.console_id, zenoh_settings, stick, controls=PilotControls())
    with stop_on_signals() as stop:
        return run(link, stick, heading_deg, distance, args, stop)


def run(link: PilotLink, stick: PlannerStick, heading_deg: float, distance: float, args: argparse.Namespace,
        stop: threading.Event) -> int:  # fmt: skip
    """Drive until arrived, handed over, stopped or timed out; the lease is given back on the way out."""
    localiser = Localiser(use_truth=args.localisation == "auto")
    brain: PilotBrain | None = None
    header: MapHeader | None = None
    link.start()
    started = time.monotonic()
    next_print = started
    status_code = 4
    step = Step(0.0, 0.0, None, True, "waiting")
    try:
        while not stop.wait(1.0 / STEP_HZ):
            now = time.monotonic()
            status = link.status()
            state = status.state
            pose = localiser.update(link, state)
            if brain is None and pose is not None and state is not None:
                brain = PilotBrain(PlannerConfig(), goal_point(pose, heading_deg, distance), args.console_id)
            frame = link.take_map()
            if frame is not None:
                header = frame.header  # the newest map, kept for the steps between maps
            if brain is None:
                continue
            step = brain.step(now, state, status.state_age, header, status.map_age, pose,
                              other_takes=link.other_takes())  # fmt: skip
            if _keys_pressed():
                step = Step(0.0, 0.0, step.orientation, False, "stopped", finished="key")
            stick.set(step.sigma_x, step.sigma_y)
            if step.orientation is not None:
                link.controls.set_orientation(step.orientation)
            if not args.quiet and now >= next_print:
                next_print = now + 1.0
                d = step.decision
                goal = f"{d.goal_distance:.2f} m" if d is not None else "?"
                print(
                    f"t={now - started:.1f} {step.activity} stick=({step.sigma_x:+.3f},{step.sigma_y:+.3f}) "
                    f"goal {goal} pose={localiser.source} "
                    f"assist={state.assist.action if state is not None and state.assist else '-'}",
                    flush=True,
                )
            if step.finished is not None:
                print(f"tetra pilot: finished: {step.finished}", flush=True)
                status_code = 3 if step.finished.startswith("estop") else 0
                break
            if now - started > args.timeout:
                print("tetra pilot: timed out", flush=True)
                break
    finally:
        stick.set(0.0, 0.0)
        link.controls.set_want_control(False)  # "release" until the state shows someone else or nobody
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            held = link.status().state
            if held is None or held.safety.lease_holder != args.console_id:
                break
            time.sleep(0.05)
        link.close()
    return status_code
