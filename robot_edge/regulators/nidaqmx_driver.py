"""The paper's rig: NI-DAQmx analog outputs driving 12 SMC ITV3050 proportional pressure regulators.

Sec. VI-A: a Simulink Desktop Real-Time model and NI DAQ cards generate "proportional control voltage
signals for the regulators". An ITV3050 takes 0-10 V over its own full scale of 0.9 MPa (9 bar), so

    volts = pressure / full_scale * volts_full_scale         (bar -> V; 3 bar -> 3.33 V)

The channel map says which analog output drives which PMA. The 12 channels may sit on several devices
(a PCI-6221 has 2 AO channels, a PCI-6704 16); the driver opens one task per device, since one NI task
cannot span plug-in boards, and writes them one after the other each tick (software-timed, on demand).

[regulator] keys::

    driver = "nidaqmx"
    channels = ["Dev1/ao0", ..., "Dev1/ao11"]   # 12 physical channels in pressure order L1P1..L4P3
    full_scale = 9.0          # bar, the regulator's full-scale pressure (ITV3050: 0.9 MPa)
    volts_full_scale = 10.0   # V at full scale (ITV3050 voltage-input models: 10 V)
    timeout = 0.05            # s, longest one write may take before it counts as failed

The nidaqmx package (and NI's driver beneath it, which pip cannot install) is imported only in
:meth:`NidaqmxRegulator.connect`, so nothing else in the project needs it. Tests run this driver against
tests/fakes/fake_nidaqmx.py, a fake of the documented nidaqmx API that records the writes.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from common.config import ConfigError, RobotConfig, check_range
from robot_edge.regulators.base import CHANNEL_NAMES, CHANNELS, FloatArray, RegulatorDriver, RegulatorError, check_keys


def parse_channel(name: object, index: int) -> tuple[str, str]:
    """``"Dev1/ao3"`` -> ``("Dev1", "Dev1/ao3")``; ConfigError naming the entry otherwise."""
    if not isinstance(name, str) or name.count("/") != 1:
        raise ConfigError(
            f"regulator.channels[{index}] ({CHANNEL_NAMES[index]}) = {name!r}: expected 'Device/aoN', e.g. 'Dev1/ao0'"
        )
    device, line = name.split("/")
    if not device or not line.startswith("ao") or not line[2:].isdigit():
        raise ConfigError(
            f"regulator.channels[{index}] ({CHANNEL_NAMES[index]}) = {name!r}: expected 'Device/aoN', e.g. 'Dev1/ao0'"
        )
    return device, name


class NidaqmxRegulator(RegulatorDriver):
    """12 ITV3050 regulators on NI-DAQmx analog voltage outputs."""

    name = "nidaqmx"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        check_keys(section, {"channels", "full_scale", "volts_full_scale", "timeout"})
        super().__init__(section, robot, shared)
        channels = self.section.get("channels")
        if not isinstance(channels, list | tuple) or len(channels) != CHANNELS:
            raise ConfigError(
                f"regulator.channels = {channels!r}: expected a list of {CHANNELS} AO channels "
                f"in the order {', '.join(CHANNEL_NAMES)}"
            )
        parsed = [parse_channel(c, i) for i, c in enumerate(channels)]
        names = [p[1] for p in parsed]
        duplicate = next((n for n in names if names.count(n) > 1), None)
        if duplicate is not None:
            raise ConfigError(f"regulator.channels: {duplicate!r} is mapped to more than one PMA")
        volts = self.section.get("volts_full_scale", 10.0)
        check_range("regulator.volts_full_scale", volts, 0.0, 10.0, lo_open=True)
        self.volts_full_scale = float(volts)
        timeout = self.section.get("timeout", 0.05)
        check_range("regulator.timeout", timeout, 0.0, 10.0, lo_open=True)
        self.timeout = float(timeout)
        self.channels = tuple(names)
        # One task per device, in first-appearance order; each group lists (pressure index, channel).
        self.groups: dict[str, list[tuple[int, str]]] = {}
        for index, (device, channel) in enumerate(parsed):
            self.groups.setdefault(device, []).append((index, channel))
        self._index = {d: np.array([i for i, _ in g]) for d, g in self.groups.items()}
        self._tasks: dict[str, Any] = {}
        self.writes = 0
        self.failures = 0

    def volts(self, pressures: FloatArray) -> FloatArray:
        """V for each channel: ``pressure / full_scale * volts_full_scale``."""
        out: FloatArray = pressures / self.full_scale * self.volts_full_scale
        return out

    def connect(self) -> None:
        try:
            nidaqmx = importlib.import_module("nidaqmx")
        except ImportError as exc:
            raise RegulatorError(
                "regulator driver 'nidaqmx' needs the nidaqmx Python package and NI-DAQmx driver "
                f"(pip install 'tetra-teleop[hw]', then NI's installer): {exc}"
            ) from exc
        self._check_devices(nidaqmx)
        try:
            for device, group in self.groups.items():
                task = nidaqmx.Task(f"tetra-regulators-{device}")
                self._tasks[device] = task
                for index, channel in group:
                    task.ao_channels.add_ao_voltage_chan(
                        channel,
                        name_to_assign_to_channel=CHANNEL_NAMES[index],
                        min_val=0.0,
                        max_val=self.volts_full_scale,
                    )
        except Exception as exc:
            self.close()
            raise RegulatorError(f"nidaqmx: cannot set up the analog outputs: {type(exc).__name__}: {exc}") from exc
        self.connected = True

    def _check_devices(self, nidaqmx: Any) -> None:
        """Name a missing device before NI's own (longer) error would."""
        try:
            present = {d.name for d in nidaqmx.system.System.local().devices}
        except Exception as exc:
            raise RegulatorError(f"nidaqmx: the NI-DAQmx driver is not usable: {type(exc).__name__}: {exc}") from exc
        for device in self.groups:
            if device not in present:
                listed = ", ".join(sorted(present)) or "none"
                raise RegulatorError(
                    f"nidaqmx: device {device!r} (regulator.channels) not found; devices present: {listed}"
                )

    def close(self) -> None:
        self.connected = False
        tasks, self._tasks = self._tasks, {}
        for task in tasks.values():
            # Closing is best effort: the device is released when the process ends anyway.
            with contextlib.suppress(Exception):
                task.close()

    def _send(self, pressures: FloatArray) -> None:
        volts = self.volts(pressures)
        try:
            for device, task in self._tasks.items():
                data = [float(v) for v in volts[self._index[device]]]
                task.write(data[0] if len(data) == 1 else data, auto_start=True, timeout=self.timeout)
        except Exception:
            self.failures += 1
            raise
        self.writes += 1

    def status(self) -> dict[str, str | int | float | bool | None]:
        return {
            "driver": self.name,
            "connected": self.connected,
            "tasks": len(self._tasks),
            "writes": self.writes,
            "failures": self.failures,
        }
