"""A fake of the parts of the ``nidaqmx`` API that tetra-teleop uses, recording what the tasks do.

Mirrors the documented API (nidaqmx-python 1.x):

- ``nidaqmx.Task(new_task_name)`` as a context manager, ``task.close()``;
- analog output (the regulator driver): ``task.ao_channels.add_ao_voltage_chan(physical_channel,
  name_to_assign_to_channel, min_val, max_val)``, ``task.write(data, auto_start, timeout)`` (a scalar for a
  one-channel task, a list of one value per channel otherwise);
- analog and digital input (the console's trimpot joystick): ``task.ai_channels.add_ai_voltage_chan(
  physical_channel, name_to_assign_to_channel="", terminal_config=TerminalConfiguration.DEFAULT,
  min_val=-5.0, max_val=5.0)``, ``task.di_channels.add_di_chan(lines)``, ``task.read()`` (one on-demand
  sample: a float for one channel, a list otherwise; a bool for one digital line);
- ``nidaqmx.constants.TerminalConfiguration``, ``nidaqmx.system.System.local().devices`` (objects with
  ``.name``) and ``nidaqmx.errors.DaqError``.

Like the real driver it refuses channels on missing devices, values outside a channel's [min_val,
max_val], and use of a closed task. A test sets the voltage on each analog input and the state of each
digital line in :class:`Rig`, and can make writes or reads fail.

:func:`install` puts a fresh fake in ``sys.modules["nidaqmx"]`` and returns its rig; :func:`uninstall`
removes it.
"""

from __future__ import annotations

import enum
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


class TerminalConfiguration(enum.Enum):
    """nidaqmx.constants.TerminalConfiguration (values as in NI-DAQmx)."""

    DEFAULT = -1
    RSE = 10083
    NRSE = 10078
    DIFF = 10106
    PSEUDO_DIFF = 12529


@dataclass
class Channel:
    """One analog output channel of a task."""

    physical: str
    name: str
    min_val: float
    max_val: float


@dataclass
class Rig:
    """The fake machine: which devices exist, what is on the inputs, and everything the tasks did."""

    devices: list[str] = field(default_factory=lambda: ["Dev1"])
    tasks: list[FakeTask] = field(default_factory=list)
    writes: list[tuple[str, list[float]]] = field(default_factory=list)
    """(task name, one value per channel) for every analog output write, in order."""
    fail_next_writes: int = 0
    """Make this many upcoming writes raise DaqError (a pulled cable, a driver hiccup)."""
    volts: dict[str, float] = field(default_factory=dict)
    """V on each analog input, by physical channel; an input not listed floats near 0 V."""
    lines: dict[str, bool] = field(default_factory=dict)
    """State of each digital input line, by physical line."""
    fail_next_reads: int = 0
    """Make this many upcoming reads raise DaqError (a pulled cable)."""
    channels: list[dict[str, Any]] = field(default_factory=list)
    """Every input channel ever added: physical name, kind, terminal, range."""


RIG = Rig()


def _check_device(task: FakeTask, physical: str) -> None:
    device = physical.split("/")[0]
    if device not in RIG.devices:
        raise DaqError(f"Device identifier is invalid. Device Specified: {device}", -200220, task.name)


def _check_range(task: FakeTask, min_val: float, max_val: float) -> None:
    if not -10.0 <= min_val < max_val <= 10.0:
        raise DaqError("Requested value is not a supported value for this property.", -200077, task.name)


class _AOChannels:
    def __init__(self, task: FakeTask) -> None:
        self._task = task

    def add_ao_voltage_chan(
        self,
        physical_channel: str,
        name_to_assign_to_channel: str = "",
        min_val: float = -10.0,
        max_val: float = 10.0,
        **_: Any,
    ) -> Channel:
        self._task._check_open()
        _check_device(self._task, physical_channel)
        _check_range(self._task, min_val, max_val)
        channel = Channel(physical_channel, name_to_assign_to_channel or physical_channel, min_val, max_val)
        self._task.channels.append(channel)
        return channel


