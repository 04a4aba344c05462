"""The robot configuration shared by the edge and the console.

Every field carries its unit and its source. Defaults are the paper's values (Perera et al. 2023,
cited by section); where the paper prints no value the comment says so and gives the reason for ours.

The dataclasses are frozen and validate themselves in ``__post_init__``; a bad value raises
:class:`ConfigError` naming the key, the value and the allowed range. ``RobotConfig.from_mapping``
builds a configuration from a parsed TOML table (reading the file is the caller's job: ``common`` does
no I/O) and rejects unknown keys, so that a typo never silently falls back to a default.
"""

from __future__ import annotations

import difflib
import functools
import math
import re
from collections.abc import Callable, Iterable, Mapping
from typing import Annotated, Any, ClassVar, Literal, Self, TypeVar

import msgspec
import msgspec.inspect

from common.kinematics.module import G_MAX


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


# -- one way to declare, validate and read a configuration table -----------------------------------------


def between(lo: float, hi: float, unit: str = "", *, lo_open: bool = False) -> msgspec.Meta:
    """The range (and unit) of a numeric field: ``Annotated[float, between(0.0, 10.0, "s")]``.

    ``lo_open`` excludes ``lo`` itself. The range is checked when a table is read and when a section is built
    in code, with the same message (:func:`check_range`)."""
    extra = {"unit": unit} if unit else {}
    if lo_open:
        return msgspec.Meta(gt=lo, le=hi, extra=extra)
    return msgspec.Meta(ge=lo, le=hi, extra=extra)


def unit(name: str) -> msgspec.Meta:
    """The unit of a field without a static range (its range depends on another field)."""
    return msgspec.Meta(extra={"unit": name})


class Section(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Base of every table of every TOML file the project reads (robot, edge, drivers, console, recorder).

    A section is a frozen, typed ``msgspec.Struct``: each field's type says what the table may hold, its
    ``Annotated`` metadata (:func:`between`) gives the unit and the range. A section validates itself however it
    is made: read from a table (:meth:`from_mapping`, where an unknown key is an error that names the section and
    the closest known key), built in code, or changed with :meth:`replace`. A subclass with checks across fields
    (one bound that depends on another) extends ``__post_init__`` and calls ``super().__post_init__()`` first.
    ``SECTION`` is the table's dotted name in messages ("gait", "input.keyboard").
    """

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        prefix = f"{self.SECTION}." if self.SECTION else ""
        for f in _fields_of(type(self)):
            _check_value(f"{prefix}{f.name}", getattr(self, f.name), f.type)

    @classmethod
    def from_mapping(cls, data: object) -> Self:
        """Build from a parsed TOML table; unknown keys, wrong types and values out of range raise ConfigError."""
        return decode(cls, data)

    def to_mapping(self) -> dict[str, Any]:
        """Plain dicts, lists and scalars (the config queryable; :meth:`from_mapping` reads it back)."""
        out: dict[str, Any] = msgspec.to_builtins(self)
        return out

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed, validated again."""
        return msgspec.structs.replace(self, **changes)


S = TypeVar("S")


def decode(
    cls: type[S],
    data: object,
    *,
    error: type[Exception] = ConfigError,
    where: str = "",
    dec_hook: Callable[[type, object], object] | None = None,
) -> S:
    """Read ``data`` (a parsed TOML document or table) as ``cls``, the one way every configuration is read.

    Every error is raised as ``error`` with the message a section's own check gives: the dotted key, the value
    and what is allowed; an unknown key names its section and the closest known key. ``where`` names the table
    for messages about the whole of ``data`` (default: the class's ``SECTION``, else "config"). ``dec_hook``
    builds values of types msgspec does not know (msgspec's own hook protocol).
    """
    try:
        return msgspec.convert(data, cls, strict=True, dec_hook=dec_hook)
    except msgspec.ValidationError as exc:
        cause = exc.__cause__
        if isinstance(cause, ConfigError):  # a section's own __post_init__ check: its message is already ours
            raise error(str(cause)) from None
        raise error(_explain(cls, data, str(exc), where)) from None


# -- the checks behind both paths ----------------------------------------------------------------------


@functools.cache
def _fields_of(cls: type) -> tuple[msgspec.inspect.Field, ...]:
    info = msgspec.inspect.type_info(cls)
    assert isinstance(info, msgspec.inspect.StructType)
    return info.fields


def _strip(t: msgspec.inspect.Type) -> msgspec.inspect.Type:
    return t.type if isinstance(t, msgspec.inspect.Metadata) else t


def _check_value(key: str, value: object, t: msgspec.inspect.Type) -> None:
    """Raise ConfigError unless ``value`` is of type ``t`` within its constraints (the message names ``key``)."""
    t = _strip(t)
    mi = msgspec.inspect
    if isinstance(t, mi.FloatType):
        lo = t.gt if t.gt is not None else t.ge
        hi = t.le if t.le is not None else t.lt
        if lo is not None and hi is not None:
            check_range(key, value, lo, hi, lo_open=t.gt is not None)  # type: ignore[arg-type]
        elif isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r}: expected a finite number")
    elif isinstance(t, mi.IntType):
        lo, hi = t.ge if t.ge is not None else t.gt, t.le if t.le is not None else t.lt
        if lo is None and hi is None:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{key} = {value!r}: expected an integer")
        else:
            check_int(key, value, -(2**63) if lo is None else int(lo), 2**63 if hi is None else int(hi))
    elif isinstance(t, mi.BoolType):
        if not isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: expected a bool (true or false)")
    elif isinstance(t, mi.StrType):
        if not isinstance(value, str):
            raise ConfigError(f"{key} = {value!r}: expected a string")
    elif isinstance(t, mi.LiteralType):
        if value not in t.values or isinstance(value, bool):
            raise ConfigError(f"{key} = {value!r}: allowed values are {_choices(t.values)}")
    elif isinstance(t, mi.VarTupleType | mi.TupleType):
        items = (
            (t.item_type,) * len(value)
            if isinstance(t, mi.VarTupleType) and isinstance(value, tuple)
            else (t.item_types if isinstance(t, mi.TupleType) else ())
        )
        if not isinstance(value, tuple) or len(items) != len(value):
            raise ConfigError(f"{key} = {value!r}: expected a list of {len(items) or 'any number of'} values")
        for i, (v, item) in enumerate(zip(value, items, strict=True)):
            _check_value(f"{key}[{i}]", v, item)
    elif isinstance(t, mi.UnionType):
        if value is None and any(isinstance(_strip(u), mi.NoneType) for u in t.types):
            return
        errors = []
        for u in t.types:
            if isinstance(_strip(u), mi.NoneType):
                continue
            try:
                _check_value(key, value, u)
                return  # one of the union's types fits
            except ConfigError as exc:
                errors.append(exc)
        if errors:
            raise errors[0]
    elif isinstance(t, mi.StructType) and not isinstance(value, t.cls):
        raise ConfigError(f"{key} = {value!r}: expected a [{key}] table")
    # Any, dict and other types: msgspec's decoder has checked them


