"""The ``[imu]`` table: one typed section per IMU driver, chosen by its ``driver`` key (a tagged union).

Like the regulators' and cameras' (robot_edge/regulators/config.py, robot_edge/camera/config.py), each class names
the driver class it configures (``IMPLEMENTATION``, imported only when the IMU is built), so the union below is the
one list of IMU drivers: the configuration, ``tetra edge --check`` and :func:`robot_edge.imu.factory.open_imu` all
read it. No ``[imu]`` table, or ``driver = "none"``: no IMU, and the closed-loop controllers of ``[steering]`` cannot
run (the open-loop gaits of the paper).
"""

from __future__ import annotations

import typing
from typing import Annotated, ClassVar, Literal

from common.config import Section, between


class ImuSection(Section, frozen=True, tag_field="driver"):
    """Keys every IMU driver has."""

    SECTION: ClassVar[str] = "imu"
    IMPLEMENTATION: ClassVar[str] = ""
    """"module:class" of the driver this section configures."""

    rate: Annotated[float, between(1.0, 2000.0, "Hz")] = 100.0
    """Hz. How often the edge's reader thread (robot_edge.imu.base.ImuReader) reads the IMU (the BNO055's fusion
    output is 100 Hz; the control loop takes the newest sample at its own rate)."""

    @property
    def driver(self) -> str:
        """The driver's name (the table's ``driver`` key)."""
        return str(type(self).__struct_config__.tag)


class SimImuConfig(ImuSection, frozen=True, tag="sim"):
    """``driver = "sim"``: the simulated robot's hub sensors (needs the ``sim`` regulator driver, opened first)."""

    IMPLEMENTATION: ClassVar[str] = "robot_edge.imu.sim:SimImu"


class Bno055Config(ImuSection, frozen=True, tag="bno055"):
    """``driver = "bno055"``: a Bosch BNO055 over UART (pyserial) or I2C (smbus2); robot_edge/imu/bno055.py."""

    IMPLEMENTATION: ClassVar[str] = "robot_edge.imu.bno055:Bno055"

    bus: Literal["uart", "i2c"] = "uart"
    """The wire: "uart" (the BNO055's PS1 high) or "i2c"."""
    port: str = "/dev/ttyUSB0"
    """UART: the serial device (a udev rule gives the sensor a stable name)."""
    baudrate: Annotated[int, between(1200, 4_000_000, "Bd")] = 115200
    """Bd. UART rate (the BNO055's is fixed at 115200)."""
    timeout: Annotated[float, between(0.0, 5.0, "s", lo_open=True)] = 0.05
    """s. UART: longest wait for an answer before a transaction is retried."""
    i2c_bus: Annotated[int, between(0, 255)] = 1
    """I2C: the Linux bus number (/dev/i2c-N)."""
    address: Annotated[int, between(0x08, 0x77)] = 0x28
    """I2C: the chip's 7-bit address (0x28, or 0x29 with COM3 high)."""
    mode: Literal["imu", "ndof"] = "imu"
    """Fusion mode: "imu" (accelerometer and gyroscope, relative heading, no magnetometer to be upset by the pumps
    and valves) or "ndof" (with the magnetometer, absolute heading)."""
    placement: Annotated[int, between(0, 7)] = 1
    """The datasheet's mounting P0..P7 (table 3-5), applied by the chip's axis-remap registers so that the readings
    are in the hub frame {O_R}."""


class NoImuConfig(Section, frozen=True, tag_field="driver", tag="none"):
    """``driver = "none"``: no IMU (the same as no ``[imu]`` table)."""

    SECTION: ClassVar[str] = "imu"


ImuConfig = SimImuConfig | Bno055Config
"""An IMU's ``[imu]`` table, by its ``driver``."""

IMU_DRIVERS: tuple[str, ...] = tuple(str(c.__struct_config__.tag) for c in typing.get_args(ImuConfig))
"""The IMU drivers' names, in the order of :data:`ImuConfig`."""
