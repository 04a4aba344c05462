"""The pilot's reactive planner: a vector field histogram over the obstacles the robot sees (pure, no I/O).

Inputs each step (:meth:`Planner.step`): the robot's pose on the floor (x, y, heading of the role frame: where the
gaits' "forward" points), the newest map's obstacles above the floor and its ledge (common.mapcodec.MapHeader: ground
distance, bearing and width of each, from the point below the camera), and what the edge's guards say
(``state.assist``). Output: a stick command (sigma_x, sigma_y) and what the planner is doing.

1. **Memory.** The camera sees about 77 degrees ahead and nothing nearer than 0.3 m, so obstacles are kept in a
   world-frame memory of points: each obstacle's near face becomes ``FACE_POINTS`` points across its width at its
   distance and bearing, a ledge a row of points across the corridor. A remembered point inside the camera's view
   (bearing within the field of view less a margin, range ``CLEAR_RANGE``) that ``FORGET_AFTER`` maps in a row no
   longer show near any obstacle is forgotten (a false detection, or something that moved); every point is
   forgotten after ``memory_s``. A stop by the edge's speed guard adds a point straight ahead at the guard's distance.
2. **Polar histogram** (Borenstein and Koren's VFH, binary form). ``sectors`` directions around the robot; a point
   at range r blocks every direction within ``asin((robot_radius_m + clearance_m) / r)`` of its bearing (the
   obstacle grown by the robot's radius and a clearance), if nearer than ``look_m`` and not beyond the goal.
3. **Direction.** Among the free directions the one with the least cost ``goal_weight |d - goal| + heading_weight
   |d - heading| + previous_weight |d - previous choice|`` (angles in radians): towards the goal, preferring little
   turning and no dithering between two gaps.
4. **Command.** Heading error beyond ``turn_threshold_deg``: an in-place turn towards the chosen direction (full
   stick x); else the forward crawl (full stick y) with a steering stick x proportional to the error (the turning
   crawl of eq. 10, at most ``steer_max``).
5. **Boxed in** (no free direction): an in-place turn (towards the goal's side), which also brings the obstacles
   behind into view. **Stuck** (no ``stuck_progress_m`` of progress over ``stuck_s`` while crawling forward, or
   the guard holding the crawl stopped that long): back off (backward crawl) for ``backoff_s``, then go on.
   Progress is watched while crawling and turning alike (turning in place on one spot for ``stuck_s`` is stuck).
6. **Goal** within ``goal_tolerance_m``: stop (zero stick) and report ``arrived``.

Angles are radians, anticlockwise positive; the stick's x is positive to the right (a clockwise turn), so a turn
to the left is a negative stick x.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Annotated, ClassVar

import numpy as np

from common.config import Section, between
from common.mapcodec import MapHeader
from common.protocol import AssistStatus

FACE_POINTS = 5
"""Points across an obstacle's near face in the memory."""
FOV_HALF = math.radians(34.0)
"""rad. Half the camera's horizontal view used to forget points (the simulated eye sees about +-38 degrees)."""
CLEAR_RANGE = (0.5, 1.3)
"""m. Ranges inside which the newest map is trusted to show what is there (nearer: the camera's blind zone and the
image's sides; farther: small objects fill too few pixels)."""
MATCH_M = 0.2
"""m. A remembered point this near to a newly seen obstacle's face is still there."""
MEMORY_POINTS = 2000
"""Most points remembered (the oldest go first)."""
FORGET_AFTER = 3
"""In-view maps in a row that must miss a remembered point before it is forgotten (the vision misses a real object
in a frame now and then, most often at the image's sides: docs/vision.md)."""


