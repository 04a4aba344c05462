"""The robot configuration shared by the edge and the console.

Every field carries its unit and its source. Defaults are the paper's values (Perera et al. 2023,
cited by section); where the paper prints no value the comment says so and gives the reason for ours.

The dataclasses are frozen and validate themselves in ``__post_init__``; a bad value raises
:class:`ConfigError` naming the key, the value and the allowed range. ``RobotConfig.from_mapping``
builds a configuration from a parsed TOML table (reading the file is the caller's job: ``common`` does
no I/O) and rejects unknown keys, so that a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

from common.kinematics.module import G_MAX


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


def check_range(key: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    """Raise :class:`ConfigError` unless ``lo <= value <= hi`` (``lo < value`` when ``lo_open``)."""
    bracket = "(" if lo_open else "["
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key} = {value!r}: expected a number in {bracket}{lo}, {hi}]")
    if not math.isfinite(value):
        raise ConfigError(f"{key} = {value!r}: expected a finite number in {bracket}{lo}, {hi}]")
    low_ok = value > lo if lo_open else value >= lo
    if not (low_ok and value <= hi):
        raise ConfigError(f"{key} = {value!r}: allowed range is {bracket}{lo}, {hi}]")


def check_int(key: str, value: object, lo: int, hi: int) -> None:
    """Raise :class:`ConfigError` unless ``value`` is an integer (not a bool) with ``lo <= value <= hi``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(f"{key} = {value!r}: expected an integer")
    if not lo <= value <= hi:
        raise ConfigError(f"{key} = {value!r}: allowed range is [{lo}, {hi}]")


@dataclass(frozen=True)
class ModuleConfig:
    """One soft module (limb): backbone and three PMAs (Sec. II, III-A)."""

    length: float = 0.240
    """m. L, effective length of the module (Sec. II: 240 mm)."""
    radius: float = 0.0125
    """m. r, distance from the centre line to the PMA anchors (eq. 1). Not printed in the paper; the
    module is 40 mm across and the PMAs sit in the cable carrier's grooves, about 12.5 mm out. Note what
    follows with the paper's map P = 80 l + 0.5 bar: a PMA that shortens by more than 0.5 / 80 m = 6.25 mm
    is clipped at 0 bar, which at this radius happens from phi = 0.5 rad (a gait radius of about 0.06 m),
    so the upper half of the stick range bends the limbs less than commanded (GaitOutput.saturated says
    so). The whole range fits only for r <= 5.63 mm; in the simulation that smaller radius crawls slower
    and tips more (docs/simulation.md), so the default stays the physical estimate."""
    diameter: float = 0.040
    """m. Outer diameter of the module (Sec. II: 40 mm)."""
    mass: float = 0.15
    """kg. Mass of one module (Sec. II: 0.15 kg)."""

    def __post_init__(self) -> None:
        check_range("module.length", self.length, 0.0, 2.0, lo_open=True)
        # the diameter first: the radius's range depends on it
        check_range("module.diameter", self.diameter, 0.0, 0.5, lo_open=True)
        check_range("module.radius", self.radius, 0.0, self.diameter, lo_open=True)
        check_range("module.mass", self.mass, 0.0, 10.0, lo_open=True)


@dataclass(frozen=True)
class PressureMapConfig:
    """PMA length change to regulator pressure: P = gain * l + offset, limited to [p_min, p_max]."""

    gain: float = 80.0
    """bar/m. Sec. III-A: P = 80 l + 0.5 with l in metres."""
    offset: float = 0.5
    """bar. Pressure of a PMA at zero length change, i.e. of a straight limb (Sec. III-A)."""
    p_min: float = 0.0
    """bar. Lower end of the commanded range (Sec. III-A: 0-3 bar)."""
    p_max: float = 3.0
    """bar. Upper end of the commanded range (Sec. III-A: 0-3 bar)."""

    def __post_init__(self) -> None:
        check_range("pressure.gain", self.gain, 0.0, 1e4, lo_open=True)
        check_range("pressure.p_min", self.p_min, 0.0, 10.0)
        check_range("pressure.p_max", self.p_max, self.p_min, 10.0, lo_open=True)
        check_range("pressure.offset", self.offset, self.p_min, self.p_max)


