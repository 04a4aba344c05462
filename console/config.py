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

import dataclasses
import math
import os
import socket
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.config import dataclass_from_mapping
from common.keys import check_robot_id

INPUT_KINDS = ("keyboard", "gamepad", "daq", "replay")
COLORMAPS = ("grey", "turbo")
DAQ_TERMINALS = ("RSE", "NRSE", "DIFFERENTIAL", "DEFAULT")


class ConsoleConfigError(ValueError):
    """A console setting is unknown, of the wrong type or out of range."""


def _number(key: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConsoleConfigError(f"{key} = {value!r}: expected a finite number")
    if not ((value > lo if lo_open else value >= lo) and value <= hi):
        raise ConsoleConfigError(f"{key} = {value!r}: allowed range is {'(' if lo_open else '['}{lo}, {hi}]")


def _flag(key: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ConsoleConfigError(f"{key} = {value!r}: expected true or false")


def _text(key: str, value: Any) -> None:
    if not isinstance(value, str):
        raise ConsoleConfigError(f"{key} = {value!r}: expected a string")


def _choice(key: str, value: Any, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConsoleConfigError(f"{key} = {value!r}: allowed values are {', '.join(allowed)}")


@dataclass(frozen=True)
class KeyboardConfig:
    """The keyboard as a virtual stick (see ``console.input.keyboard``)."""

    ramp_time: float = 0.5
    """s. Time a held key takes to push the stick from centre to full deflection."""
    return_time: float = 0.25
    """s. Time the stick takes to spring back from full deflection to centre after release."""
    release_timeout: float = 0.12
    """s. A terminal reports key presses, never releases: a held key auto-repeats (typically every
    30-50 ms), so a key counts as released when no repeat came for this long."""
    first_repeat_delay: float = 0.6
    """s. Terminals wait 250-600 ms before the first auto-repeat; a single press is held this long."""

    def __post_init__(self) -> None:
        _number("input.keyboard.ramp_time", self.ramp_time, 0.0, 10.0, lo_open=True)
        _number("input.keyboard.return_time", self.return_time, 0.0, 10.0, lo_open=True)
        _number("input.keyboard.release_timeout", self.release_timeout, 0.01, 2.0)
        _number("input.keyboard.first_repeat_delay", self.first_repeat_delay, self.release_timeout, 5.0)


@dataclass(frozen=True)
class GamepadConfig:
    """A Linux gamepad read through evdev (see ``console.input.gamepad``)."""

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
    scale_x: float = 1.0
    """Multiplier on the normalised x axis before clipping to [-1, 1] (below 1 = finer control)."""
    scale_y: float = 1.0
    """Multiplier on the normalised y axis before clipping to [-1, 1]."""
    deadman: str = "BTN_TL"
    """evdev key code of the enable button that must be held to drive; "" disables the deadman."""

    def __post_init__(self) -> None:
        for key in ("device", "axis_x", "axis_y", "deadman"):
            _text(f"input.gamepad.{key}", getattr(self, key))
        for key in ("invert_x", "invert_y"):
            _flag(f"input.gamepad.{key}", getattr(self, key))
        _number("input.gamepad.scale_x", self.scale_x, 0.0, 10.0, lo_open=True)
        _number("input.gamepad.scale_y", self.scale_y, 0.0, 10.0, lo_open=True)
        if not self.axis_x.startswith("ABS_") or not self.axis_y.startswith("ABS_"):
            raise ConsoleConfigError(
                f"input.gamepad.axis_x/axis_y = {self.axis_x!r}/{self.axis_y!r}: expected evdev ABS_* codes"
            )
        if self.deadman and not self.deadman.startswith("BTN_"):
            raise ConsoleConfigError(f"input.gamepad.deadman = {self.deadman!r}: expected an evdev BTN_* code or ''")


@dataclass(frozen=True)
class DaqConfig:
    """The paper's analog stick: two 10 kOhm trimpots read as 1-5 V through an NI DAQ (Sec. V-A)."""

    channel_x: str = "Dev1/ai0"
    """NI-DAQmx physical channel of the x trimpot."""
    channel_y: str = "Dev1/ai1"
    """NI-DAQmx physical channel of the y trimpot."""
    terminal: str = "RSE"
    """Input terminal configuration: a trimpot wiper against the DAQ's ground is referenced single-ended."""
    switch_line: str = ""
    """Digital input line of the stick's toggle press switch, used as the deadman; "" = none."""
    invert_x: bool = False
    """Flip x if the trimpot is mounted the other way round."""
    invert_y: bool = False
    """Flip y if the trimpot is mounted the other way round."""

    def __post_init__(self) -> None:
        for key in ("channel_x", "channel_y", "switch_line"):
            _text(f"input.daq.{key}", getattr(self, key))
        _choice("input.daq.terminal", self.terminal, DAQ_TERMINALS)
        _flag("input.daq.invert_x", self.invert_x)
        _flag("input.daq.invert_y", self.invert_y)
        if not self.channel_x or not self.channel_y:
            raise ConsoleConfigError("input.daq.channel_x and channel_y must name DAQ channels, e.g. 'Dev1/ai0'")


@dataclass(frozen=True)
class ReplayConfig:
    """A recorded stick track (see ``console.input.replay``)."""

    path: str = ""
    """CSV file with columns t (s), sigma_x, sigma_y and optionally deadman (0/1)."""
    loop: bool = False
    """Start again at the end instead of holding the stick at centre."""

    def __post_init__(self) -> None:
        _text("input.replay.path", self.path)
        _flag("input.replay.loop", self.loop)


@dataclass(frozen=True)
class InputConfig:
    """Which stick drives the robot, and the settings of each kind."""

    kind: str = "keyboard"
    """keyboard | gamepad | daq | replay."""
    keyboard: KeyboardConfig = field(default_factory=KeyboardConfig)
    gamepad: GamepadConfig = field(default_factory=GamepadConfig)
    daq: DaqConfig = field(default_factory=DaqConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)

    def __post_init__(self) -> None:
        _choice("input.kind", self.kind, INPUT_KINDS)


@dataclass(frozen=True)
class ZenohConfig:
    """How the console reaches the robot (the same keys as the edge's [zenoh] table)."""

    mode: str = "peer"
    """"peer" (direct or on one LAN) or "client" (through a router)."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to, e.g. ("tcp/192.168.1.20:7447",). Zenoh keeps retrying them."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on (peers only)."""
    multicast_scouting: bool = False
    """Find peers by UDP multicast on the LAN. Off by default: explicit endpoints are predictable."""
    gossip_scouting: bool = False
    """Learn about peers from other peers."""
    config_file: str = ""
    """A Zenoh JSON5 configuration (deploy/zenoh/: TLS, user/password) loaded first; the keys above are
    applied on top. Relative paths are relative to the console TOML file."""
    link_lease: float = 1.0
    """s. Transport lease: a frozen or cut-off robot is seen as gone after about this long
    (Zenoh's default is 10 s, too slow for an operator to notice a dead link)."""

    def __post_init__(self) -> None:
        _choice("zenoh.mode", self.mode, ("peer", "client"))
        for key in ("connect", "listen"):
            value = getattr(self, key)
            if not isinstance(value, tuple) or not all(isinstance(v, str) and "/" in v for v in value):
                raise ConsoleConfigError(f"zenoh.{key} = {value!r}: expected a list of endpoints like 'tcp/host:port'")
        _flag("zenoh.multicast_scouting", self.multicast_scouting)
        _flag("zenoh.gossip_scouting", self.gossip_scouting)
        _text("zenoh.config_file", self.config_file)
        _number("zenoh.link_lease", self.link_lease, 0.1, 600.0)


@dataclass(frozen=True)
class ConsoleSettings:
    """The console's own settings: the ``[console]`` table."""

    robot: str = "tetra1"
    """Robot id: the Zenoh namespace ``tetra/<robot>/``."""
    console_id: str = ""
    """This console's id (its liveliness token, and who holds control); "" = "<hostname>-<pid>"."""
    rate_hz: float = 50.0
    """Hz. Intents per second, sent also when the stick is still (the heartbeat the edge's watchdog needs)."""
    near_warning: float = 0.30
    """m. Nearest obstacle closer than this is shown as a warning."""
    max_range: float = 3.0
    """m. Far end of the depth colour scale; farther pixels get the darkest colour."""
    colormap: str = "grey"
    """"grey": near = bright, as in the paper's Fig. 7; "turbo": a perceptual colour map (near = red)."""

    map_fps: float = 40.0
    """Hz. How often the UI looks for a new map and draws it: at most this many maps are drawn per second
    and only the newest is drawn, so a faster camera never builds a backlog. 40 keeps the depth view fluid
    (the paper's camera gives 60) at well under half a core (bench/bench_console.py)."""
    take_control: bool = True
    """Ask for the control lease as soon as the robot is seen (the edge grants it only when it is free)."""

    def __post_init__(self) -> None:
        _flag("console.take_control", self.take_control)
        check = check_robot_id
        try:
            check(self.robot)
            if self.console_id:
                check(self.console_id)
        except ValueError as exc:
            raise ConsoleConfigError(f"console: {exc}") from None
        _number("console.rate_hz", self.rate_hz, 1.0, 1000.0)
        _number("console.map_fps", self.map_fps, 1.0, 240.0)
        _number("console.near_warning", self.near_warning, 0.0, 100.0)
        _number("console.max_range", self.max_range, 0.1, 1000.0)
        _choice("console.colormap", self.colormap, COLORMAPS)

    @property
    def resolved_console_id(self) -> str:
        """The console id, defaulting to ``<hostname>-<pid>`` reduced to the characters keys allow."""
        if self.console_id:
            return self.console_id
        host = "".join(c if c.isalnum() or c in "_-" else "-" for c in socket.gethostname())[:40] or "console"
        return f"{host}-{os.getpid()}"


@dataclass(frozen=True)
class ConsoleConfig:
    """Everything in a console TOML file."""

    console: ConsoleSettings = field(default_factory=ConsoleSettings)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    input: InputConfig = field(default_factory=InputConfig)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> ConsoleConfig:
        """Build from a parsed TOML document; unknown keys raise :class:`ConsoleConfigError`."""
        return dataclass_from_mapping(cls, data, error=ConsoleConfigError)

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
            config = dataclasses.replace(config, zenoh=dataclasses.replace(z, config_file=resolved))
        return config

    def replace(self, **sections: Any) -> ConsoleConfig:
        """A copy with some sections replaced (``dataclasses.replace`` for the nested tables)."""
        return dataclasses.replace(self, **sections)


