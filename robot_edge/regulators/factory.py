"""Build the regulator driver a typed ``[regulator]`` section names, importing its module lazily.

The sections are robot_edge/regulators/config.py's tagged union; each names its driver class
(``IMPLEMENTATION``). Every class is built as ``cls(section, robot, shared)`` with the section's validated keys:

- ``"sim"``: ``robot_edge.sim.driver.SimRegulatorDriver`` (the MuJoCo robot), handed the ``[sim]`` physics and
  the simulated camera's optics; if the simulation is not installed (no robot_edge.sim.driver, or no MuJoCo)
  the edge falls back to ``"lag"`` and logs a warning.
- ``"lag"``: :class:`robot_edge.regulators.lag.LagRegulator`, a first-order pressure-lag model.
- ``"nidaqmx"``: :class:`robot_edge.regulators.nidaqmx_driver.NidaqmxRegulator`, the paper's rig.
- ``"dry-run"``: :class:`robot_edge.regulators.dryrun.DryRunRegulator`, a CSV file.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Mapping
from typing import Any

from common.config import RobotConfig, decode
from robot_edge.regulators.base import RegulatorDriver, RegulatorError
from robot_edge.regulators.config import LagConfig, RegulatorConfig, RegulatorSection, SimRegulatorConfig
from robot_edge.sim.config import SimCameraConfig, SimConfig

log = logging.getLogger(__name__)


def regulator_section(table: Mapping[str, Any]) -> RegulatorConfig:
    """A ``[regulator]`` table (with its ``driver``) read as its typed section; ConfigError names a bad key."""
    return decode(RegulatorConfig, table, where="regulator")  # type: ignore[arg-type]


def _load(section: RegulatorSection) -> type[Any]:
    module_name, class_name = section.IMPLEMENTATION.split(":")
    module = importlib.import_module(module_name)
    cls: type[Any] = getattr(module, class_name)
    return cls


def open_regulator(
    section: RegulatorConfig,
    robot: RobotConfig,
    shared: dict[str, object],
    *,
    sim: SimConfig | None = None,
    sim_camera: SimCameraConfig | None = None,
) -> RegulatorDriver:
    """Build (not connect) the driver ``section`` configures. ConfigError / RegulatorError name the problem.

    ``sim`` (the ``[sim]`` table) and ``sim_camera`` (the optics of a ``"sim"`` camera) go to the simulated
    robot, which builds the world its cameras render; the fallback to ``"lag"`` uses neither.
    """
    try:
        cls = _load(section)
    except ImportError as exc:
        if not isinstance(section, SimRegulatorConfig):
            raise RegulatorError(f"regulator driver {section.driver!r} is not available in this build ({exc})") from exc
        log.warning("regulator driver 'sim' unavailable (%s); using the first-order lag model 'lag'", exc)
        shared["regulator_fallback"] = f"sim unavailable ({exc}); lag model"
        return _load(LagConfig())(LagConfig(full_scale=section.full_scale).to_mapping(), robot, shared)  # type: ignore[no-any-return]
    table = section.to_mapping()
    if isinstance(section, SimRegulatorConfig):
        camera = {k: v for k, v in (sim_camera or SimCameraConfig()).to_mapping().items() if k != "driver"}
        table = {**(sim or SimConfig()).to_mapping(), **camera, "full_scale": section.full_scale}
    driver = cls(table, robot, shared)
    return driver  # type: ignore[no-any-return]
