"""The gait core: stick and manoeuvre commands to the 12 PMA pressures (paper Sec. IV, V-B, V-E, V-F).

Pure: ``GaitCore.step(state, command, dt) -> (state, output)`` reads no clock and does no I/O; the
caller passes the elapsed time. The same state, command and dt always give the same output.

Pipeline of one tick
--------------------
1. Phase: ``phase += dt / period`` (mod 1), always running, so a gait never restarts from a jump.
2. Decision: the gait-joystick map (:func:`common.joystick.decide`) or an operator manoeuvre gives the
   active :class:`GaitMode` and target radii for role Limbs 2, 3, 4.
3. Smoothing, so that no command makes a pressure jump:
   - every radius slews towards its target at ``gait.rho_rate`` (m/s);
   - every mode has a weight; the active mode's weight rises at ``1 / gait.blend_time`` per second and
     the others shrink in proportion, so the limb-tip targets cross-fade between gaits (even when the
     mode changes again mid-fade);
   - the CoG shift of Limb1 (Sec. IV-D) slews at ``1 / gait.blend_time`` per second.
4. Tip targets per role limb, eq. (9) in the form used here (see below), blended by the mode weights.
5. Remapping (Sec. V-E): role k is played by physical limb ``roles[k]``; its target angle becomes
   ``theta - twist[k]`` (:mod:`common.remap`). A change of orientation first brings the gait to rest
   (all limbs straight, where every role assignment gives the same pressures), then switches.
6. Eq. (5): ``theta = atan2(y, x)``, ``phi = g^-1(r / L)`` (:func:`phi_of_ratio`, a fixed-cost Hermite
   table, memoised per limb while its radius does not change); eq. (1): PMA length changes; pressure
   map ``P = gain l + offset`` clipped to ``[p_min, p_max]``, with every clipped PMA reported.

The limb-tip circle (eq. 9)
---------------------------
In each ground limb's base frame of eq. (6) +X points mostly down (world z of X_j is -0.943 for the robot
as built), so the tip is lowest (the stance) at ``theta = 0``. We write the circle as

    theta_j(t) = s_j 2 pi t / tau + b_j,    x_j = rho_j cos(theta_j),    y_j = rho_j sin(theta_j)

with the rotation sense ``s_j = +1`` anti-clockwise about +Z of {O_j}. The printed eq. (9),
``x = -rho cos(2 pi t / tau + beta)``, ``y = rho sin(...)``, is ``theta = pi - 2 pi t / tau - beta``:
clockwise for every limb, which contradicts Sec. IV-B (erratum E2), and a phase shift cannot turn Limb4
into Limb3's mirror image (erratum E3). The senses and phases live in :class:`common.config.GaitConfig`;
the defaults give the motion the text describes:

=============  ======================================  ==========================================
mode           limbs                                   theta (role frame)
=============  ======================================  ==========================================
forward        Limb3, Limb4 (rho3, rho4)               s3 w t + b3,  s4 w t + b4  (s3=+1, s4=-1)
backward       Limb3, Limb4                            -s3 w t + b3, -s4 w t + b4
turn_left      Limb2, Limb3, Limb4 (rho = v)           turn_sense w t  (Sec. IV-C: clockwise)
turn_right     Limb2, Limb3, Limb4                     -turn_sense w t
correct_right  Limb3 (gait.correction_rho)             -w t  (Sec. V-F: counter-clockwise about -Z)
correct_left   Limb4 (gait.correction_rho)             +w t  (the mirror image on Limb4)
lift           Limb2 (gait.correction_rho)             0     (bent towards its stance point, held)
rest           none                                    limbs straight
=============  ======================================  ==========================================

Limb1 (the body limb) carries the CoG shift: its tip moves towards the direction of travel (+X for
forward, -X for backward, in {O_R}) by ``cog_shift * gait.cog_shift_reach``.

Everything on the control path is plain ``math`` on floats: for 4 limbs NumPy's per-call overhead costs
more than the arithmetic (bench/bench_gait_tick.py measures the tick).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal, NamedTuple, get_args

import numpy as np

from common.config import RobotConfig
from common.joystick import GaitMode, StickDecision, decide
from common.kinematics.module import G_MAX, g_inverse, g_inverse_scalar, g_prime
from common.remap import ORIENTATIONS

__all__ = [
    "MODES",
    "CogShift",
    "GaitCommand",
    "GaitCore",
    "GaitMode",
    "GaitOutput",
    "GaitState",
    "Manoeuvre",
    "bound_ratio",
    "rest_pressures",
    "tip_circle",
    "tip_circle_as_printed",
]

CogShift = Literal["auto", "on", "off"]
"""Sec. IV-D: ``auto`` shifts the CoG when the crawl is fast, ``on`` whenever crawling, ``off`` never."""
Manoeuvre = Literal["correct_left", "correct_right", "lift"]
"""Sec. V-F orientation-correction manoeuvres (see :class:`GaitMode`)."""

_COG_CHOICES: Final = get_args(CogShift)
_ORIENTATION_COUNT: Final = len(ORIENTATIONS)
_MANOEUVRE_CHOICES: Final = get_args(Manoeuvre)

MODES: Final = tuple(GaitMode)
"""Every mode, in the order of ``GaitState.weights``."""
_MODE_INDEX: Final = {mode: i for i, mode in enumerate(MODES)}
_REST: Final = _MODE_INDEX[GaitMode.REST]
# Enum members as module constants: ``GaitMode.FORWARD`` is a class-attribute lookup through the enum
# machinery (~0.2-0.4 us each in CPython 3.11), a cost the control tick pays several times otherwise.
_FORWARD: Final = GaitMode.FORWARD
_BACKWARD: Final = GaitMode.BACKWARD

RADIUS_RATIO_MIN: Final = 0.5
"""Beyond the paper (issue 14, docs/simulation.md "Steering"): while crawling, the weaker rear limb's radius is at
least this fraction of the stronger one's. Eq. (10) gives ``rho_weak / rho_strong = (v - |sigma_x|) / (v - D)``,
below 1/2 when the stick points more than about 60 degrees off the y axis; there a strong limb with a nearly idle
partner turns the robot towards its own side in the simulation. The bound keeps the pair's mean radius (so the
crawl's speed still follows the stick) and moves the two radii together: unchanged wherever eq. (10) already keeps
the ratio. 0 would be the paper's map."""

