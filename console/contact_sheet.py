"""``tetra report --contact-sheet``: a grid of the camera frames of a recording, each beside the depth map of the
same frame (paired by sequence number, as the console pairs them), with its time and the nearest obstacle.

The frames are spread evenly over the recording (``count`` of them, among the images that have a map of the
same frame). The depth map is drawn in the console's grey scale (near = bright, Fig. 7; invalid pixels dark blue)
at the image's size, and the nearest obstacle is marked on both, in the console's marker colour.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common import keys
from common.imagemsg import ImageMessageError, unpack_image
from common.mapcodec import MapCodecError, decode_map, depth_m
from console.widgets.depth_colours import colour_table, quantise
from console.widgets.marker import draw_marker

CAPTION = 18
"""px of caption under each pair."""
GAP = 6
"""px between cells."""


@dataclass(frozen=True)
class SheetFrame:
    """One cell of the sheet."""

    time: float
    """s from the start of the recording."""
    sequence: int
    image: NDArray[np.uint8]
    """(H, W, 3) RGB."""
    depth: NDArray[np.float32]
    """m, NaN invalid, the map's resolution."""
    nearest_m: float | None
    nearest_xy: tuple[float, float] | None
    """px of the full-resolution left eye."""
    eye_width: int


def pair_frames(messages: Iterable[tuple[str, float, bytes]], robot_id: str) -> list[SheetFrame]:
    """Images paired with the map of the same frame from ``(key, time s, wire bytes)`` messages, in time order;
    unpaired or malformed ones are skipped."""
    from PIL import Image

    image_key, map_key = keys.image(robot_id), keys.disparity(robot_id)
    maps: dict[int, tuple[Any, NDArray[np.float32]]] = {}
    images: list[tuple[float, int, bytes]] = []
    for key, t, payload in messages:
        try:
            if key == map_key:
                header, disparity = decode_map(payload)
                maps[header.sequence] = (header, depth_m(header, disparity))
            elif key == image_key:
                h, encoded = unpack_image(payload)
                images.append((t, h.sequence, encoded))
        except (MapCodecError, ImageMessageError, ValueError):
            continue
    out = []
    for t, seq, encoded in images:
        if seq not in maps:
            continue
        header, depth = maps[seq]
        try:
            with Image.open(io.BytesIO(encoded)) as im:
                rgb = np.asarray(im.convert("RGB"))
        except (OSError, ValueError):
            continue
        found = math.isfinite(header.nearest_m)
        out.append(SheetFrame(time=t, sequence=seq, image=rgb, depth=depth,
                              nearest_m=header.nearest_m if found else None,
                              nearest_xy=(header.nearest_x, header.nearest_y) if found else None,
                              eye_width=header.width * header.downsample))  # fmt: skip
    return out


def pick(frames: Sequence[SheetFrame], count: int) -> list[SheetFrame]:
    """``count`` frames spread evenly over ``frames`` (all of them if there are fewer)."""
    if len(frames) <= count:
        return list(frames)
    step = (len(frames) - 1) / max(1, count - 1)
    return [frames[round(i * step)] for i in range(count)]


def depth_picture(depth: NDArray[np.floating], width: int, height: int, max_range: float) -> NDArray[np.uint8]:
    """The depth map as an RGB picture of ``width`` x ``height`` in the console's grey scale (nearest resampling)."""
    table = colour_table("grey")
    ys = np.minimum(((np.arange(height) + 0.5) * depth.shape[0] / height).astype(np.intp), depth.shape[0] - 1)
    xs = np.minimum(((np.arange(width) + 0.5) * depth.shape[1] / width).astype(np.intp), depth.shape[1] - 1)
    return table[quantise(np.asarray(depth)[np.ix_(ys, xs)], max_range)]


def contact_sheet(frames: Sequence[SheetFrame], *, columns: int = 2, max_range: float = 3.0) -> Any:
    """The sheet as a PIL image: ``columns`` (image | depth) pairs a row, a caption under each."""
    from PIL import Image, ImageDraw, ImageFont

    if not frames:
        raise ValueError("no camera image in the recording has the map of its frame")
    h, w = frames[0].image.shape[:2]
    cell_w, cell_h = 2 * w + GAP, h + CAPTION
    rows = math.ceil(len(frames) / columns)
    sheet = Image.new("RGB", (columns * cell_w + (columns + 1) * GAP, rows * cell_h + (rows + 1) * GAP), (16, 16, 16))
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default()
    for i, f in enumerate(frames):
        x0 = GAP + (i % columns) * (cell_w + GAP)
        y0 = GAP + (i // columns) * (cell_h + GAP)
        image = np.array(f.image[:, :w] if f.image.shape[1] >= w else f.image)
        depth = depth_picture(f.depth, image.shape[1], image.shape[0], max_range)
        if f.nearest_xy is not None:
            scale = image.shape[1] / f.eye_width
            for picture in (image, depth):
                draw_marker(picture, f.nearest_xy[0] * scale, f.nearest_xy[1] * scale, radius=6)
        sheet.paste(Image.fromarray(image), (x0, y0))
        sheet.paste(Image.fromarray(depth), (x0 + w + GAP, y0))
        nearest = "no obstacle" if f.nearest_m is None else f"nearest {f.nearest_m:.2f} m"
        draw.text((x0, y0 + h + 3), f"t = {f.time:7.2f} s · frame {f.sequence} · {nearest}", fill=(220, 220, 220),
                  font=font)  # fmt: skip
    return sheet


def write_contact_sheet(recording: str | Path, out: str | Path, *, count: int = 12, columns: int = 2,
                        max_range: float = 3.0) -> Path:  # fmt: skip
    """Read ``recording`` (MCAP), pair its images with their maps, and write the sheet to ``out`` (PNG)."""
    from recording import read_recording

    messages = []
    start: int | None = None
    robot_id: str | None = None
    for m in read_recording(recording):
        if not m.on_wire:
            continue
        robot_id = robot_id or keys.robot_id_from_key(m.key)
        start = m.log_time if start is None else start
        messages.append((m.key, (m.log_time - start) / 1e9, m.payload()))
    if robot_id is None:
        raise ValueError(f"{recording}: no robot messages")
    sheet = contact_sheet(pick(pair_frames(messages, robot_id), count), columns=columns, max_range=max_range)
    path = Path(out)
    sheet.save(path, format="PNG")
    return path
