"""Synthetic rectified stereo pairs with a known disparity everywhere (for tests, benchmarks and replay).

A scene is a stack of fronto-parallel or slanted textured layers seen by an ideal rectified pair: each layer
has a mask in the left image and a disparity that may vary with the row (a ground plane). The right image
samples each layer's texture at ``x + d`` (sub-pixel, bilinear), the nearest layer winning, so the left image's
true disparity and its occlusions are known exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


def texture(
    height: int, width: int, rng: np.random.Generator, *, octaves: int = 4, contrast: float = 1.0
) -> NDArray[np.float32]:
    """A multi-scale random texture in [0, 255] (float32): sums of upsampled noise, like natural surfaces."""
    out = np.zeros((height, width), np.float32)
    for octave in range(octaves):
        step = 2**octave
        small = rng.standard_normal((height // step + 2, width // step + 2)).astype(np.float32)
        grown = np.asarray(cv2.resize(small, (width + 2 * step, height + 2 * step), interpolation=cv2.INTER_CUBIC),
                           np.float32)  # fmt: skip
        out += grown[step : step + height, step : step + width] / np.float32(1.0 + octave)
    out = (out - out.mean()) / (out.std() + 1e-6)
    return np.asarray(np.clip(128.0 + 40.0 * contrast * out, 0, 255), np.float32)


@dataclass(frozen=True)
class Layer:
    """One surface: where it is in the left image and its disparity (px) per row."""

    mask: NDArray[np.bool_]
    """(H, W) bool: pixels of the left image this layer covers (if nothing nearer covers them)."""
    disparity: NDArray[np.float32]
    """(H,) px: disparity of the layer on each row (constant for a fronto-parallel plane)."""
    texture: NDArray[np.float32]
    """(H, W + margin) texture in left-image coordinates (margin >= the largest disparity)."""


@dataclass(frozen=True)
class StereoScene:
    """A rendered pair and its truth."""

    left: NDArray[np.uint8]
    """(H, W) grey left image."""
    right: NDArray[np.uint8]
    """(H, W) grey right image."""
    disparity: NDArray[np.float32]
    """(H, W) px: true disparity of every left pixel."""
    visible: NDArray[np.bool_]
    """(H, W): left pixels also visible in the right image (not occluded, not outside it)."""

    def merged(self, bgr: bool = True) -> NDArray[np.uint8]:
        """The side-by-side frame the camera would deliver (BGR or grey)."""
        m = np.hstack([self.left, self.right])
        return np.asarray(cv2.cvtColor(m, cv2.COLOR_GRAY2BGR), np.uint8) if bgr else m


def render(layers: list[Layer], height: int, width: int, noise: float = 0.0, seed: int = 0) -> StereoScene:
    """Render ``layers`` (listed far to near) into a pair; ``noise`` is the std of added pixel noise (grey levels)."""
    rng = np.random.default_rng(seed)
    left = np.zeros((height, width), np.float32)
    right = np.zeros((height, width), np.float32)
    truth = np.zeros((height, width), np.float32)
    layer_left = np.full((height, width), -1, np.int32)
    layer_right = np.full((height, width), -1, np.int32)
    xs = np.arange(width, dtype=np.float32)[None, :].repeat(height, 0)
    ys = np.arange(height, dtype=np.float32)[:, None].repeat(width, 1)
    for i, layer in enumerate(layers):  # far to near: nearer layers overwrite
        d = layer.disparity.astype(np.float32)[:, None]
        left = np.where(layer.mask, layer.texture[:, :width], left)
        truth = np.where(layer.mask, np.broadcast_to(d, (height, width)), truth)
        layer_left[layer.mask] = i
        # right pixel x' shows the layer point at left x = x' + d, if the layer covers that left pixel
        src_x = xs + d
        sample = cv2.remap(layer.texture, src_x, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        covered = cv2.remap(layer.mask.astype(np.uint8), np.round(src_x), ys, cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)  # fmt: skip
        right = np.where(covered, sample, right)
        layer_right[covered] = i
    # a left pixel is visible in the right image if the right pixel it lands on shows its layer
    target = np.round(xs - truth).astype(np.int32)
    inside = (target >= 0) & (target < width)
    visible = np.zeros((height, width), bool)
    rows = ys.astype(np.int32)
    visible[inside] = layer_right[rows[inside], target[inside]] == layer_left[inside]
    if noise > 0:
        left += rng.normal(0, noise, left.shape).astype(np.float32)
        right += rng.normal(0, noise, right.shape).astype(np.float32)
    return StereoScene(
        left=np.clip(left, 0, 255).round().astype(np.uint8),
        right=np.clip(right, 0, 255).round().astype(np.uint8),
        disparity=truth,
        visible=visible,
    )


def obstacle_scene(
    height: int = 240,
    width: int = 320,
    *,
    seed: int = 0,
    background: float = 6.0,
    ground: tuple[float, float] = (8.0, 24.0),
    boxes: tuple[tuple[int, int, int, int, float], ...] = ((120, 70, 90, 100, 32.0), (40, 150, 40, 40, 45.5)),
    noise: float = 2.0,
    plain_box: bool = False,
) -> StereoScene:
    """A textured far wall, a ground plane in the lower half whose disparity grows towards the camera, and
    box obstacles ``(x, y, w, h, disparity px)``. ``plain_box`` makes the first box's face textureless
    except for its outline (a plain surface, where block matching leaves holes)."""
    rng = np.random.default_rng(seed)
    margin = 96
    layers = [
        Layer(np.ones((height, width), bool), np.full(height, background, np.float32),
              texture(height, width + margin, rng)),
    ]  # fmt: skip
    horizon = height // 2
    g = np.full(height, background, np.float32)
    g[horizon:] = np.linspace(ground[0], ground[1], height - horizon, dtype=np.float32)
    mask = np.zeros((height, width), bool)
    mask[horizon:] = True
    layers.append(Layer(mask, g, texture(height, width + margin, rng)))
    for i, (x, y, w, h, d) in enumerate(boxes):
        m = np.zeros((height, width), bool)
        m[y : y + h, x : x + w] = True
        tex = texture(height, width + margin, rng)
        if plain_box and i == 0:
            # a flat grey face with a dark 3 px outline: only the outline has texture to match
            face = np.full_like(tex, 150.0)
            yy, xx = np.mgrid[0:height, 0 : width + margin]
            rim = (yy >= y) & (yy < y + h) & (xx >= x) & (xx < x + w)
            inner = (yy >= y + 3) & (yy < y + h - 3) & (xx >= x + 3) & (xx < x + w - 3)
            face[rim & ~inner] = 40.0
            tex = face
        layers.append(Layer(m, np.full(height, d, np.float32), tex))
    return render(layers, height, width, noise=noise, seed=seed)


def floor_scene(
    normal: tuple[float, float, float],
    camera_height: float,
    focal_px: float,
    baseline_m: float,
    height: int = 240,
    width: int = 320,
    *,
    boxes: tuple[tuple[float, float, float, float], ...] = (),
    ledge: tuple[float, float] | None = None,
    seed: int = 0,
    noise: float = 2.0,
) -> StereoScene:
    """The floor seen by a pitched camera (no roll: ``normal`` = (0, n_y, n_z), the floor's upward normal in
    the OpenCV camera frame) ``camera_height`` m above it, with upright boxes ``(depth, x_left, x_right, top)``
    (m; a face at that depth along the optical axis, between those lateral offsets, from the floor up to
    ``top`` above it), and optionally a ``ledge`` ``(depth, drop)``: beyond that depth the floor lies ``drop``
    m lower. Texture everywhere; the true disparity is exact. The principal point is the image centre."""
    rng = np.random.default_rng(seed)
    margin = 128
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    _, ny, nz = normal
    rows = (np.arange(height, dtype=np.float64) - cy) / focal_px
    nr = ny * rows + nz  # n . r per row; < 0 where the ray goes down to the floor
    fb = focal_px * baseline_m
    with np.errstate(divide="ignore", invalid="ignore"):
        depth_upper = np.where(nr < 0, -camera_height / nr, np.inf)
    far = np.full(height, 0.05, np.float32)  # the far wall at 0.05 px: practically at infinity
    layers = [Layer(np.ones((height, width), bool), far, texture(height, width + margin, rng))]
    floor_d = np.where(np.isfinite(depth_upper), fb / depth_upper, 0.05).astype(np.float32)
    floor_mask = np.repeat((nr < 0)[:, None], width, axis=1)
    if ledge is not None:
        edge_depth, drop = ledge
        lower = np.where(nr < 0, -(camera_height + drop) / nr, np.inf)
        beyond = depth_upper > edge_depth
        low_d = np.where(np.isfinite(lower), fb / lower, 0.05).astype(np.float32)
        layers.append(Layer(floor_mask & beyond[:, None], low_d, texture(height, width + margin, rng)))
        floor_mask = floor_mask & ~beyond[:, None]
    layers.append(Layer(floor_mask, floor_d, texture(height, width + margin, rng)))
    cols = (np.arange(width, dtype=np.float64) - cx) / focal_px
    for depth, x_left, x_right, top in sorted(boxes, key=lambda b: -b[0]):  # far to near
        # a point of the face at depth Z on row v stands h + Z (n . r) above the floor
        above = camera_height + depth * nr
        row_ok = (above >= 0) & (above <= top)
        x = depth * cols
        col_ok = (x >= x_left) & (x <= x_right)
        mask = row_ok[:, None] & col_ok[None, :]
        layers.append(Layer(mask, np.full(height, fb / depth, np.float32), texture(height, width + margin, rng)))
    return render(layers, height, width, noise=noise, seed=seed)
