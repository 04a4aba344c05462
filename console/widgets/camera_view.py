"""The camera view: what the robot sees (Fig. 7A), beside or under the depth map.

Two ways to draw the pixels:

- colour half-block cells (any terminal; the default): each cell is two pixels stacked, "▀" in the top pixel's
  colour on the bottom pixel's, at the panel's size with the aspect kept (the same geometry as the depth view,
  :func:`console.widgets.depth_view.fit_size`). Colours are cut to 5 bits a channel so runs of equal cells merge
  into one segment and styles are cached;
- the terminal's graphics protocol (Kitty's, or Sixel: Sixel also covers iTerm2 3.3 and later, WezTerm, foot,
  xterm -ti vt340) through the textual-image library, detected once at start by :func:`detect_graphics` (it must
  query the terminal before Textual takes it over); ``tetra console --camera-view cells|kitty|sixel`` forces one.

Either way the panel marks the nearest obstacle (from the map of the same frame, else the newest map), can tint
the near pixels of the image from that map (the "overlay" layout: pixels nearer than ``tint_range`` turn red in
proportion to their nearness), and shows the image's sequence, rate, age, codec, quality and size. An image older
than ``stale_after`` (or 2.5 periods of the rate the edge says it sends at, if longer) is drawn dimmed with
"STALE" and the reason (the camera disconnected, the robot offline), never as live.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray
from rich.color import Color
from rich.segment import Segment
from rich.style import Style
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.geometry import Size
from textual.strip import Strip
from textual.widget import Widget
from textual.widgets import Static

from common.imagemsg import FLAG_SCALED, LAYOUT_STEREO_RAW
from console.image_link import ImageFrame
from console.widgets.cells import CellCanvas, pair_strips
from console.widgets.depth_view import fit_size, resample_index
from console.widgets.marker import draw_marker

LAYOUTS: Final = ("depth", "camera", "side", "overlay")
"""The console's views, in the order the ``v`` key steps through them: depth only, camera only, both side by side
(Fig. 7), the camera with the near pixels tinted from the depth map."""
VIEW_MODES: Final = ("auto", "cells", "kitty", "sixel")
"""``--camera-view``: detect, or force half-block cells or one graphics protocol."""
TINT_RGB: Final = np.array([255.0, 40.0, 40.0], np.float32)
"""The overlay's colour for near pixels."""
_STYLE_CACHE_LIMIT: Final = 65536


def detect_graphics(mode: str = "auto") -> str | None:
    """The graphics protocol to draw the camera with: "kitty", "sixel", or None (half-block cells).

    ``auto`` asks textual-image what the terminal supports (it queries the terminal: call this before the app
    starts); without a terminal or the library, cells. ``kitty``/``sixel`` force that protocol, ``cells`` cells.
    """
    if mode not in VIEW_MODES:
        raise ValueError(f"camera view {mode!r}: allowed values are {', '.join(VIEW_MODES)}")
    if mode == "cells":
        return None
    try:
        from textual_image import renderable
        from textual_image import widget as _widget  # noqa: F401  (measures the cell size while it still can)
    except Exception:  # not installed, or the terminal query failed
        if mode != "auto":
            raise
        return None
    if mode != "auto":
        return mode
    if renderable.Image is renderable.TGPImage:
        return "kitty"
    if renderable.Image is renderable.SixelImage:
        return "sixel"
    return None


