"""The fixed-rate control loop: newest valid intent -> gait core -> safety filter -> regulator write.

Threads and hand-over. Zenoh callbacks (their own threads) call :meth:`Inbox.offer` with the raw payload,
the edge's receive time and the console id of the key it arrived on: an e-stop request in it is noted
first, before any other check (a rejected intent's e-stop is never lost); then it decodes and validates
(common.protocol), checks the message's console id against the key's, orders by sequence
(:class:`robot_edge.safety.SequenceGate`), counts rejections, and stores the intent in a per-console
slot that keeps only the newest (plus whether any superseded one pressed reset). Puts on the e-stop key
go to :meth:`Inbox.offer_estop`, which notes the request whatever the payload. That takes microseconds
and never blocks on anything but a short lock, so a flood of garbage cannot stall a callback, and
nothing the network does can make the loop wait: each tick swaps the slots out in O(1).

One tick (:meth:`ControlLoop.tick`, plain logic driven by the loop's clock, so tests run it tick by tick):

1. liveliness events: a console whose token went away loses the lease (the robot stops) and may not
   take it again until its token is back;
2. e-stop requests (from any console, in an intent or on the e-stop key, valid or not) latch; then
   intents: ``take`` (only for a console whose liveliness token is present) / ``release`` the lease; the
   holder's intent becomes the active command; other consoles' drive intents are counted ``not_holder``;
3. lease expiry and watchdog (no valid intent from the holder within ``edge.watchdog``);
4. command: e-stop or fault -> rest pressures at once; watchdog tripped -> a zero stick, so the gait
   ramps down (``gait.rho_rate``) to rest, forced to rest after ``edge.stop_timeout``; else the stick, through
   the speed and ledge guards when ``[assist]`` enables them (robot_edge/assist.py) and the closed-loop
   controllers when configured (robot_edge/steering.py);
5. gait core step (common.gait), then clamp and slew limit (robot_edge.safety.PressureFilter);
6. the regulator write; a failure latches the e-stop as a fault and the loop keeps commanding rest.

Orientation (limb remapping, Sec. V-E). The gaits run in the orientation the lease holder's intent names,
unless the edge remapped by itself (``auto_remap``, beyond the paper): another thread, which watches the
IMU, calls :meth:`ControlLoop.request_remap` with the suggested orientation and the target it was
computed against; the next tick adopts it only if that target is still the one commanded (a remap the
operator sent in between wins). The edge's remap then stands until the holder's intents name a *new*
orientation (the operator remapped: that wins) or name the edge's one (the console adopted it); a
console that keeps repeating the orientation it sent before the topple does not undo it. Either way the
gait core brings the robot to rest before the roles switch.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.gait import GaitCommand, GaitCore, GaitMode, GaitOutput, GaitState, rest_pressures
from common.protocol import (
    MAX_ERRORS,
    MAX_TEXT,
    UPGRADE_HINT,
    GaitStatus,
    Intent,
    IntentEcho,
    ProtocolError,
    Reason,
    RobotState,
    SafetyStatus,
    decode_estop,
    decode_intent,
)
from common.remap import ORIENTATIONS
from robot_edge.assist import AssistGuard
from robot_edge.config import EdgeConfig
from robot_edge.imu.base import ImuReader
from robot_edge.lease import ControlLease
from robot_edge.pacing import Pacer, reduce_timer_slack, set_realtime
from robot_edge.regulators.base import RegulatorDriver
from robot_edge.safety import EStopLatch, PressureFilter, RejectCounters, SequenceGate
from robot_edge.steering import Steering
from robot_edge.vision.floor import ShapeHolder, travel_from_stick

log = logging.getLogger(__name__)

MAX_DT_PERIODS = 5
"""A tick after a stall advances the gait by at most this many periods (the gait slows, never jumps)."""
IMU_UP_MAX_AGE_S = 0.1
"""s. An IMU sample older than this no longer gives the vision its vertical (the limb shape alone does)."""


@dataclass
class _Slot:
    intent: Intent
    received: float
    count: int = 1
    estop: bool = False
    reset: bool = False


@dataclass
class EStopEvent:
    """Someone asked for an e-stop: an intent with ``estop`` true (valid or not) or a put on the e-stop key."""

    console_id: str
    """The console id of the key it arrived on (else the message's, else "unknown")."""
    received: float


@dataclass
class LivenessEvent:
    """A console's liveliness token appeared (alive=True) or went away."""

    console_id: str
    alive: bool
    received: float


class Inbox:
    """Where the network hands intents and liveliness events to the loop (thread-safe, non-blocking)."""

    def __init__(self, counters: RejectCounters, gate: SequenceGate, sigma_max: float) -> None:
        self.counters = counters
        self.gate = gate
        self.sigma_max = sigma_max
        self._lock = threading.Lock()
        self._slots: dict[str, _Slot] = {}
        self._events: deque[LivenessEvent] = deque(maxlen=256)
        # Bounded, and an e-stop is idempotent: if a flood overflows it, the newest requests still latch.
        self._estops: deque[EStopEvent] = deque(maxlen=64)
        self.accepted = 0
        self.estop_requests = 0
        self.last_error: str | None = None
        self.notice: str | None = None
        """An operator-facing notice for the next tick (an old client, a console id that is not its key's)."""

    def offer(self, payload: object, received: float, console: str | None = None) -> Reason | None:
        """Decode, validate and order one intent payload; store it if valid. Returns the rejection reason.

        ``console``: the console id of the key the sample arrived on (``keys.console_of_key``); the
        transport always passes it, and an intent naming another console is rejected (``identity``).
        None only in-process (tests, replays), where the message's own id is used.
        """
        try:
            intent = decode_intent(payload, sigma_max=self.sigma_max)
        except ProtocolError as exc:
            if exc.estop:
                self.request_estop(console or "unknown", received)
            self.counters.count(exc.reason)
            self.last_error = str(exc)[:MAX_TEXT]
            if exc.reason == Reason.SCHEMA and UPGRADE_HINT in exc.detail:
                self.notice = f"intent from an old client ({exc.detail})"[:MAX_TEXT]
            return exc.reason
        if intent.estop:
            self.request_estop(console or intent.console_id, received)
        if console is not None and intent.console_id != console:
            self.counters.count(Reason.IDENTITY)
            self.last_error = f"identity: intent names console {intent.console_id!r} on the key of {console!r}"
            self.notice = self.last_error
            return Reason.IDENTITY
        reason = self.gate.admit(intent, received)
        if reason is not None:
            self.counters.count(reason)
            return reason
        self.put(intent, received)
        return None

    def offer_estop(self, payload: object, received: float, console: str) -> Reason | None:
        """A put on the e-stop key of ``console``: it latches whatever the payload; a bad one is also counted."""
        self.request_estop(console, received)
        try:
            request = decode_estop(payload)
        except ProtocolError as exc:
            self.counters.count(exc.reason)
            self.last_error = f"e-stop request of {console}: {exc}"[:MAX_TEXT]
            return exc.reason
        if request.console_id != console:
            self.counters.count(Reason.IDENTITY)
            self.last_error = f"identity: e-stop names console {request.console_id!r} on the key of {console!r}"
            return Reason.IDENTITY
        return None

    def offer_legacy(self, payload: object, received: float) -> Reason:
        """A put on protocol 1's shared intent key: never accepted (``schema``), but its e-stop latches."""
        self.notice = f"an intent arrived on the protocol 1 key: {UPGRADE_HINT}"
        try:
            estop = decode_intent(payload, sigma_max=self.sigma_max).estop
            reason = Reason.SCHEMA  # even a protocol 2 intent: its key names no console
        except ProtocolError as exc:
            estop, reason = exc.estop, exc.reason
        if estop:
            self.request_estop("unknown", received)
        self.counters.count(reason)
        return reason

    def reject_encoding(self, payload: object, received: float, console: str, encoding: str) -> Reason:
        """An intent sample with an encoding other than msgpack: rejected (``encoding``); its e-stop latches."""
        try:
            estop = decode_intent(payload, sigma_max=self.sigma_max).estop
        except ProtocolError as exc:
            estop = exc.estop
        if estop:
            self.request_estop(console, received)
        self.counters.count(Reason.ENCODING)
        self.last_error = f"encoding: intent of {console} sent as {encoding[:80]!r}, expected application/msgpack"
        return Reason.ENCODING

    def request_estop(self, console_id: str, received: float) -> None:
        """Note an e-stop request; the next tick latches it before it looks at anything else."""
        with self._lock:
            self._estops.append(EStopEvent(console_id, received))
            self.estop_requests += 1

    def put(self, intent: Intent, received: float) -> None:
        """Store an already validated, in-order intent (newest per console wins)."""
        with self._lock:
            old = self._slots.get(intent.console_id)
            slot = _Slot(intent, received)
            if old is not None:
                slot.count = old.count + 1
                slot.estop, slot.reset = old.estop, old.reset
            slot.estop |= intent.estop
            slot.reset |= intent.reset
            self._slots[intent.console_id] = slot
            self.accepted += 1

    def liveliness(self, console_id: str, alive: bool, received: float) -> None:
        """A console's token appeared or vanished (from the liveliness subscriber's callback)."""
        if not alive:
            self.gate.forget(console_id)
        with self._lock:
            self._events.append(LivenessEvent(console_id, alive, received))

    def take(self) -> tuple[list[_Slot], list[LivenessEvent]]:
        """Everything that arrived since the last call (O(1) under the lock), e-stop requests aside."""
        with self._lock:
            slots, self._slots = self._slots, {}
            events = list(self._events)
            self._events.clear()
        return list(slots.values()), events

    def take_estops(self) -> list[EStopEvent]:
        """The e-stop requests since the last call."""
        if not self._estops:  # the usual case, without the lock
            return []
        with self._lock:
            estops = list(self._estops)
            self._estops.clear()
        return estops


@dataclass
class TickReport:
    """What one tick did (for tests and for the state)."""

    now: float
    safety: str
    commanded: np.ndarray
    watchdog_tripped: bool
    intent_age: float | None
    output: GaitOutput | None = None


@dataclass
class _Errors:
    items: deque[str] = field(default_factory=lambda: deque(maxlen=MAX_ERRORS))

    def add(self, text: str) -> None:
        text = text[:MAX_TEXT]
        if not self.items or self.items[-1] != text:
            self.items.append(text)
            log.error("%s", text)


class ControlLoop:
    """The control loop (see the module docstring). ``tick`` is the logic; ``run`` paces it."""

    def __init__(
        self,
        config: EdgeConfig,
        driver: RegulatorDriver,
        inbox: Inbox,
        *,
        publish_state: Callable[[RobotState], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.settings = config.edge
        self.driver = driver
        self.inbox = inbox
        self.counters = inbox.counters
        self.publish_state = publish_state
        self.clock = clock
        robot = config.robot
        self.gait = GaitCore(robot)
        self.gait_state: GaitState = self.gait.initial_state()
        self.rest_tuple = tuple(rest_pressures(robot))
        self.rest = np.array(self.rest_tuple, dtype=np.float64)
        self.filter = PressureFilter(driver.p_min, driver.p_max, self.rest)
        self.lease = ControlLease(timeout=self.settings.lease_timeout)
        self.estop = EStopLatch()
        self._protected: str | None = None
        self.present: dict[str, None] = {}
        """Consoles whose liveliness token is present (only they may take control, ``edge.require_token``)."""
        self.gone: dict[str, float] = {}
        """Consoles whose liveliness token went away (and has not come back): edge receive time of the loss."""
        self.errors = _Errors()
        self.pacer = Pacer(
            self.settings.period, spin_margin=self.settings.spin_margin, window=self.settings.stats_window, clock=clock
        )
        self.dead_zone = robot.joystick.dead_zone
        self.commanded = self.rest.copy()
        self.active: Intent | None = None
        self.active_received: float | None = None
        self.last_output: GaitOutput | None = None
        self.safety_state = "starting"
        self.watchdog_tripped = True
        self.stop_since: float | None = None
        self.notice: str | None = None
        self.driver_ok = True
        self.last_tick: float | None = None
        self.ticks = 0
        self.state_seq = 0
        self._state_every = max(1, round(self.settings.control_rate / self.settings.state_rate))
        self.shapes: ShapeHolder | None = None
        """Where each tick's written pressures go for the vision worker, which follows them with the limbs' lag
        to the camera's pose at a frame's capture time (robot_edge/vision/floor.py); set by the service. A lock,
        a few float operations and an append per tick."""
        self.tick_hook: Callable[[TickReport], None] | None = None
        """Called at the end of every tick (tests, benchmarks). Must be quick."""
        self.remap_override: int | None = None
        """Orientation the edge remapped to by itself (auto remap), standing until the operator sends a new one."""
        self.command_orientation = 0
        """The orientation the last tick commanded the gait core (it switches there once at rest)."""
        self.auto_remaps = 0
        """How many edge remaps were adopted (for the state's notice, tests and logs)."""
        self._remap_lock = threading.Lock()
        self._remap_request: tuple[int, int, str] | None = None
        self._holder_orientation: tuple[str, int] | None = None
        self.steering: Steering | None = None
        """The closed-loop controllers (robot_edge.steering), with :attr:`imu_reader`; None: open loop (default)."""
        self.imu_reader: ImuReader | None = None
        self.assist: AssistGuard | None = None
        """The speed and ledge guards (robot_edge.assist), set by the service with ``[assist] enabled``; None: off."""

    # -----------------------------------------------------------------------------------------------
    # remapping requested by the edge itself (another thread)

    def request_remap(self, orientation: int, based_on: int, notice: str) -> None:
        """Ask the next tick to remap to ``orientation`` (0..11) by itself (thread-safe, O(1)).

        ``based_on`` is the :attr:`command_orientation` the suggestion was computed against: if the
        target has changed since (the operator remapped), the request is stale and the tick drops it.
        ``notice`` becomes the state's notice when the remap is adopted.
        """
        if isinstance(orientation, bool) or not isinstance(orientation, int) or not 0 <= orientation < 12:
            raise ValueError(f"request_remap: orientation = {orientation!r}: expected 0..11")
        with self._remap_lock:
            self._remap_request = (orientation, based_on, notice)

    def _take_remap_request(self) -> tuple[int, int, str] | None:
        if self._remap_request is None:  # the usual case, without the lock (reading one attribute is atomic)
            return None
        with self._remap_lock:
            request, self._remap_request = self._remap_request, None
        return request

    # -----------------------------------------------------------------------------------------------
    # one tick

    def tick(self, now: float) -> TickReport:
        """Run one control step at edge time ``now`` (s, monotonic)."""
        dt = self.settings.period if self.last_tick is None else now - self.last_tick
        dt = min(max(dt, 0.0), MAX_DT_PERIODS * self.settings.period)
        self.last_tick = now
        # E-stop requests first, before any ordering, lease or liveliness question is asked.
        for request in self.inbox.take_estops():
            if not self.estop.latched:
                self.notice = f"e-stop pressed on console {request.console_id}"
            self.estop.engage(request.console_id)
        slots, events = self.inbox.take()
        if self.inbox.notice is not None:
            self.notice, self.inbox.notice = self.inbox.notice, None

        for event in events:
            if event.alive:
                self.gone.pop(event.console_id, None)
                self.present[event.console_id] = None
                while len(self.present) > 256:  # bounded: a flood of tokens forgets the oldest, never the holder
                    oldest = next(iter(self.present))
                    self.present.pop(oldest)
                    if oldest == self.lease.holder:
                        self.present[oldest] = None
                continue
            self.present.pop(event.console_id, None)
            self.gone[event.console_id] = event.received
            while len(self.gone) > 256:
                self.gone.pop(next(iter(self.gone)))
            if self.lease.release(event.console_id):
                self.notice = f"console {event.console_id} went away (liveliness lost): stopping"
                self.active = None
                self.active_received = None

        for slot in slots:
            self._admit(slot, now)

        if self.lease.holder != self._protected:
            # Keep the holder's sequence track safe from eviction by a flood of other console ids (an
            # evicted track would let a replayed old intent of the holder through once), and its reset flag.
            self._protected = self.lease.holder
            self.inbox.gate.protect(self.lease.holder)
            self.estop.protect(self.lease.holder)  # and its held reset, which must not turn into a press
        gone = self.lease.expire(now)
        if gone is not None:
            self.notice = f"console {gone} silent for {self.settings.lease_timeout:g} s: lease released"
            self.active = None
            self.active_received = None

        age = None if self.active_received is None else now - self.active_received
        holder_ok = self.lease.holder is not None and self.active is not None
        self.watchdog_tripped = not holder_ok or age is None or age > self.settings.watchdog

        # The orientation to command: the edge's own remap, else the holder's, else keep the gait's.
        driving = not self.watchdog_tripped and self.active is not None
        requested = self.active.orientation if driving and self.active is not None else self.gait_state.orientation
        request = self._take_remap_request()
        if request is not None:
            wanted, based_on, note = request
            current = self.remap_override if self.remap_override is not None else requested
            if based_on == current and wanted != current:
                self.remap_override = wanted
                self.auto_remaps += 1
                self.notice = note
        orientation = self.remap_override if self.remap_override is not None else requested
        self.command_orientation = orientation

        output: GaitOutput | None = None
        rate = self.settings.slew_rate
        if self.estop.latched:
            self.gait_state = self.gait.initial_state(orientation=self.gait_state.orientation)
            target = self.rest_tuple
            rate = self.settings.estop_slew_rate
            self.safety_state = "fault" if self.estop.fault else "estop"
            self.stop_since = None
        else:
            if self.watchdog_tripped:
                if self.stop_since is None:
                    self.stop_since = now
                command = GaitCommand(orientation=orientation)
            else:
                self.stop_since = None
                assert self.active is not None
                a = self.active
                command = GaitCommand(
                    sigma_x=a.sigma_x,
                    sigma_y=a.sigma_y,
                    cog_shift=a.cog_shift,  # type: ignore[arg-type]
                    manoeuvre=a.manoeuvre,
                    orientation=orientation,  # type: ignore[arg-type]
                )
                if self.assist is not None:  # the speed and ledge guards (robot_edge/assist.py)
                    command = self.assist.command(command, a, now, dt)
                    self.notice = self.assist.take_notice() or self.notice
                if self.steering is not None:
                    command = self._steer(command, now, dt)
            self.gait_state, output = self.gait.step(self.gait_state, command, dt)
            target = output.pressures
            at_rest = output.mode == GaitMode.REST and output.rho3 == 0.0 and output.rho4 == 0.0
            if self.watchdog_tripped:
                stopping_for = 0.0 if self.stop_since is None else now - self.stop_since
                if not at_rest and stopping_for > self.settings.stop_timeout:
                    self.gait_state = self.gait.initial_state(orientation=self.gait_state.orientation)
                    target = self.rest_tuple
                self.safety_state = "rest" if at_rest and self.filter.at(self.rest_tuple) else "stopping"
            else:
                self.safety_state = "running"
        filtered = self.filter.step(target, dt, rate)
        self._write(filtered)
        self.last_output = output
        if self.shapes is not None:
            stick = self.active if not self.watchdog_tripped and not self.estop.latched else None
            travel = travel_from_stick(stick.sigma_x, stick.sigma_y) if stick is not None else (1.0, 0.0)
            roles = output.roles if output is not None else ORIENTATIONS[self.gait_state.orientation].roles
            self.shapes.publish_pressures(now, filtered, roles, travel, self._imu_up(now))
        self.ticks += 1
        report = TickReport(
            now=now,
            safety=self.safety_state,
            commanded=self.commanded,
            watchdog_tripped=self.watchdog_tripped,
            intent_age=age,
            output=output,
        )
        if self.publish_state is not None and (self.ticks - 1) % self._state_every == 0:
            self.publish_state(self.snapshot(now, age))
        if self.tick_hook is not None:
            self.tick_hook(report)
        return report

    def _imu_up(self, now: float) -> tuple[float, float, float] | None:
        """The IMU's upward vertical in {O_R} for the vision's floor (robot_edge/vision/floor.py), None without
        an IMU or when its newest sample is older than :data:`IMU_UP_MAX_AGE_S`."""
        latest = self.imu_reader.latest() if self.imu_reader is not None else None
        if latest is None or not 0.0 <= now - latest[0] <= IMU_UP_MAX_AGE_S:
            return None
        row = latest[1].rotation()[2]  # R_world_robot^T (0, 0, 1): the world's up in the hub frame
        return (float(row[0]), float(row[1]), float(row[2]))

    def _steer(self, command: GaitCommand, now: float, dt: float) -> GaitCommand:
        """The closed-loop controllers' command from the IMU reader's newest sample (open loop without one)."""
        assert self.steering is not None
        latest = self.imu_reader.latest() if self.imu_reader is not None else None
        sample, age = (None, None) if latest is None else (latest[1], now - latest[0])
        allowed = self.active.controllers if self.active is not None else None  # the operator's switch
        return self.steering.command(command, sample, age, dt, self.gait_state.orientation, allowed)

    def _admit(self, slot: _Slot, now: float) -> None:
        intent = slot.intent
        cid = intent.console_id
        # Every console's reset flag is tracked, so one that takes control with reset held down does not
        # clear the e-stop: it must release and press again.
        reset_pressed = self.estop.observe_reset(cid, pressed=slot.reset, latest=intent.reset)
        # (an e-stop in any of these intents was latched already, from the inbox's e-stop requests)
        if intent.control == "release":
            if self.lease.release(cid):
                self.notice = f"console {cid} released control"
                self.active = None
                self.active_received = None
            return
        # A console whose token went away may not take control again until its token is back: its last
        # intents may still be in flight after the loss, and must not hand it the robot again.
        # A console without a liveliness token could not be seen leaving: it may not take control.
        if intent.control == "take" and self.lease.holder != cid and cid not in self.gone:
            if self.settings.require_token and cid not in self.present:
                self.notice = f"console {cid} has no liveliness token: control refused"
            elif self.lease.take(cid, now):
                self.notice = f"console {cid} took control"
        if self.lease.holder != cid:
            if not slot.estop:
                self.counters.count(Reason.NOT_HOLDER, slot.count)
            return
        self.lease.touch(cid, slot.received)
        self._follow_operator_orientation(cid, intent.orientation)
        self.active = intent
        self.active_received = slot.received
        if reset_pressed and self.estop.latched:
            centred = abs(intent.sigma_x) <= self.dead_zone and abs(intent.sigma_y) <= self.dead_zone
            refusal = self.estop.try_reset(
                holder=True, estop_pressed=intent.estop, stick_centred=centred, driver_ok=self.driver_ok
            )
            self.notice = refusal or f"e-stop reset by console {cid}"

    def _follow_operator_orientation(self, cid: str, orientation: int) -> None:
        """End the edge's own remap when the holder names a new orientation, or adopts the edge's one."""
        previous = self._holder_orientation
        self._holder_orientation = (cid, orientation)
        if self.remap_override is None:
            return
        if orientation == self.remap_override:
            self.remap_override = None  # the console follows the robot now: nothing left to override
        elif previous is not None and previous[0] == cid and previous[1] != orientation:
            self.remap_override = None  # the operator remapped after the edge did: the operator wins
            self.notice = f"console {cid} remapped to orientation {orientation}"

    def _write(self, pressures: np.ndarray) -> None:
        try:
            self.commanded = self.driver.write(pressures)
            self.driver_ok = True
        except Exception as exc:  # any driver failure -> safe state; the loop must survive it
            self.driver_ok = False
            self.errors.add(f"regulator write failed: {exc}")
            if not self.estop.latched or not self.estop.fault:
                self.notice = "regulator write failed: e-stop latched (fault); rest pressures commanded"
            self.estop.engage("edge", fault=True)
            self.filter.reset_to(self.rest)
            self.gait_state = self.gait.initial_state(orientation=self.gait_state.orientation)

    # -----------------------------------------------------------------------------------------------
    # state

    def snapshot(self, now: float, age: float | None) -> RobotState:
        """The state as of now, without loop statistics and device status (the publisher adds them)."""
        out = self.last_output
        gait = GaitStatus(
            mode=str(out.mode.value) if out is not None else "rest",
            rho3=max(0.0, out.rho3) if out is not None else 0.0,
            rho4=max(0.0, out.rho4) if out is not None else 0.0,
            phase=min(max(out.phase, 0.0), 1.0) if out is not None else 0.0,
            cog_shift=min(max(out.cog_shift, 0.0), 1.0) if out is not None else 0.0,
            orientation=self.gait_state.orientation,
            roles=out.roles if out is not None else (1, 2, 3, 4),
            controllers=self.steering.active if self.steering is not None else (),
        )
        a = self.active
        echo = None if a is None else IntentEcho(seq=a.seq, epoch=a.epoch, sent=a.sent, console_id=a.console_id)
        self.state_seq += 1
        return RobotState(
            robot_id=self.config.robot_id,
            seq=self.state_seq,
            time=now,
            pressures=tuple(float(p) for p in self.commanded),
            gait=gait,
            safety=SafetyStatus(
                state=self.safety_state,
                watchdog_tripped=self.watchdog_tripped,
                intent_age=None if age is None else max(0.0, age),
                watchdog_timeout=self.settings.watchdog,
                estop_latched=self.estop.latched,
                estop_source=self.estop.source,
                lease_holder=self.lease.holder,
                notice=self.notice,
            ),
            intent=echo,
            rejected=self.counters.snapshot(),
            errors=tuple(self.errors.items),
            assist=None if self.assist is None else self.assist.status(now),
        )

    # -----------------------------------------------------------------------------------------------
    # running

    def write_rest(self) -> bool:
        """Command rest pressures directly (start-up, shutdown, fatal error). True if the write succeeded."""
        try:
            self.commanded = self.driver.write(self.rest)
            self.filter.reset_to(self.rest)
            return True
        except Exception as exc:
            self.errors.add(f"writing rest pressures failed: {exc}")
            return False

    def run(self, stop: threading.Event) -> None:
        """Pace :meth:`tick` at ``edge.control_rate`` until ``stop`` is set; rest pressures on the way out.

        Never raises for a tick's error: it is recorded, the e-stop latches as a fault, and the loop
        goes on commanding rest (a dead loop would leave the regulators at their last value).
        """
        reduce_timer_slack()
        for problem in set_realtime(self.settings.realtime_priority, self.settings.cpu_affinity):
            self.errors.add(problem)
        self.pacer.start()
        try:
            while not stop.is_set():
                timing = self.pacer.wait(stop)
                if stop.is_set():
                    break
                try:
                    self.tick(timing.now)
                except Exception as exc:  # a bug must not leave the PMAs pressurised
                    log.exception("control tick failed")
                    self.errors.add(f"control tick failed: {type(exc).__name__}: {exc}")
                    self.estop.engage("edge", fault=True)
                    self.write_rest()
                self.pacer.done(timing.now)
        finally:
            self.safety_state = "shutdown"
            self.write_rest()
            if self.publish_state is not None:  # tell the consoles: the robot is at rest and going away
                try:
                    self.publish_state(self.snapshot(self.clock(), None))
                except Exception:
                    log.exception("publishing the shutdown state failed")
