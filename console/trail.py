"""Where the robot has been: its trail from the true pose or a dead-reckoned estimate, and how far it drove.

Two sources, never mixed up on the screen:

- **true pose**: a simulated robot publishes its ground-truth pose on ``sim/pose`` (robot_edge/sim/
  ground_truth.py); the trail is that pose.
- **estimate**: a real robot has no position sensor. The trail is then dead-reckoned from the gait the
  robot reports it is running (``state.gait``: mode, rho3, rho4), integrated over the edge's clock with
  the speed and turn rate the simulation measured for that gait (docs/simulation.md, "stick response",
  period 2 s). It is an estimate and is always labelled so: on the real robot slip, the floor and the
  limbs' state change the speed by tens of percent (the spread over friction and stiffness in
  docs/simulation.md is 8-31 mm/s forward at full stick).

Distance driven (:func:`driven_distance`): the hub of a crawling robot sways back and forth within each
gait cycle, so the length of the raw pose path counts the sway as travel (three times the net distance in
a 30 s demo). The *cycle-averaged* path is the polyline through the first pose, the mean position over each
complete gait period, and the last pose: the sway averages out over a period, the progress does not. Net is
the straight line from the first pose to the last. ``tetra demo --headless`` reports the same two figures.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

# -- distance driven ---------------------------------------------------------------------------------------


def cycle_means(poses: Sequence[tuple[float, float, float]], period: float) -> list[tuple[float, float]]:
    """Mean (x, y) over each complete ``period`` s window of ``(t, x, y)`` poses (t increasing), from the first."""
    if not poses or period <= 0:
        return []
    means: list[tuple[float, float]] = []
    start = poses[0][0]
    sx = sy = 0.0
    n = 0
    for t, x, y in poses:
        while t - start >= period:  # the window is complete: close it (an empty one is skipped)
            if n:
                means.append((sx / n, sy / n))
            start += period
            sx = sy = 0.0
            n = 0
        sx, sy, n = sx + x, sy + y, n + 1
    return means


def driven_distance(poses: Sequence[tuple[float, float, float]], period: float) -> tuple[float, float]:
    """(cycle-averaged path length, net distance) in m of ``(t, x, y)`` poses; see the module docstring."""
    if len(poses) < 2:
        return 0.0, 0.0
    first, last = poses[0][1:3], poses[-1][1:3]
    points = [first, *cycle_means(poses, period), last]
    path = sum(math.dist(a, b) for a, b in itertools.pairwise(points))
    return path, math.dist(first, last)


# -- dead reckoning from the commanded gait ----------------------------------------------------------------

FORWARD_SPEED: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (0.04, 0.0002),
    (0.068, 0.0046),
    (0.09, 0.0148),
    (0.105, 0.0211),
    (0.12, 0.0168),
)
"""(mean rho m, forward speed m/s): the simulated robot's forward crawl against the stick at a 2 s period
(docs/simulation.md, "small sticks hardly propel"; the stick's v maps to rho one to one at sigma_max =
rho_max = 0.12)."""
BACKWARD_FACTOR = 37.0 / 16.8
"""The backward crawl is faster than the forward one: medians 37.0 and 16.8 mm/s at full stick."""
DIFFERENTIAL_TURN = math.radians(38.0 / 20.0) / 0.050
"""rad/s per m of rho3 - rho4 while crawling: stick (0.06, 0.10) gives rho3 - rho4 = 0.050 m and turned the
robot -38 degrees (median) in 20 s, clockwise (rho3 > rho4 turns right, Sec. IV-B)."""
IN_PLACE_TURN = math.radians(12.0)
"""rad/s of the in-place turn at full stick (docs/simulation.md: 8-17 deg/s; the middle of the range)."""
MAX_STEP = 0.5
"""s. A longer gap between two states (the robot was offline) is not integrated over."""


def interpolate(table: Sequence[tuple[float, float]], x: float) -> float:
    """Piecewise-linear ``table`` at ``x``, held constant beyond its ends."""
    if x <= table[0][0]:
        return table[0][1]
    for (x0, y0), (x1, y1) in itertools.pairwise(table):
        if x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return table[-1][1]


def gait_velocity(mode: str, rho3: float, rho4: float, rho_max: float = 0.12) -> tuple[float, float]:
    """(forward speed m/s in the robot's frame, turn rate rad/s anticlockwise) of a gait, estimated."""
    if mode in ("forward", "backward"):
        speed = interpolate(FORWARD_SPEED, (rho3 + rho4) / 2)
        turn = -DIFFERENTIAL_TURN * (rho3 - rho4)
        if mode == "backward":
            return -BACKWARD_FACTOR * speed, -turn  # reversing mirrors the heading change (Sec. IV-B)
        return speed, turn
    if mode in ("turn_left", "turn_right"):
        rate = IN_PLACE_TURN * min(1.0, max(rho3, rho4) / rho_max) if rho_max > 0 else 0.0
        return 0.0, rate if mode == "turn_left" else -rate
    return 0.0, 0.0  # rest, the correction manoeuvres (they right the robot, they do not drive it)


# -- the trail ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TrailPoint:
    t: float
    """s, the source's clock (simulated time or the edge's clock)."""
    x: float
    y: float
    heading: float
    """rad, anticlockwise from +x."""


class Trail:
    """The robot's trail, from true poses (:meth:`add_pose`) or dead reckoning (:meth:`add_gait`).

    A true pose wins: gait updates are ignored while true poses keep coming (for ``TRUE_POSE_HOLD`` s of
    the edge's clock), and the estimate carries on from the last true pose when they stop.
    """

    TRUE_POSE_HOLD = 1.0
    """s. After this long without a true pose the trail is dead-reckoned again."""

    def __init__(self, period: float = 2.0, maxlen: int = 4000) -> None:
        self.period = period
        self.points: deque[TrailPoint] = deque(maxlen=maxlen)
        self.source = "none"
        """"true pose", "estimate" or "none" (nothing received yet)."""
        self._last_gait_time: float | None = None
        self._last_true_at: float | None = None  # edge time of the gait update when the last true pose came
        self._latest_gait_time: float | None = None

    def clear(self) -> None:
        self.points.clear()
        self.source = "none"
        self._last_gait_time = self._last_true_at = None

    def add_pose(self, t: float, x: float, y: float, heading: float) -> None:
        """A true pose (simulated time ``t``); a pose older than the last one is a restarted simulation."""
        if self.points and self.source == "true pose" and t < self.points[-1].t:
            self.clear()
        if self.points and self.source == "true pose" and t == self.points[-1].t:
            return
        if self.source != "true pose":
            self.points.clear()  # the estimate so far is replaced by the truth
        self.source = "true pose"
        self.points.append(TrailPoint(t, x, y, heading))
        self._last_true_at = self._latest_gait_time

    def add_gait(self, t: float, mode: str, rho3: float, rho4: float, rho_max: float = 0.12) -> None:
        """The gait the robot reports at edge time ``t``: dead-reckon from it unless true poses are coming."""
        self._latest_gait_time = t
        previous, self._last_gait_time = self._last_gait_time, t
        if self.source == "true pose":
            if self._last_true_at is not None and t - self._last_true_at <= self.TRUE_POSE_HOLD:
                return
            self.source = "estimate"  # true poses stopped: carry on from the last one
        if self.source == "none":
            self.source = "estimate"
            self.points.append(TrailPoint(t, 0.0, 0.0, 0.0))
            return
        if previous is None or not 0 < t - previous <= MAX_STEP:
            return
        dt = t - previous
        speed, turn = gait_velocity(mode, rho3, rho4, rho_max)
        last = self.points[-1]
        heading = last.heading + turn * dt
        mid = last.heading + turn * dt / 2
        x, y = last.x + speed * dt * math.cos(mid), last.y + speed * dt * math.sin(mid)
        if speed == 0 and turn == 0:
            self.points[-1] = TrailPoint(t, last.x, last.y, last.heading)  # standing still: no new point
        else:
            self.points.append(TrailPoint(t, x, y, heading))

    def distances(self) -> tuple[float, float]:
        """(cycle-averaged path, net) in m; see :func:`driven_distance`."""
        return driven_distance([(p.t, p.x, p.y) for p in self.points], self.period)
