"""The stick drawn like the paper's Fig. 5: the gait-joystick map, its dead zone, and where the stick is.

The square is the stick's range (sigma_x, sigma_y in [-sigma_max, sigma_max], right and forward +).
The dead-zone bands (|sigma_x| <= D_dz and |sigma_y| <= D_dz, Sec. V-A) are hatched; the dotted rings
are constant v = hypot(sigma_x, sigma_y) (eq. 10a), which sets the limb-trajectory radius (the red
lines of Fig. 5). The regions are tinted by the mode they select (``common.joystick.decide``): crawl
forward, crawl backward, in-place turn, rest. Below the square: the mode and the rho3 and rho4 that the
stick maps to (eq. 10b, 10c, with erratum E4) as bars up to rho_max.
"""

from __future__ import annotations

import math

from rich.text import Text
from textual.widgets import Static

from common.config import GaitConfig, JoystickConfig
from common.joystick import GaitMode, decide
from console.input.base import StickSample

MODE_TINT = {
    GaitMode.REST: "grey30",
    GaitMode.FORWARD: "dark_green",
    GaitMode.BACKWARD: "dark_blue",
    GaitMode.TURN_LEFT: "dark_magenta",
    GaitMode.TURN_RIGHT: "dark_magenta",
}
"""Background of each region of the map (dim, so the marker and rings stay readable)."""

MODE_LABEL = {
    GaitMode.REST: "rest",
    GaitMode.FORWARD: "forward",
    GaitMode.BACKWARD: "backward",
    GaitMode.TURN_LEFT: "turn left in place",
    GaitMode.TURN_RIGHT: "turn right in place",
}


def bar(value: float, full: float, width: int) -> str:
    """A horizontal bar of ``width`` cells for ``value`` in [0, full] (eighth-cell resolution)."""
    if width <= 0:
        return ""
    fraction = 0.0 if full <= 0 or not math.isfinite(value) else min(max(value / full, 0.0), 1.0)
    eighths = round(fraction * width * 8)
    full_cells, rest = divmod(eighths, 8)
    partial = " ▏▎▍▌▋▊▉"[rest] if rest else ""
    return ("█" * full_cells + partial).ljust(width, "·")[:width]


def describe(mode: GaitMode, rho3: float, rho4: float) -> str:
    """Mode text, with the turn direction while moving (rho3 != rho4, Sec. IV-B)."""
    label, turning = describe_parts(mode, rho3, rho4)
    return f"{label}, {turning}" if turning else label


def describe_parts(mode: GaitMode, rho3: float, rho4: float) -> tuple[str, str]:
    """(mode, turn direction while moving or ""): drawn on two lines, each narrower than the side column."""
    label = MODE_LABEL.get(mode, mode.value)
    if mode in (GaitMode.FORWARD, GaitMode.BACKWARD) and abs(rho3 - rho4) > 1e-6:
        # rho3 (left limb) faster than rho4 turns right (Sec. IV-B); reversing mirrors the heading change
        return label, "turning right" if rho3 > rho4 else "turning left"
    return label, ""