_PATH = re.compile(r" - at `\$(?P<path>[^`]*)`$")
_STEP = re.compile(r"\.(?P<key>[^.\[]+)|\[(?P<index>\d+)\]")


def _explain(cls: type, data: object, message: str, where: str) -> str:
    """Turn a msgspec validation message into the project's: the dotted key, the value, what is allowed."""
    m = _PATH.search(message)
    path = m.group("path") if m else ""
    text = message[: m.start()] if m else message
    # Walk data and types along the path, so the message can say what the value is and what the key may hold.
    t: msgspec.inspect.Type = msgspec.inspect.type_info(cls)
    value: object = data
    root = where or getattr(cls, "SECTION", "")
    keys: list[str] = [root] if root else []
    for step in _STEP.finditer(path):
        key, index = step.group("key"), step.group("index")
        t = _resolve(t, value)
        if key is not None:
            keys.append(key)
            tags = _tags(t, key)
            value = value.get(key) if isinstance(value, Mapping) else None
            t = tags or next((f.type for f in _fields(t) if f.encode_name == key), msgspec.inspect.AnyType())
        else:
            keys[-1:] = [f"{keys[-1] if keys else ''}[{index}]"]
            value = value[int(index)] if isinstance(value, list | tuple) else None
            t = _strip(t)
            t = (
                t.item_type
                if isinstance(t, msgspec.inspect.VarTupleType)
                else (
                    t.item_types[int(index)] if isinstance(t, msgspec.inspect.TupleType) else msgspec.inspect.AnyType()
                )
            )
    dotted = ".".join(keys)
    section = dotted or "config"
    unknown = re.fullmatch(r"Object contains unknown field `(?P<key>.*)`", text)
    if unknown:
        return unknown_key(unknown.group("key"), [f.encode_name for f in _fields(_resolve(t, value))], dotted)
    if re.fullmatch(r"Expected `object`, got `\w+`", text):
        return f"{section}: expected a table, got {value!r}"
    missing = re.fullmatch(r"Object missing required field `(?P<key>.*)`", text)
    if missing:
        tags = _tags(t, missing.group("key"))
        allowed = f"; allowed values are {_choices(tags.values)}" if tags else ""
        return f"{_join(dotted, missing.group('key'))}: missing (a required key of [{section}]){allowed}"
    try:
        _check_value(section, value, t)
    except ConfigError as exc:
        return str(exc)
    return f"{section} = {value!r}: {text}"