@dataclass(frozen=True, slots=True)
class DepthHint:
    """What the camera view takes from a map: depth for the tint and the nearest obstacle for the marker."""

    sequence: int
    depth: NDArray[np.float32]
    """m, NaN invalid, the map's own resolution."""
    nearest_m: float | None
    nearest_xy: tuple[float, float] | None
    """px of the full-resolution left eye."""
    eye_width: int
    """px, the full-resolution eye width (map width x downsample)."""

    @classmethod
    def of_map(cls, frame: Any) -> DepthHint:
        """From a :class:`console.link.MapFrame` (its header and depth)."""
        h = frame.header
        found = math.isfinite(h.nearest_m)
        return cls(
            sequence=h.sequence,
            depth=frame.depth,
            nearest_m=h.nearest_m if found else None,
            nearest_xy=(h.nearest_x, h.nearest_y) if found else None,
            eye_width=h.width * h.downsample,
        )

    @property
    def marker_in_map(self) -> tuple[float, float] | None:
        """The nearest obstacle in the map's own pixels (for the depth view's marker)."""
        if self.nearest_xy is None:
            return None
        k = self.eye_width / self.depth.shape[1]
        return self.nearest_xy[0] / k, self.nearest_xy[1] / k


def image_marker(hint: DepthHint | None, frame: ImageFrame) -> tuple[float, float] | None:
    """The nearest obstacle in the image's pixels (the left eye's position, scaled to a shrunk image)."""
    if hint is None or hint.nearest_xy is None:
        return None
    x, y = hint.nearest_xy
    h = frame.header
    eye_width = h.width // 2 if h.layout == LAYOUT_STEREO_RAW else h.width
    scale = eye_width / hint.eye_width if (h.flags & FLAG_SCALED or h.layout == LAYOUT_STEREO_RAW) else 1.0
    return x * scale, y * scale


def tint_near(rgb: NDArray[np.uint8], depth: NDArray[np.floating], tint_range: float) -> NDArray[np.uint8]:
    """``rgb`` with the pixels nearer than ``tint_range`` (m) blended towards red, up to 65 % at 0 m; ``depth`` is
    resampled (nearest) to the image's size, and the left eye's half of a side-by-side image gets it."""
    height, width = rgb.shape[:2]
    dh, dw = depth.shape
    target_w = width if dw * 1.5 >= width else width // 2  # a side-by-side image: the map covers the left half
    ys, xs = resample_index(dh, dw, target_w, height)
    d = np.asarray(depth, np.float32)[np.ix_(ys, xs)]
    with np.errstate(invalid="ignore"):
        alpha = np.where(np.isfinite(d) & (d > 0) & (d < tint_range), 0.65 * (1.0 - d / tint_range), 0.0)
    out = rgb.astype(np.float32)
    part = out[:, :target_w]
    part += alpha[..., None].astype(np.float32) * (TINT_RGB - part)
    return np.clip(out, 0, 255).astype(np.uint8)


