"""Scripted replay of a recorded stick track, for tests and demos.

A track is a CSV file with a header line and the columns ``t`` (s from the start, strictly increasing),
``sigma_x``, ``sigma_y`` (the paper's stick values, Sec. V-B) and optionally ``deadman`` (0 or 1). The
stick is linearly interpolated between rows, starts at the first ``read`` and, after the last row,
returns to centre (or starts again with ``loop``). Values beyond the stick range are clipped.
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from common.config import JoystickConfig
from console.config import ReplayConfig
from console.input.base import StickInput, StickSample


class TrackError(ValueError):
    """A stick track file is missing, malformed or not in time order."""


@dataclass(frozen=True, slots=True)
class TrackPoint:
    """One row of a stick track."""

    t: float
    """s from the start of the track."""
    sigma_x: float
    sigma_y: float
    deadman: bool = True


def load_track(path: str | Path) -> list[TrackPoint]:
    """Read a track CSV (see the module docstring). Raises :class:`TrackError` naming the bad line."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise TrackError(f"cannot read stick track {path}: {exc.strerror}") from None
    if not rows:
        raise TrackError(f"stick track {path} is empty")
    header = [h.strip() for h in rows[0]]
    if header[:3] != ["t", "sigma_x", "sigma_y"] or header[3:] not in ([], ["deadman"]):
        raise TrackError(f"{path}: header must be 't,sigma_x,sigma_y[,deadman]', got {','.join(header)!r}")
    points: list[TrackPoint] = []
    for number, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise TrackError(f"{path}:{number}: expected {len(header)} columns, got {len(row)}")
        try:
            values = [float(cell) for cell in row]
        except ValueError:
            raise TrackError(f"{path}:{number}: not a number in {row!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise TrackError(f"{path}:{number}: non-finite value in {row!r}")
        point = TrackPoint(values[0], values[1], values[2], bool(values[3]) if len(values) > 3 else True)
        if points and point.t <= points[-1].t:
            raise TrackError(f"{path}:{number}: t = {point.t} does not increase (previous {points[-1].t})")
        if point.t < 0:
            raise TrackError(f"{path}:{number}: t = {point.t} is negative")
        points.append(point)
    if not points:
        raise TrackError(f"stick track {path} has no rows")
    return points


class ReplayStick(StickInput):
    """Plays a list of :class:`TrackPoint` against the console's clock."""

    name = "replay"

    def __init__(self, joystick: JoystickConfig, points: Sequence[TrackPoint], *, loop: bool = False) -> None:
        super().__init__(joystick)
        if not points:
            raise TrackError("a stick track needs at least one point")
        self.points = list(points)
        self.loop = loop
        self.has_deadman = any(not p.deadman for p in self.points)
        self._times = [p.t for p in self.points]
        self._start: float | None = None

    @classmethod
    def from_file(cls, joystick: JoystickConfig, config: ReplayConfig) -> ReplayStick:
        """The track named in the configuration."""
        if not config.path:
            raise TrackError("input.kind = 'replay' needs input.replay.path (a CSV stick track)")
        return cls(joystick, load_track(config.path), loop=config.loop)

    @property
    def duration(self) -> float:
        """s. Time of the last point."""
        return self._times[-1]

    def restart(self) -> None:
        """Start again from the beginning at the next read."""
        self._start = None

    def read(self, now: float) -> StickSample:
        if self._start is None:
            self._start = now
        t = now - self._start
        if t > self.duration:
            if not self.loop or self.duration <= 0:
                return StickSample(status="replay finished")
            t = math.fmod(t, self.duration)
        i = bisect.bisect_right(self._times, t)
        if i == 0:
            p = self.points[0]
            x, y, deadman = p.sigma_x, p.sigma_y, p.deadman
        elif i >= len(self.points):
            p = self.points[-1]
            x, y, deadman = p.sigma_x, p.sigma_y, p.deadman
        else:
            a, b = self.points[i - 1], self.points[i]
            w = (t - a.t) / (b.t - a.t)
            x = a.sigma_x + w * (b.sigma_x - a.sigma_x)
            y = a.sigma_y + w * (b.sigma_y - a.sigma_y)
            deadman = a.deadman  # a button does not interpolate: it holds until the next row
        s = self.joystick.sigma_max
        return self.sample_from_unit(x / s, y / s, enabled=deadman, status=f"replay {t:5.1f}/{self.duration:.1f} s")