def _choices(values: Iterable[object]) -> str:
    """ "a, b, c"; a pair of signed numbers "+1 and -1"."""
    values = list(values)
    if len(values) == 2 and all(isinstance(v, int) for v in values):
        return " and ".join(f"{v:+d}" for v in sorted(values, reverse=True))  # type: ignore[type-var]
    return ", ".join(map(str, values))


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _resolve(t: msgspec.inspect.Type, value: object) -> msgspec.inspect.Type:
    """The struct type a value at a union-typed place decodes to (a tagged union picks by its tag)."""
    t = _strip(t)
    if isinstance(t, msgspec.inspect.UnionType):
        structs = [u for u in map(_strip, t.types) if isinstance(u, msgspec.inspect.StructType)]
        if isinstance(value, Mapping):
            for u in structs:
                if u.tag_field is not None and value.get(u.tag_field) == u.tag:
                    return u
        if len(structs) == 1:
            return structs[0]
    return t


def _tags(t: msgspec.inspect.Type, key: str) -> msgspec.inspect.LiteralType | None:
    """The tags of a tagged union whose tag field is ``key``, as a literal type; None if ``t`` is no such union."""
    t = _strip(t)
    if not isinstance(t, msgspec.inspect.UnionType):
        return None
    tags = [u.tag for u in map(_strip, t.types) if isinstance(u, msgspec.inspect.StructType) and u.tag_field == key]
    return msgspec.inspect.LiteralType(values=tuple(tags)) if tags else None


def _fields(t: msgspec.inspect.Type) -> tuple[msgspec.inspect.Field, ...]:
    return t.fields if isinstance(t, msgspec.inspect.StructType) else ()


def unknown_key(key: str, known: Iterable[str], section: str = "") -> str:
    """The message for an unknown key: the dotted key, its section, the closest known key, all known keys."""
    names = sorted(known)
    close = (
        difflib.get_close_matches(key, names, n=1, cutoff=0.6)
        or [n for n in names if len(n) >= 3 and (key.startswith(n) or n.startswith(key))][:1]
    )
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    where = f" in [{section}]" if section else ""
    return f"unknown key '{_join(section, key)}'{where}{hint}; known keys: {', '.join(names)}"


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


class ModuleConfig(Section, frozen=True):
    """One soft module (limb): backbone and three PMAs (Sec. II, III-A)."""

    SECTION: ClassVar[str] = "module"

    length: Annotated[float, between(0.0, 2.0, "m", lo_open=True)] = 0.240
    """m. L, effective length of the module (Sec. II: 240 mm)."""
    radius: Annotated[float, between(0.0, 0.5, "m", lo_open=True)] = 0.0125
    """m. r, distance from the centre line to the PMA anchors (eq. 1); at most the diameter. Not printed in the
    paper; the module is 40 mm across and the PMAs sit in the cable carrier's grooves, about 12.5 mm out. Note what
    follows with the paper's map P = 80 l + 0.5 bar: a PMA that shortens by more than 0.5 / 80 m = 6.25 mm
    is clipped at 0 bar, which at this radius happens from phi = 0.5 rad (a gait radius of about 0.06 m),
    so the upper half of the stick range bends the limbs less than commanded (GaitOutput.saturated says
    so). The whole range fits only for r <= 5.63 mm; in the simulation that smaller radius crawls slower
    and tips more (docs/simulation.md), so the default stays the physical estimate."""
    diameter: Annotated[float, between(0.0, 0.5, "m", lo_open=True)] = 0.040
    """m. Outer diameter of the module (Sec. II: 40 mm)."""
    mass: Annotated[float, between(0.0, 10.0, "kg", lo_open=True)] = 0.15
    """kg. Mass of one module (Sec. II: 0.15 kg)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("module.radius", self.radius, 0.0, self.diameter, lo_open=True)


class PressureMapConfig(Section, frozen=True):
    """PMA length change to regulator pressure: P = gain * l + offset, limited to [p_min, p_max]."""

    SECTION: ClassVar[str] = "pressure"

    gain: Annotated[float, between(0.0, 1e4, "bar/m", lo_open=True)] = 80.0
    """bar/m. Sec. III-A: P = 80 l + 0.5 with l in metres."""
    offset: Annotated[float, between(0.0, 10.0, "bar")] = 0.5
    """bar. Pressure of a PMA at zero length change, i.e. of a straight limb (Sec. III-A); in [p_min, p_max]."""
    p_min: Annotated[float, between(0.0, 10.0, "bar")] = 0.0
    """bar. Lower end of the commanded range (Sec. III-A: 0-3 bar)."""
    p_max: Annotated[float, between(0.0, 10.0, "bar", lo_open=True)] = 3.0
    """bar. Upper end of the commanded range (Sec. III-A: 0-3 bar); above p_min."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("pressure.p_max", self.p_max, self.p_min, 10.0, lo_open=True)
        check_range("pressure.offset", self.offset, self.p_min, self.p_max)


