"""The live depth map in half-block cells, its colour legend in metres, and the nearest-obstacle warning.

Each terminal cell shows two pixels stacked: the upper half block "▀" in the foreground colour of the
top pixel on the background colour of the bottom one, so a W x H image needs W cells x H/2 rows and the
pixels come out square on a terminal whose cells are twice as tall as wide. The map is scaled (nearest
neighbour) to the largest size that fits while keeping its aspect.

Cost: a new map is quantised and laid out once, in ``update_map`` (numpy, then one pass that merges
runs of equal cells into one segment); ``render_line`` only hands back the prepared strips. Only the
newest map is kept: a map that arrives before the last one was drawn simply replaces it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.geometry import Size
from textual.strip import Strip
from textual.widgets import Static

from common.mapcodec import MapHeader
from console.widgets.cells import HALF_BLOCK, CellCanvas, pair_strips  # noqa: F401  (HALF_BLOCK: its old home)
from console.widgets.depth_colours import INVALID, LEVELS, colour_table, quantise
from console.widgets.marker import cell_of, mark_cell


@dataclass(frozen=True, slots=True)
class ObstacleMark:
    """An obstacle the robot found above the floor, as the depth view marks it."""

    distance_m: float
    """m. Ground distance to its nearest part."""
    bearing_rad: float
    """rad. Direction of its centre, 0 straight ahead, positive to the left."""
    box: tuple[float, float, float, float]
    """(x0, y0, x1, y1) of its box as fractions of the image's width and height (0 = left / top)."""


@dataclass(frozen=True, slots=True)
class DepthFrame:
    """One map as the console draws it."""

    depth: NDArray[np.float32]
    """m, shape (H, W); NaN where the map has no valid disparity."""
    nearest: float | None
    """m. Nearest obstacle in the forward window, as the robot computed it (None = nothing valid)."""
    seq: int = 0
    """The map's sequence number."""
    valid_fraction: float | None = None
    """Fraction of the map's pixels with a disparity (None if unknown)."""
    calibrated: bool = True
    """False when the robot computed depth from the nominal f and B, not from a calibration."""
    obstacles: tuple[ObstacleMark, ...] = ()
    """Obstacles above the floor, when the robot publishes them (nearest first); drawn as numbered boxes."""
    marker: tuple[float, float] | None = None
    """The nearest obstacle's position in ``depth``'s pixels (x, y), drawn as the same marker as on the camera
    image (console/widgets/marker.py); None: no marker."""


def obstacle_marks(header: MapHeader) -> tuple[ObstacleMark, ...]:
    """The map header's obstacles as the view marks them: boxes from full-resolution pixels to fractions."""
    width = header.width * header.downsample
    height = header.height * header.downsample
    if width < 1 or height < 1:
        return ()
    return tuple(
        ObstacleMark(ob.distance_m, ob.bearing_rad, (ob.x0 / width, ob.y0 / height, ob.x1 / width, ob.y1 / height))
        for ob in header.obstacles
    )


