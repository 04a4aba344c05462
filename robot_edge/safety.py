"""The edge's safety layer: intent admission, watchdog, e-stop latch, pressure clamp and slew limit.

The edge never trusts the link. Each piece here is plain state with an explicit clock argument, so the
tests drive it tick by tick; docs/safety.md lists each behaviour and the test that pins it.

- :class:`RejectCounters`: rejected intents by :class:`common.protocol.Reason`, thread-safe (the Zenoh
  callback thread and the control loop both count).
- :class:`SequenceGate`: per console, intents must come in strictly increasing ``(epoch, seq)`` order;
  duplicates and older ones are rejected; a new epoch (a restarted console) is accepted only once the
  old one has been silent for the grace time, or its liveliness token went away. It also rejects
  intents delivered late (``stale``): it keeps, per console, the smallest ``receive time - sent time``
  seen over a sliding window, and an intent whose difference exceeds that minimum by more than
  ``max_delay`` waited in some queue for that long. Only differences of the console's own time stamps
  enter this, never a comparison of its clock with ours. One time stamp alone never sets the reference:
  an intent that looks early by more than ``max_delay`` (its ``sent`` far ahead: a bad clock, or a clock
  step forward) is admitted without entering the window until a second one confirms the step, and a
  track's reference needs two consistent intents, so one bad stamp cannot make the following intents
  stale (and stop the robot).
- :class:`EStopLatch`: latched by any console or by the edge itself; cleared only by a rising edge of
  ``reset`` from the lease holder, with e-stop released and the stick centred.
- :class:`PressureFilter`: clamps to the regulator range and limits the rate of change (bar/s).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from common.protocol import Intent, Reason

FloatArray = NDArray[np.float64]

MAX_CONSOLES = 64
"""Consoles the gate remembers; the least recently heard is forgotten first (bounded memory)."""
DELAY_WINDOW = 10.0
"""s. Window of the minimum-delay estimate: a console clock stepping backwards is forgiven after this."""


class RejectCounters:
    """Counts rejections by reason; safe to call from several threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {r.value: 0 for r in Reason}

    def count(self, reason: Reason, n: int = 1) -> None:
        """Add ``n`` rejections for ``reason``."""
        with self._lock:
            self._counts[reason.value] += n

    def snapshot(self) -> dict[str, int]:
        """A copy of all counters (every reason present, zeros included)."""
        with self._lock:
            return dict(self._counts)

    def total(self) -> int:
        """All rejections so far."""
        with self._lock:
            return sum(self._counts.values())


@dataclass
class _ConsoleTrack:
    epoch: int
    seq: int
    last_receive: float
    delays: deque[tuple[float, float]] = field(default_factory=deque)
    """(receive time, receive - sent) with increasing offsets: a monotonic deque for the window minimum."""
    candidate: float | None = None
    """An offset seen once and not yet confirmed (a new track's first, or one far below the window's)."""


class SequenceGate:
    """Admits intents in order per console; thread-safe (called from the Zenoh callback thread)."""

    def __init__(self, epoch_grace: float, max_delay: float) -> None:
        self.epoch_grace = epoch_grace
        """s. How long a console's old epoch must be silent before a new epoch is accepted."""
        self.max_delay = max_delay
        """s. Largest delay over the best observed delivery (0 disables the stale check)."""
        self._lock = threading.Lock()
        self._tracks: OrderedDict[str, _ConsoleTrack] = OrderedDict()
        self._protected: str | None = None

    def protect(self, console_id: str | None) -> None:
        """Never evict this console's track (the lease holder's), whatever a flood of other ids does."""
        with self._lock:
            self._protected = console_id

    def admit(self, intent: Intent, received: float) -> Reason | None:
        """None if ``intent`` (received at edge time ``received``, s) is next in order, else the reason."""
        with self._lock:
            track = self._tracks.get(intent.console_id)
            if track is not None and intent.epoch != track.epoch:
                if received - track.last_receive < self.epoch_grace:
                    return Reason.OUT_OF_ORDER
                track = None  # an old epoch long silent: the console restarted
            if track is not None:
                if intent.seq == track.seq:
                    return Reason.DUPLICATE
                if intent.seq < track.seq:
                    return Reason.OUT_OF_ORDER
            candidate = track.candidate if track is not None else None
            if self.max_delay > 0.0:
                offset = received - intent.sent
                delays = track.delays if track is not None else deque()
                while delays and delays[0][0] < received - DELAY_WINDOW:
                    delays.popleft()
                confirms = candidate is not None and abs(offset - candidate) <= self.max_delay
                if not delays:  # no reference yet: two consistent stamps make one
                    if confirms:
                        delays.append((received, offset))
                    candidate = None if confirms else offset
                elif offset < delays[0][1] - self.max_delay:  # early: a bad stamp, or the clock stepped
                    if confirms:
                        delays.clear()
                        delays.append((received, offset))
                    candidate = None if confirms else offset
                elif offset - delays[0][1] > self.max_delay:
                    # Stale: still advance the sequence so its successors are judged on their own.
                    if track is not None:
                        track.seq, track.last_receive = intent.seq, received
                    else:
                        self._remember(intent, received, delays)
                    return Reason.STALE
                else:
                    while delays and delays[-1][1] >= offset:
                        delays.pop()
                    delays.append((received, offset))
                    candidate = None
            else:
                delays = track.delays if track is not None else deque()
            if track is not None:
                track.seq, track.last_receive, track.candidate = intent.seq, received, candidate
                self._tracks.move_to_end(intent.console_id)
            else:
                self._remember(intent, received, delays)
                self._tracks[intent.console_id].candidate = candidate
            return None

    def _remember(self, intent: Intent, received: float, delays: deque[tuple[float, float]]) -> None:
        self._tracks[intent.console_id] = _ConsoleTrack(intent.epoch, intent.seq, received, delays)
        self._tracks.move_to_end(intent.console_id)
        while len(self._tracks) > MAX_CONSOLES:
            oldest = next(iter(self._tracks))
            if oldest == self._protected:
                self._tracks.move_to_end(oldest)
                oldest = next(iter(self._tracks))
            del self._tracks[oldest]

    def forget(self, console_id: str) -> None:
        """The console's liveliness token went away: its next epoch is welcome at once."""
        with self._lock:
            self._tracks.pop(console_id, None)


