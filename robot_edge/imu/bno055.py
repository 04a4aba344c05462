"""The ``bno055`` IMU: a Bosch BNO055 absolute-orientation sensor over UART (pyserial) or I2C (smbus2).

The BNO055 runs its own sensor fusion; this driver configures it and reads its registers (Bosch BNO055 datasheet,
BST-BNO055-DS000, sections 3 and 4). Keys of the ``[imu]`` table:

- ``bus``: ``"uart"`` (default) or ``"i2c"``;
- ``port`` (uart, e.g. ``"/dev/ttyUSB0"``; a udev rule gives the sensor a stable name), ``baudrate`` (115200, the
  BNO055's fixed UART rate), ``timeout`` (s, 0.05);
- ``i2c_bus`` (the Linux bus number, 1) and ``address`` (0x28, or 0x29 with COM3 high);
- ``mode``: ``"imu"`` (default: accelerometer and gyroscope fused, relative heading, no magnetometer to be upset by
  the pumps and valves) or ``"ndof"`` (with the magnetometer, absolute heading);
- ``placement``: 0..7, the datasheet's mounting P0..P7 (table 3-5, default 1), which the chip's axis-remap
  registers apply so the readings are in the hub frame {O_R};
- ``rate`` (Hz, read by the edge's :class:`robot_edge.imu.base.ImuReader`; the fusion output is 100 Hz).

The keys' types, units and ranges are :class:`robot_edge.imu.config.Bno055Config`'s.

UART protocol (datasheet 4.7): a write is ``AA 00 reg len data...`` answered ``EE status`` (01 = success); a read is
``AA 01 reg len`` answered ``BB len data...`` or ``EE status``. Status 07 (bus over-run: the chip was busy) is
retried, as the datasheet advises. I2C (4.6): plain register reads and writes at ``address``.

Start-up: check CHIP_ID (0xA0), CONFIG mode, page 0, units (m/s^2, rad/s), axis remap, normal power, then the
fusion mode (7 ms to switch out of CONFIG, 19 ms into it). One sample is one burst read of 32 bytes from
ACC_DATA_X_LSB (0x08) to QUA_DATA_Z_MSB (0x27): accelerometer (1 m/s^2 = 100 LSB), magnetometer (skipped),
gyroscope (1 rad/s = 900 LSB), Euler angles (skipped), quaternion (1 = 2^14 LSB).
"""

from __future__ import annotations

import importlib
import struct
import time
from collections.abc import Callable, Mapping
from typing import Any, Final, Protocol

from robot_edge.imu.base import Imu, ImuError, ImuSample, make_sample
from robot_edge.imu.config import Bno055Config

CHIP_ID: Final = 0xA0
REG_CHIP_ID: Final = 0x00
REG_PAGE_ID: Final = 0x07
REG_ACC_DATA: Final = 0x08
BURST_LENGTH: Final = 0x28 - 0x08
"""Bytes from ACC_DATA_X_LSB to QUA_DATA_Z_MSB."""
REG_CALIB_STAT: Final = 0x35
REG_SYS_STATUS: Final = 0x39
REG_SYS_ERR: Final = 0x3A
REG_UNIT_SEL: Final = 0x3B
REG_OPR_MODE: Final = 0x3D
REG_PWR_MODE: Final = 0x3E
REG_SYS_TRIGGER: Final = 0x3F
REG_AXIS_MAP_CONFIG: Final = 0x41
REG_AXIS_MAP_SIGN: Final = 0x42

MODE_CONFIG: Final = 0x00
MODES: Final = {"imu": 0x08, "ndof": 0x0C}
UNIT_SEL: Final = 0b0000_0010
"""Accelerometer m/s^2 (bit 0 = 0), gyroscope rad/s (bit 1 = 1), Euler radians (bit 2), Celsius, Windows orientation."""
PLACEMENTS: Final = (
    (0x21, 0x04),
    (0x24, 0x00),
    (0x24, 0x06),
    (0x21, 0x02),
    (0x24, 0x03),
    (0x21, 0x01),
    (0x21, 0x07),
    (0x24, 0x05),
)
"""(AXIS_MAP_CONFIG, AXIS_MAP_SIGN) of placements P0..P7 (datasheet table 3-5)."""
ACC_LSB: Final = 100.0
GYR_LSB: Final = 900.0
QUA_LSB: Final = float(1 << 14)