TRIM_LIMIT: Final = 0.5
"""m. Largest |GaitCommand.turn_trim| and |GaitCommand.roll_bend| accepted (the core then limits the radii)."""

_TWO_PI: Final = 2.0 * math.pi
_HALF_SQRT3: Final = 0.5 * math.sqrt(3.0)
_ROLE_LIMBS: Final = 4


def tip_circle(rho: float, phase: float, sense: int, offset: float) -> tuple[float, float]:
    """Eq. (9) in this project's form: the tip target ``(x, y)`` (m) in a limb's base frame.

    ``theta = sense * 2 pi phase + offset``; ``phase`` is ``t / tau`` (cycles), ``sense`` +1 turns
    anti-clockwise about the limb's +Z, ``offset`` is the phase shift beta (rad). Stance at theta = 0.
    """
    theta = sense * _TWO_PI * phase + offset
    return rho * math.cos(theta), rho * math.sin(theta)


def tip_circle_as_printed(rho: float, phase: float, beta: float) -> tuple[float, float]:
    """Eq. (9a, 9b) exactly as printed: ``(-rho cos(2 pi t/tau + beta), rho sin(2 pi t/tau + beta))`` (m).

    Kept only so that errata E2 and E3 can be demonstrated by tests. It equals
    ``tip_circle(rho, phase, -1, pi - beta)``: clockwise for every limb and every beta.
    """
    angle = _TWO_PI * phase + beta
    return -rho * math.cos(angle), rho * math.sin(angle)


def rest_pressures(config: RobotConfig) -> tuple[float, ...]:
    """The 12 pressures (bar) of the robot at rest: every limb straight, every PMA at ``pressure.offset``."""
    return (config.pressure.offset,) * (3 * _ROLE_LIMBS)


