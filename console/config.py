"""Console settings: one TOML file, validated on load.

The robot's own parameters (stick range, dead zone, gait radii) come from ``common.config.RobotConfig``;
this file holds only what belongs to the operator's laptop: which robot, how to reach it over Zenoh, the
intent rate, the input device and its mapping, and display thresholds. Every key is optional; a missing
key takes the default written next to it. Unknown keys are errors, so a typo never silently falls back
to a default. Command-line options override the file (see ``console.app.main``).

Example (every key shown with its default)::

    [console]
    robot = "tetra1"         # robot id, the Zenoh namespace tetra/<robot>/
    console_id = ""          # "" = "<hostname>-<pid>"
    rate_hz = 50.0           # Hz, intents per second (also the heartbeat when the stick is still)
    near_warning = 0.30      # m, nearest obstacle closer than this shows a warning
    max_range = 3.0          # m, far end of the depth colour scale
    colormap = "grey"        # "grey" (near = bright, paper Fig. 7) or "turbo"
    map_fps = 40.0           # Hz, most maps drawn per second (the newest wins; the rest are skipped)
    take_control = true      # ask for the control lease at start (else watch until 't')

    [zenoh]
    mode = "peer"            # "peer" or "client"
    connect = []             # e.g. ["tcp/192.168.1.20:7447"]
    listen = []
    multicast_scouting = false
    gossip_scouting = false
    config_file = ""         # a Zenoh JSON5 file (deploy/zenoh/, TLS or passwords) applied first
    link_lease = 1.0         # s, transport lease: a cut link is seen within about this long

    [input]
    kind = "keyboard"        # keyboard | gamepad | daq | replay

    [input.keyboard]
    ramp_time = 0.5          # s, centre to full deflection while a key is held
    return_time = 0.25       # s, full deflection back to centre after release
    release_timeout = 0.12   # s without a key repeat after which a held key counts as released
    first_repeat_delay = 0.6 # s, allowance for the terminal's initial auto-repeat delay

    [input.gamepad]
    device = ""              # /dev/input/eventN or a device-name substring; "" = first with axis_x
    axis_x = "ABS_X"
    axis_y = "ABS_Y"
    invert_x = false
    invert_y = true          # most pads report up as negative
    scale_x = 1.0
    scale_y = 1.0
    deadman = "BTN_TL"       # "" = no deadman (not recommended)

    [input.daq]
    channel_x = "Dev1/ai0"
    channel_y = "Dev1/ai1"
    terminal = "RSE"         # RSE | NRSE | DIFFERENTIAL | DEFAULT
    switch_line = ""         # digital line of the stick's press switch, e.g. "Dev1/port0/line0"; "" = none
    invert_x = false
    invert_y = false

    [input.replay]
    path = ""                # CSV: t,sigma_x,sigma_y[,deadman]
    loop = false
"""

from __future__ import annotations

import os
import socket
import tomllib
import typing
from pathlib import Path
from typing import Annotated, ClassVar, Literal

import msgspec

from common.config import ConfigError, Section, between, check_range, decode
from common.keys import check_robot_id
from kit.zenoh import ConsoleZenohSettings

InputKind = Literal["keyboard", "gamepad", "daq", "replay"]
INPUT_KINDS: tuple[str, ...] = typing.get_args(InputKind)
"""The stick inputs (``[input] kind``, ``tetra console --input``)."""
Colormap = Literal["grey", "turbo"]
COLORMAPS: tuple[str, ...] = typing.get_args(Colormap)
DaqTerminal = Literal["RSE", "NRSE", "DIFFERENTIAL", "DEFAULT"]
DAQ_TERMINALS: tuple[str, ...] = typing.get_args(DaqTerminal)


ZenohConfig = ConsoleZenohSettings
"""The console's ``[zenoh]`` table under its former name (kit/zenoh.py holds the one settings class)."""

ConsoleConfigError = ConfigError
"""A console setting is unknown, of the wrong type or out of range: the one configuration error of the project."""


