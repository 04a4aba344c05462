"""A fake of the parts of python-evdev the console's gamepad driver uses.

Mirrors python-evdev 1.x: ``evdev.list_devices()`` (paths), ``evdev.InputDevice(path)`` with ``.path``,
``.name``, ``.capabilities()`` (``{EV_ABS: [(code, AbsInfo), ...], EV_KEY: [code, ...]}``),
``.absinfo(code)``, ``.active_keys()``, ``.read_one()`` (the next pending ``InputEvent`` or None, never
blocking), ``.close()``; ``evdev.AbsInfo(value, min, max, fuzz, flat, resolution)``;
``evdev.ecodes`` with ``EV_KEY``, ``EV_ABS``, ``ecodes`` (name -> code) and the codes themselves.
A device that is unplugged raises ``OSError(ENODEV)`` from ``read_one``, as the kernel does.

:func:`install` puts a fresh fake in ``sys.modules["evdev"]`` and returns its :class:`Bus`; the test
plugs devices in with :meth:`Bus.plug` and queues events with :meth:`FakeDevice.push`.
"""

from __future__ import annotations

import errno
import sys
import types
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

EV_SYN, EV_KEY, EV_ABS = 0x00, 0x01, 0x03
CODES = {
    "ABS_X": 0x00, "ABS_Y": 0x01, "ABS_Z": 0x02, "ABS_RX": 0x03, "ABS_RY": 0x04, "ABS_RZ": 0x05,
    "BTN_SOUTH": 0x130, "BTN_A": 0x130, "BTN_EAST": 0x131, "BTN_TL": 0x136, "BTN_TR": 0x137,
}  # fmt: skip


class AbsInfo(NamedTuple):
    value: int
    min: int
    max: int
    fuzz: int = 0
    flat: int = 0
    resolution: int = 0


class InputEvent(NamedTuple):
    sec: int
    usec: int
    type: int
    code: int
    value: int


@dataclass
class DeviceSpec:
    """What a plugged-in device looks like."""

    path: str
    name: str
    axes: dict[int, AbsInfo]
    keys: list[int] = field(default_factory=list)
    pressed: set[int] = field(default_factory=set)
    queue: deque[InputEvent] = field(default_factory=deque)
    plugged: bool = True


class Bus:
    """The fake /dev/input."""

    def __init__(self) -> None:
        self.devices: dict[str, DeviceSpec] = {}
        self.opened: list[FakeDevice] = []

    def plug(self, path: str, name: str, axes: dict[str, AbsInfo], keys: list[str] = ()) -> DeviceSpec:  # type: ignore[assignment]
        spec = DeviceSpec(path, name, {CODES[a]: info for a, info in axes.items()}, [CODES[k] for k in keys])
        self.devices[path] = spec
        return spec

    def unplug(self, path: str) -> None:
        self.devices[path].plugged = False

    def push(self, path: str, kind: str, code: str, value: int) -> None:
        """Queue an event: ``kind`` "abs" or "key"; updates the device's state when it is read."""
        spec = self.devices[path]
        spec.queue.append(InputEvent(0, 0, EV_ABS if kind == "abs" else EV_KEY, CODES[code], value))
        spec.queue.append(InputEvent(0, 0, EV_SYN, 0, 0))


BUS = Bus()


class FakeDevice:
    """evdev.InputDevice."""

    def __init__(self, path: str) -> None:
        spec = BUS.devices.get(path)
        if spec is None or not spec.plugged:
            raise FileNotFoundError(errno.ENOENT, "No such file or directory", path)
        self._spec = spec
        self.path = path
        self.name = spec.name
        self.closed = False
        BUS.opened.append(self)

    def capabilities(self, verbose: bool = False, absinfo: bool = True) -> dict[int, list[Any]]:
        caps: dict[int, list[Any]] = {EV_SYN: [0]}
        if self._spec.axes:
            caps[EV_ABS] = [(code, info) for code, info in self._spec.axes.items()]
        if self._spec.keys:
            caps[EV_KEY] = list(self._spec.keys)
        return caps

    def _check(self) -> None:
        if self.closed:
            raise OSError(errno.EBADF, "Bad file descriptor")
        if not self._spec.plugged:
            raise OSError(errno.ENODEV, "No such device")

    def absinfo(self, code: int) -> AbsInfo:
        self._check()
        return self._spec.axes[code]

    def active_keys(self) -> list[int]:
        self._check()
        return sorted(self._spec.pressed)

    def read_one(self) -> InputEvent | None:
        self._check()
        if not self._spec.queue:
            return None
        event = self._spec.queue.popleft()
        if event.type == EV_ABS:
            self._spec.axes[event.code] = self._spec.axes[event.code]._replace(value=event.value)
        elif event.type == EV_KEY:
            (self._spec.pressed.add if event.value else self._spec.pressed.discard)(event.code)
        return event

    def close(self) -> None:
        self.closed = True


def list_devices() -> list[str]:
    return sorted(path for path, spec in BUS.devices.items() if spec.plugged)


def install() -> Bus:
    """Put a fresh fake ``evdev`` in ``sys.modules``; return its bus."""
    global BUS
    BUS = Bus()
    module = types.ModuleType("evdev")
    ecodes = types.ModuleType("evdev.ecodes")
    ecodes.EV_SYN, ecodes.EV_KEY, ecodes.EV_ABS = EV_SYN, EV_KEY, EV_ABS  # type: ignore[attr-defined]
    ecodes.ecodes = {"EV_SYN": EV_SYN, "EV_KEY": EV_KEY, "EV_ABS": EV_ABS, **CODES}  # type: ignore[attr-defined]
    for name, code in CODES.items():
        setattr(ecodes, name, code)
    module.ecodes = ecodes  # type: ignore[attr-defined]
    module.InputDevice = FakeDevice  # type: ignore[attr-defined]
    module.list_devices = list_devices  # type: ignore[attr-defined]
    module.AbsInfo = AbsInfo  # type: ignore[attr-defined]
    module.InputEvent = InputEvent  # type: ignore[attr-defined]
    sys.modules["evdev"] = module
    sys.modules["evdev.ecodes"] = ecodes
    return BUS
