"""A fake of the parts of the ``nidaqmx`` API the console's analog stick uses (analog and digital input).

Mirrors the documented API (nidaqmx-python 1.x): ``nidaqmx.Task()``,
``task.ai_channels.add_ai_voltage_chan(physical_channel, name_to_assign_to_channel="",
terminal_config=TerminalConfiguration.DEFAULT, min_val=-5.0, max_val=5.0)``,
``task.di_channels.add_di_chan(lines)``, ``task.read()`` (one on-demand sample: a float for a one-channel
task, a list of one value per channel otherwise; a bool for one digital line), ``task.close()``,
``nidaqmx.constants.TerminalConfiguration`` (DEFAULT, RSE, NRSE, DIFF, PSEUDO_DIFF) and
``nidaqmx.errors.DaqError``. Like the real driver it refuses channels on missing devices and use of a
closed task. The test sets the voltage on each physical channel in :class:`Rig` and can make reads fail.

:func:`install` puts a fresh fake in ``sys.modules["nidaqmx"]`` and returns its rig.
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
class Rig:
    """The fake machine: devices, the voltage on each analog input, the state of each digital line."""

    devices: list[str] = field(default_factory=lambda: ["Dev1"])
    volts: dict[str, float] = field(default_factory=dict)
    lines: dict[str, bool] = field(default_factory=dict)
    fail_next_reads: int = 0
    """Make this many upcoming reads raise DaqError (a pulled cable)."""
    tasks: list[FakeTask] = field(default_factory=list)
    channels: list[dict[str, Any]] = field(default_factory=list)
    """Every channel ever added: physical name, kind, terminal, range."""


RIG = Rig()


def _check_device(task: FakeTask, physical: str) -> None:
    device = physical.split("/")[0]
    if device not in RIG.devices:
        raise DaqError(f"Device identifier is invalid. Device Specified: {device}", -200220, task.name)


class _AIChannels:
    def __init__(self, task: FakeTask) -> None:
        self._task = task

    def add_ai_voltage_chan(
        self, physical_channel: str, name_to_assign_to_channel: str = "",
        terminal_config: TerminalConfiguration = TerminalConfiguration.DEFAULT, min_val: float = -5.0,
        max_val: float = 5.0, **_: Any,
    ) -> None:
        self._task._check_open()
        _check_device(self._task, physical_channel)
        if not isinstance(terminal_config, TerminalConfiguration):
            raise DaqError(f"invalid terminal configuration {terminal_config!r}", -200077, self._task.name)
        if not -10.0 <= min_val < max_val <= 10.0:
            raise DaqError("Requested value is not a supported value for this property.", -200077, self._task.name)
        self._task.ai.append(physical_channel)
        RIG.channels.append({"physical": physical_channel, "kind": "ai", "terminal": terminal_config,
                             "min_val": min_val, "max_val": max_val})


class _DIChannels:
    def __init__(self, task: FakeTask) -> None:
        self._task = task

    def add_di_chan(self, lines: str, name_to_assign_to_lines: str = "", **_: Any) -> None:
        self._task._check_open()
        _check_device(self._task, lines)
        self._task.di.append(lines)
        RIG.channels.append({"physical": lines, "kind": "di"})


class FakeTask:
    """nidaqmx.Task with analog and digital input channels."""

    def __init__(self, new_task_name: str = "") -> None:
        self.name = new_task_name or f"_unnamedTask<{len(RIG.tasks)}>"
        self.ai: list[str] = []
        self.di: list[str] = []
        self.closed = False
        self.reads = 0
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

    def read(self, number_of_samples_per_channel: Any = None, timeout: float = 10.0) -> Any:
        self._check_open()
        if not self.ai and not self.di:
            raise DaqError("Task contains no channels.", -200478, self.name)
        if RIG.fail_next_reads > 0:
            RIG.fail_next_reads -= 1
            raise DaqError("Device has been removed (fake).", -88709, self.name)
        self.reads += 1
        if self.ai:
            values = [float(RIG.volts.get(c, 0.0)) for c in self.ai]  # an open input floats near 0 V
            return values[0] if len(values) == 1 else values
        states = [bool(RIG.lines.get(c, False)) for c in self.di]
        return states[0] if len(states) == 1 else states

    def close(self) -> None:
        self.closed = True


def install() -> Rig:
    """Put a fresh fake ``nidaqmx`` (with ``constants`` and ``errors``) in ``sys.modules``; return its rig."""
    global RIG
    RIG = Rig()
    module = types.ModuleType("nidaqmx")
    constants = types.ModuleType("nidaqmx.constants")
    errors = types.ModuleType("nidaqmx.errors")
    constants.TerminalConfiguration = TerminalConfiguration  # type: ignore[attr-defined]
    errors.DaqError = DaqError  # type: ignore[attr-defined]
    module.Task = FakeTask  # type: ignore[attr-defined]
    module.constants = constants  # type: ignore[attr-defined]
    module.errors = errors  # type: ignore[attr-defined]
    sys.modules["nidaqmx"] = module
    sys.modules["nidaqmx.constants"] = constants
    sys.modules["nidaqmx.errors"] = errors
    return RIG
