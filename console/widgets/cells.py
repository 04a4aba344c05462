"""Half-block cell strips shared by the depth and camera views.

Each terminal cell shows two pixels stacked: the upper half block "▀" in the foreground colour of the top pixel on
the background colour of the bottom one. A view reduces its image to one integer code per (top, bottom) pixel pair
and a style per code; :func:`pair_strips` lays the codes out, centred, merging runs of equal cells into one segment
(tens per row, not hundreds), with the run boundaries of all rows found in one vectorised pass so that Python takes
one step per run, and that step a dictionary look-up of a segment made before.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from rich.segment import Segment
from rich.style import Style
from textual.filter import ANSIToTruecolor, LineFilter
from textual.geometry import Size
from textual.strip import Strip
from textual.widget import Widget

HALF_BLOCK = "▀"


SEGMENT_CACHE_LIMIT = 1 << 16
"""Segments a view keeps for reuse (see :func:`pair_strips`); past this the cache starts again."""


def pair_strips(
    pairs: NDArray[np.integer],
    cols: int,
    rows: int,
    style_of: Callable[[int], Style],
    segments: dict[int, Segment] | None = None,
) -> list[Strip]:
    """``rows`` strips of ``cols`` cells with the (h/2, w) cell codes ``pairs`` (at most 47 bits) centred in them.

    ``segments`` keeps the run segments for reuse between pictures, keyed by code and run length: a noisy depth
    map has about a thousand runs a picture but few distinct (code, length) pairs, and making a segment costs
    several times looking one up. The caller owns it and must clear it when ``style_of`` changes.
    """
    half_h, w = pairs.shape
    left = (cols - w) // 2
    top = (rows - half_h) // 2
    pad_left = [Segment(" " * left)] if left else []
    pad_right_n = cols - w - left
    pad_right = [Segment(" " * pad_right_n)] if pad_right_n else []
    blank = Strip([Segment(" " * cols)], cols)
    strips = [blank] * top
    if segments is None or len(segments) > SEGMENT_CACHE_LIMIT:
        segments = {} if segments is None else segments
        segments.clear()
    codes = pairs.astype(np.int64)
    change = np.ones(codes.shape, dtype=bool)
    change[:, 1:] = codes[:, 1:] != codes[:, :-1]
    flat_starts = np.flatnonzero(change)  # run starts of all rows, row-major
    rows_of = flat_starts // max(w, 1)
    ends = np.empty_like(flat_starts)
    ends[:-1] = flat_starts[1:]
    ends[-1:] = codes.size
    row_ends = (rows_of + 1) * w
    lengths = np.minimum(ends, row_ends) - flat_starts  # a run ends at its row's end at the latest
    keys = ((codes.reshape(-1)[flat_starts] << 16) | lengths).tolist()
    bounds = np.searchsorted(rows_of, np.arange(half_h + 1)).tolist()
    get = segments.get
    for r in range(half_h):
        row = list(pad_left)
        for key in keys[bounds[r] : bounds[r + 1]]:
            seg = get(key)
            if seg is None:
                seg = segments[key] = Segment(HALF_BLOCK * (key & 0xFFFF), style_of(key >> 16))
            row.append(seg)
        row.extend(pad_right)
        strips.append(Strip(row, cols))
    strips.extend([blank] * (rows - len(strips)))
    return strips


class CellCanvas(Widget):
    """A Line API widget that shows strips laid out once per picture and size (the depth and camera views).

    Subclasses implement :meth:`_layout` (fill ``_strips`` for ``size``; ``_laid_out_for`` remembers for what)."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)  # type: ignore[arg-type]
        self._strips: list[Strip] = []
        self._laid_out_for: tuple[int, int, int] | None = None

    def _layout(self, size: Size) -> None:
        raise NotImplementedError

    def on_resize(self) -> None:
        # The compositor may already have painted this size from the old strips: lay out anew and repaint
        # (a single picture, as a scripted or stalled feed gives, would otherwise stay blank after a resize).
        self._laid_out_for = None
        self._layout(self.size)
        self.refresh()

    def get_line_filters(self) -> Sequence[LineFilter]:
        """The app's line filters less the ANSI-to-truecolour one: every colour here is RGB already, so it would
        change nothing, yet it remakes each of a picture's thousand-odd segments at every draw, through a style
        cache (1,024 entries) that a depth map's 1,089 colour pairs overflow. It was most of the depth view's
        drawing time (docs/benchmarks.md, Console). Filters that do change RGB (monochrome, dim) stay."""
        return [f for f in super().get_line_filters() if not isinstance(f, ANSIToTruecolor)]

    def render_line(self, y: int) -> Strip:
        if y < len(self._strips):
            return self._strips[y]
        return Strip.blank(self.size.width, self.rich_style)
