"""A fake Bosch BNO055 behind fakes of pyserial and smbus2, speaking the chip's documented protocols.

- :class:`Chip`: the register map (page 0) as the datasheet (BST-BNO055-DS000) describes it: CHIP_ID 0xA0 at 0x00,
  OPR_MODE 0x3D (register writes other than to OPR_MODE / PAGE_ID / SYS_TRIGGER / PWR_MODE are refused outside
  CONFIG mode, as on the chip), UNIT_SEL 0x3B, AXIS_MAP_CONFIG/SIGN 0x41/0x42, SYS_STATUS 0x39 (5 = fusion running
  once a fusion mode is set), and the data registers from 0x08 filled from :meth:`Chip.set_motion` in the units
  UNIT_SEL selects (m/s^2 x 100 or mg; dps x 16 or rad/s x 900; quaternion x 2^14). ``busy`` answers the next N UART
  transactions with bus over-run (0x07), as the chip does while it updates its registers.
- ``serial.Serial(port, baudrate=, timeout=)`` with ``write``, ``read(n)``, ``reset_input_buffer``, ``close``: the
  UART framing of datasheet 4.7 (``AA 00 reg len data`` -> ``EE 01``; ``AA 01 reg len`` -> ``BB len data``).
  ``serial.SerialException`` (an OSError) for a missing port.
- ``smbus2.SMBus(bus)`` with ``read_i2c_block_data(addr, reg, n)``, ``write_byte_data(addr, reg, value)`` and
  ``close``: a wrong address raises OSError (no ACK), as the kernel does.

:func:`install` puts fresh fakes in ``sys.modules["serial"]`` and ``["smbus2"]`` and returns the :class:`Chip`
wired to the port ``/dev/ttyBNO`` and to I2C bus 1, address 0x28.
"""

from __future__ import annotations

import struct
import sys
import types
from dataclasses import dataclass, field

WRITABLE_ANY_MODE = {0x07, 0x3D, 0x3E, 0x3F}


@dataclass
class Chip:
    registers: bytearray = field(default_factory=lambda: bytearray(0x80))
    busy: int = 0
    """UART transactions still to answer with bus over-run."""
    writes: list[tuple[int, int]] = field(default_factory=list)
    transactions: int = 0
    dead: bool = False
    """Answer nothing (a pulled cable)."""

    def __post_init__(self) -> None:
        self.registers[0x00] = 0xA0
        self.registers[0x01] = 0xFB  # ACC_ID
        self.registers[0x41] = 0x24  # AXIS_MAP_CONFIG reset value (P1)
        self.registers[0x3B] = 0x80  # UNIT_SEL reset value (Android orientation, m/s^2, dps, degrees)
        self.set_motion((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 9.81))

    @property
    def mode(self) -> int:
        return self.registers[0x3D] & 0x0F

    def set_motion(
        self,
        quaternion: tuple[float, float, float, float],
        gyro_rad_s: tuple[float, float, float],
        accel_m_s2: tuple[float, float, float],
    ) -> None:
        unit = self.registers[0x3B]
        acc = [a * 100.0 if not unit & 1 else a / 9.80665 * 1000.0 for a in accel_m_s2]
        gyr = [g * 900.0 if unit & 2 else g * 57.29577951308232 * 16.0 for g in gyro_rad_s]
        qua = [q * (1 << 14) for q in quaternion]
        self._motion = (quaternion, gyro_rad_s, accel_m_s2)
        block = struct.pack("<3h", *(round(v) for v in acc)) + bytes(6) + struct.pack("<3h", *(round(v) for v in gyr))
        block += bytes(6) + struct.pack("<4h", *(round(v) for v in qua))
        self.registers[0x08 : 0x08 + len(block)] = block

    def write(self, register: int, value: int) -> int:
        """Returns the UART status: 1 success, 4 invalid address, 5 write disabled."""
        if register >= 0x6B:
            return 0x04
        if self.mode != 0 and register not in WRITABLE_ANY_MODE:
            return 0x05
        self.writes.append((register, value))
        self.registers[register] = value
        if register == 0x3D:
            self.registers[0x39] = 0x05 if value & 0x0F else 0x00
        if register == 0x3B:
            self.set_motion(*self._motion)  # the data registers follow the new units
        return 0x01

    def read(self, register: int, length: int) -> bytes | None:
        if register + length > 0x80:
            return None
        return bytes(self.registers[register : register + length])


