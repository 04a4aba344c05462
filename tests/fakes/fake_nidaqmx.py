"""A fake of the parts of the ``nidaqmx`` API the regulator driver uses, recording every write.

Mirrors the documented API (nidaqmx-python 1.x): ``nidaqmx.Task(new_task_name)`` as a context manager,
``task.ao_channels.add_ao_voltage_chan(physical_channel, name_to_assign_to_channel, min_val, max_val)``,
``task.write(data, auto_start, timeout)`` (a scalar for a one-channel task, a list of one value per
channel otherwise), ``task.close()``, ``nidaqmx.system.System.local().devices`` (objects with ``.name``)
and ``nidaqmx.errors.DaqError``. Like the real driver it refuses channels on missing devices, values
outside a channel's [min_val, max_val], and use of a closed task.

Use :func:`install` in a test to put a fresh fake in ``sys.modules["nidaqmx"]``.
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass, field
from typing import Any


class DaqError(Exception):
    """nidaqmx.errors.DaqError(message, error_code, task_name='')."""

    def __init__(self, message: str, error_code: int, task_name: str = "") -> None:
        super().__init__(message)
        self.error_code = error_code
        self.task_name = task_name


@dataclass
class Channel:
    physical: str
    name: str
    min_val: float
    max_val: float


@dataclass
class Rig:
    """The fake machine: which devices exist, and everything the tasks did."""

    devices: list[str] = field(default_factory=lambda: ["Dev1"])
    tasks: list[FakeTask] = field(default_factory=list)
    writes: list[tuple[str, list[float]]] = field(default_factory=list)
    """(task name, one value per channel) for every write, in order."""
    fail_next_writes: int = 0
    """Make this many upcoming writes raise DaqError (a pulled cable, a driver hiccup)."""


RIG = Rig()


class _AOChannels:
    def __init__(self, task: FakeTask) -> None:
        self._task = task

    def add_ao_voltage_chan(
        self, physical_channel: str, name_to_assign_to_channel: str = "", min_val: float = -10.0,
        max_val: float = 10.0, **_: Any,
    ) -> Channel:
        self._task._check_open()
        device = physical_channel.split("/")[0]
        if device not in RIG.devices:
            raise DaqError(f"Device identifier is invalid. Device Specified: {device}", -200220, self._task.name)
        if not -10.0 <= min_val < max_val <= 10.0:
            raise DaqError("Requested value is not a supported value for this property.", -200077, self._task.name)
        channel = Channel(physical_channel, name_to_assign_to_channel or physical_channel, min_val, max_val)
        self._task.channels.append(channel)
        return channel


class FakeTask:
    """nidaqmx.Task."""

    def __init__(self, new_task_name: str = "") -> None:
        self.name = new_task_name or f"_unnamedTask<{len(RIG.tasks)}>"
        if any(t.name == self.name and not t.closed for t in RIG.tasks):
            raise DaqError(f"Task name is already in use: {self.name}", -50103, self.name)
        self.channels: list[Channel] = []
        self.closed = False
        self.ao_channels = _AOChannels(self)
        RIG.tasks.append(self)

    def __enter__(self) -> FakeTask:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise DaqError("Task specified is invalid or does not exist.", -200088, self.name)

    def write(self, data: Any, auto_start: Any = True, timeout: float = 10.0) -> int:
        self._check_open()
        values = [float(data)] if not isinstance(data, list | tuple) else [float(v) for v in data]
        if len(self.channels) > 1 and len(values) != len(self.channels):
            raise DaqError("Write cannot be performed, because the number of channels in the data does not "
                           "match the number of channels in the task.", -200524, self.name)
        if RIG.fail_next_writes > 0:
            RIG.fail_next_writes -= 1
            raise DaqError("Onboard device memory underflow (fake).", -200621, self.name)
        for value, channel in zip(values, self.channels, strict=False):
            if not channel.min_val <= value <= channel.max_val:
                raise DaqError(f"Requested value {value} is out of range for {channel.physical}", -200561, self.name)
        RIG.writes.append((self.name, values))
        return 1

    def close(self) -> None:
        self.closed = True


@dataclass
class _Device:
    name: str


class _System:
    @staticmethod
    def local() -> _System:
        return _System()

    @property
    def devices(self) -> list[_Device]:
        return [_Device(n) for n in RIG.devices]


def install(devices: list[str] | None = None) -> Rig:
    """Put a fresh fake ``nidaqmx`` (with these devices) into sys.modules; returns its Rig."""
    global RIG
    RIG = Rig(devices=list(devices) if devices is not None else ["Dev1"])
    module = types.ModuleType("nidaqmx")
    module.Task = FakeTask  # type: ignore[attr-defined]
    errors = types.ModuleType("nidaqmx.errors")
    errors.DaqError = DaqError  # type: ignore[attr-defined]
    system = types.ModuleType("nidaqmx.system")
    system.System = _System  # type: ignore[attr-defined]
    module.errors = errors  # type: ignore[attr-defined]
    module.system = system  # type: ignore[attr-defined]
    sys.modules["nidaqmx"] = module
    sys.modules["nidaqmx.errors"] = errors
    sys.modules["nidaqmx.system"] = system
    return RIG


def uninstall() -> None:
    """Remove the fake from sys.modules."""
    for name in ("nidaqmx", "nidaqmx.errors", "nidaqmx.system"):
        sys.modules.pop(name, None)