def dim(rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """A stale image: grey at a third of its brightness, so it can never pass for live."""
    grey = rgb.astype(np.float32).mean(axis=-1, keepdims=True) * 0.35
    return np.repeat(grey, 3, axis=-1).astype(np.uint8)


class CellStyles:
    """Styles of (top, bottom) 15-bit colour pairs, made on first use (bounded)."""

    def __init__(self) -> None:
        self._cache: dict[int, Style] = {}

    def __getitem__(self, pair: int) -> Style:
        style = self._cache.get(pair)
        if style is None:
            if len(self._cache) >= _STYLE_CACHE_LIMIT:
                self._cache.clear()
            top, bottom = pair >> 15, pair & 0x7FFF
            style = Style(color=_colour(top), bgcolor=_colour(bottom))
            self._cache[pair] = style
        return style


def _colour(code: int) -> Color:
    return Color.from_rgb(((code >> 10) & 31) * 8 + 4, ((code >> 5) & 31) * 8 + 4, (code & 31) * 8 + 4)


def rgb_strips(
    rgb: NDArray[np.uint8],
    cols: int,
    rows: int,
    styles: CellStyles,
    marker: tuple[float, float] | None = None,
    segments: dict[int, Segment] | None = None,
) -> list[Strip]:
    """The image as ``rows`` strips of ``cols`` half-block cells, centred, aspect kept; ``marker`` (image px) is
    drawn as a crosshair of pixels at the cell scale, so it stays visible however small the panel."""
    height, width = rgb.shape[:2]
    w, h = fit_size((height, width), cols, rows)
    if w == 0:
        return []
    ys, xs = resample_index(height, width, w, h)
    px = np.array(rgb[np.ix_(ys, xs)])
    if marker is not None:
        draw_marker(px, marker[0] * w / width, marker[1] * h / height, radius=max(2, min(w, h) // 12))
    q = (px >> 3).astype(np.int64)
    code = (q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]
    pairs = (code[0::2] << 15) | code[1::2]
    return pair_strips(pairs, cols, rows, styles.__getitem__, segments)


class CameraCells(CellCanvas):
    """The image in half-block cells (Line API: strips prepared once per image and size)."""

    DEFAULT_CSS = """
    CameraCells { width: 1fr; height: 1fr; }
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._styles = CellStyles()
        self._segments: dict[int, Segment] = {}
        """Run segments kept between images (console/widgets/cells.py)."""
        self._rgb: NDArray[np.uint8] | None = None
        self._marker: tuple[float, float] | None = None
        self.frames_drawn = 0
        """Images laid out for display."""

    def set_image(self, rgb: NDArray[np.uint8] | None, marker: tuple[float, float] | None) -> None:
        """Show ``rgb`` (None: nothing) with the nearest-obstacle ``marker`` (image px, or None)."""
        self._rgb, self._marker = rgb, marker
        self._laid_out_for = None
        self._layout(self.size)
        self.refresh()

    def _layout(self, size: Size) -> None:
        rgb = self._rgb
        if rgb is None or size.width < 1 or size.height < 1:
            self._strips = []
            return
        key = (size.width, size.height, id(rgb))
        if key == self._laid_out_for:
            return
        self._laid_out_for = key
        self._strips = rgb_strips(rgb, size.width, size.height, self._styles, self._marker, self._segments)
        self.frames_drawn += 1


def graphics_widget(protocol: str) -> Widget:
    """textual-image's widget for ``protocol`` ("kitty" or "sixel")."""
    from textual_image.widget import SixelImage, TGPImage

    cls = TGPImage if protocol == "kitty" else SixelImage
    widget: Widget = cls(id="camera-pixels")
    widget.styles.width = "1fr"
    widget.styles.height = "1fr"
    return widget


class CameraInfo(Static):
    """One line under the image: sequence, rate, age, codec, size; or why the feed is stale."""

    DEFAULT_CSS = """
    CameraInfo { height: 1; width: 1fr; }
    CameraInfo.-stale { background: $error; color: $text; text-style: bold; }
    """

    def __init__(self, text: str, **kwargs: Any) -> None:
        super().__init__(text, **kwargs)
        self._said = text

    def say(self, text: str) -> None:
        """Show ``text`` if it is new. One row whatever it says: no layout (that would re-render the whole
        screen at every status update, console/widgets/status.py)."""
        if text != self._said:
            self._said = text
            self.update(text, layout=False)


class CameraPanel(Vertical):
    """The camera image and its info line; :meth:`show` a new image, :meth:`tick` to age it."""

    DEFAULT_CSS = """
    CameraPanel { height: 1fr; }
    """

    def __init__(self, *, graphics: str | None = None, stale_after: float = 1.0, tint_range: float = 1.0,
                 **kwargs: Any) -> None:  # fmt: skip
        super().__init__(**kwargs)
        self.graphics = graphics
        self.stale_after = stale_after
        self.tint_range = tint_range
        self.overlay = False
        """Tint the near pixels from the depth map (the "overlay" layout)."""
        self.cells = CameraCells(id="camera-cells")
        self.pixels: Widget | None = graphics_widget(graphics) if graphics else None
        self.info = CameraInfo("camera: no image yet")
        self.frame: ImageFrame | None = None
        self.stale = False
        self.images_shown = 0
        self._maps: OrderedDict[int, DepthHint] = OrderedDict()
        self._drawn_key: tuple[int, bool, bool, int | None] | None = None
        self._reason = ""

    def compose(self) -> ComposeResult:
        yield self.pixels if self.pixels is not None else self.cells
        yield self.info

    # -- inputs --------------------------------------------------------------------------------------------
    def note_map(self, hint: DepthHint) -> None:
        """Remember a map (the last 32, by sequence) to pair with the image of the same frame."""
        self._maps[hint.sequence] = hint
        while len(self._maps) > 32:
            self._maps.popitem(last=False)
        if self.frame is not None and (self.overlay or self._drawn_key is None or self._drawn_key[3] is None):
            self._draw()

    def show(self, frame: ImageFrame) -> None:
        """A new image (newest only)."""
        self.frame = frame
        self.stale = False
        self.images_shown += 1
        self._draw()

    def set_overlay(self, on: bool) -> None:
        """Switch the depth tint on or off and redraw."""
        self.overlay = on
        self._drawn_key = None
        if self.frame is not None:
            self._draw()

    def tick(self, now: float, *, age: float | None, rate: float, camera_connected: bool | None,
             robot_alive: bool) -> None:  # fmt: skip
        """Refresh the info line and the stale mark: ``age`` s since the newest image arrived, ``rate`` Hz
        received, ``camera_connected`` from the robot's state (None if unknown)."""
        frame = self.frame
        limit = self.stale_after
        if frame is not None and frame.header.rate > 0:
            limit = max(limit, 2.5 / frame.header.rate)
        stale = frame is not None and (age is None or age > limit or not robot_alive)
        if not robot_alive:
            reason = "robot offline"
        elif camera_connected is False:
            reason = "camera disconnected"
        else:
            reason = "no image arriving"
        if stale != self.stale or reason != self._reason:
            self.stale, self._reason = stale, reason
            if frame is not None:
                self._draw()
        self.info.set_class(stale or (frame is None and camera_connected is False), "-stale")
        self.set_class(stale, "-stale")
        if frame is None:
            self.info.say("camera: camera disconnected" if camera_connected is False else "camera: no image yet")
            return
        h = frame.header
        if stale:
            text = f"STALE: no image for {age if age is not None else math.inf:.1f} s ({reason}); last {h.sequence}"
        else:
            latency = f" · {frame.latency * 1e3:.0f} ms" if frame.latency is not None else ""
            text = (f"img {h.sequence} · {rate:.1f}/{h.rate:g} fps · age {age or 0.0:.2f} s{latency}"
                    + (" · REDUCED by the link" if h.reduced else ""))  # fmt: skip
        self.info.say(text)

    # -- drawing -----------------------------------------------------------------------------------------
    def _hint_for(self, frame: ImageFrame) -> DepthHint | None:
        hint = self._maps.get(frame.header.sequence)
        if hint is None and self._maps:
            hint = next(reversed(self._maps.values()))  # not arrived (or lost): the newest map
        return hint

    def _draw(self) -> None:
        frame = self.frame
        if frame is None:
            return
        hint = self._hint_for(frame)
        key = (id(frame), self.overlay, self.stale, None if hint is None else hint.sequence)
        if key == self._drawn_key:
            return
        self._drawn_key = key
        rgb = frame.rgb
        if self.overlay and hint is not None:
            rgb = tint_near(rgb, hint.depth, self.tint_range)
        if self.stale:
            rgb = dim(rgb)
        marker = None if self.stale else image_marker(hint, frame)  # an old obstacle position is no guide
        paired = hint is not None and hint.sequence == frame.header.sequence
        h = frame.header
        subtitle = f"{h.codec_name} q{h.quality} {frame.size / 1e3:.1f} kB {h.width}x{h.height}"
        self.border_subtitle = subtitle + (" + its map" if paired else "") + (" · depth tint" if self.overlay else "")
        if self.pixels is not None:
            from PIL import Image

            if marker is not None:
                rgb = np.array(rgb)
                draw_marker(rgb, marker[0], marker[1], radius=max(4, rgb.shape[1] // 40))
            self.pixels.image = Image.fromarray(rgb)  # type: ignore[attr-defined]
        else:
            self.cells.set_image(rgb, marker)
