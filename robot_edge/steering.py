"""Closed-loop controllers on the edge, beyond the paper (its conclusion's "adaptive stability control").

Both are optional, off unless an IMU is configured and the ``[steering]`` table switches them on; the operator sees
which run in the state (``gait.controllers``). Each tick the control loop hands them the stick command it would
send open-loop and the newest IMU sample; they return the command to send instead. Pure logic (no I/O, no clock):
the caller passes the sample and dt, so tests drive them tick by tick.

Yaw-rate tracking (:class:`YawRateController`). While crawling, the stick's x is a yaw-rate command instead of the
eq. (10) radius difference: full stick is ``yaw_rate_max`` (stick right: clockwise going forward, anti-clockwise
reversing, as the open-loop map), and the crawl runs straight (``sigma_x = 0``: both rear radii ``|sigma_y| - D``)
with a trim ``GaitCommand.turn_trim`` (+ on Limb3, - on Limb4): a feedforward from the commanded rate plus a PI on
the heading error against a reference that advances at the commanded rate, so the rate's error vanishes on average.
With the stick straight (``|sigma_x| <= D``) the reference stands still: heading hold, from the heading the robot
had when the stick came straight. The body yaws back and forth by about 13 degrees every gait cycle, so the
controller looks only at whole cycles: heading and reference are compared as their means over the last gait
period. In-place turns (stick on the x axis) and manoeuvres pass through unchanged.

Roll stabilisation (:class:`RollStabiliser`). The crawl rolls the body about 24 degrees each way every cycle: the
rear limbs run half a cycle apart and lift it on the left, then on the right (docs/simulation.md "Closed loop").
Once a crawl rolls past ``roll_limit`` the straight crawl switches to in-phase rear limbs (``GaitCommand.in_phase``:
role Limb4's phase onto Limb3's, each the other's mirror image, so the body pitches instead of rolling; the CoG shift
off when it was "auto") until the crawl stops; a turning crawl keeps the paper's phases (the in-phase crawl hardly
answers a radius difference), and so, while the in-phase crawl runs, the yaw controller's trim is suspended. Limb1,
the body limb on top, also bends against the measured roll: ``GaitCommand.roll_bend = -(roll_gain * roll +
roll_rate_gain * roll rate)``, towards the high side (a roll to the left, left side low, bends it right), limited to
``roll_reach`` (alone it leaves the roll as it is: session 4's measurement).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import Annotated, ClassVar

import numpy as np

from common.config import Section, between
from common.gait import RADIUS_RATIO_MIN, GaitCommand
from common.protocol import CONTROLLERS
from common.remap import ORIENTATIONS
from robot_edge.imu.base import ImuSample

_TWO_PI = 2.0 * math.pi


class SteeringConfig(Section, frozen=True):
    """``[steering]``: which closed-loop controllers run (they need an ``[imu]``) and their gains."""

    SECTION: ClassVar[str] = "steering"

    yaw_rate: bool = False
    """Yaw-rate tracking and heading hold while crawling."""
    roll: bool = False
    """Roll stabilisation with Limb1."""
    yaw_rate_max: Annotated[float, between(0.0, 2.0, "rad/s", lo_open=True)] = math.radians(1.5)
    """rad/s. Yaw rate commanded at full stick x. 1.5 deg/s is within what the trim can give at full forward stick
    over the spread (at the slow corner, period 3 s, about 1.6-2 deg/s; docs/simulation.md "Closed loop")."""
    yaw_feedforward: Annotated[float, between(0.0, 10.0, "m cycle/rad")] = 0.3
    """m per (rad per gait cycle). Trim for a commanded turn before any error: the commanded rate times the period
    times this (the inverse of the open-loop turn per cycle per metre of trim, docs/simulation.md)."""
    yaw_kp: Annotated[float, between(0.0, 10.0, "m/rad")] = 1.0
    """m/rad. Proportional gain from the heading error (reference minus heading, cycle means) to the trim: 17 mm of
    trim per degree. High, because the simulated crawl hardly answers a trim of less than about 10 mm once it has
    been turning (its yaw rate then carries a bias of a few tenths of a degree per second that depends on what it did
    before), so a small heading error must already ask for a trim that it answers."""
    yaw_ki: Annotated[float, between(0.0, 10.0, "m/rad")] = 0.02
    """m/rad per gait cycle. Integral gain: the trim grows by this times the heading error every period (it takes up
    the crawl's bias, so that the heading error, not only the rate's, goes to zero)."""
    heading_error_max: Annotated[float, between(0.0, 3.2, "rad", lo_open=True)] = math.radians(10.0)
    """rad. Largest heading error the loop carries: a robot that falls further behind (or ahead of) the reference
    drags it along, so after a saturated stretch it turns at the commanded rate again instead of catching up."""
    trim_max: Annotated[float, between(0.0, 0.12, "m")] = 0.04
    """m. Largest trim (each rear radius moves by at most this)."""
    roll_gain: Annotated[float, between(0.0, 10.0, "m/rad")] = 0.25
    """m/rad. Limb1's sideways bend per radian of roll."""
    roll_rate_gain: Annotated[float, between(0.0, 10.0, "m s/rad")] = 0.02
    """m s/rad. Its bend per rad/s of roll rate (damping)."""
    roll_reach: Annotated[float, between(0.0, 0.12, "m")] = 0.10
    """m. Largest sideways bend of Limb1's tip."""
    roll_limit: Annotated[float, between(0.0, 1.6, "rad")] = math.radians(8.0)
    """rad. A crawl that rolls past this is switched to in-phase rear limbs (GaitCommand.in_phase, over one period)
    until it stops (the paper's crawl rolls about 24 degrees each way; 0: never switch)."""
    max_age: Annotated[float, between(0.0, 10.0, "s", lo_open=True)] = 0.1
    """s. An IMU sample older than this (edge clock) switches the controllers to open loop until a fresh one."""

    @property
    def configured(self) -> tuple[str, ...]:
        """The controllers switched on, in the state's order ("yaw_rate", "roll")."""
        return tuple(name for name in CONTROLLERS if getattr(self, name))