def fit_size(image_shape: tuple[int, int], cols: int, rows: int) -> tuple[int, int]:
    """Pixel size (w, h) of the image scaled to fit ``cols`` x ``rows`` half-block cells, aspect kept.

    ``h`` is even (two pixels per cell); both are at least 2 when there is room at all, else (0, 0).
    """
    height, width = image_shape
    if cols < 1 or rows < 1 or height < 1 or width < 1:
        return 0, 0
    scale = min(cols / width, 2 * rows / height)
    w = max(1, min(cols, int(width * scale)))
    h = max(2, min(2 * rows, int(height * scale) // 2 * 2))
    return w, h


def resample_index(height: int, width: int, w: int, h: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Nearest-neighbour source rows and columns for an ``h`` x ``w`` target (pixel centres)."""
    ys = np.minimum(((np.arange(h) + 0.5) * height / h).astype(np.intp), height - 1)
    xs = np.minimum(((np.arange(w) + 0.5) * width / w).astype(np.intp), width - 1)
    return ys, xs


class DepthImage(CellCanvas):
    """The map itself (Line API widget)."""

    DEFAULT_CSS = """
    DepthImage { width: 1fr; height: 1fr; }
    """

    def __init__(self, *, max_range: float = 3.0, colormap: str = "grey", **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.max_range = max_range
        self.table = colour_table(colormap)
        self._styles = self._style_cache()
        self._segments: dict[int, Segment] = {}
        """Run segments kept between maps (console/widgets/cells.py); made anew with the colour scale."""
        self._frame: DepthFrame | None = None
        self.frames_drawn = 0
        """Maps laid out for display (the benchmark's 'drawn' count)."""

    def _style_cache(self) -> dict[int, Style]:
        """Style for every (top, bottom) colour pair, keyed top * (LEVELS + 1) + bottom."""
        from rich.color import Color

        colours = [Color.from_rgb(*map(int, rgb)) for rgb in self.table]
        n = LEVELS + 1
        return {a * n + b: Style(color=colours[a], bgcolor=colours[b]) for a in range(n) for b in range(n)}

    def set_colormap(self, name: str) -> None:
        """Switch the colour scale and redraw."""
        self.table = colour_table(name)
        self._styles = self._style_cache()
        self._segments.clear()
        self._laid_out_for = None
        self.refresh()

    def update_map(self, frame: DepthFrame) -> None:
        """Show ``frame`` (it replaces any map not yet drawn)."""
        self._frame = frame
        self._layout(self.size)
        self.refresh()

    def _layout(self, size: Size) -> None:
        frame = self._frame
        cols, rows = size.width, size.height
        if frame is None or cols < 1 or rows < 1:
            self._strips = []
            return
        key = (cols, rows, id(frame))
        if key == self._laid_out_for:
            return
        self._laid_out_for = key
        self._strips = layout_strips(frame.depth, cols, rows, self.max_range, self._styles, self._segments)
        if frame.obstacles:
            mark_obstacles(self._strips, frame.obstacles, fit_size(frame.depth.shape, cols, rows), cols, rows)
        if frame.marker is not None:
            cell = cell_of(frame.depth.shape, cols, rows, *frame.marker)
            if cell is not None:
                self._strips = mark_cell(self._strips, *cell)
        self.frames_drawn += 1


def layout_strips(
    depth: NDArray[np.floating],
    cols: int,
    rows: int,
    max_range: float,
    styles: dict[int, Style],
    segments: dict[int, Segment] | None = None,
) -> list[Strip]:
    """The map as ``rows`` strips of ``cols`` cells (centred, half-block pixels); see the module docstring."""
    height, width = depth.shape
    w, h = fit_size((height, width), cols, rows)
    if w == 0:
        return []
    ys, xs = resample_index(height, width, w, h)
    index = quantise(np.asarray(depth)[np.ix_(ys, xs)], max_range)
    pairs = index[0::2].astype(np.int32) * (LEVELS + 1) + index[1::2]  # (h/2, w): top and bottom pixel
    return pair_strips(pairs, cols, rows, styles.__getitem__, segments)


BOX_STYLE = Style(color="bright_yellow", bgcolor="black", bold=True)
"""The obstacle boxes: drawn over the map's colours, readable on either scale."""


def mark_obstacles(
    strips: list[Strip], obstacles: tuple[ObstacleMark, ...], fitted: tuple[int, int], cols: int, rows: int
) -> None:
    """Draw each obstacle's box (numbered 1.. in list order) over ``strips``, the map laid out by
    :func:`layout_strips` as ``fitted`` (w, h) pixels centred in ``cols`` x ``rows`` cells. In place."""
    w, h = fitted
    if w == 0 or not strips:
        return
    left, top = (cols - w) // 2, (rows - h // 2) // 2
    overlay: dict[int, dict[int, str]] = {}
    for number, ob in enumerate(obstacles, start=1):
        x0, y0, x1, y1 = ob.box
        c0 = left + min(w - 1, max(0, int(x0 * w)))
        c1 = left + min(w - 1, max(0, math.ceil(x1 * w) - 1))
        r0 = top + min(h // 2 - 1, max(0, int(y0 * h / 2)))
        r1 = top + min(h // 2 - 1, max(0, math.ceil(y1 * h / 2) - 1))
        c1, r1 = max(c1, c0 + 1), max(r1, r0 + 1)  # at least a corner pair, so a far object still shows
        for r in (r0, r1):
            row = overlay.setdefault(r, {})
            for c in range(c0 + 1, c1):
                row[c] = "─"
        for r in range(r0 + 1, r1):
            overlay.setdefault(r, {}).update({c0: "│", c1: "│"})
        overlay[r0].update({c0: "┌", c1: "┐"})
        overlay[r1].update({c0: "└", c1: "┘"})
        label = str(number)
        for k, ch in enumerate(label):
            if c0 + 1 + k < c1:
                overlay[r0][c0 + 1 + k] = ch
    for r, marks in overlay.items():
        if not 0 <= r < len(strips):
            continue
        cells = [(ch, seg.style) for seg in strips[r] for ch in seg.text]
        for c, ch in marks.items():
            if 0 <= c < len(cells):
                cells[c] = (ch, BOX_STYLE)
        segments: list[Segment] = []
        start = 0
        for k in range(1, len(cells) + 1):  # one segment per run of equal style
            if k == len(cells) or cells[k][1] != cells[start][1]:
                segments.append(Segment("".join(ch for ch, _ in cells[start:k]), cells[start][1]))
                start = k
        strips[r] = Strip(segments, cols)


def side(bearing: float) -> str:
    """Bearing in words: degrees and left / right / ahead."""
    deg = math.degrees(bearing)
    return "ahead" if abs(deg) < 2.5 else f"{abs(deg):.0f}° {'left' if deg > 0 else 'right'}"


class DepthLegend(Static):
    """The colour scale with tick labels in metres, and the invalid-pixel colour."""

    DEFAULT_CSS = """
    DepthLegend { height: 2; width: 1fr; }
    """

    def __init__(self, *, max_range: float = 3.0, colormap: str = "grey", **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.max_range = max_range
        self.colormap = colormap

    def render(self) -> Text:
        table = colour_table(self.colormap)
        width = max(10, min(self.size.width - 12, 64))
        bar = Text()
        for i in range(width):
            level = round(i * (LEVELS - 1) / max(1, width - 1))
            r, g, b = (int(v) for v in table[level])
            bar.append(" ", style=f"on rgb({r},{g},{b})")
        r, g, b = (int(v) for v in table[INVALID])
        bar.append("  ")
        bar.append("  ", style=f"on rgb({r},{g},{b})")
        bar.append(" none")
        labels = [" "] * width
        ticks = 4
        for k in range(ticks + 1):
            label = f"{self.max_range * k / ticks:.1f}" + ("m" if k == ticks else "")
            pos = round(k * (width - 1) / ticks)
            # first label starts at the left end, last ends at the right end, the others are centred
            start = 0 if k == 0 else pos - len(label) + 1 if k == ticks else pos - len(label) // 2
            start = max(0, min(width - len(label), start))
            labels[start : start + len(label)] = list(label)
        return Text.assemble(bar, "\n", "".join(labels))


class NearestWarning(Static):
    """The nearest obstacle's distance; a warning style when it is closer than the threshold."""

    DEFAULT_CSS = """
    NearestWarning { height: 1; width: 1fr; }
    NearestWarning.-near { background: $error; color: $text; text-style: bold; }
    """

    def __init__(self, *, threshold: float = 0.3, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.threshold = threshold
        self.nearest: float | None = None
        self.has_map = False
        self.obstacles: tuple[ObstacleMark, ...] = ()
        self._shown: str | None = None

    def show(self, nearest: float | None, *, has_map: bool = True, obstacles: tuple[ObstacleMark, ...] = ()) -> None:
        """Update with the newest map's nearest-obstacle distance (m) and its obstacles (if it lists them)."""
        near = nearest is not None and nearest < self.threshold
        self.set_class(near, "-near")
        self.nearest, self.has_map, self.obstacles = nearest, has_map, obstacles
        shown = self.render()
        if shown != self._shown:  # repaint only when the words change (two decimals: not with every map)
            self._shown = shown
            self.refresh()

    def render(self) -> str:
        if not self.has_map:
            return "nearest obstacle: no map"
        listed = "  ".join(
            f"{k} {ob.distance_m:.2f} m {side(ob.bearing_rad)}" for k, ob in enumerate(self.obstacles, start=1)
        )
        if self.nearest is None:
            return f"obstacles: {listed}" if listed else "nearest obstacle: none in view"
        if self.nearest < self.threshold:
            head = f"⚠ OBSTACLE {self.nearest:.2f} m AHEAD (< {self.threshold:.2f} m)"
        else:
            head = f"nearest obstacle: {self.nearest:.2f} m"
        return f"{head} · {listed}" if listed else head


SUBTITLE_PERIOD = 0.5
"""s. How often the depth panel's border follows the map number and valid share."""


class DepthPanel(Vertical):
    """Map, legend and warning stacked: the console's left panel."""

    DEFAULT_CSS = """
    DepthPanel { height: 1fr; }
    """

    def __init__(
        self, *, max_range: float = 3.0, colormap: str = "grey", near_warning: float = 0.3, **kwargs: object
    ) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self.image = DepthImage(max_range=max_range, colormap=colormap)
        self.legend = DepthLegend(max_range=max_range, colormap=colormap)
        self.warning = NearestWarning(threshold=near_warning)
        self._subtitle_at = -math.inf
        self._subtitle_calibrated: bool | None = None

    def compose(self) -> ComposeResult:
        yield self.image
        yield self.warning
        yield self.legend

    def show(self, frame: DepthFrame, now: float | None = None) -> None:
        """Draw a new map; the border says how much of it is valid and whether depth is calibrated.

        The border's map number and valid share follow at most every ``SUBTITLE_PERIOD`` (``now``, s, default
        the monotonic clock): a new border repaints the whole panel, at about a third of the cost of drawing
        the map itself. A change of calibration shows at once.
        """
        self.image.update_map(frame)
        self.warning.show(frame.nearest, obstacles=frame.obstacles)
        now = time.monotonic() if now is None else now
        if frame.calibrated != self._subtitle_calibrated or now - self._subtitle_at >= SUBTITLE_PERIOD:
            self._subtitle_at, self._subtitle_calibrated = now, frame.calibrated
            subtitle = f"map {frame.seq}"
            if frame.valid_fraction is not None:
                subtitle += f" · {frame.valid_fraction:.0%} valid"
            if not frame.calibrated:
                subtitle += " · UNCALIBRATED: nominal f, B"
            self.border_subtitle = subtitle

    def clear(self) -> None:
        """No map (robot offline)."""
        self.warning.show(None, has_map=False)
