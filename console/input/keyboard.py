"""The keyboard as a virtual stick: arrows or WASD push it with a ramp, it springs back on release.

A terminal reports key presses (and auto-repeats of a held key), never releases. A key therefore counts
as held until no repeat has come for ``release_timeout``; right after the first press the allowance is
``first_repeat_delay``, because terminals wait a few hundred ms before they start repeating. While a key is
held the stick moves toward full deflection on that axis at 1/ramp_time per second (proportional: a short
hold gives a small deflection); released, it returns to centre at 1/return_time per second. Space
centres the stick at once and forgets every held key.

All methods take the monotonic time explicitly, so the behaviour is deterministic under test. Presses
come from the UI thread and reads from the sender thread: a lock guards the state.
"""

from __future__ import annotations

import threading
from typing import Final

from common.config import JoystickConfig
from console.config import KeyboardConfig
from console.input.base import StickInput, StickSample

#: key name (Textual's) -> (axis, direction). Axis 0 is x (right +), 1 is y (forward +).
KEY_DIRECTIONS: Final[dict[str, tuple[int, int]]] = {
    "up": (1, 1),
    "w": (1, 1),
    "down": (1, -1),
    "s": (1, -1),
    "left": (0, -1),
    "a": (0, -1),
    "right": (0, 1),
    "d": (0, 1),
}


def advance(value: float, target: float, dt: float, ramp_rate: float, return_rate: float) -> float:
    """Move ``value`` toward ``target`` (both in [-1, 1]) over ``dt`` s.

    Moving away from centre goes at ``ramp_rate`` (1/s); moving toward centre (release, or a reversal
    that first has to cross zero) at ``return_rate``.
    """
    while dt > 0.0:
        if value == target:
            return value
        toward_centre = target == 0.0 or value * target < 0.0 or abs(target) < abs(value)
        if toward_centre:
            stop = 0.0 if (target == 0.0 or value * target < 0.0) else target
            step = return_rate * dt
            if abs(stop - value) <= step:
                dt -= abs(stop - value) / return_rate
                value = stop
                continue
            return value + step if stop > value else value - step
        step = ramp_rate * dt
        if abs(target - value) <= step:
            return target
        return value + step if target > value else value - step
    return value


class KeyboardStick(StickInput):
    """Virtual stick driven by :meth:`press` (from key events) and :meth:`stop` (space)."""

    name = "keyboard"

    def __init__(self, joystick: JoystickConfig, config: KeyboardConfig | None = None) -> None:
        super().__init__(joystick)
        self.config = config or KeyboardConfig()
        self._lock = threading.Lock()
        self._value = [0.0, 0.0]
        # per axis: (direction, time the hold expires, time of the first press of this hold)
        self._held: list[tuple[int, float, float] | None] = [None, None]
        self._last_time: float | None = None

    def press(self, key: str, now: float) -> bool:
        """A key event at ``now`` (s). Returns False if the key is not a stick key."""
        direction = KEY_DIRECTIONS.get(key)
        if direction is None:
            return False
        axis, sign = direction
        with self._lock:
            self._integrate(now)
            held = self._held[axis]
            if held is not None and held[0] == sign and now <= held[1]:
                # an auto-repeat of the held key: from now on repeats come fast
                self._held[axis] = (sign, now + self.config.release_timeout, held[2])
            else:
                self._held[axis] = (sign, now + self.config.first_repeat_delay, now)
        return True

    def stop(self, now: float) -> None:
        """Centre the stick at once and release every key (the space bar)."""
        with self._lock:
            self._held = [None, None]
            self._value = [0.0, 0.0]
            self._last_time = now

    def read(self, now: float) -> StickSample:
        with self._lock:
            self._integrate(now)
            x, y = self._value
        return self.sample_from_unit(x, y)

    def _integrate(self, now: float) -> None:
        """Advance the ramp to ``now``, splitting at the instant a hold expires."""
        last = self._last_time
        self._last_time = now if last is None else max(last, now)
        if last is None or now <= last:
            return
        ramp_rate = 1.0 / self.config.ramp_time
        return_rate = 1.0 / self.config.return_time
        for axis in (0, 1):
            t = last
            held = self._held[axis]
            if held is not None and held[1] < now:
                # held until the expiry, then released
                if held[1] > t:
                    self._value[axis] = advance(self._value[axis], float(held[0]), held[1] - t, ramp_rate, return_rate)
                    t = held[1]
                self._held[axis] = None
                held = None
            target = 0.0 if held is None else float(held[0])
            self._value[axis] = advance(self._value[axis], target, now - t, ramp_rate, return_rate)

    @property
    def held_keys(self) -> tuple[int, int]:
        """Direction held on each axis (-1, 0, +1), for display."""
        with self._lock:
            return tuple(0 if h is None else h[0] for h in self._held)  # type: ignore[return-value]