def _role_rotation(sample: ImuSample, orientation: int) -> np.ndarray:
    """R_world_role: the body rotation times the orientation's g (common.remap), the frame the gaits mean."""
    rotation: np.ndarray = sample.rotation() @ ORIENTATIONS[orientation].rotation
    return rotation


class _CycleWindow:
    """Running mean of a signal over the last ``period`` seconds of samples (the gait cycle)."""

    def __init__(self) -> None:
        self.items: deque[tuple[float, float]] = deque()
        self.total = 0.0

    def add(self, t: float, value: float, period: float) -> None:
        self.items.append((t, value))
        self.total += value
        while self.items and self.items[0][0] <= t - period:
            self.total -= self.items.popleft()[1]

    def full(self, t: float, period: float) -> bool:
        return bool(self.items) and self.items[0][0] <= t - period + 0.1 * period

    @property
    def mean(self) -> float:
        return self.total / len(self.items) if self.items else 0.0

    def clear(self) -> None:
        self.items.clear()
        self.total = 0.0


class YawRateController:
    """Yaw-rate tracking and heading hold (see the module docstring).

    A heading reference advances at the commanded rate (it stands still with the stick straight: heading hold); the
    trim is a feedforward from the commanded rate plus a PI on the reference's cycle mean minus the heading's cycle
    mean (both over the same last period, so both lag alike and the body's swing within a cycle averages out). A
    loop on the heading rather than on the rate makes the rate's error vanish on average: whatever heading the robot
    loses it must make up. When the stick comes back straight the reference is re-anchored on the heading, so the
    robot stops turning where it is instead of catching up a lag.

    The trim is kept within ``trim_max`` and within what keeps the weaker rear radius at least
    :data:`common.gait.RADIUS_RATIO_MIN` of the stronger (below that ratio the simulated robot turns the wrong way:
    docs/simulation.md "Steering"), which the straight crawl's radius ``|sigma_y| - D`` gives.
    """

    def __init__(self, config: SteeringConfig, dead_zone: float, sigma_max: float) -> None:
        self.config = config
        self.dead_zone = dead_zone
        self.sigma_max = sigma_max
        self.rate = _CycleWindow()
        self.heading_mean = _CycleWindow()
        self.reference_mean = _CycleWindow()
        self.heading = 0.0
        """rad. Unwrapped heading of the role frame, from the IMU's orientation."""
        self.commanded = 0.0
        """rad. The commanded rate integrated since the start (the reference without its anchor)."""
        self.anchor: float | None = None
        """rad. Reference = :attr:`commanded` + anchor (None until the first whole cycle of samples)."""
        self._last_heading: float | None = None
        self._last_time: float | None = None
        self._turning = False
        self.integral = 0.0
        """rad s. Integral of the heading error."""
        self.command_rate = 0.0
        """rad/s. The yaw rate asked for on the last tick."""
        self.measured_rate = 0.0
        """rad/s. The cycle-mean yaw rate on the last tick."""
        self.error = 0.0
        """rad. Cycle-mean reference minus cycle-mean heading on the last tick."""
        self.trim = 0.0

    @property
    def hold(self) -> float | None:
        """rad. The heading held while the stick is straight (None while turning or not crawling)."""
        if self.anchor is None or self._turning:
            return None
        return self.commanded + self.anchor

    def observe(self, sample: ImuSample, orientation: int, period: float) -> None:
        """Feed one IMU sample (each new sample once)."""
        if self._last_time is not None and sample.time <= self._last_time:
            return
        r = _role_rotation(sample, orientation)
        h = math.atan2(float(r[1, 0]), float(r[0, 0]))
        if self._last_heading is not None:
            self.heading += (h - self._last_heading + math.pi) % _TWO_PI - math.pi
        self._last_heading = h
        yaw_rate = float(sample.rotation()[2] @ sample.gyro)  # world-vertical component of the hub's rate
        self._last_time = sample.time
        self.rate.add(sample.time, yaw_rate, period)
        self.heading_mean.add(sample.time, self.heading, period)
        self.reference_mean.add(sample.time, self.commanded, period)

    def reset(self) -> None:
        self.integral = 0.0
        self.anchor = None
        self.trim = 0.0
        self._turning = False

    def trim_limit(self, sigma_y: float) -> float:
        """m. Largest |trim| for the straight crawl at ``sigma_y``: ``trim_max``, and the radius ratio's bound."""
        mean = max(0.0, abs(sigma_y) - self.dead_zone)  # eq. (10) with sigma_x = 0: both rear radii
        ratio = RADIUS_RATIO_MIN
        return min(self.config.trim_max, mean * (1.0 - ratio) / (1.0 + ratio))

    def command(self, command: GaitCommand, dt: float, period: float) -> GaitCommand:
        """The command to send instead of ``command`` (open loop unless crawling)."""
        c, dz = self.config, self.dead_zone
        sx, sy = command.sigma_x, command.sigma_y
        if command.manoeuvre is not None or abs(sy) <= dz or self._last_time is None:
            self.reset()
            return command
        forward = 1.0 if sy > 0.0 else -1.0
        turning = abs(sx) > dz
        if turning:
            level = min(1.0, (abs(sx) - dz) / (self.sigma_max - dz))
            # stick right: clockwise going forward, anti-clockwise reversing (docs/simulation.md)
            wanted = -forward * math.copysign(level * c.yaw_rate_max, sx)
        else:
            wanted = 0.0
        self.commanded += wanted * dt
        if not self.heading_mean.full(self._last_time, period):
            # less than one cycle of samples since the start: crawl straight, no trim yet
            self.anchor = None
            return replace(command, sigma_x=0.0, turn_trim=0.0)
        if self.anchor is None or (self._turning and not turning):  # start, or the stick came straight: hold here
            self.anchor = self.heading_mean.mean - self.reference_mean.mean
            self.integral = 0.0  # what it held was the deficit of the turn
        self._turning = turning
        error = self.reference_mean.mean + self.anchor - self.heading_mean.mean
        if abs(error) > c.heading_error_max:  # a robot that cannot follow drags the reference along (no catch-up)
            excess = error - math.copysign(c.heading_error_max, error)
            self.anchor -= excess
            error -= excess
        # + trim turns a forward crawl clockwise and a backward one anti-clockwise
        plant_sign = -forward
        limit = self.trim_limit(sy)
        integral = self.integral + error * dt
        if c.yaw_ki > 0.0 and limit > 0.0:
            bound = limit * period / c.yaw_ki
            integral = max(-bound, min(bound, integral))
        trim = plant_sign * (c.yaw_feedforward * wanted * period + c.yaw_kp * error + c.yaw_ki * integral / period)
        if abs(trim) > limit:  # saturated: keep the integral from winding up further
            trim = math.copysign(limit, trim)
        else:
            self.integral = integral
        self.command_rate, self.measured_rate, self.error, self.trim = wanted, self.rate.mean, error, trim
        return replace(command, sigma_x=0.0, turn_trim=trim)