class BodyConfig(Section, frozen=True):
    """The whole robot: four modules on a tetrahedral joint (Sec. II, III-B)."""

    SECTION: ClassVar[str] = "body"

    total_mass: Annotated[float, between(0.0, 100.0, "kg", lo_open=True)] = 0.65
    """kg. Whole robot without supply tubes (Sec. II). The hub carries total - 4 x module mass."""
    exact_tetrahedral_angle: bool = True
    """Use the exact angle between limb axes, arccos(-1/3) = 1.910633 rad, for pi/2 + delta in eq. (6).
    False uses the paper's rounded 1.91 rad (delta = 1.91 - pi/2); the limb axes then miss a regular
    tetrahedron by 0.6 mrad."""
    hub_radius: Annotated[float, between(0.0, 0.5, "m")] = 0.0
    """m. Distance from the robot centre to each limb's base along the limb axis. Eq. (6) puts every
    base at the centre (0); a physical hub (the 3D-printed tetrahedral joint) gives a few centimetres."""

    @property
    def limb_angle(self) -> float:
        """rad. pi/2 + delta of eq. (6): the angle between Limb1's axis and each ground limb's axis."""
        return math.acos(-1.0 / 3.0) if self.exact_tetrahedral_angle else 1.91


Sense = Literal[1, -1]
"""A rotation sense: +1 anti-clockwise, -1 clockwise."""

PHASE = between(-2 * math.pi, 2 * math.pi, "rad")


class GaitConfig(Section, frozen=True):
    """Crawling gaits (Sec. IV). See docs/paper-errata.md for the rotation senses."""

    SECTION: ClassVar[str] = "gait"

    period: Annotated[float, between(0.05, 60.0, "s")] = 2.0
    """s. tau, the period of one limb-tip circle. The paper prints tau = 100 with no unit (Sec. IV-A);
    read as 100 control steps of 20 ms it is 2 s, the period the simulation prototype crawled at. We
    keep seconds so that the gait does not change when the control rate does."""
    rho_max: Annotated[float, between(0.0, 0.5, "m", lo_open=True)] = 0.12
    """m. Largest limb-tip circle radius (Sec. IV-A: rho in [0, 0.12])."""
    limb3_sense: Sense = 1
    """+1 or -1. Forward-gait rotation sense of Limb3's tip about +Z of {O3}: +1 anti-clockwise, as
    Sec. IV-B says (the printed eq. 9 turns clockwise; erratum E2)."""
    limb4_sense: Sense = -1
    """+1 or -1. Forward-gait rotation sense of Limb4 about +Z of {O4}: -1 clockwise, the mirror image
    of Limb3 (Sec. IV-B; a phase shift alone cannot mirror, erratum E3)."""
    limb3_phase: Annotated[float, PHASE] = 0.0
    """rad. beta3 for the forward gait (Sec. IV-B: 0)."""
    limb4_phase: Annotated[float, PHASE] = math.pi
    """rad. beta4 for the forward gait (Sec. IV-B: pi): Limb3 and Limb4 touch down half a cycle apart."""
    turn_sense: Sense = -1
    """+1 or -1. Rotation sense of Limbs 2-4 about their +Z for the left in-place turn (Sec. IV-C:
    x = rho cos(wt), y = rho sin(wt + pi), i.e. clockwise); the right turn uses the opposite sense."""
    blend_time: Annotated[float, between(0.0, 10.0, "s")] = 0.5
    """s. Time over which a change of gait (mode) cross-fades the limb-tip targets."""
    rho_rate: Annotated[float, between(0.0, 100.0, "m/s", lo_open=True)] = 0.24
    """m/s. Largest rate of change of a gait radius, so a stick that jumps never makes pressures jump."""
    cog_shift_threshold: Annotated[float, between(0.0, 0.5, "m")] = 0.09
    """m. Gait radius above which the CoG shift of Sec. IV-D starts (the paper says rho > 0.12 while it
    also bounds rho to 0.12; we start below the bound so the shift is reachable); at most rho_max."""
    cog_shift_ramp: Annotated[float, between(0.0, 1.0, "m", lo_open=True)] = 0.02
    """m. Width of the radius band over which the CoG shift fades in (no pressure jump)."""
    cog_shift_reach: Annotated[float, between(0.0, 0.5, "m")] = 0.06
    """m. How far Limb1's tip is bent toward the direction of travel when the shift is fully on."""
    correction_rho: Annotated[float, between(0.0, 0.5, "m")] = 0.10
    """m. Tip-circle radius of the orientation-correction manoeuvre (Sec. V-F)."""

    def __post_init__(self) -> None:
        for key in ("limb3_sense", "limb4_sense", "turn_sense"):
            value = getattr(self, key)
            if value not in (1, -1) or isinstance(value, bool):
                raise ConfigError(f"gait.{key} = {value!r}: allowed values are +1 and -1")
        super().__post_init__()
        check_range("gait.cog_shift_threshold", self.cog_shift_threshold, 0.0, self.rho_max)