@dataclass(frozen=True, slots=True)
class GaitCommand:
    """What the operator asks of the gait core on this tick. Validated on construction.

    Stick values outside ``[-joystick.sigma_max, joystick.sigma_max]`` are accepted here and clamped by
    the core (the limit is configuration); non-finite ones, unknown choices and orientation indices
    outside 0..11 raise ``ValueError``.
    """

    sigma_x: float = 0.0
    """Stick X (right +), nominally in [-0.12, 0.12] (Sec. V-B)."""
    sigma_y: float = 0.0
    """Stick Y (forward +), nominally in [-0.12, 0.12] (Sec. V-B)."""
    cog_shift: CogShift = "auto"
    """Sec. IV-D CoG shift policy."""
    manoeuvre: Manoeuvre | None = None
    """Sec. V-F manoeuvre; when set it replaces the stick's gait."""
    orientation: int = 0
    """Index into :data:`common.remap.ORIENTATIONS`: which physical limb plays which role (Sec. V-E)."""
    turn_trim: float = 0.0
    """m. Beyond the paper: the edge's yaw-rate controller (robot_edge.steering) adds this to role Limb3's crawl
    radius and takes it from Limb4's (after eq. 10; both kept in [0, rho_max]); + turns a forward crawl clockwise.
    Used only while crawling; at most TRIM_LIMIT in size."""
    roll_bend: float = 0.0
    """m. Beyond the paper: the edge's roll stabiliser bends Limb1's tip this far towards +Y of the role frame (the
    robot's left), on top of the CoG shift's bend along X; kept within rho_max. Ignored at rest and in manoeuvres."""
    in_phase: float = 0.0
    """Beyond the paper: the edge's roll stabiliser moves role Limb4's crawl phase this fraction of the way from
    ``limb4_phase`` onto ``limb3_phase``, in [0, 1]. At 1 the rear limbs are each other's mirror image at every
    instant (they touch down together): the body pitches instead of rolling (docs/simulation.md "Closed loop").
    Slewed over half a gait period; used only while crawling."""

    def __post_init__(self) -> None:
        # Built for every intent on the robot side: the common case (two floats, defaults) is checked
        # first with cheap exact-type tests; anything else takes the full checks below.
        sx, sy = self.sigma_x, self.sigma_y
        if not (type(sx) is float and type(sy) is float and math.isfinite(sx) and math.isfinite(sy)):
            for name, value in (("sigma_x", sx), ("sigma_y", sy)):
                if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                    raise ValueError(f"GaitCommand.{name} = {value!r}: expected a finite number")
        trim, bend = self.turn_trim, self.roll_bend
        if trim != 0.0 or bend != 0.0:
            for name, value in (("turn_trim", trim), ("roll_bend", bend)):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, int | float)
                    or not math.isfinite(value)
                    or abs(value) > TRIM_LIMIT
                ):
                    raise ValueError(
                        f"GaitCommand.{name} = {value!r} m: expected a finite number within +-{TRIM_LIMIT} m"
                    )
        p = self.in_phase
        if p != 0.0 and (isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0):
            raise ValueError(f"GaitCommand.in_phase = {p!r}: expected a number in [0, 1]")
        if self.cog_shift not in _COG_CHOICES:
            raise ValueError(f"GaitCommand.cog_shift = {self.cog_shift!r}: allowed values are {_COG_CHOICES}")
        if self.manoeuvre is not None and self.manoeuvre not in _MANOEUVRE_CHOICES:
            raise ValueError(
                f"GaitCommand.manoeuvre = {self.manoeuvre!r}: allowed values are None and {_MANOEUVRE_CHOICES}"
            )
        o = self.orientation
        if type(o) is not int or not 0 <= o < _ORIENTATION_COUNT:
            raise ValueError(f"GaitCommand.orientation = {o!r}: expected an integer 0..{_ORIENTATION_COUNT - 1}")


class GaitState(NamedTuple):
    """Everything the core carries from one tick to the next (immutable)."""

    phase: float
    """Gait phase t / tau in [0, 1)."""
    mode: GaitMode
    """The mode decided on the last tick."""
    weights: tuple[float, ...]
    """Blend weight of every mode, in the order of :data:`MODES`; they sum to 1."""
    radii: tuple[float, float, float]
    """m. Slewed tip-circle radii of role Limbs 2, 3, 4."""
    cog: float
    """Signed CoG shift in [-1, 1]: +1 is Limb1 fully bent towards +X of the role frame."""
    orientation: int
    """The orientation (index into ORIENTATIONS) the pressures are mapped with."""
    trim: float = 0.0
    """m. Slewed turn trim (GaitCommand.turn_trim) applied to the crawl radii of role Limbs 3 and 4."""
    roll: float = 0.0
    """m. Slewed sideways bend of Limb1 (GaitCommand.roll_bend)."""
    in_phase: float = 0.0
    """Slewed GaitCommand.in_phase."""


