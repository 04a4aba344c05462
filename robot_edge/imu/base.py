"""The IMU interface: what every inertial-measurement-unit driver on the edge implements.

An IMU on the hub gives the edge's closed-loop controllers (:mod:`robot_edge.steering`) the body's orientation and
angular rate. Contract (docs/architecture.md, "Devices"):

- built by :func:`robot_edge.imu.factory.open_imu` as ``driver_class(section, shared)``: its typed ``[imu]`` section
  (robot_edge/imu/config.py; a plain table is read as the driver's section, so a bad key is the same ConfigError)
  and the edge's shared dict (the simulated IMU finds the simulated robot in it);
- a context manager: ``with imu:`` calls :meth:`Imu.connect` and :meth:`Imu.close`;
- :meth:`Imu.read` returns the newest :class:`ImuSample` (orientation of the hub in the world, its angular rate in
  the hub frame, specific force) or raises :class:`ImuError`; it may block for one bus transaction, so the edge
  calls it from :class:`ImuReader`'s thread, never from the control thread, which only takes the newest sample.

Frames: the hub frame is {O_R} (+Z along Limb1, +X towards Limb2, docs/architecture.md); a driver whose sensor sits
otherwise maps its axes into {O_R} before returning (the BNO055's axis remap registers, for example).
"""

from __future__ import annotations

import abc
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from common.config import decode
from kit.process import BackgroundLoop
from robot_edge.imu.config import ImuSection

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)


class ImuError(RuntimeError):
    """An IMU cannot be opened, or a read failed."""


@dataclass(frozen=True)
class ImuSample:
    """One reading of the hub IMU."""

    time: float
    """s. When it was taken, on the reader's clock (monotonic on the edge, simulated time in the simulation)."""
    quaternion: FloatArray
    """(4,) w, x, y, z, unit: orientation of the hub in the world (R_world_robot)."""
    gyro: FloatArray
    """rad/s, (3,): angular velocity of the hub in the hub frame."""
    accel: FloatArray
    """m/s^2, (3,): specific force in the hub frame (+9.81 along the hub's up at rest)."""

    def rotation(self) -> FloatArray:
        """(3, 3) R_world_robot of :attr:`quaternion`."""
        w, x, y, z = (float(v) for v in self.quaternion)
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )


def make_sample(time_s: float, quaternion: Any, gyro: Any, accel: Any) -> ImuSample:
    """An :class:`ImuSample` from raw values, checked: ImuError for a wrong shape, a non-finite value or a zero
    quaternion (a driver never hands a controller a reading it cannot use)."""
    q = np.asarray(quaternion, dtype=np.float64).reshape(-1)
    g = np.asarray(gyro, dtype=np.float64).reshape(-1)
    a = np.asarray(accel, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or g.shape != (3,) or a.shape != (3,):
        raise ImuError(f"IMU sample of shapes {q.shape}, {g.shape}, {a.shape}: expected (4,), (3,), (3,)")
    if not (math.isfinite(time_s) and np.isfinite(q).all() and np.isfinite(g).all() and np.isfinite(a).all()):
        raise ImuError("IMU sample with a non-finite value")
    norm = float(np.linalg.norm(q))
    if norm < 0.5:  # a fusion filter that has not started reports zeros
        raise ImuError(f"IMU quaternion of norm {norm:.3f}: no orientation yet")
    return ImuSample(float(time_s), q / norm, g, a)


class Imu(abc.ABC):
    """Base class of every IMU driver (see the module docstring for the contract)."""

    name: str = "imu"
    """The driver's name in the configuration."""
    CONFIG: ClassVar[type[ImuSection]] = ImuSection
    """The driver's typed ``[imu]`` section (robot_edge/imu/config.py)."""

    def __init__(self, section: ImuSection | Mapping[str, Any], shared: dict[str, object]) -> None:
        if isinstance(section, Mapping):
            section = decode(self.CONFIG, {**section, "driver": self.name}, where="imu")
        elif not isinstance(section, self.CONFIG):
            raise ImuError(f"imu {self.name}: configured by a {type(section).__name__}, not a {self.CONFIG.__name__}")
        self.config: ImuSection = section
        self.shared = shared
        self.connected = False
        self.reads = 0
        self.errors = 0

    @abc.abstractmethod
    def connect(self) -> None:
        """Open the device and start its measurements. Raises :class:`ImuError`."""

    @abc.abstractmethod
    def _read(self) -> ImuSample:
        """One reading (the driver's part of :meth:`read`)."""

    def read(self) -> ImuSample:
        """The newest reading. Raises :class:`ImuError` (also when not connected)."""
        if not self.connected:
            raise ImuError(f"imu {self.name}: not connected")
        try:
            sample = self._read()
        except ImuError:
            self.errors += 1
            raise
        self.reads += 1
        return sample

    def close(self) -> None:
        """Release the device (idempotent)."""
        self.connected = False

    def status(self) -> dict[str, str | int | float | bool | None]:
        """What the state's devices map shows."""
        return {"driver": self.name, "connected": self.connected, "reads": self.reads, "errors": self.errors}

    def __enter__(self) -> Imu:
        self.connect()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class ImuReader(BackgroundLoop):
    """Reads an :class:`Imu` on its own thread at ``rate`` Hz and keeps the newest sample for the control thread.

    :meth:`latest` never blocks (one attribute read): the control loop must not wait for a bus. A read that fails
    is counted and logged once per kind; the sample it would have replaced stays, and its age says how stale it is.
    """

    def __init__(self, imu: Imu, rate: float, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__("imu-reader")
        if not (math.isfinite(rate) and 1.0 <= rate <= 2000.0):
            raise ValueError(f"imu rate = {rate!r} Hz: allowed range is [1, 2000]")
        self.imu = imu
        self.interval = 1.0 / rate
        self.clock = clock
        self._latest: tuple[float, ImuSample] | None = None
        self.failures = 0
        self.last_error: str | None = None
        self._lock = threading.Lock()

    def latest(self) -> tuple[float, ImuSample] | None:
        """(reader-clock time it arrived, sample), or None before the first good read."""
        return self._latest

    def poll(self) -> None:
        """One read (the thread's body; tests call it directly)."""
        try:
            sample = self.imu.read()
        except ImuError as exc:
            self.failures += 1
            text = str(exc)
            if text != self.last_error:
                log.warning("imu read failed: %s", text)
            self.last_error = text
            return
        self._latest = (self.clock(), sample)

    def _run(self) -> None:
        deadline = self.clock()
        while not self._stop.is_set():
            self.poll()
            deadline += self.interval
            delay = deadline - self.clock()
            if delay < 0.0:
                deadline = self.clock()  # behind (a slow bus): do not try to catch up in a burst
                delay = 0.0
            self._stop.wait(delay)
