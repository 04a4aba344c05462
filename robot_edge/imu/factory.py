"""Build the IMU a typed ``[imu]`` section names, importing its driver (and vendor library) lazily.

The sections are robot_edge/imu/config.py's tagged union; each names its driver class (``IMPLEMENTATION``):
``"sim"`` (:class:`robot_edge.imu.sim.SimImu`, the simulated robot's hub sensors) or ``"bno055"``
(:class:`robot_edge.imu.bno055.Bno055`, UART via pyserial or I2C via smbus2). No ``[imu]`` table, or
``driver = "none"``: no IMU, and the closed-loop controllers stay off (the open-loop gaits of the paper).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from common.config import decode
from robot_edge.imu.base import Imu
from robot_edge.imu.config import ImuConfig, ImuSection, NoImuConfig


def imu_section(table: Mapping[str, Any]) -> ImuSection | None:
    """An ``[imu]`` table read as its typed section (None for ``driver = "none"``); ConfigError names a bad key."""
    if table.get("driver") == "none":
        decode(NoImuConfig, table)  # no other key
        return None
    section: ImuSection = decode(ImuConfig, table, where="imu")  # type: ignore[arg-type]
    return section


def open_imu(section: ImuSection | Mapping[str, Any] | None, shared: dict[str, object]) -> Imu | None:
    """Build (not connect) the IMU of ``section`` (the ``[imu]`` section or table), or None when there is none."""
    if section is None:
        return None
    if not isinstance(section, ImuSection):
        if not section:
            return None
        section = imu_section(section)
        if section is None:
            return None
    module_name, class_name = section.IMPLEMENTATION.split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    imu: Imu = cls(section, shared)
    return imu