class RollStabiliser:
    """Roll stabilisation (see the module docstring): Limb1 bends against the measured roll, and a crawl that rolls
    past ``roll_limit`` is switched to in-phase rear limbs until it stops."""

    def __init__(self, config: SteeringConfig, dead_zone: float = 0.01) -> None:
        self.config = config
        self.dead_zone = dead_zone
        self.roll = 0.0
        """rad. Lean of the role Limb1's axis to the left of the heading (the Trial's roll), last sample."""
        self.roll_rate = 0.0
        self.bend = 0.0
        self.in_phase = False
        """True once the crawl rolled past ``roll_limit``: the rear limbs run in phase until the crawl stops."""
        self.switches = 0
        """How many times a crawl was switched to in-phase rear limbs."""
        self._last: tuple[float, float] | None = None

    def observe(self, sample: ImuSample, orientation: int) -> None:
        if self._last is not None and sample.time <= self._last[0]:
            return
        r = _role_rotation(sample, orientation)
        up = r[:, 2]
        heading = math.atan2(float(r[1, 0]), float(r[0, 0]))
        across = -math.sin(heading) * float(up[0]) + math.cos(heading) * float(up[1])
        roll = math.atan2(across, float(up[2]))
        if self._last is not None:
            self.roll_rate = (roll - self._last[1]) / (sample.time - self._last[0])
        self._last = (sample.time, roll)
        self.roll = roll

    def update(self, command: GaitCommand) -> bool:
        """Latch (or release) the in-phase crawl for ``command``; True if it applies to it: the crawl rolled past
        the limit and the stick is straight (the in-phase crawl hardly answers a radius difference, so a turn runs
        the paper's crawl, docs/simulation.md "Closed loop")."""
        c = self.config
        if command.manoeuvre is not None or self._last is None or abs(command.sigma_y) <= self.dead_zone:
            self.in_phase = False  # not crawling (rest, an in-place turn): the next crawl starts as the paper's
        elif not self.in_phase and 0.0 < c.roll_limit < abs(self.roll):
            self.in_phase = True
            self.switches += 1
        return self.in_phase and abs(command.sigma_x) <= self.dead_zone

    def command(self, command: GaitCommand, applies: bool | None = None) -> GaitCommand:
        """The command with Limb1's bend and, where it applies, the in-phase crawl. ``applies``: what :meth:`update`
        said of the operator's stick this tick (the yaw controller may have rewritten ``command``'s)."""
        if applies is None:
            applies = self.update(command)
        if command.manoeuvre is not None or self._last is None:
            self.bend = 0.0
            return command
        c = self.config
        bend = -(c.roll_gain * self.roll + c.roll_rate_gain * self.roll_rate)
        self.bend = max(-c.roll_reach, min(c.roll_reach, bend))
        if not applies:
            return replace(command, roll_bend=self.bend)
        cog = "off" if command.cog_shift == "auto" else command.cog_shift  # the in-phase crawl is faster without
        return replace(command, roll_bend=self.bend, in_phase=1.0, cog_shift=cog)


