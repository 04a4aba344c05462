"""The paper's analog stick: two 10 kOhm trimpots read as 1-5 V through an NI DAQ (Sec. V-A).

The trimpot wipers go to two analog inputs (``channel_x``, ``channel_y``); one on-demand sample per axis
is read at the console's intent rate. Volts become stick values through the project's joystick map
(``common.joystick.stick_from_volts``: 1 V -> -sigma_max, 5 V -> +sigma_max, 3 V centre), which also
judges wiring faults: a reading far outside 1-5 V (an open wiper reads about 0 V) centres the whole
stick and is shown as a fault, never as full deflection. The stick's press switch, if wired to a
digital line (``switch_line``), is the deadman: the robot is driven only while it is closed.

``nidaqmx`` (NI's Python API; it also needs NI's driver, which pip cannot install) is imported when
the stick is opened. A DAQ error closes the tasks and centres the stick; the driver reopens them once a
second.
"""

from __future__ import annotations

from typing import Any

from common.config import JoystickConfig
from common.joystick import stick_from_volts
from console.config import DaqConfig
from console.input.base import StickInput, StickSample

RETRY_INTERVAL = 1.0
"""s. How often a failed DAQ is opened again."""
AI_RANGE = (0.0, 10.0)
"""V. Input range asked of the DAQ: covers the 1-5 V stick with room to see wiring faults (0 V, 5+ V)."""


class DaqStick(StickInput):
    """See the module docstring."""

    name = "daq"

    def __init__(self, joystick: JoystickConfig, config: DaqConfig | None = None) -> None:
        super().__init__(joystick)
        self.config = config or DaqConfig()
        self.has_deadman = bool(self.config.switch_line)
        self._nidaqmx: Any = None
        self._ai: Any = None
        self._di: Any = None
        self._status = "not opened"
        self._next_try = 0.0
        self.last_volts: tuple[float, float] | None = None
        """V. The last raw trimpot readings (x, y), for display and diagnosis."""

    def _load(self) -> Any:
        if self._nidaqmx is None:
            try:
                import nidaqmx
            except ImportError as exc:
                raise RuntimeError(
                    "the DAQ stick needs NI-DAQmx: pip install 'tetra-teleop[hw]' and NI's driver"
                ) from exc
            self._nidaqmx = nidaqmx
        return self._nidaqmx

    def _terminal(self, nidaqmx: Any) -> Any:
        constants = nidaqmx.constants.TerminalConfiguration
        name = self.config.terminal
        if name == "DIFFERENTIAL":  # nidaqmx >= 0.6 calls it DIFF, older releases DIFFERENTIAL
            return getattr(constants, "DIFF", None) or constants.DIFFERENTIAL
        return getattr(constants, name)

    def open(self) -> None:
        try:
            self._connect()
        except Exception as exc:  # the console must start even without the DAQ: read() reports it
            self._status = str(exc)
            self.close()

    def _connect(self) -> None:
        nidaqmx = self._load()
        ai = nidaqmx.Task()
        try:
            for channel in (self.config.channel_x, self.config.channel_y):
                ai.ai_channels.add_ai_voltage_chan(
                    channel, terminal_config=self._terminal(nidaqmx), min_val=AI_RANGE[0], max_val=AI_RANGE[1]
                )
        except Exception:
            ai.close()
            raise
        self._ai = ai
        if self.config.switch_line:
            di = nidaqmx.Task()
            try:
                di.di_channels.add_di_chan(self.config.switch_line)
            except Exception:
                di.close()
                raise
            self._di = di
        self._status = f"DAQ {self.config.channel_x}, {self.config.channel_y}"

    def close(self) -> None:
        for name in ("_ai", "_di"):
            task = getattr(self, name)
            setattr(self, name, None)
            if task is not None:
                try:
                    task.close()
                except Exception as exc:  # a task that fails to close is gone anyway
                    self._status = f"closing DAQ task: {exc}"

    def read(self, now: float) -> StickSample:
        if self._ai is None:
            if now >= self._next_try:
                self._next_try = now + RETRY_INTERVAL
                self.open()
            if self._ai is None:
                return StickSample(enabled=False, ok=False, status=self._status)
        try:
            volts = self._ai.read()
            closed = bool(self._di.read()) if self._di is not None else True
            vx, vy = float(volts[0]), float(volts[1])
        except Exception as exc:  # nidaqmx.errors.DaqError, a short read: centre and retry later
            self._status = f"DAQ read failed: {exc}"
            self.close()
            self._next_try = now + RETRY_INTERVAL
            return StickSample(enabled=False, ok=False, status=self._status)
        self.last_volts = (vx, vy)
        try:
            reading = stick_from_volts(vx, vy, self.joystick)
        except ValueError as exc:  # NaN from the driver
            return StickSample(enabled=False, ok=False, status=f"DAQ reading unusable: {exc}")
        if reading.fault:
            faults = "; ".join(reading.describe_faults())
            return StickSample(enabled=False, ok=False, status=f"stick wiring fault: {faults}")
        sx = -reading.sigma_x if self.config.invert_x else reading.sigma_x
        sy = -reading.sigma_y if self.config.invert_y else reading.sigma_y
        s = self.joystick.sigma_max
        return self.sample_from_unit(sx / s, sy / s, enabled=closed, status=f"{vx:.2f} V, {vy:.2f} V")