@dataclass(frozen=True)
class BodyConfig:
    """The whole robot: four modules on a tetrahedral joint (Sec. II, III-B)."""

    total_mass: float = 0.65
    """kg. Whole robot without supply tubes (Sec. II). The hub carries total - 4 x module mass."""
    exact_tetrahedral_angle: bool = True
    """Use the exact angle between limb axes, arccos(-1/3) = 1.910633 rad, for pi/2 + delta in eq. (6).
    False uses the paper's rounded 1.91 rad (delta = 1.91 - pi/2); the limb axes then miss a regular
    tetrahedron by 0.6 mrad."""
    hub_radius: float = 0.0
    """m. Distance from the robot centre to each limb's base along the limb axis. Eq. (6) puts every
    base at the centre (0); a physical hub (the 3D-printed tetrahedral joint) gives a few centimetres."""

    def __post_init__(self) -> None:
        check_range("body.total_mass", self.total_mass, 0.0, 100.0, lo_open=True)
        check_range("body.hub_radius", self.hub_radius, 0.0, 0.5)
        if not isinstance(self.exact_tetrahedral_angle, bool):
            raise ConfigError(f"body.exact_tetrahedral_angle = {self.exact_tetrahedral_angle!r}: expected a bool")

    @property
    def limb_angle(self) -> float:
        """rad. pi/2 + delta of eq. (6): the angle between Limb1's axis and each ground limb's axis."""
        return math.acos(-1.0 / 3.0) if self.exact_tetrahedral_angle else 1.91


@dataclass(frozen=True)
class GaitConfig:
    """Crawling gaits (Sec. IV). See docs/paper-errata.md for the rotation senses."""

    period: float = 2.0
    """s. tau, the period of one limb-tip circle. The paper prints tau = 100 with no unit (Sec. IV-A);
    read as 100 control steps of 20 ms it is 2 s, the period the simulation prototype crawled at. We
    keep seconds so that the gait does not change when the control rate does."""
    rho_max: float = 0.12
    """m. Largest limb-tip circle radius (Sec. IV-A: rho in [0, 0.12])."""
    limb3_sense: int = 1
    """+1 or -1. Forward-gait rotation sense of Limb3's tip about +Z of {O3}: +1 anti-clockwise, as
    Sec. IV-B says (the printed eq. 9 turns clockwise; erratum E2)."""
    limb4_sense: int = -1
    """+1 or -1. Forward-gait rotation sense of Limb4 about +Z of {O4}: -1 clockwise, the mirror image
    of Limb3 (Sec. IV-B; a phase shift alone cannot mirror, erratum E3)."""
    limb3_phase: float = 0.0
    """rad. beta3 for the forward gait (Sec. IV-B: 0)."""
    limb4_phase: float = math.pi
    """rad. beta4 for the forward gait (Sec. IV-B: pi): Limb3 and Limb4 touch down half a cycle apart."""
    turn_sense: int = -1
    """+1 or -1. Rotation sense of Limbs 2-4 about their +Z for the left in-place turn (Sec. IV-C:
    x = rho cos(wt), y = rho sin(wt + pi), i.e. clockwise); the right turn uses the opposite sense."""
    blend_time: float = 0.5
    """s. Time over which a change of gait (mode) cross-fades the limb-tip targets."""
    rho_rate: float = 0.24
    """m/s. Largest rate of change of a gait radius, so a stick that jumps never makes pressures jump."""
    cog_shift_threshold: float = 0.09
    """m. Gait radius above which the CoG shift of Sec. IV-D starts (the paper says rho > 0.12 while it
    also bounds rho to 0.12; we start below the bound so the shift is reachable)."""
    cog_shift_ramp: float = 0.02
    """m. Width of the radius band over which the CoG shift fades in (no pressure jump)."""
    cog_shift_reach: float = 0.06
    """m. How far Limb1's tip is bent toward the direction of travel when the shift is fully on."""
    correction_rho: float = 0.10
    """m. Tip-circle radius of the orientation-correction manoeuvre (Sec. V-F)."""

    def __post_init__(self) -> None:
        check_range("gait.period", self.period, 0.05, 60.0)
        check_range("gait.rho_max", self.rho_max, 0.0, 0.5, lo_open=True)
        for key in ("limb3_sense", "limb4_sense", "turn_sense"):
            value = getattr(self, key)
            if value not in (1, -1) or isinstance(value, bool):
                raise ConfigError(f"gait.{key} = {value!r}: allowed values are +1 and -1")
        check_range("gait.limb3_phase", self.limb3_phase, -2 * math.pi, 2 * math.pi)
        check_range("gait.limb4_phase", self.limb4_phase, -2 * math.pi, 2 * math.pi)
        check_range("gait.blend_time", self.blend_time, 0.0, 10.0)
        check_range("gait.rho_rate", self.rho_rate, 0.0, 100.0, lo_open=True)
        check_range("gait.cog_shift_threshold", self.cog_shift_threshold, 0.0, self.rho_max)
        check_range("gait.cog_shift_ramp", self.cog_shift_ramp, 0.0, 1.0, lo_open=True)
        check_range("gait.cog_shift_reach", self.cog_shift_reach, 0.0, 0.5)
        check_range("gait.correction_rho", self.correction_rho, 0.0, 0.5)


