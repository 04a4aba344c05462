"""The ``sim`` regulator driver: the 12 pressures go to the simulated robot instead of to regulators.

Built by :func:`robot_edge.regulators.factory.open_regulator` as ``SimRegulatorDriver(section, robot,
shared)`` with the ``[sim]`` table (keys: :class:`robot_edge.sim.config.SimConfig`, the camera optics of
:class:`robot_edge.sim.config.SimCameraConfig`, and the regulator's ``full_scale``). It creates the
:class:`robot_edge.sim.simulation.Simulation` in ``shared["simulation"]`` (or reuses the one the camera
made) and, while connected, keeps its real-time thread running. Closing it puts the limbs at rest.

It offers the edge, typed (no keys in ``shared``): a :class:`robot_edge.pose.ToppleWatch` over the simulated IMU
(the top limb and the suggested remap in the state, the optional ``auto_remap``) and the ground-truth pose
publisher as an edge part (:class:`robot_edge.sim.ground_truth.GroundTruthPart`).

Clamping is the regulator base class's: a pressure outside the range is limited, NaN or infinity becomes
the low end of the range, and what was really commanded is returned.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import mujoco  # noqa: F401  (imported here so that the factory falls back to "lag" when MuJoCo is absent)

from common.config import RobotConfig, section_fields
from robot_edge.pose import PoseSource, ToppleWatch
from robot_edge.regulators.base import EdgePart, FloatArray, RegulatorDriver, RegulatorError, check_keys
from robot_edge.sim.config import SimCameraConfig, SimConfig, split_section
from robot_edge.sim.ground_truth import GroundTruthPart
from robot_edge.sim.simulation import Simulation, shared_simulation
from robot_edge.sim.topple import ToppleMonitor

_KEYS = {*section_fields(SimConfig), *section_fields(SimCameraConfig)}


class SimRegulatorDriver(RegulatorDriver):
    """Regulators of the simulated robot (see the module docstring)."""

    name = "sim"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        super().__init__(section, robot, shared)
        check_keys(section, _KEYS | {"full_scale"}, table="sim")
        self.sim_config, self.camera_config = split_section({k: v for k, v in section.items() if k != "full_scale"})
        self.simulation: Simulation | None = None

    def connect(self) -> None:
        """Create (or join) the shared simulation and start its real-time thread."""
        if self.connected:
            return
        try:
            sim = shared_simulation(self.shared, self.robot, self.sim_config, self.camera_config)
        except (ValueError, RuntimeError, OSError) as exc:  # MuJoCo compile errors are ValueErrors
            raise RegulatorError(f"sim: cannot build the simulated robot: {exc}") from exc
        sim.acquire()
        self.simulation = sim
        self.connected = True

    def pose_source(self) -> PoseSource | None:
        """The simulated IMU through a topple monitor (settling, the suggested remap, ``[sim] auto_remap``)."""
        sim = self.simulation
        if sim is None:
            return None
        return ToppleWatch(ToppleMonitor(auto_remap=sim.config.auto_remap), sim.imu)

    def edge_parts(self) -> Sequence[EdgePart]:
        """The ground-truth pose publisher (``tetra/<id>/sim/pose``)."""
        return () if self.simulation is None else (GroundTruthPart(self.simulation),)

    def close(self) -> None:
        """Limbs to rest and leave the simulation (its thread stops when no device uses it)."""
        sim, self.simulation = self.simulation, None
        if sim is None:
            self.connected = False
            return
        sim.set_pressures(sim.rest_pressures)
        self.connected = False
        sim.release()

    def _send(self, pressures: FloatArray) -> None:
        if self.simulation is None:
            raise RegulatorError("sim: not connected")
        self.simulation.set_pressures(pressures)

    def status(self) -> dict[str, str | int | float | bool | None]:
        """Driver state plus the simulation's clock and world."""
        out = super().status()
        sim = self.simulation
        if sim is not None:
            out.update(
                {
                    "sim_time": sim.time,
                    "world": sim.config.world,
                    "sim_running": sim.running,
                    "sim_overruns": sim.overruns,
                }
            )
        return out
