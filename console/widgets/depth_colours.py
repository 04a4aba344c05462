"""Colour scales for the depth map: grey (near = bright, paper Fig. 7) and turbo (perceptual).

Depths are quantised to ``LEVELS`` steps so the terminal renderer can cache one style per pair of
colours; the last entry of every table is the colour of invalid pixels (no disparity), kept neutral and
distinct from the scale so the operator never reads a hole as near or far.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

LEVELS: Final = 32
"""Number of colour steps between 0 m and the far end of the scale."""
INVALID: Final = LEVELS
"""Index of the invalid-pixel colour in every table."""


def _turbo(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Google's turbo colour map, polynomial approximation (Mikhailov 2019), x in [0, 1] -> RGB in [0, 1]."""
    r = 0.13572138 + x * (4.61539260 + x * (-42.66032258 + x * (132.13108234 + x * (-152.94239396 + x * 59.28637943))))
    g = 0.09140261 + x * (2.19418839 + x * (4.84296658 + x * (-14.18503333 + x * (4.27729857 + x * 2.82956604))))
    b = 0.10667330 + x * (12.64194608 + x * (-60.58204836 + x * (110.36276771 + x * (-89.90310912 + x * 27.34824973))))
    return np.clip(np.stack([r, g, b], axis=-1), 0.0, 1.0)


def colour_table(name: str) -> NDArray[np.uint8]:
    """``(LEVELS + 1, 3)`` RGB table: index 0 is nearest, LEVELS - 1 farthest, LEVELS invalid."""
    t = np.linspace(0.0, 1.0, LEVELS)
    if name == "grey":
        # near = light (Fig. 7); the far end stays a visible dark grey, not black, so the map edge shows
        grey = np.round(235.0 - t * (235.0 - 40.0))
        rgb = np.stack([grey, grey, grey], axis=-1)
        invalid = np.array([[20.0, 40.0, 70.0]])  # dark blue: outside the grey scale
    elif name == "turbo":
        rgb = np.round(_turbo(1.0 - t) * 255.0)  # near = red end, far = blue end
        invalid = np.array([[60.0, 60.0, 60.0]])  # neutral grey: outside the turbo hues
    else:
        raise ValueError(f"colour map {name!r}: allowed values are grey, turbo")
    return np.vstack([rgb, invalid]).astype(np.uint8)


def quantise(depth: NDArray[np.floating], max_range: float) -> NDArray[np.uint8]:
    """Depth (m, NaN/inf/<=0 invalid) -> colour index: 0 at 0 m ... LEVELS - 1 at and beyond ``max_range``."""
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    scaled = np.where(valid, d, 0.0) * np.float32((LEVELS - 1) / max_range)
    index = np.minimum(np.round(scaled), LEVELS - 1).astype(np.uint8)
    index[~valid] = INVALID
    return index


def level_depth(level: int, max_range: float) -> float:
    """m. Depth at the centre of colour step ``level`` (for the legend)."""
    return level * max_range / (LEVELS - 1)
