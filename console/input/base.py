"""The stick-input interface and the factory that picks a driver by name, importing it lazily."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from types import TracebackType
from typing import Self

from common.config import JoystickConfig
from console.config import InputConfig


@dataclass(frozen=True, slots=True)
class StickSample:
    """One reading of the operator's stick.

    ``sigma_x``/``sigma_y`` are the paper's stick values (Sec. V-B), already clipped to
    [-sigma_max, sigma_max]: +x right, +y forward. ``enabled`` is False while a deadman exists and is not
    held (the console then commands a stop). ``ok`` is False when the device is missing or failed; the
    sample is then centred and ``status`` says why.
    """

    sigma_x: float = 0.0
    sigma_y: float = 0.0
    enabled: bool = True
    ok: bool = True
    status: str = ""

    @property
    def active(self) -> tuple[float, float]:
        """The stick the robot should get: centred unless the sample is ok and enabled."""
        if self.ok and self.enabled:
            return self.sigma_x, self.sigma_y
        return 0.0, 0.0


CENTRE = StickSample()


def clip_unit(value: float) -> float:
    """Clip to [-1, 1]; NaN (a broken reading) becomes 0 so it can never reach the robot."""
    if not math.isfinite(value):
        return 0.0
    return -1.0 if value < -1.0 else 1.0 if value > 1.0 else value


class StickInput(ABC):
    """A stick the console reads at its intent rate.

    ``read`` is called from the console's sender thread at a fixed rate (default 50 Hz); it must return
    promptly (a few ms at most) and never raise for a device problem: it returns a centred sample with
    ``ok=False`` and a status instead, and tries to recover by itself on later reads.
    """

    #: short name shown in the console ("keyboard", "gamepad", ...)
    name: str = "stick"
    #: whether this input has an enable button; without one ``enabled`` is always True
    has_deadman: bool = False

    def __init__(self, joystick: JoystickConfig) -> None:
        self.joystick = joystick

    def open(self) -> None:  # noqa: B027 - optional hook, most drivers need nothing
        """Acquire the device. Failures are reported by ``read``, not raised, so the console starts anyway."""

    @abstractmethod
    def read(self, now: float) -> StickSample:
        """The stick at monotonic time ``now`` (s)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the device. Idempotent."""

    def sample_from_unit(self, x: float, y: float, *, enabled: bool = True, status: str = "") -> StickSample:
        """A sample from normalised axes in [-1, 1] (clipped), scaled to sigma (Sec. V-B)."""
        s = self.joystick.sigma_max
        return StickSample(clip_unit(x) * s, clip_unit(y) * s, enabled=enabled, status=status)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_input(config: InputConfig, joystick: JoystickConfig) -> StickInput:
    """The driver named by ``config.kind``, constructed (not yet opened). Vendor libraries load on open."""
    if config.kind == "keyboard":
        from console.input.keyboard import KeyboardStick

        return KeyboardStick(joystick, config.keyboard)
    if config.kind == "gamepad":
        from console.input.gamepad import GamepadStick

        return GamepadStick(joystick, config.gamepad)
    if config.kind == "daq":
        from console.input.daq import DaqStick

        return DaqStick(joystick, config.daq)
    if config.kind == "replay":
        from console.input.replay import ReplayStick

        return ReplayStick.from_file(joystick, config.replay)
    raise ValueError(f"input.kind = {config.kind!r}: allowed values are keyboard, gamepad, daq, replay")
