"""The regulator interface: what every pressure-regulator driver implements.

A driver owns the 12 proportional pressure regulators (one per PMA; the paper's rig uses SMC ITV3050s
driven by NI DAQ analog outputs, Sec. VI-A). Contract (docs/architecture.md, "Devices"):

- constructed by :func:`robot_edge.regulators.factory.open_regulator` as
  ``driver_class(section, robot, shared)``: its TOML table, the robot configuration and the edge's
  per-process dict of shared objects (the simulation's driver and camera share one world through it);
- a context manager: ``with driver:`` calls :meth:`connect` and :meth:`close`;
- :meth:`write` takes 12 pressures in bar, ordered limb-major by physical limb (L1P1..L4P3), and returns
  what was really commanded after clamping to the regulator range; it raises :class:`RegulatorError`
  when the hardware refuses, which the control loop turns into its safe state.

Drivers never trust their input: NaN or infinite pressures are replaced by the low end of the range
before anything reaches hardware (the safety filter upstream should have caught them already).
"""

from __future__ import annotations

import abc
from collections.abc import Mapping, Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Any, Final, Protocol

import numpy as np
from numpy.typing import NDArray

from common.config import ConfigError, RobotConfig, check_range

if TYPE_CHECKING:
    from robot_edge.pose import PoseSource

FloatArray = NDArray[np.float64]

CHANNELS: Final = 12
"""Regulators per robot: four limbs of three PMAs."""
CHANNEL_NAMES: Final = tuple(f"L{j}P{i}" for j in range(1, 5) for i in range(1, 4))
"""Names of the 12 channels in pressure order: L1P1, L1P2, L1P3, L2P1, ..., L4P3."""


class RegulatorError(RuntimeError):
    """A regulator driver cannot be opened, or a write failed."""


class RegulatorDriver(abc.ABC):
    """Base class of every regulator driver (see the module docstring for the contract)."""

    name: str = "regulator"
    """The driver's name in the configuration ("sim", "lag", "nidaqmx", "dry-run")."""

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        self.robot = robot
        self.shared = shared
        self.section = dict(section)
        full_scale = self.section.get("full_scale", 9.0)
        check_range("regulator.full_scale", full_scale, 0.0, 100.0, lo_open=True)
        self.full_scale = float(full_scale)
        """bar. The regulator's own full-scale pressure (ITV3050: 0.9 MPa = 9 bar)."""
        # The commanded range is the robot's (0-3 bar, Sec. III-A) inside what the regulator can do.
        self.p_min = float(robot.pressure.p_min)
        self.p_max = float(min(robot.pressure.p_max, self.full_scale))
        if self.p_max <= self.p_min:
            raise ConfigError(f"regulator.full_scale = {self.full_scale!r}: below pressure.p_min = {self.p_min} bar")
        self.connected = False

    # lifecycle ------------------------------------------------------------------------------------

    def __enter__(self) -> RegulatorDriver:
        self.connect()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device. Raises RegulatorError naming what is missing."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device. Safe to call twice and after a failed connect."""

    @abc.abstractmethod
    def _send(self, pressures: FloatArray) -> None:
        """Command the already clamped pressures (bar, shape (12,))."""

    # writing --------------------------------------------------------------------------------------

    def clamp(self, pressures: object) -> FloatArray:
        """12 pressures limited to [p_min, p_max] bar; NaN and +-inf become p_min (the safe side)."""
        values = np.asarray(pressures, dtype=np.float64).reshape(-1)
        if values.shape != (CHANNELS,):
            raise RegulatorError(f"{self.name}: expected {CHANNELS} pressures, got {values.shape[0]}")
        # ufuncs directly: np.clip's Python wrapper costs more than the work for 12 values.
        safe = np.where(np.isfinite(values), values, self.p_min)
        out: FloatArray = np.minimum(np.maximum(safe, self.p_min), self.p_max)
        return out

    def write(self, pressures: object) -> FloatArray:
        """Command 12 pressures (bar); returns what was really commanded after clamping.

        Raises RegulatorError if the driver is not connected or the device refused the write.
        """
        if not self.connected:
            raise RegulatorError(f"{self.name}: write before connect (or after close)")
        commanded = self.clamp(pressures)
        try:
            self._send(commanded)
        except RegulatorError:
            raise
        except Exception as exc:  # vendor libraries raise their own types; the loop needs one
            raise RegulatorError(f"{self.name}: write failed: {type(exc).__name__}: {exc}") from exc
        return commanded

    def status(self) -> dict[str, str | int | float | bool | None]:
        """Small map of scalars for the robot state. Never blocks, never raises."""
        return {"driver": self.name, "connected": self.connected}

    # what the driver offers the edge besides pressures (the simulated robot offers both) ---------------

    def pose_source(self) -> PoseSource | None:
        """How the body lies (robot_edge/pose.py), if this driver can sense it; asked after :meth:`connect`."""
        return None

    def edge_parts(self) -> Sequence[EdgePart]:
        """Parts the edge runs beside the control loop while this driver is connected (started after the
        transport opens, stopped before it closes), e.g. the simulation's ground-truth pose publisher."""
        return ()


class EdgePart(Protocol):
    """Something a driver adds to the edge: started with the open transport, stopped in reverse order."""

    def start(self, transport: Any) -> None:
        """Start, given the edge's :class:`robot_edge.transport.EdgeTransport` (open)."""

    def stop(self) -> None:
        """Stop (idempotent; never raises)."""


def check_keys(section: Mapping[str, Any], allowed: set[str], table: str = "regulator") -> None:
    """Reject keys a driver does not know (a typo must not fall back to a default silently)."""
    unknown = sorted(set(section) - allowed - {"driver"})
    if unknown:
        raise ConfigError(f"unknown key '{table}.{unknown[0]}'; known keys: {', '.join(sorted(allowed | {'driver'}))}")