class Steering:
    """Both controllers behind one call for the control loop: ``command(command, sample, age, dt, orientation,
    allowed)``.

    ``age`` (s) is how old the newest IMU sample is on the edge's clock; past ``max_age`` (or with no sample) the
    command goes out open-loop and :attr:`active` lists nothing, so the state shows the loop is open.
    """

    def __init__(self, config: SteeringConfig, dead_zone: float, sigma_max: float, period: float) -> None:
        self.config = config
        self.period = period
        self.yaw = YawRateController(config, dead_zone, sigma_max) if config.yaw_rate else None
        self.roll = RollStabiliser(config, dead_zone) if config.roll else None
        self.active: tuple[str, ...] = ()
        """The controllers that shaped the last command ("yaw_rate", "roll")."""

    @property
    def configured(self) -> tuple[str, ...]:
        return tuple(name for name, on in (("yaw_rate", self.yaw), ("roll", self.roll)) if on is not None)

    def command(
        self,
        command: GaitCommand,
        sample: ImuSample | None,
        age: float | None,
        dt: float,
        orientation: int,
        allowed: tuple[str, ...] | None = None,
    ) -> GaitCommand:
        """The command to send. ``allowed`` (the operator's intent ``controllers``; None: all) switches configured
        controllers off; one switched off starts afresh (no integral, no held heading) when switched on again."""
        stale = sample is None or age is None or age > self.config.max_age
        yaw = self.yaw if self.yaw is not None and (allowed is None or "yaw_rate" in allowed) else None
        roll = self.roll if self.roll is not None and (allowed is None or "roll" in allowed) else None
        if self.yaw is not None and (stale or yaw is None):
            self.yaw.reset()
        if stale:
            self.active = ()
            return command
        assert sample is not None
        active: list[str] = []
        if self.yaw is not None:
            self.yaw.observe(sample, orientation, self.period)  # the cycle windows stay full while switched off
        if self.roll is not None:
            self.roll.observe(sample, orientation)
        in_phase = roll.update(command) if roll is not None else False  # decided on the operator's stick
        if yaw is not None and in_phase:
            yaw.reset()  # the straight in-phase crawl: a trim would only disturb it (it hardly steers)
            yaw = None
        if yaw is not None:
            out = yaw.command(command, dt, self.period)
            if out is not command:
                active.append("yaw_rate")
            command = out
        if roll is not None:
            out = roll.command(command, in_phase)
            if out is not command:
                active.append("roll")
            command = out
        self.active = tuple(active)
        return command