class StickView(Static):
    """See the module docstring. Call :meth:`show` with each new stick sample."""

    DEFAULT_CSS = """
    StickView { height: auto; width: 1fr; }
    """

    def __init__(
        self,
        joystick: JoystickConfig | None = None,
        gait: GaitConfig | None = None,
        *,
        rows: int = 11,
        **kwargs: object,
    ) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.joystick = joystick or JoystickConfig()
        self.gait = gait or GaitConfig()
        self.rows = self.cols = 0
        self.set_rows(rows)
        self.sample = StickSample()
        self.input_name = "keyboard"
        self._bg: list[list[tuple[str, str]]] = []
        self._bg_key: object = None

    def show(self, sample: StickSample, input_name: str | None = None) -> None:
        """Draw a new stick sample (nothing is redrawn if it did not change)."""
        if sample == self.sample and (input_name is None or input_name == self.input_name):
            return
        self.sample = sample
        if input_name is not None:
            self.input_name = input_name
        self.refresh()

    def set_rows(self, rows: int) -> None:
        """Draw the square ``rows`` cells tall (odd, at least 5): the console shrinks it on a short terminal."""
        rows = max(5, rows | 1)  # odd, so there is a centre row
        if rows == self.rows:
            return
        self.rows = rows
        self.cols = 2 * rows - 1  # cells are about twice as tall as wide: this looks square
        self.refresh(layout=True)

    def configure(self, joystick: JoystickConfig, gait: GaitConfig) -> None:
        """Use the robot's own stick range, dead zone and rho_max (from its config queryable)."""
        self.joystick, self.gait = joystick, gait
        self.refresh()

    def cell_of(self, sigma_x: float, sigma_y: float) -> tuple[int, int]:
        """(column, row) of a stick position in the square (row 0 at the top = full forward)."""
        s = self.joystick.sigma_max
        c = round((min(max(sigma_x / s, -1.0), 1.0) + 1.0) / 2.0 * (self.cols - 1))
        r = round((1.0 - min(max(sigma_y / s, -1.0), 1.0)) / 2.0 * (self.rows - 1))
        return c, r

    def _background(self) -> list[list[tuple[str, str]]]:
        """The map without the marker, one (char, style) per cell; computed once per configuration."""
        key = (self.joystick, self.gait.rho_max, self.rows)  # cols follows rows
        if self._bg_key == key:
            return self._bg
        j, s = self.joystick, self.joystick.sigma_max
        half_c, half_r = (self.cols - 1) / 2, (self.rows - 1) / 2
        cell_x, cell_y = s / half_c, s / half_r  # stick units per cell
        rows: list[list[tuple[str, str]]] = []
        for r in range(self.rows):
            sy = (half_r - r) * cell_y
            row: list[tuple[str, str]] = []
            for c in range(self.cols):
                sx = (c - half_c) * cell_x
                mode = decide(sx, sy, j, self.gait.rho_max).mode
                style = f"on {MODE_TINT.get(mode, 'grey30')}"
                char = " "
                if abs(sx) <= max(j.dead_zone, cell_x / 2) or abs(sy) <= max(j.dead_zone, cell_y / 2):
                    char = "░"  # Fig. 5 hatches the dead zone
                v = math.hypot(sx, sy)
                if any(abs(v - ring) < 0.25 * math.hypot(cell_x, cell_y) for ring in (s / 3, 2 * s / 3, s)):
                    char, style = "·", style + " red"  # constant v: the trajectory radius of eq. (10a)
                row.append((char, style))
            rows.append(row)
        self._bg, self._bg_key = rows, key
        return rows

    def render(self) -> Text:
        j = self.joystick
        marker = self.cell_of(*self.sample.active) if self.sample.ok else None
        raw = self.cell_of(self.sample.sigma_x, self.sample.sigma_y)
        grid: list[Text] = [Text(f"{'forward':^{self.cols + 2}}", style="dim")]
        for r, row in enumerate(self._background()):
            cells = list(row)
            if marker is not None and marker[1] == r:
                cells[marker[0]] = ("●", "bold bright_white on red") if self.sample.enabled else ("○", "bold white")
            elif marker is None and raw[1] == r:
                cells[raw[0]] = ("×", "bold yellow")
            line = Text("│", style="dim")
            start = 0
            for k in range(1, len(cells) + 1):  # one span per run of equal style: far fewer spans to lay out
                if k == len(cells) or cells[k][1] != cells[start][1]:
                    line.append("".join(ch for ch, _ in cells[start:k]), style=cells[start][1])
                    start = k
            line.append("│", style="dim")
            grid.append(line)
        grid.append(Text(f"{'backward':^{self.cols + 2}}", style="dim"))

        sx, sy = self.sample.active
        decision = decide(sx, sy, j, self.gait.rho_max)
        width = 8
        label, turning = describe_parts(decision.mode, decision.rho3, decision.rho4)
        side: list[Text] = [
            Text(f"σx {sx:+.3f}", style="bold"),
            Text(f"σy {sy:+.3f}", style="bold"),
            Text(f"[{self.input_name}]", style="dim"),
            Text("→ " + label, style="bold cyan"),
            Text(f"  {turning}", style="bold cyan"),
            Text(f"ρ3 {bar(decision.rho3, self.gait.rho_max, width)} {decision.rho3:.3f}"),
            Text(f"ρ4 {bar(decision.rho4, self.gait.rho_max, width)} {decision.rho4:.3f} m"),
        ]
        if decision.mode in (GaitMode.TURN_LEFT, GaitMode.TURN_RIGHT):
            side.append(Text("Limbs 2-4 at ρ = v", style="dim"))
        if not self.sample.ok:
            side.append(Text(self.sample.status or "stick not available", style="bold red"))
        elif not self.sample.enabled:
            side.append(Text("deadman released: stop", style="bold yellow"))
        text = Text(no_wrap=True, overflow="ellipsis")  # a long line is cut, never wrapped onto the drawing
        for k in range(max(len(grid), len(side))):
            if k < len(grid):
                text.append_text(grid[k])
            else:
                text.append(" " * (self.cols + 2))
            if k < len(side):
                text.append(" ")
                text.append_text(side[k])
            if k < max(len(grid), len(side)) - 1:
                text.append("\n")
        return text