class SerialException(OSError):
    pass


class FakeSerial:
    def __init__(self, chip: Chip, port: str, baudrate: int, timeout: float | None) -> None:
        self.chip, self.port, self.baudrate, self.timeout = chip, port, baudrate, timeout
        self._out = bytearray()
        self.closed = False

    def reset_input_buffer(self) -> None:
        self._out.clear()

    def write(self, data: bytes) -> int:
        if self.closed:
            raise SerialException("port is closed")
        chip = self.chip
        chip.transactions += 1
        if chip.dead:
            return len(data)
        if chip.busy > 0:
            chip.busy -= 1
            self._out += bytes((0xEE, 0x07))
            return len(data)
        if len(data) < 4 or data[0] != 0xAA:
            self._out += bytes((0xEE, 0x06))
            return len(data)
        op, register, length = data[1], data[2], data[3]
        if op == 0x00:
            if len(data) != 4 + length or length < 1:
                self._out += bytes((0xEE, 0x09))
                return len(data)
            status = 0x01
            for k, value in enumerate(data[4:]):
                status = chip.write(register + k, value)
                if status != 0x01:
                    break
            self._out += bytes((0xEE, status))
        elif op == 0x01:
            block = chip.read(register, length)
            self._out += bytes((0xEE, 0x04)) if block is None else bytes((0xBB, length)) + block
        else:
            self._out += bytes((0xEE, 0x06))
        return len(data)

    def read(self, n: int) -> bytes:
        chunk, self._out = bytes(self._out[:n]), self._out[n:]
        return chunk

    def close(self) -> None:
        self.closed = True


class FakeSMBus:
    def __init__(self, chip: Chip, address: int, bus: int) -> None:
        self.chip, self.address, self.bus = chip, address, bus
        self.closed = False

    def _check(self, address: int) -> None:
        if self.closed or address != self.address or self.chip.dead:
            raise OSError(121, "Remote I/O error")

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]:
        self._check(address)
        if length > 32:
            raise OSError(22, "Invalid argument")  # SMBus block transfers are at most 32 bytes
        block = self.chip.read(register, length)
        if block is None:
            raise OSError(121, "Remote I/O error")
        return list(block)

    def write_byte_data(self, address: int, register: int, value: int) -> None:
        self._check(address)
        if self.chip.write(register, value) != 0x01:
            raise OSError(121, "Remote I/O error")

    def close(self) -> None:
        self.closed = True


def install(port: str = "/dev/ttyBNO", i2c_bus: int = 1, address: int = 0x28) -> Chip:
    chip = Chip()
    serial_module = types.ModuleType("serial")

    def make_serial(name: str, baudrate: int = 9600, timeout: float | None = None) -> FakeSerial:
        if name != port:
            raise SerialException(f"could not open port {name}: No such file or directory")
        return FakeSerial(chip, name, baudrate, timeout)

    serial_module.Serial = make_serial  # type: ignore[attr-defined]
    serial_module.SerialException = SerialException  # type: ignore[attr-defined]
    smbus_module = types.ModuleType("smbus2")

    def make_bus(bus: int) -> FakeSMBus:
        if bus != i2c_bus:
            raise FileNotFoundError(2, f"No such file or directory: '/dev/i2c-{bus}'")
        return FakeSMBus(chip, address, bus)

    smbus_module.SMBus = make_bus  # type: ignore[attr-defined]
    sys.modules["serial"] = serial_module
    sys.modules["smbus2"] = smbus_module
    return chip


def uninstall() -> None:
    sys.modules.pop("serial", None)
    sys.modules.pop("smbus2", None)
