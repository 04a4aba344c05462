"""What the pilot decides each step, from what it receives: pure logic, shared by ``tetra pilot`` and the benchmark.

Each step (:meth:`PilotBrain.step`, about 10 Hz) takes the newest robot state and its age, the newest map's header
and its age, and the robot's pose on the floor, and returns a :class:`Step`: the stick to send, the orientation to
send, whether to keep the control lease, and when to finish. In this order:

1. **E-stop** latched on the robot (any console's, or the edge's fault): stop, give the lease back (only its holder
   may reset, and that must be the operator) and finish (``estop``). The pilot never resets an e-stop.
2. **Another console asks for control** (its intents say ``take``): give the lease back at once and finish
   (``operator``): the operator takes the robot back with one key (the console's ``t``).
3. **Stale inputs**: no state within ``state_timeout_s`` or no map within ``map_timeout_s``: zero stick (``waiting``).
4. **Topple**: the robot reports a settled pose whose suggested orientation differs from the one the gaits run in
   (the edge's topple monitor, ``state.pose``): send the suggestion as the orientation (the edge brings the gait
   to rest, then switches the roles: Sec. V-E) and wait, zero stick, until the gaits run in it; the obstacle memory
   is cleared (the camera rode on the limb that is now elsewhere).
5. Otherwise the planner (pilot/planner.py), on the pose averaged over the last gait cycle (``smooth_s``): its
   stick, until ``arrived``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.mapcodec import MapHeader
from common.protocol import RobotState
from pilot.planner import Decision, Planner, PlannerConfig, Pose, PoseSmoother


@dataclass(frozen=True, slots=True)
class Step:
    """What the pilot sends now."""

    sigma_x: float
    sigma_y: float
    orientation: int | None
    """Orientation to send (None: follow the robot's, as a console does)."""
    keep_lease: bool
    """False: send ``release`` (the pilot is finishing)."""
    activity: str
    """``waiting``, ``lease``, ``remap``, the planner's activity (``crawl``, ``turn``, ``boxed_in``, ``backing_off``,
    ``arrived``), or the reason it finishes (``estop``, ``operator``)."""
    finished: str | None = None
    """None while running; ``arrived``, ``estop`` or ``operator`` when the pilot is done."""
    decision: Decision | None = None


def goal_point(start: Pose, heading_deg: float, distance_m: float) -> tuple[float, float]:
    """The goal ``distance_m`` m away at ``heading_deg`` degrees anticlockwise from the start heading (m, m)."""
    a = start.heading + math.radians(heading_deg)
    return start.x + distance_m * math.cos(a), start.y + distance_m * math.sin(a)


class PilotBrain:
    """The pilot's decisions (module docstring). ``console_id`` is the pilot's own id on the robot."""

    def __init__(self, config: PlannerConfig, goal: tuple[float, float], console_id: str) -> None:
        self.config = config
        self.planner = Planner(config, goal)
        self.smoother = PoseSmoother(config.smooth_s)
        self.console_id = console_id
        self.orientation: int | None = None
        self.remaps = 0
        self._last_map_seq: int | None = None

    def step(self, now: float, state: RobotState | None, state_age: float | None, header: MapHeader | None,
             map_age: float | None, pose: Pose | None, *, other_takes: str | None = None) -> Step:  # fmt: skip
        """One decision. ``other_takes``: the id of another console that asked for control since the last step."""
        c = self.config
        if state is not None and state.safety.estop_latched:
            who = state.safety.estop_source or "?"
            return Step(0.0, 0.0, self.orientation, False, "estop", finished=f"estop ({who})")
        if other_takes is not None:
            return Step(0.0, 0.0, self.orientation, False, "operator", finished=f"operator ({other_takes})")
        if state is None or state_age is None or state_age > c.state_timeout_s:
            return Step(0.0, 0.0, self.orientation, True, "waiting")
        if pose is not None:
            pose = self.smoother.add(now, pose)  # the mean over a gait cycle: the crawl sways within one
        if header is None or map_age is None or map_age > c.map_timeout_s or pose is None:
            return Step(0.0, 0.0, self.orientation, True, "waiting")
        if state.safety.lease_holder != self.console_id:
            return Step(0.0, 0.0, self.orientation, True, "lease")
        suggested = state.pose.suggested_orientation
        running = state.gait.orientation
        if suggested is not None and suggested != running and self.orientation != suggested:
            self.orientation = suggested  # the edge's suggestion after a topple (Sec. V-E)
            self.remaps += 1
            self.planner.points.clear()
            self.planner.previous = None
            self.smoother.clear()
        if self.orientation is not None and running != self.orientation:
            return Step(0.0, 0.0, self.orientation, True, "remap")
        if header.sequence != self._last_map_seq:
            self._last_map_seq = header.sequence
            self.planner.observe(pose, header, now)
        decision = self.planner.step(pose, now, state.assist)
        finished = "arrived" if decision.activity == "arrived" else None
        return Step(decision.sigma_x, decision.sigma_y, self.orientation, finished is None, decision.activity,
                    finished=finished, decision=decision)  # fmt: skip
