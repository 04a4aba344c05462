"""The robot's trail seen from above, in braille dots, with a heading arrow and the distance driven.

Each cell holds 2 x 4 braille dots, so on a terminal whose cells are twice as tall as wide the dots are
square and the trail keeps its shape. The view fits the whole trail (at least ``MIN_SPAN`` m across),
+x to the right and +y up (the world frame of the simulation; the estimate starts at the origin facing
+x). The border says what the trail is (the true pose, or an ESTIMATE dead-reckoned from the gait the
robot runs, console/trail.py) and the distance driven, net and cycle-averaged, and the heading.
"""

from __future__ import annotations

import math
import time

from rich.text import Text
from textual.widgets import Static

from console.trail import Trail

MIN_SPAN = 0.5
"""m. The smallest extent the view shows (a robot standing still is not zoomed in on its sway)."""
REFRESH = 0.25
"""s. The view follows the trail at most this often."""
ARROWS = "→↗↑↖←↙↓↘"
"""Heading arrows, anticlockwise from +x in steps of 45 degrees."""
_DOT = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
"""Braille dot bits by (row 0..3, column 0..1) within a cell."""


def arrow(heading: float) -> str:
    """The arrow nearest to ``heading`` (rad, anticlockwise from +x)."""
    return ARROWS[round(heading / (math.pi / 4)) % 8]


class TrailView(Static):
    """See the module docstring. Call :meth:`show` after the trail changed."""

    DEFAULT_CSS = """
    TrailView { height: 1fr; width: 1fr; }
    """

    def __init__(self, trail: Trail, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.trail = trail
        self._key: object = None
        self._shown_at = -math.inf
        self._titles: tuple[str, str] = self._compose_titles()
        self._rendered: tuple[object, Text] | None = None

    def show(self, now: float | None = None) -> None:
        """Redraw if the trail changed, at most every ``REFRESH`` s of ``now`` (s; default the monotonic clock)
        unless what the trail is changed (true pose / estimate): the trail holds up to thousands of points and
        the distances go over all of them, while at crawling speed it moves by a dot a second or so."""
        points = self.trail.points
        key = (self.trail.source, len(points), points[-1] if points else None)
        if key == self._key:
            return
        now = time.monotonic() if now is None else now
        source_changed = not isinstance(self._key, tuple) or self._key[0] != key[0]
        if not source_changed and now - self._shown_at < REFRESH:
            return
        self._key, self._shown_at = key, now
        self._titles = self._compose_titles()
        self.refresh()

    def titles(self) -> tuple[str, str]:
        """(border title, border subtitle) as of the last redraw: what the trail is, the distance driven, heading."""
        return self._titles

    def _compose_titles(self) -> tuple[str, str]:
        trail = self.trail
        if trail.source == "none" or not trail.points:
            return "trail (top view) · no pose yet", ""
        path, net = trail.distances()
        what = "true pose" if trail.source == "true pose" else "[b]ESTIMATE[/b] from the gait"
        heading = trail.points[-1].heading
        return (
            f"trail · {what}",
            f"net {100 * net:.0f} cm · driven {100 * path:.0f} cm · {arrow(heading)} {math.degrees(heading):+.0f}°",
        )

    def render(self) -> Text:
        drawn = (self._key, self.size)
        if self._rendered is None or self._rendered[0] != drawn:
            self._rendered = drawn, self._draw()
        return self._rendered[1]

    def _draw(self) -> Text:
        cols, rows = self.size.width, self.size.height
        text = Text(no_wrap=True)
        if cols < 2 or rows < 1 or not self.trail.points:
            return text
        points = list(self.trail.points)
        xs = [p.x for p in points]
        ys = [p.y for p in points]
        dots_w, dots_h = 2 * cols, 4 * rows
        span = max(MIN_SPAN, max(xs) - min(xs), max(ys) - min(ys))
        scale = (min(dots_w, dots_h) - 1) / span  # dots per m; square dots
        cx, cy = (max(xs) + min(xs)) / 2, (max(ys) + min(ys)) / 2
        grid = [[0] * cols for _ in range(rows)]

        def dot(x: float, y: float) -> tuple[int, int]:
            return round(dots_w / 2 + (x - cx) * scale), round(dots_h / 2 - (y - cy) * scale)

        for p in points:
            u, v = dot(p.x, p.y)
            if 0 <= u < dots_w and 0 <= v < dots_h:
                grid[v // 4][u // 2] |= _DOT[v % 4][u % 2]
        last = points[-1]
        u, v = dot(last.x, last.y)
        here = (min(max(v // 4, 0), rows - 1), min(max(u // 2, 0), cols - 1))
        style = "green" if self.trail.source == "true pose" else "yellow"
        for r in range(rows):
            if r:
                text.append("\n")
            line = "".join(chr(0x2800 + bits) if bits else " " for bits in grid[r])
            if r == here[0]:
                c = here[1]
                text.append(line[:c], style=style)
                text.append(arrow(last.heading), style="bold bright_white on red")
                text.append(line[c + 1 :], style=style)
            else:
                text.append(line, style=style)
        return text