UART_START: Final = 0xAA
UART_WRITE, UART_READ = 0x00, 0x01
UART_ACK: Final = 0xEE
UART_READ_OK: Final = 0xBB
UART_WRITE_SUCCESS: Final = 0x01
UART_BUS_OVER_RUN: Final = 0x07
UART_STATUS: Final = {
    0x01: "write success",
    0x02: "read fail",
    0x03: "write fail",
    0x04: "invalid register address",
    0x05: "register write disabled",
    0x06: "wrong start byte",
    0x07: "bus over-run",
    0x08: "maximum length error",
    0x09: "minimum length error",
    0x0A: "receive character timeout",
}
RETRIES: Final = 5
"""Attempts per UART transaction when the chip answers bus over-run or nothing."""


class RegisterBus(Protocol):
    """Register access to the chip, whatever the wire."""

    def read(self, register: int, length: int) -> bytes: ...

    def write(self, register: int, value: int) -> None: ...

    def close(self) -> None: ...


class UartBus:
    """The BNO055's UART protocol over a pyserial ``Serial`` (datasheet 4.7)."""

    def __init__(self, serial_port: Any) -> None:
        self.port = serial_port

    def _transact(self, request: bytes, what: str) -> bytes:
        for _ in range(RETRIES):
            self.port.reset_input_buffer()
            self.port.write(request)
            head = self.port.read(2)
            if len(head) < 2:
                continue  # no answer within the timeout: try again
            if head[0] == UART_ACK:
                if head[1] == UART_BUS_OVER_RUN:
                    continue
                if request[1] == UART_WRITE and head[1] == UART_WRITE_SUCCESS:
                    return b""
                raise ImuError(f"bno055 {what}: {UART_STATUS.get(head[1], f'status 0x{head[1]:02x}')}")
            if head[0] == UART_READ_OK and request[1] == UART_READ:
                body = self.port.read(head[1])
                if len(body) != head[1] or head[1] != request[3]:
                    raise ImuError(f"bno055 {what}: {len(body)} of {request[3]} bytes")
                return bytes(body)
            raise ImuError(f"bno055 {what}: unexpected answer {head.hex()}")
        raise ImuError(f"bno055 {what}: no answer after {RETRIES} attempts")

    def read(self, register: int, length: int) -> bytes:
        return self._transact(bytes((UART_START, UART_READ, register, length)), f"read 0x{register:02x}")

    def write(self, register: int, value: int) -> None:
        self._transact(bytes((UART_START, UART_WRITE, register, 1, value)), f"write 0x{register:02x}")

    def close(self) -> None:
        self.port.close()


class I2cBus:
    """Register access over an smbus2 ``SMBus`` (datasheet 4.6)."""

    def __init__(self, smbus: Any, address: int) -> None:
        self.bus = smbus
        self.address = address

    def read(self, register: int, length: int) -> bytes:
        try:
            return bytes(self.bus.read_i2c_block_data(self.address, register, length))
        except OSError as exc:
            raise ImuError(f"bno055 i2c read 0x{register:02x}: {exc}") from exc

    def write(self, register: int, value: int) -> None:
        try:
            self.bus.write_byte_data(self.address, register, value)
        except OSError as exc:
            raise ImuError(f"bno055 i2c write 0x{register:02x}: {exc}") from exc

    def close(self) -> None:
        self.bus.close()


