"""A first-order pressure-lag model of the regulators: the simulated robot until MuJoCo is there.

Each regulator's output pressure follows its command as ``dp/dt = (p_cmd - p) / tau`` (an SMC ITV3050
settles in about 0.1 s, anchors.md; the tubing adds some). The model integrates exactly between writes,
``p <- p_cmd + (p - p_cmd) exp(-dt / tau)``, so the result does not depend on the control rate.

[regulator] keys: ``driver = "lag"``, ``tau`` (s, default 0.15), ``full_scale`` (bar, default 9).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from common.config import RobotConfig, check_range
from robot_edge.regulators.base import CHANNELS, FloatArray, RegulatorDriver, check_keys


class LagRegulator(RegulatorDriver):
    """Twelve first-order lags; :meth:`measured` is the simulated regulator output (bar)."""

    name = "lag"

    def __init__(
        self,
        section: Mapping[str, Any],
        robot: RobotConfig,
        shared: dict[str, object],
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        check_keys(section, {"tau", "full_scale"})
        super().__init__(section, robot, shared)
        tau = self.section.get("tau", 0.15)
        check_range("regulator.tau", tau, 0.0, 10.0)
        self.tau = float(tau)
        """s. Time constant of every regulator (0: the output follows the command at once)."""
        self._clock = clock
        self._output = np.full(CHANNELS, robot.pressure.offset)
        self._command = self._output.copy()
        self._last: float | None = None
        self.writes = 0

    def connect(self) -> None:
        self.connected = True
        self._last = self._clock()

    def close(self) -> None:
        self.connected = False

    def _advance(self, now: float) -> None:
        if self._last is not None:
            dt = max(0.0, now - self._last)
            decay = 0.0 if self.tau == 0.0 else math.exp(-dt / self.tau)
            self._output = self._command + (self._output - self._command) * decay
        self._last = now

    def _send(self, pressures: FloatArray) -> None:
        self._advance(self._clock())
        self._command = pressures.copy()
        self.writes += 1

    def measured(self) -> FloatArray:
        """bar. The simulated regulator outputs now (shape (12,))."""
        self._advance(self._clock())
        return self._output.copy()

    def status(self) -> dict[str, str | int | float | bool | None]:
        return {"driver": self.name, "connected": self.connected, "tau": self.tau, "writes": self.writes}
