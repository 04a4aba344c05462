"""Pick and build the regulator driver the configuration names, importing it lazily.

``driver`` in [regulator]:

- ``"sim"``: ``robot_edge.sim.driver.SimRegulatorDriver`` (the MuJoCo robot), constructed with the
  [sim] table; if the simulation is not installed (no robot_edge.sim.driver, or no MuJoCo) the edge
  falls back to ``"lag"`` and logs a warning.
- ``"lag"``: :class:`robot_edge.regulators.lag.LagRegulator`, a first-order pressure-lag model.
- ``"nidaqmx"``: :class:`robot_edge.regulators.nidaqmx_driver.NidaqmxRegulator`, the paper's rig.
- ``"dry-run"``: :class:`robot_edge.regulators.dryrun.DryRunRegulator`, a CSV file.

Every class is built as ``cls(section, robot, shared)``.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Mapping
from typing import Any

from common.config import ConfigError, RobotConfig
from robot_edge.regulators.base import RegulatorDriver, RegulatorError

log = logging.getLogger(__name__)

DRIVERS: dict[str, str] = {
    "sim": "robot_edge.sim.driver:SimRegulatorDriver",
    "lag": "robot_edge.regulators.lag:LagRegulator",
    "nidaqmx": "robot_edge.regulators.nidaqmx_driver:NidaqmxRegulator",
    "dry-run": "robot_edge.regulators.dryrun:DryRunRegulator",
}


def _load(name: str) -> type[Any]:
    module_name, class_name = DRIVERS[name].split(":")
    module = importlib.import_module(module_name)
    cls: type[Any] = getattr(module, class_name)
    return cls


def open_regulator(
    name: str, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]
) -> RegulatorDriver:
    """Build (not connect) driver ``name`` from its table. ConfigError / RegulatorError name the problem.

    For ``"sim"`` pass the [sim] table as ``section``; the fallback to ``"lag"`` uses no keys from it.
    """
    if name not in DRIVERS:
        raise ConfigError(f"regulator.driver = {name!r}: allowed values are {', '.join(DRIVERS)}")
    try:
        cls = _load(name)
    except ImportError as exc:
        if name != "sim":
            raise RegulatorError(f"regulator driver {name!r} is not available in this build ({exc})") from exc
        log.warning("regulator driver 'sim' unavailable (%s); using the first-order lag model 'lag'", exc)
        shared["regulator_fallback"] = f"sim unavailable ({exc}); lag model"
        return _load("lag")({}, robot, shared)  # type: ignore[no-any-return]
    driver = cls(section, robot, shared)
    return driver  # type: ignore[no-any-return]
