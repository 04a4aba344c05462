"""Where the edge's sensed pose comes from: the typed way a device tells the edge how the body lies.

The state carries ``pose`` (the top limb and the suggested orientation, docs/protocol.md). A regulator driver
that can sense the body offers a :class:`PoseSource` (``RegulatorDriver.pose_source()``; the simulated robot
does, a real robot with an IMU would); the edge asks it once per published state, on the state publisher's
thread, never on the control thread (a :class:`robot_edge.sim.topple.ToppleMonitor` update costs about 0.1 ms).

- :class:`OrientationPose`: the top limb and the suggested orientation straight from ``R_world_robot``.
- :class:`ToppleWatch`: one IMU sample per state through a topple monitor; the state carries the top limb and
  suggestion of the last time the robot had settled (nil before it first settles; a robot still tumbling is
  never reported as toppled). With the monitor's ``auto_remap`` on, a settled topple is remapped by the edge
  itself, once per topple, through :meth:`robot_edge.control_loop.ControlLoop.request_remap` (the operator's own
  remap wins).

Neither ever raises: a bad sample is a diagnostic (counted, logged every 100th), never a reason to stop publishing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from common.protocol import PoseStatus
from common.remap import detect_top_limb, suggest_orientation

if TYPE_CHECKING:
    from robot_edge.control_loop import ControlLoop

log = logging.getLogger("tetra.edge")


class PoseSource(Protocol):
    """Gives the state's ``pose``; called on the state publisher's thread with the running control loop."""

    def pose(self, loop: ControlLoop | None) -> PoseStatus: ...


class OrientationPose:
    """The pose straight from a callable returning the body's 3x3 ``R_world_robot`` (or None: unknown)."""

    def __init__(self, orientation: Callable[[], Any]) -> None:
        self.orientation = orientation

    def pose(self, loop: ControlLoop | None) -> PoseStatus:
        try:
            rotation = self.orientation()
            if rotation is None:
                return PoseStatus()
            return PoseStatus(
                top_limb=detect_top_limb(rotation), suggested_orientation=suggest_orientation(rotation).index
            )
        except Exception:
            return PoseStatus()


class ToppleWatch:
    """The pose through a topple monitor fed one IMU sample per call (see the module docstring)."""

    def __init__(self, monitor: Any, imu: Callable[[], Any]) -> None:
        self.monitor = monitor
        """A :class:`robot_edge.sim.topple.ToppleMonitor` (or anything with its ``update``)."""
        self.imu = imu
        """Returns an IMU reading with ``time``, ``rotation`` and ``gyro``."""
        self.status: Any = None
        """The latest :class:`robot_edge.sim.topple.ToppleStatus`, or None."""
        self.errors = 0
        """Samples the monitor could not take."""
        self._settled = PoseStatus()

    def pose(self, loop: ControlLoop | None) -> PoseStatus:
        if loop is None:
            return self._settled
        try:
            gait_orientation = loop.gait_state.orientation  # an immutable tuple: one consistent read
            target = loop.command_orientation
            reading = self.imu()
            status = self.monitor.update(reading.time, reading.rotation, reading.gyro, gait_orientation)
        except Exception as exc:
            self.errors += 1
            if self.errors == 1 or self.errors % 100 == 0:
                log.warning("topple monitor update failed (%d so far): %s", self.errors, exc)
            return self._settled
        self.status = status
        if status.settled:
            self._settled = PoseStatus(top_limb=status.top_limb, suggested_orientation=status.suggested)
        # Only when no remap is under way (target == the gaits' orientation): an operator's remap in
        # progress is never overridden by a suggestion computed for the old roles.
        if status.apply and target == gait_orientation:
            note = f"auto remap: limb {status.top_limb} on top, orientation {gait_orientation} -> {status.suggested}"
            loop.request_remap(status.suggested, target, note)
            log.info("%s", note)
        return self._settled
