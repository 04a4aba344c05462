"""The gait-joystick map: trimpot volts to stick values, stick values to a gait and its radii (Sec. V-A, V-B).

Stick values ``sigma_x`` (right +) and ``sigma_y`` (forward +) lie in ``[-sigma_max, sigma_max]``
(paper: +-0.12). The map of Fig. 5 has four regions, decided with the dead zone ``D_dz``:

- ``v = hypot(sigma_x, sigma_y) <= D_dz``: the stick is centred; the robot rests.
- ``|sigma_y| <= D_dz`` (and ``v > D_dz``): the stick lies along the X axis; in-place turning
  (Sec. IV-C) left for ``sigma_x < 0``, right for ``sigma_x > 0``, on Limbs 2-4 with radius ``v`` (eq. 10a).
- ``sigma_y > D_dz``: crawl forward; ``sigma_y < -D_dz``: crawl backward. The radii of Limb3 and Limb4
  come from eq. (10b, 10c); they are equal (straight crawl) while ``|sigma_x| <= D_dz`` and differ
  (turn while moving, Sec. IV-B) outside it. Backward uses the same radii, so the robot reverses like a
  car: the stick back-right drives it backward along a curve to its right.

Every radius is limited to ``[0, rho_max]``. Eq. (10b) is used with the sign of its last step corrected
(erratum E4 in docs/paper-errata.md); :func:`crawl_radii_as_printed` keeps the printed form for the test.

Everything here is plain ``math`` on floats: it runs on every control tick.
"""

from __future__ import annotations

import math
from enum import StrEnum
from typing import Final, NamedTuple

from common.config import JoystickConfig


class GaitMode(StrEnum):
    """What the gait core is doing. The string values are the wire and CSV names."""

    REST = "rest"
    """All limbs straight, every PMA at the rest pressure."""
    FORWARD = "forward"
    """Crawl towards +X of {O_R} (Sec. IV-B), turning while moving when rho3 != rho4."""
    BACKWARD = "backward"
    """Crawl towards -X of {O_R} (Sec. IV-B)."""
    TURN_LEFT = "turn_left"
    """In-place turn, anti-clockwise seen from above (Sec. IV-C)."""
    TURN_RIGHT = "turn_right"
    """In-place turn, clockwise seen from above (Sec. IV-C)."""
    CORRECT_LEFT = "correct_left"
    """Orientation correction (Sec. V-F) for a robot toppled onto its right side: Limb4 circles
    anti-clockwise about +Z of {O4}, the mirror image of ``correct_right``."""
    CORRECT_RIGHT = "correct_right"
    """Orientation correction (Sec. V-F, Fig. 8: toppled to the left, a right turn corrects it): Limb3
    circles counter-clockwise about -Z of {O3}, i.e. clockwise about +Z."""
    LIFT = "lift"
    """Orientation correction (Sec. V-F): Limb2 bends towards its stance point and pushes the body up."""


# ---------------------------------------------------------------------------------------------------
# trimpot volts -> stick values (Sec. V-A)

VOLTS_TOLERANCE: Final = 0.25
"""V. How far outside ``[volts_min, volts_max]`` a reading may lie and still count as the end stop
(trimpot tolerance, DAQ offset). Farther out it is a wiring fault: an open wiper or a broken supply
reads about 0 V, a short to the supply reads above the range."""


class AxisStatus(StrEnum):
    """How a trimpot reading was interpreted."""

    OK = "ok"
    """Inside ``[volts_min, volts_max]``."""
    CLAMPED = "clamped"
    """Within :data:`VOLTS_TOLERANCE` outside the range: clamped to the end stop."""
    FAULT = "fault"
    """Farther outside the range: a wiring fault. The axis reads as centred."""


class AxisReading(NamedTuple):
    """One trimpot axis: the stick value it gives and how the voltage was judged."""

    sigma: float
    """Stick value in ``[-sigma_max, sigma_max]``; 0 for a faulty axis."""
    volts: float
    """V. The raw reading."""
    status: AxisStatus


class StickReading(NamedTuple):
    """Both axes of the stick. If either axis is faulty both stick values are 0 (the robot rests):
    a stick with one dead axis would otherwise turn the robot in place or crawl it straight on its own."""

    sigma_x: float
    sigma_y: float
    x: AxisReading
    y: AxisReading

    @property
    def fault(self) -> bool:
        """True if either axis reads a wiring fault."""
        return AxisStatus.FAULT in (self.x.status, self.y.status)

    def describe_faults(self) -> list[str]:
        """Human-readable reasons for every axis that is not OK (empty when both are)."""
        return [
            f"{name} axis: {reading.volts:.3f} V is {reading.status.value}"
            for name, reading in (("x", self.x), ("y", self.y))
            if reading.status is not AxisStatus.OK
        ]