class PlannerConfig(Section, frozen=True):
    """``[pilot]`` tuning of the planner (module docstring)."""

    SECTION: ClassVar[str] = "pilot"

    sectors: Annotated[int, between(8, 720)] = 72
    """Directions of the polar histogram (72: every 5 degrees)."""
    robot_radius_m: Annotated[float, between(0.0, 2.0, "m")] = 0.24
    """m. The robot's radius on the floor (its ground tips span 0.43 m with their end caps)."""
    clearance_m: Annotated[float, between(0.0, 2.0, "m")] = 0.08
    """m. Clearance kept beyond the radius."""
    look_m: Annotated[float, between(0.1, 10.0, "m")] = 1.2
    """m. Obstacles farther than this do not block a direction yet."""
    memory_s: Annotated[float, between(0.0, 3600.0, "s")] = 60.0
    """s. A remembered obstacle point is forgotten after this long."""
    goal_tolerance_m: Annotated[float, between(0.01, 10.0, "m")] = 0.15
    """m. The goal is reached within this distance."""
    turn_threshold_deg: Annotated[float, between(1.0, 180.0, "deg")] = 20.0
    """deg. A heading error beyond this turns in place; within it the robot crawls forward, steering."""
    steer_gain: Annotated[float, between(0.0, 1.0, "1/rad")] = 0.15
    """Stick x per radian of heading error while crawling forward."""
    steer_max: Annotated[float, between(0.0, 0.12)] = 0.05
    """Largest stick x while crawling forward."""
    goal_weight: Annotated[float, between(0.0, 100.0)] = 5.0
    heading_weight: Annotated[float, between(0.0, 100.0)] = 2.0
    previous_weight: Annotated[float, between(0.0, 100.0)] = 1.0
    stuck_s: Annotated[float, between(1.0, 600.0, "s")] = 20.0
    """s. No progress over this long while crawling forward (or held by the guard) is being stuck."""
    stuck_progress_m: Annotated[float, between(0.0, 10.0, "m")] = 0.03
    """m. Progress that counts over ``stuck_s``."""
    backoff_s: Annotated[float, between(0.0, 600.0, "s")] = 5.0
    """s. How long to back off when stuck."""
    map_timeout_s: Annotated[float, between(0.05, 60.0, "s")] = 1.0
    """s. Without a map this fresh the pilot stops (zero stick)."""
    state_timeout_s: Annotated[float, between(0.05, 60.0, "s")] = 0.5
    """s. Without a state this fresh the pilot stops."""
    stick: Annotated[float, between(0.0, 1.0)] = 0.12
    """Stick magnitude of the forward crawl, backing and in-place turns (the robot's sigma_max: full stick)."""
    smooth_s: Annotated[float, between(0.0, 60.0, "s")] = 2.0
    """s. The pose the planner uses is the mean over this long (the gait period: the hub sways by about 5 cm and
    the body yaws by about 13 degrees each way within every crawl cycle, docs/simulation.md)."""


def wrap(angle: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, slots=True)
class Pose:
    """The robot on the floor: position (m) and the heading (rad) of the gaits' forward direction."""

    x: float
    y: float
    heading: float


class PoseSmoother:
    """The mean pose over the last ``window`` s (position: arithmetic mean; heading: circular mean)."""

    def __init__(self, window: float) -> None:
        self.window = window
        self.items: deque[tuple[float, float, float, float]] = deque()

    def add(self, t: float, pose: Pose) -> Pose:
        self.items.append((t, pose.x, pose.y, pose.heading))
        while self.items and self.items[0][0] < t - self.window:
            self.items.popleft()
        n = len(self.items)
        x = sum(i[1] for i in self.items) / n
        y = sum(i[2] for i in self.items) / n
        heading = math.atan2(sum(math.sin(i[3]) for i in self.items), sum(math.cos(i[3]) for i in self.items))
        return Pose(x, y, heading)

    def clear(self) -> None:
        self.items.clear()


@dataclass(frozen=True, slots=True)
class Decision:
    """What the planner asks for on one step."""

    sigma_x: float
    sigma_y: float
    activity: str
    """``arrived``, ``crawl``, ``turn``, ``boxed_in``, ``backing_off``."""
    direction: float | None = None
    """rad, world frame: the chosen direction of travel (None when arrived or backing off)."""
    goal_distance: float = 0.0
    """m. Distance left to the goal."""
    free: int = 0
    """Free directions in the histogram."""


