"""The operator's standing requests, and the one function that turns them into the next intent.

The console keeps the operator's choices as *levels* (e-stop engaged, CoG shift mode, orientation,
manoeuvre, wanting control), not as one-shot button events, and repeats them in every intent
(``common.protocol.Intent``). A lost message therefore changes nothing, and an edge that restarts learns
the operator's e-stop and the robot's orientation from the very next intent.

Rules that need the robot's state (the newest ``RobotState``):

- Orientation: until this console holds the control lease it follows the orientation the robot reports
  (another console may have remapped it). Its own choice wins while it holds the lease, and also while
  the lease is free after it held it last (an edge that restarted reports "as built" and a free lease:
  the robot has not moved, so the console's remap stands and is sent with its "take"). Before the first
  state arrives nothing is sent at all (:meth:`OperatorControls.ready`), so a console that starts never
  remaps a toppled robot back to "as built".
- While this console holds the lease and the robot reports a new orientation it did not ask for (the
  edge's automatic remap after a topple, ``[sim] auto_remap``), the console adopts it.
- Control: ``want_control`` asks for the lease ("take") until the state names this console as holder,
  then "keep"; giving it up sends "release" until the state shows someone else or nobody.
- Reset: a rising edge of ``reset`` for ``RESET_INTENTS`` intents, sent with the e-stop released and the
  stick centred, as the edge requires (docs/protocol.md).
- The stick is zero while the e-stop is engaged, while a reset is being sent and when the stick sample
  is not ``active`` (deadman released or device lost: "releasing the deadman sends a stop").

Thread safety: the UI thread changes the levels, the sender thread builds intents; a lock guards both.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from common.protocol import COG_SHIFT_CHOICES, MANOEUVRE_CHOICES, ORIENTATION_COUNT, Intent, RobotState
from console.input.base import StickSample

CLOSED_LOOP_CHOICES: tuple[tuple[str, tuple[str, ...] | None], ...] = (
    ("auto", None),
    ("off", ()),
    ("yaw_rate", ("yaw_rate",)),
    ("roll", ("roll",)),
)
"""The operator's closed-loop switch (``k``), label and intent ``controllers``: "auto" leaves the field out (every
controller the edge's ``[steering]`` switches on), "off" none, else only the one named (docs/protocol.md)."""

RESET_INTENTS = 10
"""Intents that carry ``reset = True`` after the operator asks for a reset (0.2 s at 50 Hz): enough for
the edge's next control ticks to see the rising edge even if a few intents are lost."""


@dataclass(frozen=True, slots=True)
class ControlsView:
    """A consistent copy of the operator's levels, for display."""

    estop: bool
    resetting: bool
    cog_shift: str
    orientation: int
    orientation_adopted: bool
    manoeuvre: str | None
    want_control: bool
    closed_loop: str = "auto"
    """The closed-loop switch's label (:data:`CLOSED_LOOP_CHOICES`)."""