def sigma_from_volts(volts: float, config: JoystickConfig, *, tolerance: float = VOLTS_TOLERANCE) -> AxisReading:
    """Sec. V-A: a trimpot voltage (V) to a stick value, linear from ``volts_min -> -sigma_max`` to
    ``volts_max -> +sigma_max`` (paper: 1-5 V to -0.12..0.12; 3 V is the centre).

    Policy for readings outside the range: within ``tolerance`` volts of it the reading is clamped to
    the end stop (status CLAMPED); farther out it is a wiring fault (status FAULT) and the axis reads
    centred, never full deflection, so that a broken wire (0 V) does not drive the robot at full speed.
    Raises ``ValueError`` for a non-finite or non-numeric reading (a driver bug, not a wiring fault).
    """
    if isinstance(volts, bool) or not isinstance(volts, int | float) or not math.isfinite(volts):
        raise ValueError(f"trimpot reading {volts!r}: expected a finite voltage")
    if not (math.isfinite(tolerance) and tolerance >= 0.0):
        raise ValueError(f"tolerance = {tolerance!r} V: expected a finite value >= 0")
    lo, hi = config.volts_min, config.volts_max
    status = AxisStatus.OK
    if volts < lo or volts > hi:
        if volts < lo - tolerance or volts > hi + tolerance:
            return AxisReading(0.0, float(volts), AxisStatus.FAULT)
        status = AxisStatus.CLAMPED
    clamped = min(max(float(volts), lo), hi)
    sigma = config.sigma_max * (2.0 * (clamped - lo) / (hi - lo) - 1.0)
    return AxisReading(sigma, float(volts), status)


def stick_from_volts(
    volts_x: float, volts_y: float, config: JoystickConfig, *, tolerance: float = VOLTS_TOLERANCE
) -> StickReading:
    """Both trimpots (V) to a :class:`StickReading`; a fault on either axis centres the whole stick."""
    x = sigma_from_volts(volts_x, config, tolerance=tolerance)
    y = sigma_from_volts(volts_y, config, tolerance=tolerance)
    if AxisStatus.FAULT in (x.status, y.status):
        return StickReading(0.0, 0.0, x, y)
    return StickReading(x.sigma, y.sigma, x, y)


# ---------------------------------------------------------------------------------------------------
# stick values -> gait radii: eq. (10)


def smooth_step(a: float, b: float, sharpness: float) -> float:
    """Eq. (10)'s ``f(a, b) = (tanh(k (a + b)) + 1) / 2``: 0 for ``a + b < 0``, 1 for ``a + b > 0``, 1/2 at 0.

    ``math.tanh`` saturates to +-1 instead of overflowing (the exponential form ``1 / (1 + exp(-2x))``
    would overflow for ``k (a + b)`` below about -355), so any ``k`` is safe.
    """
    return 0.5 * (math.tanh(sharpness * (a + b)) + 1.0)


def crawl_radii(sigma_x: float, sigma_y: float, config: JoystickConfig) -> tuple[float, float]:
    """Eq. (10a-c), with eq. (10b) corrected (erratum E4): ``(rho3, rho4)`` in m, not yet limited.

    ``v = hypot(sigma_x, sigma_y)`` (10a);
    ``rho3 = f(sx, v) (sx + v) f(-sx, -D) + (v - D) f(sx, D)`` (10b, corrected: printed ``f(-sx, D)``);
    ``rho4 = f(-sx, v) (-sx + v) f(sx, -D) + (v - D) f(-sx, D)`` (10c, as printed).
    Away from the step edges this is ``rho3 = v + sx`` for ``sx < -D`` and ``v - D`` otherwise, and
    ``rho4 = v - sx`` for ``sx > D`` and ``v - D`` otherwise: continuous at ``sx = +-D``, equal in the
    dead zone, and ``rho3(sx) = rho4(-sx)`` (a left stick mirrors a right one).
    """
    return _crawl_radii(sigma_x, math.hypot(sigma_x, sigma_y), config.step_sharpness, config.dead_zone)


