"""A Linux gamepad through evdev: axis mapping, inversion, scale and a deadman (enable) button.

``evdev`` (python-evdev, Linux only) is imported when the stick is opened, so the console runs without
it when another input is chosen. The device is read without blocking: every ``read`` drains the events
that arrived since the last one and keeps the newest axis values. Axes are normalised with the device's
own ``absinfo`` range (centre = (min + max) / 2) and its ``flat`` band (the pad's own centre tolerance)
is treated as zero, so a pad that rests slightly off-centre does not creep.

Safety: with a deadman configured, the stick is centred unless the button is held, and a pad that is
unplugged gives a centred, not-ok sample (the robot stops); the driver tries to find it again once a
second.
"""

from __future__ import annotations

import contextlib
import errno
from typing import Any

from common.config import JoystickConfig
from console.config import GamepadConfig
from console.input.base import StickInput, StickSample

RETRY_INTERVAL = 1.0
"""s. How often a missing or lost pad is looked for again."""


class GamepadError(RuntimeError):
    """No matching gamepad, or evdev is not installed."""


class GamepadStick(StickInput):
    """Reads one evdev device; see the module docstring."""

    name = "gamepad"

    def __init__(self, joystick: JoystickConfig, config: GamepadConfig | None = None) -> None:
        super().__init__(joystick)
        self.config = config or GamepadConfig()
        self.has_deadman = bool(self.config.deadman)
        self._evdev: Any = None
        self._device: Any = None
        self._codes: dict[str, int] = {}
        self._axes: dict[int, float] = {}  # axis code -> normalised value in [-1, 1]
        self._ranges: dict[int, tuple[float, float, float]] = {}  # code -> (centre, half range, flat)
        self._deadman_down = False
        self._status = "not opened"
        self._next_try = 0.0

    # -- device handling -------------------------------------------------------------------------
    def open(self) -> None:
        try:
            self._connect()
        except GamepadError as exc:
            self._status = str(exc)

    def _load_evdev(self) -> Any:
        if self._evdev is None:
            try:
                import evdev
            except ImportError as exc:
                raise GamepadError(
                    "the gamepad input needs python-evdev: pip install 'tetra-teleop[hw]' (Linux only)"
                ) from exc
            self._evdev = evdev
        return self._evdev

    def _code(self, name: str) -> int:
        code = self._evdev.ecodes.ecodes.get(name)
        if code is None:
            raise GamepadError(f"unknown evdev code {name!r} in the gamepad configuration")
        return int(code)

    def _connect(self) -> None:
        evdev = self._load_evdev()
        self._codes = {"x": self._code(self.config.axis_x), "y": self._code(self.config.axis_y)}
        if self.config.deadman:
            self._codes["deadman"] = self._code(self.config.deadman)
        device = self._find(evdev)
        try:
            ranges = {}
            for axis, axis_name in (("x", self.config.axis_x), ("y", self.config.axis_y)):
                code = self._codes[axis]
                info = device.absinfo(code)
                half = (info.max - info.min) / 2.0
                if half <= 0:
                    raise GamepadError(f"{device.name}: axis {axis_name} has an empty range")
                ranges[code] = ((info.max + info.min) / 2.0, half, float(info.flat))
            self._ranges = ranges
            self._axes = {code: self._normalise(code, device.absinfo(code).value) for code in ranges}
            self._deadman_down = "deadman" in self._codes and self._codes["deadman"] in device.active_keys()
        except GamepadError:
            device.close()
            raise
        except OSError as exc:
            device.close()
            raise GamepadError(f"{device.path}: {exc.strerror or exc}") from exc
        self._device = device
        self._status = f"{device.name} ({device.path})"

    def _find(self, evdev: Any) -> Any:
        """The configured device: a path, a name substring, or the first device with the x axis."""
        wanted = self.config.device
        if wanted.startswith("/"):
            try:
                return evdev.InputDevice(wanted)
            except OSError as exc:
                raise GamepadError(f"gamepad {wanted}: {exc.strerror or exc}") from exc
        for path in evdev.list_devices():
            try:
                device = evdev.InputDevice(path)
            except OSError:
                continue  # no permission or gone: not ours
            caps = device.capabilities().get(evdev.ecodes.EV_ABS, [])
            abs_codes = {c[0] if isinstance(c, tuple) else c for c in caps}
            if (wanted.lower() in device.name.lower() if wanted else True) and self._codes["x"] in abs_codes:
                return device
            device.close()
        what = f"named like {wanted!r}" if wanted else f"with axis {self.config.axis_x}"
        raise GamepadError(f"no gamepad {what} (is it plugged in, and may this user read /dev/input?)")

    def close(self) -> None:
        if self._device is not None:
            with contextlib.suppress(OSError):
                self._device.close()
            self._device = None

    # -- reading ---------------------------------------------------------------------------------
    def _normalise(self, code: int, raw: float) -> float:
        centre, half, flat = self._ranges[code]
        offset = raw - centre
        if abs(offset) <= flat:
            return 0.0
        return max(-1.0, min(1.0, offset / half))

    def read(self, now: float) -> StickSample:
        if self._device is None:
            if now >= self._next_try:
                self._next_try = now + RETRY_INTERVAL
                try:
                    self._connect()
                except GamepadError as exc:
                    self._status = str(exc)
            if self._device is None:
                return StickSample(enabled=False, ok=False, status=self._status)
        try:
            self._drain()
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                pass
            else:
                self.close()
                self._status = f"gamepad lost: {exc.strerror or exc}"
                self._next_try = now + RETRY_INTERVAL
                return StickSample(enabled=False, ok=False, status=self._status)
        x = self._axes.get(self._codes["x"], 0.0)
        y = self._axes.get(self._codes["y"], 0.0)
        if self.config.invert_x:
            x = -x
        if self.config.invert_y:
            y = -y
        enabled = self._deadman_down if self.has_deadman else True
        return self.sample_from_unit(
            x * self.config.scale_x, y * self.config.scale_y, enabled=enabled, status=self._status
        )

    def _drain(self) -> None:
        ecodes = self._evdev.ecodes
        while True:
            event = self._device.read_one()
            if event is None:
                return
            if event.type == ecodes.EV_ABS and event.code in self._ranges:
                self._axes[event.code] = self._normalise(event.code, event.value)
            elif event.type == ecodes.EV_KEY and event.code == self._codes.get("deadman"):
                self._deadman_down = event.value != 0  # 1 press, 2 auto-repeat, 0 release