class JoystickConfig(Section, frozen=True):
    """The operator's stick and its map to gait radii (Sec. V-A, V-B, eq. 10)."""

    SECTION: ClassVar[str] = "joystick"

    volts_min: Annotated[float, between(-20.0, 20.0, "V")] = 1.0
    """V. Trimpot output at full deflection one way (Sec. V-A: 1-5 V)."""
    volts_max: Annotated[float, between(-20.0, 20.0, "V")] = 5.0
    """V. Trimpot output at full deflection the other way (Sec. V-A); above volts_min."""
    sigma_max: Annotated[float, between(0.0, 1.0, lo_open=True)] = 0.12
    """Stick value at full deflection; sigma_x, sigma_y in [-sigma_max, sigma_max] (Sec. V-B)."""
    dead_zone: Annotated[float, between(0.0, 1.0)] = 0.01
    """D_dz, dead zone about each axis (Sec. V-A: +-0.01); at most sigma_max."""
    step_sharpness: Annotated[float, between(1.0, 1e12)] = 1e6
    """Gain k of the smooth step f(a, b) = (tanh(k (a + b)) + 1) / 2 of eq. (10) (paper: 1e6)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("joystick.volts_max", self.volts_max, self.volts_min, 20.0, lo_open=True)
        check_range("joystick.dead_zone", self.dead_zone, 0.0, self.sigma_max)


class RobotConfig(Section, frozen=True):
    """Everything both sides need to know about the robot: the tables of :data:`ROBOT_TABLES`."""

    module: ModuleConfig = msgspec.field(default_factory=ModuleConfig)
    pressure: PressureMapConfig = msgspec.field(default_factory=PressureMapConfig)
    body: BodyConfig = msgspec.field(default_factory=BodyConfig)
    gait: GaitConfig = msgspec.field(default_factory=GaitConfig)
    joystick: JoystickConfig = msgspec.field(default_factory=JoystickConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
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
    def from_document(cls, data: Mapping[str, Any]) -> RobotConfig:
        """The robot part of a whole robot TOML document, read by the edge and the console alike: its
        ``[robot]`` table, or the tables of :data:`ROBOT_TABLES` at the top level (not both)."""
        top = {k: data[k] for k in ROBOT_TABLES if k in data}
        if "robot" in data and top:
            raise ConfigError(f"robot tables given twice: [robot] and top-level [{next(iter(top))}]; use one of them")
        return decode(cls, data["robot"], where="robot") if "robot" in data else decode(cls, top)


ROBOT_TABLES: tuple[str, ...] = tuple(f.name for f in _fields_of(RobotConfig))
"""The tables of :class:`RobotConfig`; a robot TOML has them in ``[robot]`` or at its top level."""


def section_fields(cls: type[Section]) -> tuple[str, ...]:
    """The keys of a section's table, in declaration order."""
    return tuple(f.name for f in _fields_of(cls))


def field_unit(cls: type[Section], name: str) -> str:
    """The unit declared on a field ("" if none)."""
    for f in _fields_of(cls):
        if f.name == name and isinstance(f.type, msgspec.inspect.Metadata) and f.type.extra:
            return str(f.type.extra.get("unit", ""))
    return ""


DEFAULT_CONFIG = RobotConfig()
"""The paper's robot."""