class KeyboardConfig(Section, frozen=True):
    """The keyboard as a virtual stick (see ``console.input.keyboard``)."""

    SECTION: ClassVar[str] = "input.keyboard"

    ramp_time: Annotated[float, between(0.0, 10.0, "s", lo_open=True)] = 0.5
    """s. Time a held key takes to push the stick from centre to full deflection."""
    return_time: Annotated[float, between(0.0, 10.0, "s", lo_open=True)] = 0.25
    """s. Time the stick takes to spring back from full deflection to centre after release."""
    release_timeout: Annotated[float, between(0.01, 2.0, "s")] = 0.12
    """s. A terminal reports key presses, never releases: a held key auto-repeats (typically every
    30-50 ms), so a key counts as released when no repeat came for this long."""
    first_repeat_delay: Annotated[float, between(0.01, 5.0, "s")] = 0.6
    """s. Terminals wait 250-600 ms before the first auto-repeat; a single press is held this long (at least
    release_timeout)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("input.keyboard.first_repeat_delay", self.first_repeat_delay, self.release_timeout, 5.0)


class GamepadConfig(Section, frozen=True):
    """A Linux gamepad read through evdev (see ``console.input.gamepad``)."""

    SECTION: ClassVar[str] = "input.gamepad"

    device: str = ""
    """/dev/input/eventN, or a substring of the device name; "" takes the first device with ``axis_x``."""
    axis_x: str = "ABS_X"
    """evdev absolute-axis code for the stick's x (turn) axis."""
    axis_y: str = "ABS_Y"
    """evdev absolute-axis code for the stick's y (forward) axis."""
    invert_x: bool = False
    """Flip x (right must be +sigma_x)."""
    invert_y: bool = True
    """Flip y. Most pads report pushing up as a negative value; forward must be +sigma_y."""
    scale_x: Annotated[float, between(0.0, 10.0, lo_open=True)] = 1.0
    """Multiplier on the normalised x axis before clipping to [-1, 1] (below 1 = finer control)."""
    scale_y: Annotated[float, between(0.0, 10.0, lo_open=True)] = 1.0
    """Multiplier on the normalised y axis before clipping to [-1, 1]."""
    deadman: str = "BTN_TL"
    """evdev key code of the enable button that must be held to drive; "" disables the deadman."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.axis_x.startswith("ABS_") or not self.axis_y.startswith("ABS_"):
            raise ConsoleConfigError(
                f"input.gamepad.axis_x/axis_y = {self.axis_x!r}/{self.axis_y!r}: expected evdev ABS_* codes"
            )
        if self.deadman and not self.deadman.startswith("BTN_"):
            raise ConsoleConfigError(f"input.gamepad.deadman = {self.deadman!r}: expected an evdev BTN_* code or ''")


class DaqConfig(Section, frozen=True):
    """The paper's analog stick: two 10 kOhm trimpots read as 1-5 V through an NI DAQ (Sec. V-A)."""

    SECTION: ClassVar[str] = "input.daq"

    channel_x: str = "Dev1/ai0"
    """NI-DAQmx physical channel of the x trimpot."""
    channel_y: str = "Dev1/ai1"
    """NI-DAQmx physical channel of the y trimpot."""
    terminal: DaqTerminal = "RSE"
    """Input terminal configuration: a trimpot wiper against the DAQ's ground is referenced single-ended."""
    switch_line: str = ""
    """Digital input line of the stick's toggle press switch, used as the deadman; "" = none."""
    invert_x: bool = False
    """Flip x if the trimpot is mounted the other way round."""
    invert_y: bool = False
    """Flip y if the trimpot is mounted the other way round."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.channel_x or not self.channel_y:
            raise ConsoleConfigError("input.daq.channel_x and channel_y must name DAQ channels, e.g. 'Dev1/ai0'")


class ReplayConfig(Section, frozen=True):
    """A recorded stick track (see ``console.input.replay``)."""

    SECTION: ClassVar[str] = "input.replay"

    path: str = ""
    """CSV file with columns t (s), sigma_x, sigma_y and optionally deadman (0/1)."""
    loop: bool = False
    """Start again at the end instead of holding the stick at centre."""


class InputConfig(Section, frozen=True):
    """Which stick drives the robot, and the settings of each kind."""

    SECTION: ClassVar[str] = "input"

    kind: InputKind = "keyboard"
    """keyboard | gamepad | daq | replay."""
    keyboard: KeyboardConfig = msgspec.field(default_factory=KeyboardConfig)
    gamepad: GamepadConfig = msgspec.field(default_factory=GamepadConfig)
    daq: DaqConfig = msgspec.field(default_factory=DaqConfig)
    replay: ReplayConfig = msgspec.field(default_factory=ReplayConfig)


class ConsoleSettings(Section, frozen=True):
    """The console's own settings: the ``[console]`` table."""

    SECTION: ClassVar[str] = "console"

    robot: str = "tetra1"
    """Robot id: the Zenoh namespace ``tetra/<robot>/``."""
    console_id: str = ""
    """This console's id (its liveliness token, and who holds control); "" = "<hostname>-<pid>"."""
    rate_hz: Annotated[float, between(1.0, 1000.0, "Hz")] = 50.0
    """Hz. Intents per second, sent also when the stick is still (the heartbeat the edge's watchdog needs)."""
    near_warning: Annotated[float, between(0.0, 100.0, "m")] = 0.30
    """m. Nearest obstacle closer than this is shown as a warning."""
    max_range: Annotated[float, between(0.1, 1000.0, "m")] = 3.0
    """m. Far end of the depth colour scale; farther pixels get the darkest colour."""
    colormap: Colormap = "grey"
    """"grey": near = bright, as in the paper's Fig. 7; "turbo": a perceptual colour map (near = red)."""

    map_fps: Annotated[float, between(1.0, 240.0, "Hz")] = 40.0
    """Hz. How often the UI looks for a new map and draws it: at most this many maps are drawn per second
    and only the newest is drawn, so a faster camera never builds a backlog. 40 keeps the depth view fluid
    (the paper's camera gives 60); on a quiet machine the console then drew 39 maps/s at 57 % of a core, and
    at 30 it drew 29 at 53 %: most of the cost is not the drawing (docs/benchmarks.md, bench/bench_console.py)."""
    take_control: bool = True
    """Ask for the control lease as soon as the robot is seen (the edge grants it only when it is free)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        try:
            check_robot_id(self.robot)
            if self.console_id:
                check_robot_id(self.console_id)
        except ValueError as exc:
            raise ConsoleConfigError(f"console: {exc}") from None

    @property
    def resolved_console_id(self) -> str:
        """The console id, defaulting to ``<hostname>-<pid>`` reduced to the characters keys allow."""
        if self.console_id:
            return self.console_id
        host = "".join(c if c.isalnum() or c in "_-" else "-" for c in socket.gethostname())[:40] or "console"
        return f"{host}-{os.getpid()}"


class ConsoleConfig(Section, frozen=True):
    """Everything in a console TOML file."""

    console: ConsoleSettings = msgspec.field(default_factory=ConsoleSettings)
    zenoh: ConsoleZenohSettings = msgspec.field(default_factory=ConsoleZenohSettings)
    input: InputConfig = msgspec.field(default_factory=InputConfig)

    @classmethod
    def from_mapping(cls, data: object) -> ConsoleConfig:
        """Build from a parsed TOML document; unknown keys raise :class:`ConsoleConfigError`."""
        return decode(cls, data, error=ConsoleConfigError)

    @classmethod
    def load(cls, path: str | Path) -> ConsoleConfig:
        """Read and validate a TOML file; a relative ``zenoh.config_file`` is resolved against its folder."""
        try:
            with open(path, "rb") as f:
                data = tomllib.load(f)
        except OSError as exc:
            raise ConsoleConfigError(f"cannot read console config {path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConsoleConfigError(f"console config {path} is not valid TOML: {exc}") from None
        config = cls.from_mapping(data)
        z = config.zenoh
        if z.config_file and not Path(z.config_file).is_absolute():
            resolved = str(Path(path).parent / z.config_file)
            config = config.replace(zenoh=z.replace(config_file=resolved))
        return config