class GaitOutput(NamedTuple):
    """What one tick of the core commands and what it decided."""

    pressures: tuple[float, ...]
    """bar. 12 pressures, physical-limb order [L1P1, L1P2, L1P3, L2P1, ..., L4P3], within [p_min, p_max]."""
    saturated: tuple[bool, ...]
    """Per pressure, in the same order: True where ``gain l + offset`` fell outside [p_min, p_max] and
    was clipped (the limb then bends less than the gait asked for)."""
    mode: GaitMode
    """The active mode."""
    rho3: float
    """m. Current (slewed) tip-circle radius of role Limb3."""
    rho4: float
    """m. Current (slewed) tip-circle radius of role Limb4."""
    phase: float
    """Gait phase t / tau in [0, 1)."""
    cog_shift: float
    """How far the CoG shift is faded in, 0..1."""
    roles: tuple[int, int, int, int]
    """Physical limb (1..4) playing roles 1..4 (as applied on this tick)."""
    theta: tuple[float, ...]
    """rad. Eq. (5a) orientation angle of each physical limb, in [-pi, pi] (0 for a straight limb)."""
    phi: tuple[float, ...]
    """rad. Eq. (5b) bending angle of each physical limb."""
    blend: float
    """Weight of the active mode, 0..1 (1 once a mode change has finished fading in)."""

    @property
    def any_saturated(self) -> bool:
        """True if any pressure was clipped to the regulator range."""
        return any(self.saturated)

    @property
    def at_rest(self) -> bool:
        """True when the core is in rest mode with every limb straight: every PMA at the rest pressure.

        (rho3 = rho4 = 0 alone does not say it: Limb2's turning radius or Limb1's CoG shift may still be
        fading out.)
        """
        return self.mode is GaitMode.REST and not any(self.phi)


# A mode's path for one role limb: (sense, offset) with theta = sense * 2 pi phase + offset, or None
# when the mode leaves that limb straight.
_Path = tuple[float, float] | None