@dataclass
class _Progress:
    since: float
    x: float
    y: float


@dataclass
class Planner:
    """The reactive planner (module docstring). ``goal`` is the goal's position in the pose's frame (m)."""

    config: PlannerConfig
    goal: tuple[float, float]
    points: deque[tuple[float, float, float, int]] = field(default_factory=lambda: deque(maxlen=MEMORY_POINTS))
    """(x, y, time seen, in-view maps in a row that missed it) of remembered obstacle points, world frame."""
    previous: float | None = None
    backoff_until: float | None = None
    _progress: _Progress | None = None
    _guard_stop_since: float | None = None
    backoffs: int = 0

    # -- memory -----------------------------------------------------------------------------------------

    def observe(self, pose: Pose, header: MapHeader | None, now: float) -> None:
        """Take in one map's obstacles (and ledge) seen from ``pose``; forget what it shows is gone."""
        c = self.config
        while self.points and self.points[0][2] < now - c.memory_s:
            self.points.popleft()
        if header is None:
            return
        faces: list[tuple[float, float]] = []
        for o in header.obstacles:
            faces.extend(self._face(pose, o.distance_m, o.bearing_rad, o.width_m))
        if header.ledge and math.isfinite(header.ledge_m):
            faces.extend(self._face(pose, header.ledge_m, 0.0, 0.7))
        if self.points:  # forget points the camera sees again and finds free, map after map
            kept: deque[tuple[float, float, float, int]] = deque(maxlen=MEMORY_POINTS)
            for px, py, t, misses in self.points:
                dx, dy = px - pose.x, py - pose.y
                r = math.hypot(dx, dy)
                bearing = wrap(math.atan2(dy, dx) - pose.heading)
                in_view = abs(bearing) < FOV_HALF and CLEAR_RANGE[0] <= r <= CLEAR_RANGE[1]
                if in_view and not any(math.hypot(px - fx, py - fy) < MATCH_M for fx, fy in faces):
                    misses += 1
                    if misses >= FORGET_AFTER:
                        continue
                elif in_view:
                    misses = 0
                kept.append((px, py, t, misses))
            self.points = kept
        self.points.extend((fx, fy, now, 0) for fx, fy in faces)

    @staticmethod
    def _face(pose: Pose, distance: float, bearing: float, width: float) -> list[tuple[float, float]]:
        """World points across an obstacle's near face (``width`` m wide at ``distance`` m, ``bearing`` rad)."""
        a = pose.heading + bearing
        cx, cy = pose.x + distance * math.cos(a), pose.y + distance * math.sin(a)
        across = (-math.sin(a), math.cos(a))
        half = max(width, 0.02) / 2.0
        return [(cx + s * across[0], cy + s * across[1]) for s in np.linspace(-half, half, FACE_POINTS)]

    def add_point_ahead(self, pose: Pose, distance: float, now: float) -> None:
        """Something stops the robot ``distance`` m straight ahead (the edge's speed guard)."""
        self.points.extend((fx, fy, now, 0) for fx, fy in self._face(pose, distance, 0.0, 0.3))

    # -- histogram ----------------------------------------------------------------------------------------

    def blocked(self, pose: Pose) -> np.ndarray:
        """(sectors,) bool: which world directions (sector k at angle 2 pi k / sectors) are blocked."""
        c = self.config
        n = c.sectors
        out = np.zeros(n, dtype=bool)
        if not self.points:
            return out
        pts = np.array([(p[0], p[1]) for p in self.points])
        d = pts - (pose.x, pose.y)
        r = np.hypot(d[:, 0], d[:, 1])
        goal_r = math.hypot(self.goal[0] - pose.x, self.goal[1] - pose.y)
        near = r < min(c.look_m, goal_r + c.robot_radius_m)
        if not near.any():
            return out
        r, d = r[near], d[near]
        phi = np.arctan2(d[:, 1], d[:, 0])
        grow = np.arcsin(np.clip((c.robot_radius_m + c.clearance_m) / np.maximum(r, 1e-6), 0.0, 1.0))
        angles = 2.0 * np.pi * np.arange(n) / n
        diff = np.abs((angles[None, :] - phi[:, None] + np.pi) % (2.0 * np.pi) - np.pi)
        covered: np.ndarray = np.asarray((diff <= grow[:, None] + np.pi / n).any(axis=0))
        return covered

    # -- one step -----------------------------------------------------------------------------------------

    def step(self, pose: Pose, now: float, assist: AssistStatus | None = None) -> Decision:
        """The command for now, from the memory (call :meth:`observe` with each new map first)."""
        c = self.config
        gx, gy = self.goal[0] - pose.x, self.goal[1] - pose.y
        goal_distance = math.hypot(gx, gy)
        if goal_distance <= c.goal_tolerance_m:
            return Decision(0.0, 0.0, "arrived", goal_distance=goal_distance)
        if self.backoff_until is not None:
            if now < self.backoff_until:
                return Decision(0.0, -c.stick, "backing_off", goal_distance=goal_distance)
            self.backoff_until = None
            self._progress = None
        guard_stop = assist is not None and assist.action == "stop"
        if guard_stop and assist is not None and assist.cause == "obstacle" and assist.obstacle_m is not None:
            self.add_point_ahead(pose, assist.obstacle_m, now)
        if guard_stop and assist is not None and assist.cause == "ledge" and assist.ledge_m is not None:
            self.add_point_ahead(pose, assist.ledge_m, now)
        blocked = self.blocked(pose)
        n = c.sectors
        angles = 2.0 * np.pi * np.arange(n) / n
        goal_dir = math.atan2(gy, gx)
        free = np.flatnonzero(~blocked)
        if not free.size:
            self.previous = None
            side = -1.0 if wrap(goal_dir - pose.heading) > 0 else 1.0  # towards the goal's side
            return Decision(side * c.stick, 0.0, "boxed_in", goal_distance=goal_distance)

        def gap(a: np.ndarray, b: float) -> np.ndarray:
            return np.abs((a - b + np.pi) % (2.0 * np.pi) - np.pi)

        cost = c.goal_weight * gap(angles[free], goal_dir) + c.heading_weight * gap(angles[free], pose.heading)
        if self.previous is not None:
            cost = cost + c.previous_weight * gap(angles[free], self.previous)
        direction = float(angles[free[int(np.argmin(cost))]])
        self.previous = direction
        error = wrap(direction - pose.heading)
        # progress is watched whatever the robot does: crawling and turning by turns on the same spot (a bump it
        # cannot climb, the heading swinging across the turn threshold) is being stuck too
        if (
            self._progress is None
            or math.hypot(pose.x - self._progress.x, pose.y - self._progress.y) >= c.stuck_progress_m
        ):
            self._progress = _Progress(now, pose.x, pose.y)
        if abs(error) > math.radians(c.turn_threshold_deg):
            self._guard_stop_since = None
            if now - self._progress.since < c.stuck_s:
                return Decision(-math.copysign(c.stick, error), 0.0, "turn", direction, goal_distance,
                                int(free.size))  # fmt: skip
        if guard_stop:
            self._guard_stop_since = now if self._guard_stop_since is None else self._guard_stop_since
        else:
            self._guard_stop_since = None
        stuck = now - self._progress.since >= c.stuck_s
        held = self._guard_stop_since is not None and now - self._guard_stop_since >= c.stuck_s / 2
        if stuck or held:
            self.backoffs += 1
            self.backoff_until = now + c.backoff_s
            self._guard_stop_since = None
            self.add_point_ahead(pose, 0.5, now)  # whatever stops us is ahead
            return Decision(0.0, -c.stick, "backing_off", goal_distance=goal_distance)
        steer = max(-c.steer_max, min(c.steer_max, -c.steer_gain * error))
        return Decision(steer, c.stick, "crawl", direction, goal_distance, int(free.size))