class Bno055(Imu):
    """A BNO055 on UART or I2C (see the module docstring). ``sleep`` and ``clock`` are injectable for tests."""

    name = "bno055"
    CONFIG = Bno055Config

    def __init__(
        self,
        section: Bno055Config | Mapping[str, Any],
        shared: dict[str, object],
        *,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(section, shared)
        cfg = self.config
        assert isinstance(cfg, Bno055Config)
        self.bus_kind, self.mode, self.placement = cfg.bus, cfg.mode, cfg.placement
        self.port, self.baudrate, self.timeout = cfg.port, cfg.baudrate, cfg.timeout
        self.i2c_bus, self.address = cfg.i2c_bus, cfg.address
        self.sleep = sleep
        self.clock = clock
        self.bus: RegisterBus | None = None
        self.calibration = 0

    def _open_bus(self) -> RegisterBus:
        if self.bus_kind == "uart":
            try:
                serial = importlib.import_module("serial")
            except ImportError as exc:
                raise ImuError(f"imu bno055 over uart needs pyserial ({exc})") from exc
            try:
                return UartBus(serial.Serial(self.port, baudrate=self.baudrate, timeout=self.timeout))
            except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
                raise ImuError(f"imu bno055: cannot open {self.port}: {exc}") from exc
        try:
            smbus2 = importlib.import_module("smbus2")
        except ImportError as exc:
            raise ImuError(f"imu bno055 over i2c needs smbus2 ({exc})") from exc
        try:
            return I2cBus(smbus2.SMBus(self.i2c_bus), self.address)
        except OSError as exc:
            raise ImuError(f"imu bno055: cannot open i2c bus {self.i2c_bus}: {exc}") from exc

    def connect(self) -> None:
        if self.connected:
            return
        bus = self._open_bus()
        try:
            chip = bus.read(REG_CHIP_ID, 1)[0]
            if chip != CHIP_ID:
                raise ImuError(f"imu bno055: chip id 0x{chip:02x}, expected 0x{CHIP_ID:02x} (not a BNO055?)")
            bus.write(REG_OPR_MODE, MODE_CONFIG)
            self.sleep(0.019)  # any mode -> CONFIG: 19 ms (datasheet table 3-6)
            bus.write(REG_PAGE_ID, 0)
            bus.write(REG_UNIT_SEL, UNIT_SEL)
            config, sign = PLACEMENTS[self.placement]
            bus.write(REG_AXIS_MAP_CONFIG, config)
            bus.write(REG_AXIS_MAP_SIGN, sign)
            bus.write(REG_PWR_MODE, 0x00)  # normal
            bus.write(REG_SYS_TRIGGER, 0x00)  # internal oscillator, no self test, no reset
            bus.write(REG_OPR_MODE, MODES[self.mode])
            self.sleep(0.007)  # CONFIG -> any mode: 7 ms
            status = bus.read(REG_SYS_STATUS, 2)
            if status[0] == 0x01:  # system error: SYS_ERR says which
                raise ImuError(f"imu bno055: system error, SYS_ERR = 0x{status[1]:02x}")
        except Exception:
            bus.close()
            raise
        self.bus = bus
        self.connected = True

    def _read(self) -> ImuSample:
        assert self.bus is not None
        raw = self.bus.read(REG_ACC_DATA, BURST_LENGTH)
        if len(raw) != BURST_LENGTH:
            raise ImuError(f"imu bno055: {len(raw)} of {BURST_LENGTH} bytes")
        values = struct.unpack("<16h", raw)
        accel = [v / ACC_LSB for v in values[0:3]]
        gyro = [v / GYR_LSB for v in values[6:9]]
        quaternion = [v / QUA_LSB for v in values[12:16]]
        return make_sample(self.clock(), quaternion, gyro, accel)

    def read_calibration(self) -> int:
        """CALIB_STAT (datasheet 4.3.54): system, gyro, accel, mag calibration, two bits each (3 = calibrated)."""
        if self.bus is None:
            raise ImuError("imu bno055: not connected")
        self.calibration = self.bus.read(REG_CALIB_STAT, 1)[0]
        return self.calibration

    def close(self) -> None:
        bus, self.bus = self.bus, None
        self.connected = False
        if bus is not None:
            try:
                bus.write(REG_OPR_MODE, MODE_CONFIG)
            except ImuError:
                pass
            finally:
                bus.close()

    def status(self) -> dict[str, str | int | float | bool | None]:
        out = super().status()
        out.update({"bus": self.bus_kind, "mode": self.mode})
        return out