class OperatorControls:
    """The operator's levels; see the module docstring."""

    def __init__(self, *, want_control: bool = True) -> None:
        self._lock = threading.Lock()
        self._estop = False
        self._reset_left = 0
        self._cog_shift = "auto"
        self._orientation = 0
        self._adopted = False
        self._manoeuvre: str | None = None
        self._want_control = want_control
        self._closed_loop = 0  # index into CLOSED_LOOP_CHOICES
        self._held_last = False  # this console was the last lease holder it saw
        self._last_reported: int | None = None  # the orientation in the previous state
        self.sigma_limit = 0.12
        """Largest |sigma| sent: the robot's ``joystick.sigma_max`` once known (the edge rejects more)."""

    # -- operator actions (UI thread) ----------------------------------------------------------------
    def engage_estop(self) -> None:
        """E-stop: latched on the console side until :meth:`reset`; any console may press it."""
        with self._lock:
            self._estop = True
            self._reset_left = 0
            self._manoeuvre = None

    def reset(self) -> None:
        """Release the console's e-stop and ask the edge to clear its latch."""
        with self._lock:
            self._estop = False
            self._reset_left = RESET_INTENTS
            self._manoeuvre = None

    def set_cog_shift(self, mode: str) -> None:
        """CoG shift of Sec. IV-D: "auto", "on" or "off"."""
        if mode not in COG_SHIFT_CHOICES:
            raise ValueError(f"cog shift {mode!r}: allowed values are {', '.join(COG_SHIFT_CHOICES)}")
        with self._lock:
            self._cog_shift = mode

    def cycle_cog_shift(self) -> str:
        """auto -> on -> off -> auto; returns the new mode."""
        with self._lock:
            i = COG_SHIFT_CHOICES.index(self._cog_shift)
            self._cog_shift = COG_SHIFT_CHOICES[(i + 1) % len(COG_SHIFT_CHOICES)]
            return self._cog_shift

    def cycle_closed_loop(self) -> str:
        """auto -> off -> yaw_rate -> roll -> auto (the edge's closed-loop controllers); returns the new label."""
        with self._lock:
            self._closed_loop = (self._closed_loop + 1) % len(CLOSED_LOOP_CHOICES)
            return CLOSED_LOOP_CHOICES[self._closed_loop][0]

    def set_orientation(self, index: int) -> None:
        """Remap (Sec. V-E): the robot now stands in orientation ``index`` (0..11, common/remap.py)."""
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < ORIENTATION_COUNT:
            raise ValueError(f"orientation {index!r}: expected 0..{ORIENTATION_COUNT - 1}")
        with self._lock:
            self._orientation = index
            self._adopted = True

    def set_manoeuvre(self, manoeuvre: str | None) -> None:
        """Start an orientation-correction manoeuvre (Sec. V-F), or stop it with None."""
        if manoeuvre is not None and manoeuvre not in MANOEUVRE_CHOICES:
            raise ValueError(f"manoeuvre {manoeuvre!r}: allowed values are {', '.join(MANOEUVRE_CHOICES)} or none")
        with self._lock:
            self._manoeuvre = manoeuvre

    def set_want_control(self, want: bool) -> None:
        """Ask for the control lease (True) or give it up (False)."""
        with self._lock:
            self._want_control = bool(want)
            if not want:
                self._manoeuvre = None

    def stop(self) -> None:
        """The space bar: cancel any manoeuvre (the stick itself is centred by the input)."""
        with self._lock:
            self._manoeuvre = None

    # -- sender thread -------------------------------------------------------------------------------
    def ready(self, state: RobotState | None) -> bool:
        """Whether intents may be sent: only once the robot's orientation is known (see module docstring)."""
        with self._lock:
            return self._adopted or state is not None

    def build(
        self, *, seq: int, sent: float, console_id: str, epoch: int, stick: StickSample, state: RobotState | None
    ) -> Intent:
        """The next intent from the levels, the stick sample and the newest robot state."""
        with self._lock:
            holder = state.safety.lease_holder if state is not None else None
            mine = holder == console_id
            if state is not None:
                if mine:
                    self._held_last = True
                elif holder is not None or not self._want_control:
                    self._held_last = False
                reported = state.gait.orientation
                if not self._adopted or not (mine or self._held_last):
                    self._orientation = reported
                    self._adopted = True
                elif (
                    mine
                    and self._last_reported is not None
                    and reported not in (self._last_reported, self._orientation)
                ):
                    # The robot changed its orientation by itself (the edge's automatic remap after a
                    # topple): adopt it, so that choosing the old orientation again is a change the edge sees.
                    self._orientation = reported
                self._last_reported = reported
            # ask until granted / give up until gone; otherwise leave the lease alone
            control = ("keep" if mine else "take") if self._want_control else ("release" if mine else "keep")
            resetting = self._reset_left > 0
            if resetting:
                self._reset_left -= 1
            sigma_x, sigma_y = stick.active
            limit = self.sigma_limit
            sigma_x = min(max(sigma_x, -limit), limit)
            sigma_y = min(max(sigma_y, -limit), limit)
            if self._estop or resetting or not (stick.ok and stick.enabled):
                sigma_x = sigma_y = 0.0
            manoeuvre = self._manoeuvre if (stick.ok and stick.enabled and not self._estop) else None
            return Intent(
                seq=seq, sent=sent, console_id=console_id, epoch=epoch, sigma_x=float(sigma_x),
                sigma_y=float(sigma_y), estop=self._estop, reset=resetting, cog_shift=self._cog_shift,
                orientation=self._orientation, manoeuvre=manoeuvre, control=control,
                controllers=CLOSED_LOOP_CHOICES[self._closed_loop][1],
            )  # fmt: skip

    def view(self) -> ControlsView:
        """A copy of the levels for display."""
        with self._lock:
            return ControlsView(
                estop=self._estop, resetting=self._reset_left > 0, cog_shift=self._cog_shift,
                orientation=self._orientation, orientation_adopted=self._adopted, manoeuvre=self._manoeuvre,
                want_control=self._want_control, closed_loop=CLOSED_LOOP_CHOICES[self._closed_loop][0],
            )  # fmt: skip