class GaitCore:
    """The gait generator of Sec. IV for one robot configuration. See the module docstring.

    ``phi_solver`` replaces the eq. (5b) solver ``s -> phi`` (``s = r / L``); the benchmark passes an
    optimiser-based one for its baseline. With a custom solver the per-limb cache is off, so the
    solver runs on every limb of every tick.
    """

    def __init__(self, config: RobotConfig, *, phi_solver: Callable[[float], float] | None = None) -> None:
        self.config = config
        gait = config.gait
        self._inv_period = 1.0 / gait.period
        self._rho_rate = gait.rho_rate
        self._rho_max = gait.rho_max
        self._blend_rate = math.inf if gait.blend_time == 0.0 else 1.0 / gait.blend_time
        self._inv_length = 1.0 / config.module.length
        self._radius = config.module.radius
        self._gain = config.pressure.gain
        self._offset = config.pressure.offset
        self._p_min = config.pressure.p_min
        self._p_max = config.pressure.p_max
        self._cog_threshold = gait.cog_shift_threshold
        self._cog_ramp = gait.cog_shift_ramp
        self._cog_reach = gait.cog_shift_reach
        # The manoeuvres use the same radius bound as the gaits (rho_max is checked against the reach).
        self._correction_rho = min(gait.correction_rho, gait.rho_max)
        if phi_solver is None:
            self._phi_solver: Callable[[float], float] = phi_of_ratio
            self._use_cache = True
        else:
            self._phi_solver = phi_solver
            self._use_cache = False
        # Per physical limb: the last (s, phi) solved, an exact-equality memo of a pure function. Each
        # entry is replaced as one tuple, so a core shared between threads never pairs an s with
        # another s's phi.
        self._phi_cache: list[tuple[float, float]] = [(-1.0, 0.0)] * _ROLE_LIMBS

        s3, s4, ts = float(gait.limb3_sense), float(gait.limb4_sense), float(gait.turn_sense)
        b3, b4 = gait.limb3_phase, gait.limb4_phase
        paths: dict[GaitMode, tuple[_Path, _Path, _Path]] = {
            GaitMode.REST: (None, None, None),
            GaitMode.FORWARD: (None, (s3, b3), (s4, b4)),
            GaitMode.BACKWARD: (None, (-s3, b3), (-s4, b4)),
            GaitMode.TURN_LEFT: ((ts, 0.0), (ts, 0.0), (ts, 0.0)),
            GaitMode.TURN_RIGHT: ((-ts, 0.0), (-ts, 0.0), (-ts, 0.0)),
            # Sec. V-F: "Limb3 rotates in a counterclockwise direction (about -Z)", i.e. clockwise about +Z.
            GaitMode.CORRECT_RIGHT: (None, (-1.0, 0.0), None),
            GaitMode.CORRECT_LEFT: (None, None, (1.0, 0.0)),
            GaitMode.LIFT: ((0.0, 0.0), None, None),
        }
        self._paths: tuple[tuple[_Path, _Path, _Path], ...] = tuple(paths[mode] for mode in MODES)
        c = self._correction_rho
        self._manoeuvre_targets: dict[str, StickDecision] = {
            "correct_right": StickDecision(GaitMode.CORRECT_RIGHT, 0.0, c, 0.0),
            "correct_left": StickDecision(GaitMode.CORRECT_LEFT, 0.0, 0.0, c),
            "lift": StickDecision(GaitMode.LIFT, c, 0.0, 0.0),
        }
        self._rest_decision = StickDecision(GaitMode.REST, 0.0, 0.0, 0.0)
        # modes in which the roll stabiliser may bend Limb1 (the gaits, not rest or the manoeuvres)
        self._roll_modes = frozenset((GaitMode.FORWARD, GaitMode.BACKWARD, GaitMode.TURN_LEFT, GaitMode.TURN_RIGHT))
        self._crawl_indices = frozenset(MODES.index(m) for m in (GaitMode.FORWARD, GaitMode.BACKWARD))
        self._in_phase_shift = gait.limb3_phase - gait.limb4_phase
        """rad. What GaitState.in_phase = 1 adds to role Limb4's crawl phase."""
        # Per orientation: physical limb index (0..3) of every role, and cos/sin of every role's twist.
        self._orientations: tuple[tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...]
        self._orientations = tuple(
            (
                tuple(limb - 1 for limb in o.roles),
                tuple(o.twists),
                tuple(math.cos(t) for t in o.twists),
                tuple(math.sin(t) for t in o.twists),
            )
            for o in ORIENTATIONS
        )
        self._roles = tuple(o.roles for o in ORIENTATIONS)
        # Per orientation and mode, the limbs that mode bends: (role - 2, physical limb index, sense,
        # offset - twist), so that outside a cross-fade a tick touches only the limbs that move.
        self._plans: tuple[tuple[tuple[tuple[int, int, float, float], ...], ...], ...] = tuple(
            tuple(
                tuple(
                    (k, limbs[k + 1], path[0], path[1] - twists[k + 1])
                    for k, path in enumerate(mode_paths)
                    if path is not None
                )
                for mode_paths in self._paths
            )
            for limbs, twists, _, _ in self._orientations
        )
        self._rest = rest_pressures(config)
        self._one_hot = tuple(tuple(1.0 if i == m else 0.0 for i in range(len(MODES))) for m in range(len(MODES)))
        # One-entry memo of the joystick map (the stick changes at the intent rate, not every tick), held
        # as one tuple for the same reason as the phi memo.
        self._last_decision: tuple[float, float, StickDecision] = (math.nan, math.nan, self._rest_decision)

    # -----------------------------------------------------------------------------------------------

    def initial_state(self, orientation: int = 0, phase: float = 0.0) -> GaitState:
        """The robot at rest, at ``phase`` (cycles, [0, 1)), mapped with ``orientation``."""
        if not 0 <= orientation < len(ORIENTATIONS):
            raise ValueError(f"orientation = {orientation!r}: expected 0..{len(ORIENTATIONS) - 1}")
        if not (math.isfinite(phase) and 0.0 <= phase < 1.0):
            raise ValueError(f"phase = {phase!r}: expected a value in [0, 1)")
        return GaitState(phase, GaitMode.REST, self._one_hot[_REST], (0.0, 0.0, 0.0), 0.0, orientation)

    def step(self, state: GaitState, command: GaitCommand, dt: float) -> tuple[GaitState, GaitOutput]:
        """Advance the gait by ``dt`` seconds under ``command``; return the new state and the output.

        Raises ``ValueError`` for a negative or non-finite ``dt`` or a stick value that is not finite.
        """
        if not (dt >= 0.0 and dt < math.inf):
            raise ValueError(f"dt = {dt!r} s: expected a finite value >= 0")
        phase = (state.phase + dt * self._inv_period) % 1.0
        if phase >= 1.0:  # (x % 1.0) rounds to 1.0 for tiny negative x
            phase = 0.0

        # 2. decision
        orientation = state.orientation
        switching = command.orientation != orientation
        if switching:
            decision = self._rest_decision
        elif command.manoeuvre is not None:
            decision = self._manoeuvre_targets[command.manoeuvre]
        else:
            sx, sy = command.sigma_x, command.sigma_y
            last = self._last_decision
            if sx == last[0] and sy == last[1]:
                decision = last[2]
            else:
                decision = decide(sx, sy, self.config.joystick, self._rho_max)
                if decision.mode is _FORWARD or decision.mode is _BACKWARD:
                    rho3, rho4 = bound_ratio(decision.rho3, decision.rho4)
                    decision = StickDecision(decision.mode, decision.rho2, rho3, rho4)
                self._last_decision = (sx, sy, decision)
        mode = decision.mode

        # 3. radii slew at rho_rate
        max_step = self._rho_rate * dt
        r2, r3, r4 = state.radii
        if r2 != decision.rho2:
            r2 = _slew(r2, decision.rho2, max_step)
        if r3 != decision.rho3:
            r3 = _slew(r3, decision.rho3, max_step)
        if r4 != decision.rho4:
            r4 = _slew(r4, decision.rho4, max_step)

        # 3. mode weights: the active one rises, the others shrink in proportion
        active = _MODE_INDEX[mode]
        weights = state.weights
        w_old = weights[active]
        if w_old < 1.0:
            w_new = min(1.0, w_old + dt * self._blend_rate) if dt > 0.0 else w_old
            if w_new >= 1.0:
                weights = self._one_hot[active]
            else:
                scale = (1.0 - w_new) / (1.0 - w_old)
                scaled = [w * scale for w in weights]
                scaled[active] = w_new
                weights = tuple(scaled)

        # 3. CoG shift (Sec. IV-D), signed towards the direction of travel
        if mode is _FORWARD or mode is _BACKWARD:
            if command.cog_shift == "auto":
                level = (max(r3, r4) - self._cog_threshold) / self._cog_ramp
                level = 0.0 if level < 0.0 else (1.0 if level > 1.0 else level)
            else:
                level = 1.0 if command.cog_shift == "on" else 0.0
            cog_target = level if mode is _FORWARD else -level
        else:
            cog_target = 0.0
        cog = state.cog
        if cog != cog_target:
            cog = _slew(cog, cog_target, dt * self._blend_rate if dt > 0.0 else 0.0)

        # 3. the closed-loop trims (robot_edge.steering), slewed like the radii
        trim, roll = state.trim, state.roll
        crawling = mode is _FORWARD or mode is _BACKWARD
        trim_target = command.turn_trim if crawling and not switching else 0.0
        roll_target = command.roll_bend if mode in self._roll_modes and not switching else 0.0
        if roll_target > self._rho_max or roll_target < -self._rho_max:
            roll_target = math.copysign(self._rho_max, roll_target)
        if trim != trim_target:
            trim = _slew(trim, trim_target, max_step)
        if roll != roll_target:
            roll = _slew(roll, roll_target, max_step)
        in_phase = state.in_phase
        in_phase_target = command.in_phase if crawling and not switching else 0.0
        if in_phase != in_phase_target:  # over half a period: a brief asymmetry, never a jump of Limb4's tip
            in_phase = _slew(in_phase, in_phase_target, 2.0 * dt * self._inv_period)

        # 5. an orientation change takes effect once the robot is at rest (all limbs straight)
        if (
            switching
            and weights[_REST] == 1.0
            and r2 == 0.0
            and r3 == 0.0
            and r4 == 0.0
            and cog == 0.0
            and trim == 0.0
            and roll == 0.0
        ):
            orientation = command.orientation

        new_state = GaitState(phase, mode, weights, (r2, r3, r4), cog, orientation, trim, roll, in_phase)
        return new_state, self._output(new_state)

    # -----------------------------------------------------------------------------------------------

    def _output(self, state: GaitState) -> GaitOutput:
        """Steps 4-6 of the tick: tip targets, remapping, eqs. (5) and (1), the pressure map."""
        orientation = state.orientation
        limbs, twists, twist_cos, twist_sin = self._orientations[orientation]
        angle = _TWO_PI * state.phase
        weights = state.weights
        radii = state.radii
        trim = state.trim
        if trim != 0.0:  # the yaw-rate controller's trim: Limb3 + trim, Limb4 - trim, each in [0, rho_max]
            r_max = self._rho_max
            r3, r4 = radii[1] + trim, radii[2] - trim
            r3 = 0.0 if r3 < 0.0 else (r_max if r3 > r_max else r3)
            r4 = 0.0 if r4 < 0.0 else (r_max if r4 > r_max else r4)
            radii = (radii[0], r3, r4)
        active = _MODE_INDEX[state.mode]
        # Bent limbs as (physical limb, tip radius r, cos theta, sin theta, theta), theta physical (eq. 5a).
        bent: list[tuple[int, float, float, float, float]] = []
        cog = state.cog
        roll = state.roll
        if roll != 0.0:  # 4. Limb1: the CoG shift along X of the role frame and the roll stabiliser's bend along Y
            x1 = cog * self._cog_reach
            r1 = math.hypot(x1, roll)
            theta = math.atan2(roll, x1) - twists[0]
            bent.append((limbs[0], r1, math.cos(theta), math.sin(theta), theta))
        elif cog != 0.0:  # 4. Limb1's CoG shift: towards +X (theta 0) or -X (theta pi) of the role frame
            theta = (0.0 if cog > 0.0 else math.pi) - twists[0]
            bent.append((limbs[0], abs(cog) * self._cog_reach, math.cos(theta), math.sin(theta), theta))
        shift4 = state.in_phase * self._in_phase_shift  # role Limb4's phase towards Limb3's, crawling only
        if weights[active] == 1.0:
            # 4.-5. outside a cross-fade: one path per limb, theta = sense w t + offset - twist
            if shift4 != 0.0 and (state.mode is _FORWARD or state.mode is _BACKWARD):
                plan = [
                    (k, j, sense, offset + shift4 if k == 2 else offset)
                    for k, j, sense, offset in self._plans[orientation][active]
                ]
            else:
                plan = self._plans[orientation][active]  # type: ignore[assignment]
            for k, j, sense, offset in plan:
                rho = radii[k]
                if rho > 0.0:
                    theta = sense * angle + offset
                    bent.append((j, rho, math.cos(theta), math.sin(theta), theta))
        else:
            # 4. within a cross-fade: blend the modes' Cartesian targets, 5. rotate by -twist
            contributing = [
                (w, self._paths[m], shift4 if m in self._crawl_indices else 0.0)
                for m, w in enumerate(weights)
                if w > 0.0
            ]
            for k in range(3):
                rho = radii[k]
                if rho <= 0.0:
                    continue
                x = y = 0.0
                for w, mode_paths, shift in contributing:
                    path = mode_paths[k]
                    if path is not None:  # a mode that holds this limb straight adds 0
                        t = path[0] * angle + path[1] + (shift if k == 2 else 0.0)
                        x += w * rho * math.cos(t)
                        y += w * rho * math.sin(t)
                c_tw, s_tw = twist_cos[k + 1], twist_sin[k + 1]
                xp = c_tw * x + s_tw * y
                yp = c_tw * y - s_tw * x
                r = math.hypot(xp, yp)
                if r > 0.0:
                    bent.append((limbs[k + 1], r, xp / r, yp / r, math.atan2(yp, xp)))

        radius, gain, offset_p = self._radius, self._gain, self._offset
        p_min, p_max = self._p_min, self._p_max
        pressures = list(self._rest)
        saturated = [False] * 12
        thetas = [0.0] * 4
        phis = [0.0] * 4
        inv_length, solver, cache = self._inv_length, self._phi_solver, self._phi_cache if self._use_cache else None
        for j, r, cos_t, sin_t, theta in bent:
            # 6. eq. (5b), memoised per limb: in a steady gait the radius does not change between ticks
            s = r * inv_length
            if cache is None:
                phi = solver(s)
            else:
                memo = cache[j]
                if memo[0] == s:
                    phi = memo[1]
                else:
                    phi = solver(s)
                    cache[j] = (s, phi)
            thetas[j] = math.remainder(theta, _TWO_PI)
            phis[j] = phi
            # eq. (1): l_i = -r phi cos(2 pi (i-1)/3 - theta), expanded in cos(theta), sin(theta);
            # l1 = -(l2 + l3) keeps the backbone constraint to one rounding
            amplitude = -radius * phi
            l2 = amplitude * (-0.5 * cos_t + _HALF_SQRT3 * sin_t)
            l3 = amplitude * (-0.5 * cos_t - _HALF_SQRT3 * sin_t)
            base = 3 * j
            p1 = gain * -(l2 + l3) + offset_p
            p2 = gain * l2 + offset_p
            p3 = gain * l3 + offset_p
            # Sec. III-A: limited to the regulator range; every clipped PMA is reported
            if p1 < p_min or p1 > p_max:
                p1 = p_min if p1 < p_min else p_max
                saturated[base] = True
            if p2 < p_min or p2 > p_max:
                p2 = p_min if p2 < p_min else p_max
                saturated[base + 1] = True
            if p3 < p_min or p3 > p_max:
                p3 = p_min if p3 < p_min else p_max
                saturated[base + 2] = True
            pressures[base] = p1
            pressures[base + 1] = p2
            pressures[base + 2] = p3
        return GaitOutput(
            tuple(pressures),
            tuple(saturated),
            state.mode,
            radii[1],
            radii[2],
            state.phase,
            abs(cog),
            self._roles[orientation],
            tuple(thetas),
            tuple(phis),
            weights[active],
        )


