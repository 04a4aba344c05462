"""Pressure-regulator drivers behind one interface (:mod:`robot_edge.regulators.base`).

Build one with :func:`robot_edge.regulators.factory.open_regulator`; driver modules load only when chosen.
"""

from robot_edge.regulators.base import CHANNEL_NAMES, CHANNELS, RegulatorDriver, RegulatorError
from robot_edge.regulators.factory import open_regulator

__all__ = ["CHANNELS", "CHANNEL_NAMES", "RegulatorDriver", "RegulatorError", "open_regulator"]
