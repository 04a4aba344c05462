"""The IMU family: the BNO055 driver against a fake of its UART and I2C protocols, the sim IMU, the reader thread."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator

import numpy as np
import pytest

from common.config import ConfigError
from robot_edge.imu.base import Imu, ImuError, ImuReader, ImuSample, make_sample
from robot_edge.imu.bno055 import Bno055
from robot_edge.imu.config import SimImuConfig
from robot_edge.imu.factory import open_imu
from tests.fakes import fake_bno055


@pytest.fixture
def chip(monkeypatch: pytest.MonkeyPatch) -> Iterator[fake_bno055.Chip]:
    monkeypatch.delitem(sys.modules, "serial", raising=False)
    monkeypatch.delitem(sys.modules, "smbus2", raising=False)
    yield fake_bno055.install()
    fake_bno055.uninstall()


def _bno(**section: object) -> Bno055:
    return Bno055({"driver": "bno055", "port": "/dev/ttyBNO", **section}, {}, sleep=lambda s: None, clock=lambda: 12.5)


@pytest.mark.parametrize("bus", ["uart", "i2c"])
def test_bno055_configures_the_chip_and_reads_orientation_rate_and_force_in_si(
    chip: fake_bno055.Chip, bus: str
) -> None:
    imu = _bno(bus=bus, placement=3)
    with imu:
        # CONFIG mode first, units m/s^2 and rad/s, placement P3's remap, then the fusion mode (IMU)
        assert chip.writes[0] == (0x3D, 0x00)
        assert (0x3B, 0b10) in chip.writes and (0x41, 0x21) in chip.writes and (0x42, 0x02) in chip.writes
        assert chip.writes[-1] == (0x3D, 0x08) and chip.mode == 0x08
        half = math.sqrt(0.5)
        chip.set_motion((half, 0.0, 0.0, half), (0.01, -0.2, 1.5), (0.3, -0.1, 9.81))
        s = imu.read()
    assert s.time == 12.5
    np.testing.assert_allclose(s.quaternion, [half, 0, 0, half], atol=1e-4)  # 2^-14 resolution
    np.testing.assert_allclose(s.gyro, [0.01, -0.2, 1.5], atol=1 / 900)
    np.testing.assert_allclose(s.accel, [0.3, -0.1, 9.81], atol=0.01)
    # a quarter turn about z: the hub's X points along world +Y
    np.testing.assert_allclose(s.rotation()[:, 0], [0, 1, 0], atol=1e-3)
    assert chip.mode == 0x00  # closing leaves the chip in CONFIG mode


def test_bno055_ndof_mode_and_i2c_address(chip: fake_bno055.Chip) -> None:
    with _bno(bus="i2c", mode="ndof"):
        assert chip.mode == 0x0C
    with pytest.raises(ImuError, match="Remote I/O"):
        _bno(bus="i2c", address=0x29).connect()


def test_bno055_retries_a_busy_chip_and_reports_a_dead_one(chip: fake_bno055.Chip) -> None:
    imu = _bno()
    imu.connect()
    chip.busy = 3  # bus over-run three times, then the answer
    assert imu.read().quaternion[0] == pytest.approx(1.0)
    chip.dead = True
    before = chip.transactions
    with pytest.raises(ImuError, match="no answer after 5 attempts"):
        imu.read()
    assert chip.transactions - before == 5 and imu.errors == 1


def test_bno055_refuses_another_chip_a_missing_port_and_missing_libraries(
    chip: fake_bno055.Chip, monkeypatch: pytest.MonkeyPatch
) -> None:
    chip.registers[0x00] = 0x55
    with pytest.raises(ImuError, match="chip id 0x55"):
        _bno().connect()
    chip.registers[0x00] = 0xA0
    with pytest.raises(ImuError, match="cannot open /dev/ttyUSB9"):
        _bno(port="/dev/ttyUSB9").connect()
    monkeypatch.setitem(sys.modules, "serial", None)  # import fails as if pyserial were not installed
    with pytest.raises(ImuError, match="needs pyserial"):
        _bno().connect()


def test_bno055_no_orientation_yet_is_an_error_not_a_zero_rotation(chip: fake_bno055.Chip) -> None:
    imu = _bno()
    imu.connect()
    chip.set_motion((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # fusion not started
    with pytest.raises(ImuError, match="no orientation yet"):
        imu.read()


@pytest.mark.parametrize(
    ("section", "match"),
    [
        ({"bus": "spi"}, "imu.bus"),
        ({"mode": "compass"}, "imu.mode"),
        ({"placement": 8}, "imu.placement"),
        ({"address": 0x100}, "imu.address"),
        ({"baud": 9600}, "unknown key 'imu.baud'"),
    ],
)
def test_bno055_bad_configuration_names_the_key(section: dict[str, object], match: str) -> None:
    with pytest.raises((ImuError, ConfigError), match=match):
        _bno(**section)


def test_factory_builds_nothing_without_a_table_and_refuses_unknown_drivers() -> None:
    assert open_imu(None, {}) is None
    assert open_imu({"driver": "none"}, {}) is None
    with pytest.raises(ConfigError, match=r"imu\.driver = 'mpu6050'"):
        open_imu({"driver": "mpu6050"}, {})


def test_sim_imu_reads_the_shared_simulated_sensors() -> None:
    class Reading:
        time = 3.0
        quaternion = np.array([1.0, 0.0, 0.0, 0.0])
        gyro = np.array([0.0, 0.0, 0.25])
        accel = np.array([0.0, 0.0, 9.81])

    shared: dict[str, object] = {}
    imu = open_imu({"driver": "sim"}, shared)
    assert imu is not None
    with pytest.raises(ImuError, match="no simulated robot"):
        imu.connect()
    shared["imu"] = Reading
    with imu:
        s = imu.read()
    assert s.time == 3.0 and s.gyro[2] == 0.25
    with pytest.raises(ImuError, match="not connected"):
        imu.read()


def test_make_sample_rejects_what_a_controller_cannot_use() -> None:
    with pytest.raises(ImuError, match="non-finite"):
        make_sample(0.0, [1, 0, 0, 0], [0, math.nan, 0], [0, 0, 0])
    with pytest.raises(ImuError, match="shapes"):
        make_sample(0.0, [1, 0, 0], [0, 0, 0], [0, 0, 0])
    s = make_sample(0.0, [2, 0, 0, 0], [0, 0, 0], [0, 0, 0])
    assert s.quaternion[0] == 1.0


class _Flaky(Imu):
    name = "flaky"

    def __init__(self) -> None:
        super().__init__(SimImuConfig(), {})  # a driver of its own, on a typed section
        self.fail = False

    def connect(self) -> None:
        self.connected = True

    def _read(self) -> ImuSample:
        if self.fail:
            raise ImuError("bus gone")
        return make_sample(1.0, [1, 0, 0, 0], [0, 0, 0.1], [0, 0, 9.81])


def test_reader_keeps_the_last_good_sample_and_counts_failures() -> None:
    imu = _Flaky()
    imu.connect()
    now = [10.0]
    reader = ImuReader(imu, 100.0, clock=lambda: now[0])
    assert reader.latest() is None
    reader.poll()
    first = reader.latest()
    assert first is not None and first[0] == 10.0
    imu.fail = True
    now[0] = 11.0
    reader.poll()
    assert reader.latest() == first and reader.failures == 1 and reader.last_error == "bus gone"
    with pytest.raises(ValueError, match="imu rate"):
        ImuReader(imu, 0.0)


def test_reader_thread_starts_and_stops() -> None:
    imu = _Flaky()
    imu.connect()
    reader = ImuReader(imu, 200.0)
    reader.start()
    try:
        from tests.support import wait_until

        wait_until(lambda: reader.latest() is not None, timeout=5.0)
    finally:
        reader.stop()
    assert not reader.running