@dataclass(frozen=True)
class JoystickConfig:
    """The operator's stick and its map to gait radii (Sec. V-A, V-B, eq. 10)."""

    volts_min: float = 1.0
    """V. Trimpot output at full deflection one way (Sec. V-A: 1-5 V)."""
    volts_max: float = 5.0
    """V. Trimpot output at full deflection the other way (Sec. V-A)."""
    sigma_max: float = 0.12
    """Stick value at full deflection; sigma_x, sigma_y in [-sigma_max, sigma_max] (Sec. V-B)."""
    dead_zone: float = 0.01
    """D_dz, dead zone about each axis (Sec. V-A: +-0.01)."""
    step_sharpness: float = 1e6
    """Gain k of the smooth step f(a, b) = (tanh(k (a + b)) + 1) / 2 of eq. (10) (paper: 1e6)."""

    def __post_init__(self) -> None:
        check_range("joystick.volts_min", self.volts_min, -20.0, 20.0)
        check_range("joystick.volts_max", self.volts_max, self.volts_min, 20.0, lo_open=True)
        check_range("joystick.sigma_max", self.sigma_max, 0.0, 1.0, lo_open=True)
        check_range("joystick.dead_zone", self.dead_zone, 0.0, self.sigma_max)
        check_range("joystick.step_sharpness", self.step_sharpness, 1.0, 1e12)


@dataclass(frozen=True)
class RobotConfig:
    """Everything both sides need to know about the robot."""

    module: ModuleConfig = field(default_factory=ModuleConfig)
    pressure: PressureMapConfig = field(default_factory=PressureMapConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)
    joystick: JoystickConfig = field(default_factory=JoystickConfig)

    def __post_init__(self) -> None:
        hub = self.body.total_mass - 4 * self.module.mass
        if hub <= 0:
            raise ConfigError(
                f"body.total_mass = {self.body.total_mass!r}: must exceed 4 x module.mass = {4 * self.module.mass}"
            )
        reach = self.module.length * G_MAX  # eq. (5b): the tip is never farther than L g_max off the axis
        if self.gait.rho_max > reach:
            raise ConfigError(
                f"gait.rho_max = {self.gait.rho_max!r}: a limb of length {self.module.length} m reaches at most "
                f"{reach:.4f} m off its axis"
            )

    @property
    def hub_mass(self) -> float:
        """kg. Mass of the tetrahedral joint and what it carries: total minus four modules."""
        return self.body.total_mass - 4 * self.module.mass

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> RobotConfig:
        """Build from a parsed TOML table ``{"module": {...}, "gait": {...}, ...}``; unknown keys are errors."""
        return dataclass_from_mapping(cls, data)

    def to_mapping(self) -> dict[str, Any]:
        """The configuration as plain dicts (for the config queryable and for TOML round trips)."""
        return dataclasses.asdict(self)


T = TypeVar("T")


def dataclass_from_mapping(
    cls: type[T],
    data: object,
    prefix: str = "",
    *,
    error: type[Exception] = ConfigError,
    ignore: Iterable[str] = (),
) -> T:
    """Instantiate dataclass ``cls`` from a parsed TOML table, the one way every configuration is read.

    Nested dataclass fields (those with a dataclass ``default_factory``) are built from sub-tables,
    lists become tuples for tuple-valued fields (the dataclasses are frozen), keys in ``ignore`` are
    skipped, and any other unknown key raises ``error`` naming it with its dotted ``prefix`` (e.g.
    ``"gait."``), so a typo never silently falls back to a default. Range checks are the dataclasses'
    own ``__post_init__``.
    """
    where = prefix.rstrip(".") or "config"
    if not isinstance(data, Mapping):
        raise error(f"{where}: expected a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields) - set(ignore))
    if unknown:
        raise error(f"unknown key '{prefix}{unknown[0]}'; known keys: {', '.join(sorted(fields))}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        if name not in fields:
            continue
        f = fields[name]
        nested = f.default_factory if f.default_factory is not dataclasses.MISSING else None
        if nested is not None and dataclasses.is_dataclass(nested):
            kwargs[name] = dataclass_from_mapping(nested, value, f"{prefix}{name}.", error=error)
        elif isinstance(value, list) and isinstance(f.default, tuple):
            kwargs[name] = tuple(value)  # a tuple-valued field of a frozen dataclass; anything else keeps its type
        else:
            kwargs[name] = value
    return cls(**kwargs)


DEFAULT_CONFIG = RobotConfig()
"""The paper's robot."""
