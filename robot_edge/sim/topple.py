"""Which limb is on top, from the IMU, and the limb remap to suggest (paper Sec. V-E, Fig. 9).

After a fall the paper's operator "can identify the current orientation (i.e., the top limb) of the robot
and remap the limb configuration from the system with the press of a button". The edge does the
identifying: :class:`ToppleMonitor` watches the IMU orientation, waits until the robot has come to rest
(the angular rate stays below a threshold for ``settle_time``), and then reports the physical limb on top
and the orientation (:data:`common.remap.ORIENTATIONS` index) that gives the gaits back their meaning.
The operator confirms it; with ``auto_remap`` (beyond the paper) the monitor says to apply it at once.

The geometry is :mod:`common.remap`'s (``detect_top_limb``, ``suggest_orientation``); this module only adds
the time logic an IMU needs (a robot still tumbling must not be remapped) and the choice of Limb2 by the
heading the robot had before it fell, so that "forward" stays roughly where the operator was going.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.remap import ORIENTATIONS, Orientation, detect_top_limb, suggest_orientation

FloatArray = NDArray[np.float64]

_UPRIGHT_TILT = math.radians(30.0)
"""rad. Below this tilt of the role top limb the robot counts as standing in its expected pose."""


@dataclass(frozen=True)
class ToppleStatus:
    """What the monitor concluded from the latest IMU sample."""

    top_limb: int
    """Physical limb (1..4) whose axis points closest to world up now."""
    orientation: int
    """Orientation index the gaits run in now (what the edge commands)."""
    suggested: int
    """Orientation index the monitor suggests (equal to ``orientation`` when no remap is needed)."""
    settled: bool
    """The angular rate has stayed below the threshold for ``settle_time``."""
    needs_remap: bool
    """Settled, and the limb on top is not the one the current orientation expects on top."""
    apply: bool
    """``auto_remap`` is on and the suggestion should be applied now (at most once per topple)."""
    tilt: float
    """rad. Angle between the current orientation's top limb and the world vertical."""

    def as_state(self) -> dict[str, int | float | bool]:
        """Scalars for the robot-state message."""
        return {
            "top_limb": self.top_limb,
            "orientation": self.orientation,
            "suggested_orientation": self.suggested,
            "settled": self.settled,
            "needs_remap": self.needs_remap,
            "tilt": self.tilt,
        }


class ToppleMonitor:
    """Top-limb detection with a settling time, and the remap suggestion (see the module docstring).

    ``settle_time`` (s) the rate must stay below ``rate_threshold`` (rad/s) before a topple is declared;
    ``auto_remap`` makes :meth:`update` ask for the suggestion to be applied as soon as it is settled.
    """

    def __init__(self, *, auto_remap: bool = False, settle_time: float = 1.0, rate_threshold: float = 0.3) -> None:
        if not (math.isfinite(settle_time) and settle_time >= 0.0):
            raise ValueError(f"settle_time = {settle_time!r}: expected a finite number >= 0 s")
        if not (math.isfinite(rate_threshold) and rate_threshold > 0.0):
            raise ValueError(f"rate_threshold = {rate_threshold!r}: expected a finite number > 0 rad/s")
        self.auto_remap = auto_remap
        self.settle_time = settle_time
        self.rate_threshold = rate_threshold
        self._calm_since: float | None = None
        self._heading: FloatArray = np.array([1.0, 0.0])
        self._applied_for: int | None = None

    def update(self, time: float, rotation: ArrayLike, gyro: ArrayLike, orientation: int) -> ToppleStatus:
        """Feed one IMU sample: ``time`` (s), ``rotation`` R_world_robot (3x3), ``gyro`` (rad/s, 3),
        and the orientation index the gaits run in now. Returns what the robot's state should report.
        """
        if not 0 <= orientation < len(ORIENTATIONS):
            raise ValueError(f"orientation = {orientation!r}: expected 0..{len(ORIENTATIONS) - 1}")
        r = np.asarray(rotation, dtype=np.float64)
        rate = float(np.linalg.norm(np.asarray(gyro, dtype=np.float64)))
        if not (r.shape == (3, 3) and np.all(np.isfinite(r)) and math.isfinite(rate)):
            raise ValueError("ToppleMonitor.update: rotation must be a finite 3x3 matrix and gyro finite")
        current: Orientation = ORIENTATIONS[orientation]
        top = detect_top_limb(r)
        if rate < self.rate_threshold:
            if self._calm_since is None:
                self._calm_since = time
        else:
            self._calm_since = None
        settled = self._calm_since is not None and time - self._calm_since >= self.settle_time
        # Role robot (common.remap): the current roles behave like an as-built robot with rotation R g.
        role_rotation = r @ current.rotation
        tilt = math.acos(max(-1.0, min(1.0, float(role_rotation[2, 2]))))
        needs_remap = settled and top != current.top_limb
        if top == current.top_limb and tilt < _UPRIGHT_TILT:
            # Remember where "forward" points while the robot is in the pose its roles expect, so that
            # after a fall Limb2's role goes to the limb facing that way.
            forward = role_rotation[:2, 0]
            norm = float(np.hypot(forward[0], forward[1]))
            if norm > 0.3:
                self._heading = forward / norm
            self._applied_for = None
        suggested = suggest_orientation(r, self._heading).index if needs_remap else orientation
        apply = self.auto_remap and needs_remap and self._applied_for != suggested
        if apply:
            self._applied_for = suggested
        return ToppleStatus(top, orientation, suggested, settled, needs_remap, apply, tilt)
