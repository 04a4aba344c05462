"""The dry-run regulator driver: every command goes to a CSV file, nothing to hardware.

One row per write: ``time`` (s since connect, monotonic clock) and the 12 commanded pressures in bar
(L1P1..L4P3, after clamping). Useful to check a configuration on the robot PC with the air off, and to
plot a gait.

[regulator] keys: ``driver = "dry-run"``, ``path`` (CSV file, relative to the robot TOML's folder; default
"dry-run.csv"), ``flush_every`` (rows between flushes, default 50), ``full_scale`` (bar, default 9).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from common.config import ConfigError, RobotConfig
from robot_edge.regulators.base import CHANNEL_NAMES, FloatArray, RegulatorDriver, RegulatorError, check_keys


class DryRunRegulator(RegulatorDriver):
    """Writes each command as a CSV row."""

    name = "dry-run"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        check_keys(section, {"path", "flush_every", "full_scale"})
        super().__init__(section, robot, shared)
        path = self.section.get("path", "dry-run.csv")
        if not isinstance(path, str | Path) or not str(path):
            raise ConfigError(f"regulator.path = {path!r}: expected a file path")
        base = shared.get("config_dir")
        self.path = Path(path) if Path(path).is_absolute() or not isinstance(base, Path) else base / path
        flush_every = self.section.get("flush_every", 50)
        if isinstance(flush_every, bool) or not isinstance(flush_every, int) or not 1 <= flush_every <= 100_000:
            raise ConfigError(f"regulator.flush_every = {flush_every!r}: allowed range is [1, 100000]")
        self.flush_every = flush_every
        self._file: IO[str] | None = None
        self._t0 = 0.0
        self.rows = 0

    def connect(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = self.path.open("w", encoding="utf-8", newline="")
        except OSError as exc:
            raise RegulatorError(f"dry-run: cannot open {self.path}: {exc}") from exc
        self._file.write("time," + ",".join(CHANNEL_NAMES) + "\n")
        self._t0 = time.monotonic()
        self.connected = True

    def close(self) -> None:
        self.connected = False
        if self._file is not None:
            try:
                self._file.close()
            finally:
                self._file = None

    def _send(self, pressures: FloatArray) -> None:
        assert self._file is not None
        self._file.write(f"{time.monotonic() - self._t0:.6f}," + ",".join(f"{p:.6f}" for p in pressures) + "\n")
        self.rows += 1
        if self.rows % self.flush_every == 0:
            self._file.flush()

    def status(self) -> dict[str, str | int | float | bool | None]:
        return {"driver": self.name, "connected": self.connected, "path": str(self.path), "rows": self.rows}