def _crawl_radii(sx: float, v: float, k: float, dz: float) -> tuple[float, float]:
    """:func:`crawl_radii` given ``v`` (eq. 10a), the step gain ``k`` and the dead zone ``dz``."""
    tanh = math.tanh
    # f(a, b) = (tanh(k (a + b)) + 1) / 2 inlined (this runs on every control tick)
    f_sx_v = 0.5 * (tanh(k * (sx + v)) + 1.0)  # f(sx, v)
    f_msx_v = 0.5 * (tanh(k * (v - sx)) + 1.0)  # f(-sx, v)
    f_msx_mdz = 0.5 * (tanh(k * (-sx - dz)) + 1.0)  # f(-sx, -D): corrected (E4)
    f_sx_mdz = 0.5 * (tanh(k * (sx - dz)) + 1.0)  # f(sx, -D)
    f_sx_dz = 0.5 * (tanh(k * (sx + dz)) + 1.0)  # f(sx, D)
    f_msx_dz = 0.5 * (tanh(k * (dz - sx)) + 1.0)  # f(-sx, D)
    rho3 = f_sx_v * (sx + v) * f_msx_mdz + (v - dz) * f_sx_dz
    rho4 = f_msx_v * (v - sx) * f_sx_mdz + (v - dz) * f_msx_dz
    return rho3, rho4


def crawl_radii_as_printed(sigma_x: float, sigma_y: float, config: JoystickConfig) -> tuple[float, float]:
    """Eq. (10b, 10c) exactly as printed, kept only so that erratum E4 can be demonstrated by a test.

    In the dead zone it gives ``rho3 = 2 v + sx - D`` but ``rho4 = v - D``: the robot would turn when the
    text says it goes straight.
    """
    k, dz = config.step_sharpness, config.dead_zone
    v = math.hypot(sigma_x, sigma_y)
    rho3 = smooth_step(sigma_x, v, k) * (sigma_x + v) * smooth_step(-sigma_x, dz, k) + (v - dz) * smooth_step(
        sigma_x, dz, k
    )
    rho4 = smooth_step(-sigma_x, v, k) * (-sigma_x + v) * smooth_step(sigma_x, -dz, k) + (v - dz) * smooth_step(
        -sigma_x, dz, k
    )
    return rho3, rho4


class StickDecision(NamedTuple):
    """What the stick asks for: a mode and the target tip-circle radius (m) of Limbs 2, 3 and 4."""

    mode: GaitMode
    rho2: float
    rho3: float
    rho4: float


def clamp_stick(value: float, config: JoystickConfig) -> float:
    """Limit a stick value to ``[-sigma_max, sigma_max]``; ``ValueError`` for NaN or infinity."""
    if not math.isfinite(value):
        raise ValueError(f"stick value {value!r}: expected a finite number")
    limit = config.sigma_max
    return -limit if value < -limit else (limit if value > limit else float(value))


def decide(sigma_x: float, sigma_y: float, config: JoystickConfig, rho_max: float) -> StickDecision:
    """The gait-joystick map of Fig. 5: stick values to a mode and radii limited to ``[0, rho_max]`` (m).

    Stick values outside ``[-sigma_max, sigma_max]`` are clamped; non-finite ones raise ``ValueError``.
    The regions (see the module docstring) are closed on the slower side: ``v = D`` rests, and
    ``|sigma_y| = D`` turns in place.
    """
    limit = config.sigma_max
    # in range (the common case) or else clamped; NaN fails both comparisons and clamp_stick raises
    sx = sigma_x if -limit <= sigma_x <= limit else clamp_stick(sigma_x, config)
    sy = sigma_y if -limit <= sigma_y <= limit else clamp_stick(sigma_y, config)
    dz = config.dead_zone
    v = math.hypot(sx, sy)
    if v <= dz:
        return _REST_DECISION
    if -dz <= sy <= dz:
        rho = v if v < rho_max else rho_max  # eq. (10a)
        return StickDecision(_TURN_LEFT if sx < 0.0 else _TURN_RIGHT, rho, rho, rho)
    rho3, rho4 = _crawl_radii(sx, v, config.step_sharpness, dz)
    rho3 = 0.0 if rho3 < 0.0 else (rho_max if rho3 > rho_max else rho3)
    rho4 = 0.0 if rho4 < 0.0 else (rho_max if rho4 > rho_max else rho4)
    return StickDecision(_FORWARD if sy > 0.0 else _BACKWARD, 0.0, rho3, rho4)


# Enum members as module constants: ``GaitMode.FORWARD`` is a class-attribute lookup through the enum
# machinery (~0.2-0.4 us each in CPython 3.11), too slow for every control tick.
_FORWARD: Final = GaitMode.FORWARD
_BACKWARD: Final = GaitMode.BACKWARD
_TURN_LEFT: Final = GaitMode.TURN_LEFT
_TURN_RIGHT: Final = GaitMode.TURN_RIGHT
_REST_DECISION: Final = StickDecision(GaitMode.REST, 0.0, 0.0, 0.0)
