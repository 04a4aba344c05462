"""The edge's configuration: one TOML file per robot, validated on load.

Layout of the file (deploy/robot.example.toml is the paper's rig, deploy/robot.sim.toml the simulation)::

    robot_id = "tetra1"
    [robot]            # optional wrapper; or put the RobotConfig tables at the top level:
    [module] [pressure] [body] [gait] [joystick]     # common.config.RobotConfig (paper defaults)
    [edge]             # EdgeSettings: rates, watchdog, lease, slew limit, real-time options
    [zenoh]            # kit.zenoh.ZenohSettings: mode, endpoints, an optional Zenoh JSON5 file, link lease
    [regulator]        # robot_edge.regulators.config: one section per driver, chosen by `driver`
    [camera]           # robot_edge.camera.config: one section per driver; absent or driver = "none": no camera
    [vision]           # robot_edge.vision.config.VisionConfig
    [image]            # robot_edge.vision.image_config.ImageFeedConfig: the camera feed
    [sim]              # robot_edge.sim.config.SimConfig: the simulated robot's physics
    [imu]              # robot_edge.imu.config: one section per driver; absent or driver = "none": no IMU
    [steering]         # robot_edge.steering.SteeringConfig: the closed-loop controllers (need an [imu])
    [assist]           # robot_edge.assist.AssistConfig: the speed and ledge guards (off unless enabled)

Every table is a typed :class:`common.config.Section` and the whole file is read in one pass
(:func:`common.config.decode`): a bad value raises :class:`common.config.ConfigError` naming the key, its value
and the allowed range, and an unknown key in any table, driver tables included, is an error naming the key, the
table and the closest known key (a typo must never fall back to a default silently). So ``tetra edge --check``
validates every key the edge will read.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar

import msgspec

from common import keys
from common.config import (
    ROBOT_TABLES,
    ConfigError,
    RobotConfig,
    Section,
    between,
    check_int,
    check_range,
    decode,
    section_fields,
    unknown_key,
)
from kit.zenoh import ZenohSettings, resolve_path
from robot_edge.assist import AssistConfig
from robot_edge.camera.config import CameraConfig, NoCameraConfig
from robot_edge.imu.config import IMU_DRIVERS, ImuConfig, NoImuConfig
from robot_edge.regulators.config import REGULATOR_DRIVERS, RegulatorConfig, SimRegulatorConfig
from robot_edge.sim.config import SimConfig
from robot_edge.steering import SteeringConfig
from robot_edge.vision.config import VisionConfig
from robot_edge.vision.image_config import ImageFeedConfig

__all__ = ["REGULATOR_DRIVERS", "ROBOT_TABLES", "EdgeConfig", "EdgeSettings", "ZenohSettings"]


class EdgeSettings(Section, frozen=True):
    """The [edge] table: timing and safety of the control loop (docs/safety.md)."""

    SECTION: ClassVar[str] = "edge"

    control_rate: Annotated[float, between(1.0, 1000.0, "Hz")] = 100.0
    """Hz. Control-loop rate (issue 3: default 100 Hz, up to 1 kHz). The paper's Simulink model
    ran at 50 Hz (20 ms steps, Sec. IV-A reads tau = 100 as 100 steps of a 2 s period)."""
    state_rate: Annotated[float, between(0.1, 100.0, "Hz")] = 20.0
    """Hz. Rate at which the robot state is published (decimated from the control loop); at most control_rate."""
    watchdog: Annotated[float, between(0.01, 10.0, "s")] = 0.3
    """s. No valid intent from the lease holder for this long -> the gait ramps to a stop, limbs to rest."""
    lease_timeout: Annotated[float, between(0.01, 600.0, "s")] = 1.0
    """s. A lease holder silent for this long has "gone": another console may take control. At least
    the watchdog time (the robot is already stopping when the lease can change hands)."""
    max_intent_delay: Annotated[float, between(0.0, 10.0, "s")] = 0.25
    """s. An intent that arrives this much later than the console's best observed delivery is rejected
    as stale (a flooded link delivering old commands). Measured from differences of the console's own
    time stamps only, never by comparing clocks; 0 disables the check."""
    slew_rate: Annotated[float, between(0.0, 1e4, "bar/s", lo_open=True)] = 20.0
    """bar/s. Largest rate of change of any commanded pressure. The paper's gait at rho = 0.12 m and a
    2 s period changes pressures by about 7 bar/s; an ITV3050 settles in about 0.1 s."""
    estop_slew_rate: Annotated[float, between(0.0, 1e4, "bar/s")] = 0.0
    """bar/s. Slew limit on the way to rest pressures after an e-stop or a driver fault; 0 = jump
    straight to rest (lower pressure relaxes a soft limb; there is nothing to crash into)."""
    stop_timeout: Annotated[float, between(0.0, 60.0, "s")] = 1.0
    """s. After the watchdog trips, if the gait has not reached rest by then (a manoeuvre in progress),
    the safety filter commands rest pressures directly."""
    stats_window: Annotated[int, between(10, 1_000_000)] = 2000
    """Ticks over which loop statistics (jitter percentiles) are computed."""
    spin_margin: Annotated[float, between(0.0, 0.01, "s")] = 0.0005
    """s. The pacer sleeps until this long before a deadline, then spins (sub-ms wake-up accuracy)."""
    switch_interval: Annotated[float, between(1e-5, 0.1, "s")] = 0.0005
    """s. sys.setswitchinterval for the edge process: how long another Python thread may hold the GIL
    before the control thread gets it back (CPython's default 5 ms would be a 5 ms jitter)."""
    realtime_priority: Annotated[int, between(0, 99)] = 0
    """SCHED_FIFO priority (1-99) for the control thread; 0 keeps the normal scheduler."""
    process_priority: Annotated[int, between(0, 98)] = 0
    """SCHED_FIFO priority (1-98, below realtime_priority) for every other thread of the edge process
    (vision, Zenoh, state publisher), so that none of them is preempted by another process while it holds
    the GIL the control thread is waiting for (robot_edge.pacing.set_process_realtime); 0 = off."""
    cpu_affinity: tuple[Annotated[int, between(0, 4095)], ...] = ()
    """CPUs to pin the control thread to; empty = no pinning."""
    require_token: bool = True
    """A console may take control only while its liveliness token ``tetra/<id>/alive/console/<console>``
    is present: without one, the edge could not see it leave (docs/safety.md)."""
    allow_open: bool = False
    """Run without authentication (an open LAN, a Zenoh config without usrpwd or TLS). The edge refuses
    to start in that case unless this is true, and then logs a warning at every start (docs/safety.md)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("edge.state_rate", self.state_rate, 0.1, min(100.0, self.control_rate))
        check_range("edge.lease_timeout", self.lease_timeout, self.watchdog, 600.0)
        check_int("edge.process_priority", self.process_priority, 0, max(0, self.realtime_priority - 1))

    @property
    def period(self) -> float:
        """s. Control period."""
        return 1.0 / self.control_rate


class EdgeConfig(Section, frozen=True):
    """The whole robot TOML file: every table a typed section, the driver tables chosen by their ``driver``."""

    robot_id: str = "tetra1"
    """The robot's id: its Zenoh namespace is tetra/<robot_id>/."""
    robot: RobotConfig = msgspec.field(default_factory=RobotConfig)
    edge: EdgeSettings = msgspec.field(default_factory=EdgeSettings)
    zenoh: ZenohSettings = msgspec.field(default_factory=ZenohSettings)
    regulator: RegulatorConfig = msgspec.field(default_factory=SimRegulatorConfig)
    """The [regulator] table (``driver`` and that driver's own keys)."""
    camera: CameraConfig | None = None
    """The [camera] table, or None to run without a camera."""
    vision: VisionConfig = msgspec.field(default_factory=VisionConfig)
    image: ImageFeedConfig = msgspec.field(default_factory=ImageFeedConfig)
    """The [image] table: the camera feed's rate, quality and adaptation (its own checks, unknown keys refused)."""
    sim: SimConfig = msgspec.field(default_factory=SimConfig)
    """The simulated robot's physics (used by the "sim" regulator and camera drivers)."""
    imu: ImuConfig | None = None
    """The [imu] table, or None to run without an IMU (the closed-loop controllers cannot run)."""
    steering: SteeringConfig = msgspec.field(default_factory=SteeringConfig)
    """The [steering] table: the closed-loop controllers (off by default: the paper's open-loop gaits)."""
    assist: AssistConfig = msgspec.field(default_factory=AssistConfig)
    """The [assist] table: the speed and ledge guards of assisted teleoperation (robot_edge/assist.py)."""
    source: Path | None = None
    """The file this was loaded from (relative paths in driver tables are relative to its folder); not a key."""

    def __post_init__(self) -> None:
        super().__post_init__()
        try:
            keys.check_robot_id(self.robot_id)
        except ValueError as exc:
            raise ConfigError(f"robot_id = {self.robot_id!r}: {exc}") from None
        if self.imu is None and self.steering.configured:
            raise ConfigError(
                f"steering.{self.steering.configured[0]} = true needs an IMU: add an [imu] table "
                f"(driver = {' or '.join(repr(d) for d in IMU_DRIVERS)}) or switch the controller off"
            )

    @property
    def regulator_driver(self) -> str:
        """The regulator driver's name."""
        return self.regulator.driver

    @property
    def camera_driver(self) -> str | None:
        """The camera driver's name, or None without a camera."""
        return None if self.camera is None else str(type(self.camera).__struct_config__.tag)

    @property
    def imu_driver(self) -> str | None:
        """The IMU driver's name, or None without an IMU."""
        return None if self.imu is None else self.imu.driver

    @property
    def base_dir(self) -> Path | None:
        """The folder of the TOML file (relative paths in it are relative to it), or None."""
        return None if self.source is None else self.source.parent

    def resolve(self, path: str) -> Path:
        """A path from the configuration, relative to the TOML file's folder unless absolute."""
        return resolve_path(path, self.base_dir)

    @classmethod
    def from_mapping(cls, data: object, source: Path | None = None) -> EdgeConfig:
        """Build from a parsed TOML document; every table is checked, unknown keys anywhere are errors."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"configuration: expected a table, got {data!r}")
        known = [*(k for k in section_fields(cls) if k != "source"), *ROBOT_TABLES]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(unknown_key(unknown[0], known))
        document: dict[str, Any] = {k: v for k, v in data.items() if k not in ROBOT_TABLES}
        document["robot"] = RobotConfig.from_document(data)
        required = {"regulator": REGULATOR_DRIVERS, "imu": ("none", *IMU_DRIVERS)}
        for table, default_driver in (("regulator", None), ("camera", "opencv"), ("imu", None)):
            section = data.get(table)
            if section is None:
                continue
            if not isinstance(section, Mapping):
                raise ConfigError(f"[{table}]: expected a table, got {section!r}")
            if "driver" not in section:
                if default_driver is None:
                    raise ConfigError(f"{table}.driver: missing; allowed values are {', '.join(required[table])}")
                section = {**section, "driver": default_driver}
            document[table] = section
        for table, none_section in (("camera", NoCameraConfig), ("imu", NoImuConfig)):
            section = document.get(table)
            if isinstance(section, Mapping) and section.get("driver") == "none":
                decode(none_section, section)  # no other key
                del document[table]
        document["source"] = source
        image = ImageFeedConfig.from_mapping(document.pop("image", None))
        return msgspec.structs.replace(decode(cls, document, dec_hook=_robot_hook), image=image)

    @classmethod
    def load(cls, path: str | Path) -> EdgeConfig:
        """Read and validate a robot TOML file. ConfigError (with the file name) on any problem."""
        p = Path(path)
        try:
            with p.open("rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"{p}: no such configuration file") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
        try:
            return cls.from_mapping(data, source=p.resolve())
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None

    def summary(self) -> dict[str, Any]:
        """The [edge] settings and driver names as plain scalars (the config queryable's ``edge`` map)."""
        e = self.edge
        return {
            "control_rate": e.control_rate,
            "state_rate": e.state_rate,
            "watchdog": e.watchdog,
            "lease_timeout": e.lease_timeout,
            "max_intent_delay": e.max_intent_delay,
            "slew_rate": e.slew_rate,
            "estop_slew_rate": e.estop_slew_rate,
            "stop_timeout": e.stop_timeout,
            "regulator": self.regulator_driver,
            "camera": self.camera_driver,
            "imu": self.imu_driver,
            "steering": list(self.steering.configured),
        }


def _robot_hook(kind: type, value: object) -> object:
    """Already-built sections (the robot tables, the source path) pass through the decoder as they are."""
    if isinstance(value, kind):
        return value
    raise NotImplementedError
