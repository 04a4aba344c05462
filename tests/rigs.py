"""The control-loop rig: a loop, its inbox and a recording driver ticked by hand on one fake clock (the loop,
steering and safety tests)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from common.config import RobotConfig
from common.protocol import Intent, Reason, encode_intent
from robot_edge.regulators.base import FloatArray, RegulatorDriver
from tests.support import FAKE_CLOCK_PERIOD, fake_clock_loop

PERIOD = FAKE_CLOCK_PERIOD


class RecordingDriver(RegulatorDriver):
    """Records every write; can be told to fail."""

    name = "recording"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        super().__init__(section, robot, shared)
        self.writes: list[FloatArray] = []
        self.fail = False

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def _send(self, pressures: FloatArray) -> None:
        if self.fail:
            raise OSError("cable pulled")
        self.writes.append(pressures.copy())


class Rig:
    """A loop, its inbox and driver, and a console helper, all on one fake clock."""

    def __init__(self, **edge: Any) -> None:
        self.config, self.driver, self.inbox, self.loop = fake_clock_loop(RecordingDriver, **edge)
        self.t = 0.0
        self.seq: dict[str, int] = {}
        self.inbox.liveliness("op1", True, self.t)  # the usual console holds its token (edge.require_token)

    def send(self, console: str = "op1", **fields: Any) -> Reason | None:
        if console not in self.seq:  # a console holds its liveliness token from its first intent on
            self.inbox.liveliness(console, True, self.t)
        seq = self.seq.get(console, 0)
        self.seq[console] = seq + 1
        intent = Intent(seq=seq, sent=self.t, console_id=console, epoch=1, **fields)
        return self.inbox.offer(encode_intent(intent), self.t)

    def tick(self) -> Any:
        self.t += PERIOD
        return self.loop.tick(self.t)

    def drive(self, ticks: int, console: str = "op1", **fields: Any) -> list[Any]:
        reports = []
        for _ in range(ticks):
            self.send(console, **fields)
            reports.append(self.tick())
        return reports
