"""Disparity to metric depth and the nearest obstacle ahead (Sec. V-D).

Depth of a rectified pair: ``Z = f B / d`` with f the rectified focal length (px), B the baseline (m) and d
the disparity (px). Disparities here are OpenCV's fixed point (16 per px, CV_16S).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from common.mapcodec import Nearest
from robot_edge.vision.stereo import DISPARITY_SCALE


def disparity_to_depth(
    disparity: NDArray[np.int16], focal_px: float, baseline_m: float, min_disparity: int = 0
) -> NDArray[np.float32]:
    """Z = f B / d in metres (float32); NaN where the pixel is invalid (below ``min_disparity``) or d <= 0."""
    d = disparity.astype(np.float32) / np.float32(DISPARITY_SCALE)
    invalid = (disparity < DISPARITY_SCALE * min_disparity) | (disparity <= 0)
    with np.errstate(divide="ignore"):
        z = np.float32(focal_px * baseline_m) / d
    z[invalid] = np.nan
    return z


@dataclass(frozen=True, slots=True)
class ForwardWindow:
    """The part of the left eye image in which obstacles count, as fractions of its width and height."""

    x0: float = 0.25
    x1: float = 0.75
    y0: float = 0.15
    y1: float = 0.85

    def slices(self, height: int, width: int) -> tuple[slice, slice]:
        """(rows, columns) of the window in an image of ``height`` x ``width`` px (never empty)."""
        r0, r1 = int(self.y0 * height), max(int(self.y0 * height) + 1, round(self.y1 * height))
        c0, c1 = int(self.x0 * width), max(int(self.x0 * width) + 1, round(self.x1 * width))
        return slice(r0, min(r1, height)), slice(c0, min(c1, width))


def nearest_obstacle(
    disparity: NDArray[np.int16],
    focal_px: float,
    baseline_m: float,
    window: ForwardWindow,
    min_pixels: int,
    min_disparity: int = 0,
) -> Nearest | None:
    """The nearest obstacle in the forward window, or None if fewer than ``min_pixels`` pixels there hold a
    positive disparity.

    Its distance is that of the ``min_pixels``-th largest disparity in the window: the nearest distance at or
    within which at least ``min_pixels`` pixels lie. A handful of wrong matches (which block matching makes on
    plain texture and noise, Sec. V-D) therefore cannot raise a false alarm, while any surface that fills a
    ``min_pixels`` patch can. Its position is the median column and row (px, full left image) of those pixels.
    """
    rows, cols = window.slices(*disparity.shape)
    patch = disparity[rows, cols]
    lo = max(1, DISPARITY_SCALE * min_disparity)  # d <= 0 is infinitely far: no obstacle
    # A histogram of the window's disparities (OpenCV's are small non-negative integers in 1/16 px) finds the
    # min_pixels-th largest in one pass, without sorting or boolean indexing.
    values = np.clip(patch, 0, None).ravel()
    counts = np.bincount(values)
    counts[:lo] = 0
    from_top = np.cumsum(counts[::-1])
    if from_top.size == 0 or from_top[-1] < min_pixels:
        return None
    kth = int(counts.size - 1 - np.searchsorted(from_top, min_pixels))
    near = patch >= kth
    distance = focal_px * baseline_m * DISPARITY_SCALE / kth
    return Nearest(
        distance_m=float(distance),
        x=_median_index(np.count_nonzero(near, axis=0)) + cols.start,
        y=_median_index(np.count_nonzero(near, axis=1)) + rows.start,
    )


def _median_index(counts: NDArray[np.intp]) -> float:
    """np.median of the indices i repeated counts[i] times (the median column or row of a mask), from the
    histogram alone: cheaper than listing the pixels with np.nonzero."""
    cumulative = np.cumsum(counts)
    n = int(cumulative[-1])
    lower = int(np.searchsorted(cumulative, (n - 1) // 2, side="right"))  # index of sorted element (n-1)//2
    upper = int(np.searchsorted(cumulative, n // 2, side="right"))  # and of element n//2
    return (lower + upper) / 2.0