def bound_ratio(rho3: float, rho4: float, ratio: float = RADIUS_RATIO_MIN) -> tuple[float, float]:
    """The crawl radii (m) with ``min / max >= ratio``, keeping their mean (see :data:`RADIUS_RATIO_MIN`).

    ``s, w`` the stronger and weaker: if ``w < ratio s`` they become ``s' = (s + w) / (1 + ratio)``, ``w' = ratio s'``
    (continuous where the bound starts to act, and ``s' <= s``, so nothing exceeds what eq. (10) asked for).
    """
    strong, weak = (rho3, rho4) if rho3 >= rho4 else (rho4, rho3)
    if weak >= ratio * strong:
        return rho3, rho4
    strong_new = (strong + weak) / (1.0 + ratio)
    weak_new = ratio * strong_new
    return (strong_new, weak_new) if rho3 >= rho4 else (weak_new, strong_new)


def _slew(value: float, target: float, max_step: float) -> float:
    """Move ``value`` towards ``target`` by at most ``max_step`` (reaching it exactly)."""
    delta = target - value
    if delta > max_step:
        return value + max_step
    if delta < -max_step:
        return value - max_step
    return target


def _build_phi_table(intervals: int, s_table: float) -> tuple[list[float], list[float], list[float], list[float]]:
    """Hermite-cubic coefficients of phi(s) on ``intervals`` uniform intervals of [0, s_table]."""
    s = np.linspace(0.0, s_table, intervals + 1)
    phi = g_inverse(s)
    slope = (s_table / intervals) / g_prime(phi)  # dphi/ds, scaled to the unit interval
    p0, p1, m0, m1 = phi[:-1], phi[1:], slope[:-1], slope[1:]
    # p0 + t (m0 + t (c2 + t c3)) on t in [0, 1]. Plain lists: indexing a list of floats is several
    # times cheaper than indexing a NumPy array from Python.
    c2 = 3.0 * (p1 - p0) - 2.0 * m0 - m1
    c3 = 2.0 * (p0 - p1) + m0 + m1
    return p0.tolist(), m0.tolist(), c2.tolist(), c3.tolist()