class _AIChannels:
    def __init__(self, task: FakeTask) -> None:
        self._task = task

    def add_ai_voltage_chan(
        self,
        physical_channel: str,
        name_to_assign_to_channel: str = "",
        terminal_config: TerminalConfiguration = TerminalConfiguration.DEFAULT,
        min_val: float = -5.0,
        max_val: float = 5.0,
        **_: Any,
    ) -> None:
        self._task._check_open()
        _check_device(self._task, physical_channel)
        if not isinstance(terminal_config, TerminalConfiguration):
            raise DaqError(f"invalid terminal configuration {terminal_config!r}", -200077, self._task.name)
        _check_range(self._task, min_val, max_val)
        self._task.ai.append(physical_channel)
        RIG.channels.append(
            {
                "physical": physical_channel,
                "kind": "ai",
                "terminal": terminal_config,
                "min_val": min_val,
                "max_val": max_val,
            }
        )


class _DIChannels:
    def __init__(self, task: FakeTask) -> None:
        self._task = task

    def add_di_chan(self, lines: str, name_to_assign_to_lines: str = "", **_: Any) -> None:
        self._task._check_open()
        _check_device(self._task, lines)
        self._task.di.append(lines)
        RIG.channels.append({"physical": lines, "kind": "di"})


class FakeTask:
    """nidaqmx.Task with analog output, analog input and digital input channels."""

    def __init__(self, new_task_name: str = "") -> None:
        self.name = new_task_name or f"_unnamedTask<{len(RIG.tasks)}>"
        if any(t.name == self.name and not t.closed for t in RIG.tasks):
            raise DaqError(f"Task name is already in use: {self.name}", -50103, self.name)
        self.channels: list[Channel] = []
        """Analog output channels, in the order added (the order of ``write``'s values)."""
        self.ai: list[str] = []
        self.di: list[str] = []
        self.closed = False
        self.reads = 0
        self.ao_channels = _AOChannels(self)
        self.ai_channels = _AIChannels(self)
        self.di_channels = _DIChannels(self)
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
            raise DaqError(
                "Write cannot be performed, because the number of channels in the data does not "
                "match the number of channels in the task.",
                -200524,
                self.name,
            )
        if RIG.fail_next_writes > 0:
            RIG.fail_next_writes -= 1
            raise DaqError("Onboard device memory underflow (fake).", -200621, self.name)
        for value, channel in zip(values, self.channels, strict=False):
            if not channel.min_val <= value <= channel.max_val:
                raise DaqError(f"Requested value {value} is out of range for {channel.physical}", -200561, self.name)
        RIG.writes.append((self.name, values))
        return 1

    def read(self, number_of_samples_per_channel: Any = None, timeout: float = 10.0) -> Any:
        self._check_open()
        if not self.ai and not self.di:
            raise DaqError("Task contains no channels.", -200478, self.name)
        if RIG.fail_next_reads > 0:
            RIG.fail_next_reads -= 1
            raise DaqError("Device has been removed (fake).", -88709, self.name)
        self.reads += 1
        if self.ai:
            values = [float(RIG.volts.get(c, 0.0)) for c in self.ai]
            return values[0] if len(values) == 1 else values
        states = [bool(RIG.lines.get(c, False)) for c in self.di]
        return states[0] if len(states) == 1 else states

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


_MODULES = ("nidaqmx", "nidaqmx.constants", "nidaqmx.errors", "nidaqmx.system")


def install(devices: list[str] | None = None) -> Rig:
    """Put a fresh fake ``nidaqmx`` (with these devices) into sys.modules; returns its Rig."""
    global RIG
    RIG = Rig(devices=list(devices) if devices is not None else ["Dev1"])
    module = types.ModuleType("nidaqmx")
    constants = types.ModuleType("nidaqmx.constants")
    errors = types.ModuleType("nidaqmx.errors")
    system = types.ModuleType("nidaqmx.system")
    module.Task = FakeTask  # type: ignore[attr-defined]
    constants.TerminalConfiguration = TerminalConfiguration  # type: ignore[attr-defined]
    errors.DaqError = DaqError  # type: ignore[attr-defined]
    system.System = _System  # type: ignore[attr-defined]
    module.constants = constants  # type: ignore[attr-defined]
    module.errors = errors  # type: ignore[attr-defined]
    module.system = system  # type: ignore[attr-defined]
    for name, mod in zip(_MODULES, (module, constants, errors, system), strict=True):
        sys.modules[name] = mod
    return RIG


def uninstall() -> None:
    """Remove the fake from sys.modules."""
    for name in _MODULES:
        sys.modules.pop(name, None)
