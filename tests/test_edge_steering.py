"""The control loop's closed-loop hook (ControlLoop.steering / imu_reader): open loop by default and without a
fresh IMU sample; the controllers' command goes to the gait core when they run. The edge builds them from its
``[imu]`` and ``[steering]`` tables (``tetra edge --check`` names a bad key) and the state names those that run."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from robot_edge.config import EdgeConfig
from robot_edge.imu.base import ImuSample, make_sample
from robot_edge.imu.config import SimImuConfig
from robot_edge.service import EdgeBuilder, EdgeService, main
from robot_edge.steering import Steering, SteeringConfig
from tests.rigs import PERIOD, Rig
from tests.support import free_port, wait_until, write_loopback_edge_config


class FakeReader:
    """Hands the loop the newest sample as an ImuReader would: a robot crawling straight, not turning."""

    def __init__(self, rig: Rig, delay: float = 0.0) -> None:
        self.rig = rig
        self.delay = delay

    def latest(self) -> tuple[float, ImuSample]:
        t = self.rig.t - self.delay
        return t, make_sample(t, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 9.81])


def _drive(rig: Rig, seconds: float, **stick: float) -> object:
    reports = rig.drive(round(seconds / PERIOD), control="take", **stick)
    return reports[-1].output


def test_open_loop_is_the_default() -> None:
    rig = Rig(slew_rate=1e4)
    assert rig.loop.steering is None and rig.loop.imu_reader is None
    out = _drive(rig, 3.0, sigma_x=0.12, sigma_y=0.08)
    assert out.rho3 > out.rho4  # eq. (10): the stick's x makes the radii differ


def test_yaw_rate_tracking_turns_the_stick_into_a_trimmed_straight_crawl() -> None:
    rig = Rig(slew_rate=1e4)
    robot = rig.config.robot
    steering = Steering(
        SteeringConfig(yaw_rate=True), robot.joystick.dead_zone, robot.joystick.sigma_max, robot.gait.period
    )
    rig.loop.steering = steering
    rig.loop.imu_reader = FakeReader(rig)  # type: ignore[assignment]
    out = _drive(rig, 4.0, sigma_x=0.12, sigma_y=0.08)
    assert steering.active == ("yaw_rate",)
    # not turning while full right is asked for: more Limb3 than the straight crawl's |sigma_y| - D, less Limb4
    straight = 0.08 - robot.joystick.dead_zone
    assert out.rho3 > straight > out.rho4
    assert out.rho3 - straight == pytest.approx(straight - out.rho4)
    assert steering.yaw is not None and steering.yaw.command_rate == pytest.approx(-steering.config.yaw_rate_max)


def test_a_stale_imu_sample_leaves_the_loop_open() -> None:
    rig = Rig(slew_rate=1e4)
    robot = rig.config.robot
    rig.loop.steering = Steering(
        SteeringConfig(yaw_rate=True, max_age=0.1),
        robot.joystick.dead_zone,
        robot.joystick.sigma_max,
        robot.gait.period,
    )
    rig.loop.imu_reader = FakeReader(rig, delay=0.5)  # type: ignore[assignment]
    out = _drive(rig, 3.0, sigma_x=0.12, sigma_y=0.08)
    assert rig.loop.steering.active == ()
    open_rig = Rig(slew_rate=1e4)
    expected = _drive(open_rig, 3.0, sigma_x=0.12, sigma_y=0.08)
    assert (out.rho3, out.rho4) == (expected.rho3, expected.rho4)


# -- the edge builds them from [imu] and [steering] ------------------------------------------------------


def _edge_toml(tmp_path: Path, extra: str, port: int = 7447) -> Path:
    path = write_loopback_edge_config(
        tmp_path / "robot.toml", "imu1", port, edge={"watchdog": 0.2}, regulator={"driver": "lag"}
    )
    path.write_text(path.read_text() + extra)
    return path


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('[imu]\ndriver = "sim"\nrat = 50\n', "unknown key 'imu.rat' in [imu] (did you mean 'rate'?)"),
        ('[imu]\ndriver = "bno055"\nbaud = 9600\n', "unknown key 'imu.baud' in [imu] (did you mean 'baudrate'?)"),
        ('[imu]\ndriver = "bno055"\nplacement = 9\n', "imu.placement = 9: allowed range is [0, 7]"),
        ("[imu]\nrate = 50\n", "imu.driver: missing; allowed values are none, sim, bno055"),
        (
            '[imu]\ndriver = "sim"\n[steering]\nyaw_rte = true\n',
            "unknown key 'steering.yaw_rte' in [steering] (did you mean 'yaw_rate'?)",
        ),
        (
            '[imu]\ndriver = "sim"\n[steering]\nroll_reach = 0.5\n',
            "steering.roll_reach = 0.5: allowed range is [0.0, 0.12]",
        ),
        ("[steering]\nroll = true\n", "steering.roll = true needs an IMU: add an [imu] table"),
    ],
)
def test_check_names_a_bad_imu_or_steering_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: str, message: str
) -> None:
    assert main(["--config", str(_edge_toml(tmp_path, extra)), "--check"]) == 2
    assert message in capsys.readouterr().err


def test_check_accepts_the_closed_loop_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = _edge_toml(tmp_path, '[imu]\ndriver = "sim"\nrate = 200\n[steering]\nyaw_rate = true\nroll = true\n')
    assert main(["--config", str(good), "--check"]) == 0
    config = EdgeConfig.load(good)
    assert isinstance(config.imu, SimImuConfig) and config.imu.rate == 200.0
    assert config.steering.configured == ("yaw_rate", "roll") and config.summary()["imu"] == "sim"
    none = EdgeConfig.load(_edge_toml(tmp_path, '[imu]\ndriver = "none"\n'))
    assert none.imu is None and none.steering.configured == ()


class _Sensor:
    """What Simulation.imu returns, level and still, its clock advancing with every read."""

    def __init__(self) -> None:
        self.t = 0.0
        self.reads = 0

    def __call__(self) -> Any:
        self.t += 0.01
        self.reads += 1
        return SimpleNamespace(
            time=self.t, quaternion=[1.0, 0.0, 0.0, 0.0], gyro=[0.0, 0.0, 0.0], accel=[0.0, 0.0, 9.81]
        )


def _service(tmp_path: Path, extra: str) -> EdgeService:
    return EdgeService(EdgeConfig.load(_edge_toml(tmp_path, extra, free_port())))


def test_the_edge_runs_the_configured_controllers_on_its_imu_and_stops_them(tmp_path: Path) -> None:
    service = _service(tmp_path, '[imu]\ndriver = "sim"\n[steering]\nyaw_rate = true\nroll = true\n')
    sensor = _Sensor()
    service.shared["imu"] = sensor  # the simulated robot's sensors, without a simulation
    with service:
        assert service.loop is not None and service.loop.steering is not None
        assert service.loop.steering.configured == ("yaw_rate", "roll")
        reader = service.imu_reader
        assert reader is not None and service.loop.imu_reader is reader
        wait_until(lambda: reader.latest() is not None and sensor.reads > 3, "IMU samples")
        imu = service.imu
        assert imu is not None and imu.connected and reader.running
    assert not imu.connected and not reader.running
    assert service.loop.imu_reader is None


def test_without_an_imu_the_edge_stays_open_loop_and_an_imu_that_fails_says_so(tmp_path: Path) -> None:
    service = _service(tmp_path, "")
    with service:
        assert service.loop is not None
        assert service.loop.steering is None and service.loop.imu_reader is None and service.imu is None
    # configured, but there is no simulated robot to read: the edge starts, open loop, and says why
    service = _service(tmp_path, '[imu]\ndriver = "sim"\n[steering]\nyaw_rate = true\n')
    with service:
        assert service.loop is not None and service.loop.steering is None and service.imu is None
        assert any("imu failed, open loop: imu sim: no simulated robot" in e for e in service.loop.errors.items)


def test_the_state_names_the_controllers_the_edge_built() -> None:
    rig = Rig(slew_rate=1e4)
    config = EdgeConfig.from_mapping(
        {"regulator": {"driver": "lag"}, "imu": {"driver": "sim"}, "steering": {"yaw_rate": True, "roll": True}}
    )
    rig.loop.steering = EdgeBuilder(config).steering()
    rig.loop.imu_reader = FakeReader(rig)  # type: ignore[assignment]
    _drive(rig, 0.2)  # at rest: nothing to steer, Limb1 still held against the roll
    assert rig.loop.snapshot(rig.t, None).gait.controllers == ("roll",)
    _drive(rig, 3.0, sigma_x=0.06, sigma_y=0.08)
    assert rig.loop.snapshot(rig.t, None).gait.controllers == ("yaw_rate", "roll")
    assert EdgeBuilder(EdgeConfig.from_mapping({"regulator": {"driver": "lag"}})).steering() is None


def test_the_operator_switches_each_controller_off_and_on_from_the_intent() -> None:
    rig = Rig(slew_rate=1e4)
    config = EdgeConfig.from_mapping(
        {"regulator": {"driver": "lag"}, "imu": {"driver": "sim"}, "steering": {"yaw_rate": True, "roll": True}}
    )
    steering = EdgeBuilder(config).steering()
    assert steering is not None
    rig.loop.steering = steering
    rig.loop.imu_reader = FakeReader(rig)  # type: ignore[assignment]
    stick = {"sigma_x": 0.06, "sigma_y": 0.08}
    out = _drive(rig, 3.0, controllers=(), **stick)  # both off: the open-loop gait, tick for tick
    assert rig.loop.snapshot(rig.t, None).gait.controllers == ()
    expected = _drive(Rig(slew_rate=1e4), 3.0, **stick)
    assert out.pressures == expected.pressures
    _drive(rig, 3.0, controllers=("roll",), **stick)
    assert rig.loop.snapshot(rig.t, None).gait.controllers == ("roll",)
    assert steering.yaw is not None and steering.yaw.integral == 0.0  # off: nothing accumulated
    _drive(rig, 3.0, controllers=("yaw_rate",), **stick)
    assert rig.loop.snapshot(rig.t, None).gait.controllers == ("yaw_rate",)
    assert steering.yaw.trim > 0.0  # asked to turn right while the (fake) robot does not: more Limb3
    _drive(rig, 0.5, **stick)  # the field left out (an older console): every configured controller
    assert rig.loop.snapshot(rig.t, None).gait.controllers == ("yaw_rate", "roll")