_PHI_INTERVALS: Final = 4096
_PHI_S_TABLE: Final = 0.9 * G_MAX
_PHI_C0, _PHI_C1, _PHI_C2, _PHI_C3 = _build_phi_table(_PHI_INTERVALS, _PHI_S_TABLE)


def phi_of_ratio(
    s: float,
    _c0: list[float] = _PHI_C0,
    _c1: list[float] = _PHI_C1,
    _c2: list[float] = _PHI_C2,
    _c3: list[float] = _PHI_C3,
    _inv_h: float = _PHI_INTERVALS / _PHI_S_TABLE,
) -> float:
    """Eq. (5b) on the control path: the bending angle phi (rad) for s = r / L >= 0.

    ``g_inverse_scalar`` (a degree-12 Chebyshev series and a Newton step) costs a few microseconds in
    Python, and a radius that slews or a stick that moves changes s on every tick. Here phi(s) is a
    piecewise-cubic Hermite interpolant through phi and dphi/ds = 1 / g'(phi) at 4097 points of
    [0, 0.9 G_MAX], computed once at import with the vectorised solver ``g_inverse``; one call is one
    cubic. Interpolation error h^4 / 384 times the largest fourth derivative of phi(s), h = 0.9 G_MAX /
    4096: a few 1e-13 rad at most (tests/test_gait.py checks it against scipy root finding). In the
    outer 10 % of the workspace, where the derivatives of phi(s) grow without bound towards the fold of
    g at PHI_MAX, it calls ``g_inverse_scalar``; past the rim it saturates at PHI_MAX (never raises).
    (The ``_c*`` defaults bind the table as fast locals; callers pass only ``s``.)
    """
    u = s * _inv_h
    if not 0.0 <= u < _PHI_INTERVALS:
        return g_inverse_scalar(s, saturate=True)
    i = int(u)
    t = u - i
    return _c0[i] + t * (_c1[i] + t * (_c2[i] + t * _c3[i]))
