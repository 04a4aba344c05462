"""The ``sim`` IMU: the simulated robot's hub sensors (MuJoCo framequat, gyro and accelerometer).

It reads the :class:`robot_edge.sim.simulation.Simulation` the ``sim`` regulator driver puts in
``shared["simulation"]`` on connect (its :meth:`~robot_edge.sim.simulation.Simulation.imu`, orientation noise
``[sim] imu_noise``), so the regulator driver must be connected first (the edge opens the IMU after it). The
sample's time is the simulation's clock. A ``shared["imu"]`` callable (a test's sensor) takes precedence.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from robot_edge.imu.base import Imu, ImuError, ImuSample, make_sample
from robot_edge.imu.config import SimImuConfig


class SimImu(Imu):
    """The simulated hub IMU (see the module docstring). Takes no keys of its own beyond ``rate``."""

    name = "sim"
    CONFIG = SimImuConfig

    def __init__(self, section: SimImuConfig | Mapping[str, Any], shared: dict[str, object]) -> None:
        super().__init__(section, shared)
        self._source: Callable[[], Any] | None = None

    def connect(self) -> None:
        source = self.shared.get("imu")
        if not callable(source):
            simulation = self.shared.get("simulation")
            source = getattr(simulation, "imu", None)
        if not callable(source):
            raise ImuError("imu sim: no simulated robot (open the 'sim' regulator driver first)")
        self._source = source
        self.connected = True

    def _read(self) -> ImuSample:
        assert self._source is not None
        r = self._source()
        return make_sample(r.time, r.quaternion, r.gyro, r.accel)