@dataclass
class EStopLatch:
    """The e-stop: latched until an explicit reset from the lease holder."""

    latched: bool = False
    source: str | None = None
    """Who latched it: a console id, or "edge" for the edge's own faults."""
    fault: bool = False
    """True when the edge latched it because of a driver fault (state "fault")."""
    _last_reset: dict[str, bool] = field(default_factory=dict)
    """The consoles whose newest ``reset`` flag was true (false is the default: not stored), oldest first."""
    _protected: str | None = None

    def protect(self, console_id: str | None) -> None:
        """Never forget this console's held reset (the lease holder's), whatever a flood of other ids does:
        a forgotten held reset would count as a new press on its next intent."""
        self._protected = console_id

    def engage(self, source: str, *, fault: bool = False) -> None:
        """Latch (idempotent; the first source is kept, a fault is always recorded)."""
        if not self.latched:
            self.latched, self.source = True, source
        self.fault = self.fault or fault

    def observe_reset(self, console_id: str, *, pressed: bool, latest: bool) -> bool:
        """Track a console's ``reset`` flag; True on a rising edge (false -> true).

        ``pressed``: any intent since the last tick had reset true; ``latest``: the newest one's flag.
        """
        before = self._last_reset.pop(console_id, False)
        if latest:
            self._last_reset[console_id] = True
        while len(self._last_reset) > MAX_CONSOLES:
            oldest = next(iter(self._last_reset))
            if oldest == self._protected:
                self._last_reset[oldest] = self._last_reset.pop(oldest)  # to the back: the next one goes
                oldest = next(iter(self._last_reset))
            del self._last_reset[oldest]
        return pressed and not before

    def try_reset(self, *, holder: bool, estop_pressed: bool, stick_centred: bool, driver_ok: bool) -> str | None:
        """Clear the latch if allowed. Returns None on success (or nothing to do), else why not (a notice)."""
        if not self.latched:
            return None
        if not holder:
            return "reset refused: only the console holding control may reset the e-stop"
        if estop_pressed:
            return "reset refused: release the e-stop first"
        if not stick_centred:
            return "reset refused: centre the stick first"
        if not driver_ok:
            return "reset refused: the regulator driver is failing"
        self.latched, self.source, self.fault = False, None, False
        return None


class PressureFilter:
    """Clamp to [p_min, p_max] and limit the slew rate of the 12 commanded pressures.

    Plain floats on the control path: for 12 values NumPy's per-call overhead costs more than the arithmetic.
    """

    def __init__(self, p_min: float, p_max: float, initial: object) -> None:
        self.p_min = float(p_min)
        self.p_max = float(p_max)
        self._last = [min(max(float(v), self.p_min), self.p_max) for v in np.asarray(initial, dtype=np.float64)]
        self.last: FloatArray = np.array(self._last)
        """bar. The last output (a fresh array after every step)."""

    def step(self, target: object, dt: float, rate: float) -> FloatArray:
        """Move toward ``target`` (bar) by at most ``rate * dt`` per pressure; ``rate`` 0 or inf = no limit.

        Non-finite targets are replaced by the previous value (never passed on).
        """
        if isinstance(target, tuple | list):
            values = target
        else:
            values = np.asarray(target, dtype=np.float64).reshape(-1).tolist()
        lo, hi = self.p_min, self.p_max
        limit = rate * max(0.0, dt) if rate > 0.0 and math.isfinite(rate) else math.inf
        out: list[float] = []
        for wanted, last in zip(values, self._last, strict=True):
            w = float(wanted)
            if not math.isfinite(w):
                w = last
            w = lo if w < lo else hi if w > hi else w
            if w - last > limit:
                w = last + limit
            elif last - w > limit:
                w = last - limit
            out.append(w)
        self._last = out
        self.last = np.array(out)
        return self.last

    def at(self, pressures: Sequence[float], tolerance: float = 1e-9) -> bool:
        """True if the last output is within ``tolerance`` bar of ``pressures`` everywhere."""
        return all(abs(a - b) <= tolerance for a, b in zip(self._last, pressures, strict=True))

    def reset_to(self, pressures: object) -> None:
        """Set the filter's memory (after a write that bypassed it, e.g. start-up rest pressures)."""
        values = np.asarray(pressures, dtype=np.float64).reshape(-1)
        self._last = [min(max(float(v), self.p_min), self.p_max) for v in values]
        self.last = np.array(self._last)
