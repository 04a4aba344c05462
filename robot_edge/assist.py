"""Assisted teleoperation on the edge: the speed guard and the ledge guard (beyond the paper, issue 19).

The operator's choice, always visible. With ``[assist] enabled = true`` the edge can guard the forward crawl; the
lease holder's intents switch the guards on or off (``assist``: true, false, or absent for the edge's default
``assist.engaged``), and the state's ``assist`` map says every tick whether they act and why (docs/protocol.md).

Where it runs. The control loop applies :meth:`AssistGuard.command` to the holder's accepted stick, before the
closed-loop controllers (robot_edge/steering.py) and the gait core (docs/safety.md section 14). It only ever takes
away forward motion: it scales the stick's forward part, never the turn, never a backward crawl, never a manoeuvre,
and the e-stop, watchdog and lease come first as always. What it sees comes from the vision worker's thread through
a :class:`HazardHolder` (the newest map's obstacles above the floor and its ledge, robot_edge/vision/floor.py): the
tick reads one reference, no lock.

The speed guard. ``d`` is the ground distance of the nearest obstacle in the direction of travel (the map's
``ahead`` record: the vision's corridor of the robot's width along the commanded direction of travel). The forward
part of the stick beyond the dead zone ``D`` is scaled by

    s(d) = creep_scale + (1 - creep_scale) clamp((d - stop_distance_m) / (slow_distance_m - stop_distance_m), 0, 1)
           for d > stop_distance_m, and 0 at or below it;
    sigma_y' = D + (sigma_y - D) s(d)   for sigma_y > D (forward crawl), else unchanged,

so the crawl radius (eq. 10: ``v - D`` on a straight stick) falls linearly from the stick's to ``creep_scale`` of it
between the two distances, and to nothing at ``stop_distance_m``: the stick's forward part is then the dead zone,
the gait core rests, or turns in place if the stick also has a turn (eq. 10 and Fig. 5: ``|sigma_y| <= D`` is the
in-place turn), so turning away stays free. Once stopped, the crawl stays stopped until the obstacle is
``resume_margin_m`` beyond the stop distance (or gone): without that margin the gait's sway and the vision's
centimetre scatter about the stop distance would start and stop a robot held at full stick over and over. The
creep keeps the robot moving up to the stop distance: a crawl
radius falling to nothing would make it approach the stop distance ever more slowly, and small sticks hardly
propel the simulated robot at all (docs/simulation.md: 0.2 mm/s at stick 0.04, 4.6 mm/s at 0.068).
A backward stick is never touched (the camera looks ahead only; backing away is what the operator should do).

Too near to see. The vision ignores the floor nearer than ``vision.obstacle_min_range_m`` (0.3 m: the robot's own
forward limb), and objects at the image's sides are often missed within 0.5 m (docs/vision.md). So an obstacle
that was in the corridor nearer than ``hold_near_m`` and then vanishes from fresh maps is *held*, not forgotten, and
taken to be at the stop distance (the edge has no odometry to tell how much nearer it has come since): the forward
crawl stops. A held obstacle (or ledge) is released once the robot has turned in place or backed for ``release_s``
in all since it was last seen (or a fresh map sees it again, which replaces it).

The ledge guard. When the map says the floor ahead ends (``ledge_m``, the vision's corridor), the same ramp applies
between ``ledge_slow_m`` and ``ledge_stop_m``: the forward crawl stops short of the edge. The operator overrides it
on purpose with ``ledge_override`` in the intents, held (the deliberate fall of Fig. 9); the speed guard still
applies during an override.

Blind. No map yet (or no camera), the newest one older than ``vision_timeout_s``, an uncalibrated camera (the
nominal camera's depth is approximate; ``require_calibration``), or no floor model (the camera's limb is not on top
after a remap): the guards cannot see. The state says which (``cause``) and, by ``when_blind``, the forward part is
limited to ``blind_scale`` (``limit``, the default) or the guards stand aside (``aside``).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from typing import Annotated, ClassVar, Literal

from common.config import ConfigError, Section, between
from common.gait import GaitCommand
from common.protocol import AssistStatus, Intent
from robot_edge.vision.floor import FloorResult

BlindPolicy = Literal["limit", "aside"]


class AssistConfig(Section, frozen=True):
    """``[assist]``: the speed and ledge guards (robot_edge/assist.py, docs/safety.md section 14)."""

    SECTION: ClassVar[str] = "assist"

    enabled: bool = False
    """The guards are available on this robot (and the state carries ``assist``). Off: the edge is as before."""
    engaged: bool = True
    """The guards are on when the holder's intents do not say (``assist`` absent); an intent's true or false wins."""
    slow_distance_m: Annotated[float, between(0.05, 10.0, "m")] = 0.9
    """m. Ground distance of the nearest obstacle in the direction of travel below which the forward part of the
    stick is scaled down (from the point below the camera, as the map's obstacles)."""
    creep_scale: Annotated[float, between(0.0, 1.0)] = 0.55
    """Factor on the forward part just beyond the stop distance (0.55 of full stick's 0.11 beyond the dead zone is
    stick 0.07, about 5 mm/s in the simulation against 17 at full stick)."""
    stop_distance_m: Annotated[float, between(0.0, 10.0, "m")] = 0.45
    """m. At or below this distance the forward crawl stops. Keep it above ``vision.obstacle_min_range_m`` (0.3 m)
    plus the distance the robot needs to stop (docs/benchmarks.md, "Assisted driving and the pilot")."""
    resume_margin_m: Annotated[float, between(0.0, 1.0, "m")] = 0.05
    """m. Once a guard has stopped the forward crawl, it stays stopped until the hazard is this much beyond its stop
    distance (or is gone): the gait's sway and the vision's centimetre scatter must not make a stopped robot creep
    on and stop again, over and over."""
    ledge_guard: bool = True
    """Stop the forward crawl short of a ledge (the floor ahead ends), unless the operator overrides it."""
    ledge_slow_m: Annotated[float, between(0.05, 10.0, "m")] = 0.8
    """m. Ledge distance below which the forward part is scaled down."""
    ledge_stop_m: Annotated[float, between(0.0, 10.0, "m")] = 0.5
    """m. Ledge distance at or below which the forward crawl stops (the robot's front limb reaches about 0.23 m
    ahead of its centre; the ledge distance is measured from the point below the camera, near the centre)."""
    hold_near_m: Annotated[float, between(0.0, 10.0, "m")] = 0.6
    """m. An obstacle or ledge last seen in the corridor nearer than this that vanishes from the maps is held (it went
    below the camera's near range or to the image's side), taken to be at the stop distance: the crawl stops."""
    release_s: Annotated[float, between(0.0, 600.0, "s")] = 2.0
    """s. A held obstacle or ledge is released after the robot turned in place or backed for this long in all."""
    vision_timeout_s: Annotated[float, between(0.01, 60.0, "s")] = 0.5
    """s. A newest map older than this (its capture time, edge clock) makes the guards blind."""
    require_calibration: bool = True
    """An uncalibrated camera (the paper's nominal one: approximate depth) makes the guards blind."""
    when_blind: BlindPolicy = "limit"
    """``limit``: the forward part is limited to ``blind_scale`` while blind; ``aside``: the guards stand aside."""
    blind_scale: Annotated[float, between(0.0, 1.0)] = 0.3
    """Factor on the forward part while blind with ``when_blind = "limit"`` (0: no forward crawl while blind)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.stop_distance_m >= self.slow_distance_m:
            raise ConfigError(f"assist.stop_distance_m = {self.stop_distance_m!r}: must be below "
                              f"assist.slow_distance_m ({self.slow_distance_m!r})")  # fmt: skip
        if self.ledge_stop_m >= self.ledge_slow_m:
            raise ConfigError(f"assist.ledge_stop_m = {self.ledge_stop_m!r}: must be below "
                              f"assist.ledge_slow_m ({self.ledge_slow_m!r})")  # fmt: skip


@dataclass(frozen=True, slots=True)
class Hazards:
    """What one map says for the guards (from the vision worker's thread)."""

    capture_time: float
    """s, edge monotonic clock: when the frame was captured."""
    floor: FloorResult | None
    """The floor analysis, None without a floor model (the camera's limb is not on top)."""
    calibrated: bool
    """Whether the camera is calibrated (the map header's flag 1)."""


class HazardHolder:
    """The newest :class:`Hazards`, handed from the vision worker to the control loop (one reference swap)."""

    def __init__(self) -> None:
        self._latest: Hazards | None = None
        self._lock = threading.Lock()  # writers only; the reader takes the reference as it is
        self.published = 0

    def publish(self, capture_time: float, floor: FloorResult | None, calibrated: bool) -> None:
        """A map was analysed (the vision worker's thread)."""
        with self._lock:
            self._latest = Hazards(float(capture_time), floor, bool(calibrated))
            self.published += 1

    def latest(self) -> Hazards | None:
        """The newest hazards, None before the first map."""
        return self._latest


def ramp(distance: float, stop: float, slow: float, creep: float) -> float:
    """The guards' factor: 1 at or beyond ``slow``, ``creep`` just beyond ``stop``, linear between, 0 at or below
    ``stop`` (m, m, m, 1)."""
    if distance <= stop:
        return 0.0
    if distance >= slow:
        return 1.0
    return creep + (1.0 - creep) * (distance - stop) / (slow - stop)


class _Track:
    """One hazard ahead (obstacle or ledge) as the maps saw it, held once too near to be seen."""

    def __init__(self) -> None:
        self.distance: float | None = None
        self.held = False

    def update(self, seen: float | None, hold_near: float) -> None:
        if seen is not None:
            self.distance, self.held = seen, False
        elif self.distance is not None and self.distance < hold_near:
            self.held = True  # vanished while near: keep it
        else:
            self.distance, self.held = None, False

    def release(self) -> None:
        if self.held:
            self.distance, self.held = None, False


class AssistGuard:
    """The speed and ledge guards (module docstring). ``command`` each driving tick; ``status`` for the state."""

    def __init__(self, config: AssistConfig, hazards: HazardHolder | None, dead_zone: float) -> None:
        self.config = config
        self.hazards = hazards
        self.dead_zone = dead_zone
        self.engaged = config.engaged
        self.obstacle = _Track()
        self.ledge = _Track()
        self._stopped: dict[str, bool] = {"obstacle": False, "ledge": False}
        """Whether each guard stopped the forward crawl on its last word (the resume margin applies)."""
        self._seen_capture: float | None = None
        self._away_s = 0.0
        self._status = AssistStatus(engaged=config.engaged, action="none" if config.engaged else "off")
        self._notice: str | None = None
        self._noticed: tuple[str, str | None] = ("none", None)

    # -- what the maps say ------------------------------------------------------------------------------

    def _observe(self, now: float) -> tuple[str | None, float | None]:
        """Take in a new map if there is one; the blind cause (None: the guards can see) and the map's age."""
        latest = self.hazards.latest() if self.hazards is not None else None
        if latest is None:
            return "no_vision", None
        age = max(0.0, now - latest.capture_time)
        if latest.capture_time != self._seen_capture:
            self._seen_capture = latest.capture_time
            floor = latest.floor
            if floor is not None:
                ahead = floor.obstacles[floor.ahead_index] if 0 <= floor.ahead_index < len(floor.obstacles) else None
                self.obstacle.update(None if ahead is None else float(ahead.distance_m), self.config.hold_near_m)
                ledge = None if math.isnan(floor.ledge_m) else float(floor.ledge_m)
                self.ledge.update(ledge, self.config.hold_near_m)
                if ahead is not None or ledge is not None:
                    self._away_s = 0.0  # seen again: a hold starts afresh from here
        if age > self.config.vision_timeout_s:
            return "stale_vision", age
        if self.config.require_calibration and not latest.calibrated:
            return "uncalibrated", age
        if latest.floor is None:
            return "no_floor_model", age
        return None, age

    # -- one tick -----------------------------------------------------------------------------------------

    def command(self, command: GaitCommand, intent: Intent, now: float, dt: float) -> GaitCommand:
        """The command to send instead of ``command`` (the holder's stick as accepted), and the status updated."""
        c, dz = self.config, self.dead_zone
        self.engaged = c.engaged if intent.assist is None else intent.assist
        blind, age = self._observe(now)
        sx, sy = command.sigma_x, command.sigma_y
        if command.manoeuvre is None and (sy < -dz or (abs(sy) <= dz and abs(sx) > dz)):
            self._away_s += dt  # backing or turning in place: what releases a held hazard
            if self._away_s >= c.release_s - 1e-6:  # (1e-6 s: the sum of dt rounds)
                self.obstacle.release()
                self.ledge.release()
        obstacle_m, ledge_m = self.obstacle.distance, self.ledge.distance
        # a held hazard is taken to be at the stop distance: it may be much nearer by now
        obstacle_eff = None if obstacle_m is None else (min(obstacle_m, c.stop_distance_m) if self.obstacle.held
                                                        else obstacle_m)  # fmt: skip
        ledge_eff = None if ledge_m is None else min(ledge_m, c.ledge_stop_m) if self.ledge.held else ledge_m
        if not self.engaged:
            self._status = AssistStatus(engaged=False, action="off", obstacle_m=obstacle_m, ledge_m=ledge_m,
                                        vision_age=age, reason="assistance off")  # fmt: skip
            return command
        forward = command.manoeuvre is None and sy > dz
        scale, cause, action, reason = 1.0, None, "none", None
        if blind is not None:
            if c.when_blind == "aside":
                action, cause, reason = "aside", blind, f"{_BLIND_TEXT[blind]}: guards stand aside"
            else:
                scale, action, cause = c.blind_scale, "limit", blind
                reason = f"{_BLIND_TEXT[blind]}: forward limited to {100 * c.blind_scale:.0f} %"
        else:
            if obstacle_eff is not None:
                s = self._held_ramp("obstacle", obstacle_eff, c.stop_distance_m, c.slow_distance_m)
                if s < scale:
                    scale, cause = s, "obstacle"
            else:
                self._stopped["obstacle"] = False
            if c.ledge_guard and ledge_eff is not None:
                s = self._held_ramp("ledge", ledge_eff, c.ledge_stop_m, c.ledge_slow_m)
                if s < scale:
                    if intent.ledge_override:
                        action, reason = "override", f"ledge {ledge_m:.2f} m ahead: overridden by the operator"
                    else:
                        scale, cause = s, "ledge"
            else:
                self._stopped["ledge"] = False
            if cause is not None:
                action = "stop" if scale == 0.0 else "slow"
                where = obstacle_m if cause == "obstacle" else ledge_m
                held = (self.obstacle if cause == "obstacle" else self.ledge).held
                verb = "forward crawl stopped" if scale == 0.0 else f"forward {100 * scale:.0f} %"
                reason = f"{cause} {where:.2f} m ahead{' (held: too near to see)' if held else ''}: {verb}"
        if not forward and action in ("slow", "stop", "limit"):
            reason = f"{reason} (not crawling forward: nothing to limit)"
        self._status = AssistStatus(engaged=True, action=action, cause=cause, scale=scale, obstacle_m=obstacle_m,
                                    ledge_m=ledge_m, vision_age=age, reason=reason)  # fmt: skip
        if forward and (action, cause) != self._noticed and action in ("stop", "limit", "aside", "override"):
            self._notice = f"assist: {reason}"  # once per change, for every console (also those without `assist`)
        self._noticed = (action, cause) if forward else self._noticed
        if not forward or scale >= 1.0:
            return command
        return replace(command, sigma_y=dz + (sy - dz) * scale if scale > 0.0 else 0.0)

    def _held_ramp(self, guard: str, distance: float, stop: float, slow: float) -> float:
        """:func:`ramp` with the resume margin: 0 while a stopped guard's hazard is within ``stop`` plus the
        margin, so a stopped crawl does not start again at a centimetre's change."""
        s = ramp(distance, stop, slow, self.config.creep_scale)
        if self._stopped[guard] and distance <= stop + self.config.resume_margin_m:
            s = 0.0
        self._stopped[guard] = s == 0.0
        return s

    def take_notice(self) -> str | None:
        """An operator notice when a guard started to stop or limit the forward crawl (once per change), or None."""
        notice, self._notice = self._notice, None
        return notice

    def status(self, now: float) -> AssistStatus:
        """What the guards did on the last driving tick, with the newest map's age at ``now`` (for the state)."""
        latest = self.hazards.latest() if self.hazards is not None else None
        age = None if latest is None else max(0.0, now - latest.capture_time)
        return replace(self._status, vision_age=age)


_BLIND_TEXT = {
    "no_vision": "no map from the camera",
    "stale_vision": "vision stale",
    "uncalibrated": "camera not calibrated",
    "no_floor_model": "no floor model (camera limb not on top, or floor removal off)",
}
