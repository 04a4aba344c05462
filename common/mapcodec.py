"""The disparity-map codec: the bytes the edge publishes on ``tetra/<robot>/disparity`` (Sec. V-D, Fig. 7).

Pure code (numpy, zstandard, stdlib): both the edge (encode) and the console (decode) use it.

A message is a little-endian header (:data:`HEADER_FORMAT`, :class:`MapHeader`: a fixed part, up to
:data:`MAX_OBSTACLES` obstacle records of :data:`OBSTACLE_FORMAT`, and the CRC-32 of both) followed by the
payload. The payload carries one *code* per pixel of the (optionally downsampled) left-eye disparity map:

    code 0          invalid (no match, occluded, out of range)
    code k >= 1     disparity d = min_disparity + (k - 1) / scale   [px of the full-resolution eye image]

``scale`` (codes per pixel of disparity) is one of 16, 8, 4, 2, 1. 16 carries OpenCV's fixed-point disparity
(4 fractional bits, StereoBM/StereoSGBM's CV_16S output) exactly; a smaller scale is asked of the encoder to
drop fractional bits that block matching does not really resolve (each step down roughly halves the size on
real maps): the disparity is then rounded *down* to a multiple of 1/scale px, and the header says so. Whatever
the scale, the codes are carried exactly: decoding returns exactly the disparities the header's scale can
express. Depth is Z = f B / d (``focal_px``, ``baseline_m`` in the header); :func:`depth_m` does it.

Downsampling by ``k`` keeps, for each k x k block, the *largest* valid disparity (the nearest surface), so a
thin link never hides an obstacle; disparities and ``focal_px`` stay in full-resolution pixels, so Z = f B / d
holds unchanged on the downsampled map.

The payload codecs (measured in bench/bench_codec.py, table in docs/benchmarks.md):

- RAW: codes as uint16, uncompressed (reference; 153.6 kB at 320x240).
- ZSTD: codes as uint16, zstd. The edge's default (with scale 4; see robot_edge/vision/config.py).
- PLANES_ZSTD: codes as uint16 split into a low-byte plane and a high-byte plane (the high plane of
  small codes is nearly constant), zstd.
- DELTA_ZSTD: per-row horizontal differences of the codes (mod 2^16), zigzag-mapped so small steps of
  either sign are small numbers, byte planes, zstd.
- RVL_ZSTD: RVL-style (Wilson 2017): alternating run lengths of invalid/valid pixels, then the zigzag
  deltas of the valid codes, zstd instead of RVL's nibble varints.
- U8_ZSTD: one byte per code, zstd: needs num_disparities x scale <= 254 (integer pixels, scale 1, for
  the usual 64 or 128 disparities).

:func:`decode_map` validates everything (magic, version, the header's CRC-32, every header field's range,
payload length and CRC-32, decompressed size, code range) and raises :class:`MapCodecError` on any
malformed or truncated message.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Final

import numpy as np
import zstandard
from numpy.typing import NDArray

MAGIC: Final = b"TDMP"
"""First four bytes of every map message."""
VERSION: Final = 2
"""Wire version; decoders refuse any other. Version 2 (this one) added the obstacle records and the header's
own CRC-32; version 1 had neither (a changed byte in its header, the focal length say, went unnoticed)."""

HEADER_FORMAT: Final = "<4sBBBBHHHQdddhHdfffIIBbHff"
"""struct layout of the fixed header: magic, version, codec, scale, downsample, flags, height, width, sequence,
capture_time, focal_px, baseline_m, min_disparity, num_disparities, nearest_m, nearest_x, nearest_y,
valid_fraction, payload_length, payload_crc32, obstacle_count, ahead_index, reserved (0), ledge_m,
camera_height_m. Then ``obstacle_count`` records of :data:`OBSTACLE_FORMAT`, then the CRC-32 of every header
byte before it (:data:`HEADER_CRC_FORMAT`), then the payload."""
HEADER_SIZE: Final = struct.calcsize(HEADER_FORMAT)
"""Bytes of the fixed header (90); a message's whole header is :func:`header_size` of its obstacle count."""
OBSTACLE_FORMAT: Final = "<ffffHHHH"
"""struct layout of one obstacle record: distance_m, bearing_rad, width_m, height_m, x0, y0, x1, y1."""
OBSTACLE_SIZE: Final = struct.calcsize(OBSTACLE_FORMAT)
"""Bytes of one obstacle record (24)."""
HEADER_CRC_FORMAT: Final = "<I"
"""The header's CRC-32 (zlib.crc32 of the fixed header and the obstacle records)."""
MAX_OBSTACLES: Final = 8
"""Most obstacle records a message carries."""


def header_size(obstacles: int) -> int:
    """Bytes of a message's header with ``obstacles`` records: fixed part, records and the header CRC."""
    return HEADER_SIZE + obstacles * OBSTACLE_SIZE + struct.calcsize(HEADER_CRC_FORMAT)


MAX_SIDE: Final = 4096
"""px. Largest height or width a map may have."""
MAX_DOWNSAMPLE: Final = 16
"""Largest downsampling factor."""
SCALES: Final = (16, 8, 4, 2, 1)
"""Allowed disparity resolutions, codes per px."""

FLAG_CALIBRATED: Final = 1
"""flags bit: f and B come from a calibration file (clear: nominal values, depth approximate)."""
FLAG_FILLED: Final = 2
"""flags bit: some values are interpolated (reserved: the edge's hole-filling matcher was removed; no edge sets
it now, a decoder still accepts it)."""
FLAG_FLOOR: Final = 4
"""flags bit: obstacles are relative to a floor model (a known camera pose or a floor found in the image);
clear: no floor model, the obstacle list is empty and ``nearest_m`` is the nearest surface in the window."""
FLAG_FLOOR_SEEN: Final = 8
"""flags bit: the floor was found in this map's pixels (not only predicted from the camera's pose)."""
FLAG_LEDGE: Final = 16
"""flags bit: the floor ahead ends (a drop, Fig. 9) at ``ledge_m``: a hazard."""
_KNOWN_FLAGS: Final = FLAG_CALIBRATED | FLAG_FILLED | FLAG_FLOOR | FLAG_FLOOR_SEEN | FLAG_LEDGE


class MapCodecError(ValueError):
    """A map message is malformed, truncated, corrupt, or the encoder was given bad input."""


class Codec(IntEnum):
    """Payload codecs (see the module docstring)."""

    RAW = 0
    ZSTD = 1
    DELTA_ZSTD = 2
    RVL_ZSTD = 3
    U8_ZSTD = 4
    PLANES_ZSTD = 5


@dataclass(frozen=True, slots=True)
class Obstacle:
    """One object standing above the floor, as the edge found it in a map.

    Distances are on the floor (horizontal, m) from the point below the left camera; the bearing is the angle
    of the object's centre about the vertical, 0 straight ahead (the robot's +X), positive to the left; the
    box is in px of the full-resolution left eye image (x1, y1 exclusive), for drawing."""

    distance_m: float
    """m. Ground distance to the object's nearest part."""
    bearing_rad: float
    """rad. Direction of its centre, positive to the left."""
    width_m: float
    """m. Its extent across the line of sight."""
    height_m: float
    """m. How far its top stands above the floor."""
    x0: int
    y0: int
    x1: int
    y1: int


@dataclass(frozen=True, slots=True)
class MapHeader:
    """What a map message says besides its pixels."""

    sequence: int
    """Camera frame sequence number the map was computed from."""
    capture_time: float
    """s. Capture time of that frame on the edge's monotonic clock (for latency and staleness)."""
    height: int
    """px. Rows of the carried (possibly downsampled) map."""
    width: int
    """px. Columns of the carried map."""
    codec: Codec
    """Payload codec."""
    scale: int
    """Codes per pixel of disparity: 16 (1/16 px steps), 8, 4, 2 or 1 (integer px)."""
    downsample: int
    """The carried map is the full map reduced by this factor (1: full resolution)."""
    focal_px: float
    """px. Rectified focal length f of the full-resolution eye image."""
    baseline_m: float
    """m. Stereo baseline B."""
    min_disparity: int
    """px. Smallest disparity searched."""
    num_disparities: int
    """Number of disparities searched: d in [min_disparity, min_disparity + num_disparities)."""
    nearest_m: float
    """m. Distance to the nearest obstacle in the forward window, NaN if none was found."""
    nearest_x: float
    """px. Column of that obstacle in the full-resolution left eye image, NaN if none."""
    nearest_y: float
    """px. Row of that obstacle, NaN if none."""
    valid_fraction: float
    """Fraction of the carried map's pixels that hold a disparity, [0, 1]."""
    flags: int = 0
    """Bits: :data:`FLAG_CALIBRATED`, :data:`FLAG_FILLED`, :data:`FLAG_FLOOR`, :data:`FLAG_FLOOR_SEEN`,
    :data:`FLAG_LEDGE`."""
    obstacles: tuple[Obstacle, ...] = ()
    """The nearest obstacles standing above the floor, nearest first (at most :data:`MAX_OBSTACLES`)."""
    ahead_index: int = -1
    """Index in :attr:`obstacles` of the nearest obstacle in the direction of travel, -1 if none."""
    ledge_m: float = math.nan
    """m. Ground distance ahead at which the floor ends (:data:`FLAG_LEDGE`), NaN if it does not."""
    camera_height_m: float = math.nan
    """m. Height of the left camera above the floor the obstacles were measured from, NaN without a floor."""

    @property
    def max_disparity(self) -> int:
        """px. One past the largest disparity searched (min_disparity + num_disparities)."""
        return self.min_disparity + self.num_disparities

    @property
    def calibrated(self) -> bool:
        """Whether f and B come from a calibration (else from the paper's nominal values)."""
        return bool(self.flags & FLAG_CALIBRATED)

    @property
    def ahead(self) -> Obstacle | None:
        """The nearest obstacle in the direction of travel, or None."""
        return self.obstacles[self.ahead_index] if 0 <= self.ahead_index < len(self.obstacles) else None

    @property
    def ledge(self) -> bool:
        """Whether the floor ahead ends (a drop)."""
        return bool(self.flags & FLAG_LEDGE)

    @property
    def min_depth_m(self) -> float:
        """m. Nearest depth the disparity range can express (at the largest disparity)."""
        d = self.max_disparity
        return self.focal_px * self.baseline_m / d if d > 0 else 0.0


@dataclass(frozen=True, slots=True)
class Nearest:
    """The nearest obstacle to put in a header: distance (m) and position (px, full-resolution left eye)."""

    distance_m: float
    x: float
    y: float


def disparity_codes(
    disparity: NDArray[np.int16], min_disparity: int, num_disparities: int, scale: int = 16
) -> NDArray[np.uint16]:
    """Codes (see the module docstring) of an OpenCV fixed-point disparity map (CV_16S, 16 per px) at
    ``scale`` codes per px (the disparity rounded down to a multiple of 1/scale px).

    Values below ``16 * min_disparity`` (OpenCV marks invalid pixels with ``16 * (min_disparity - 1)``) and
    at or above ``16 * (min_disparity + num_disparities)`` become code 0.
    """
    raw = np.asarray(disparity)
    if raw.dtype != np.int16:
        raise MapCodecError(f"disparity must be int16 (OpenCV fixed point), got {raw.dtype}")
    if scale not in SCALES:
        raise MapCodecError(f"scale = {scale!r}: expected one of {SCALES}")
    lo = 16 * int(min_disparity)
    hi = 16 * (int(min_disparity) + int(num_disparities))
    shift = (16 // scale).bit_length() - 1
    valid = (raw >= lo) & (raw < hi)
    # offset from the smallest valid value, in int16 when that cannot overflow (the usual min_disparity 0).
    # Multiplying by the mask rather than np.where/boolean indexing: several times faster on these sizes.
    if lo == 0:
        steps = (raw >> shift) + np.int16(1)
        codes: NDArray[np.uint16] = np.multiply(steps, valid, dtype=np.int16).view(np.uint16)
        return codes
    steps32 = ((raw.astype(np.int32) - lo) >> shift) + 1
    codes = np.multiply(steps32, valid, dtype=np.int32).astype(np.uint16)
    return codes


def encode_map(
    disparity: NDArray[np.int16],
    *,
    sequence: int,
    capture_time: float,
    focal_px: float,
    baseline_m: float,
    min_disparity: int,
    num_disparities: int,
    nearest: Nearest | None = None,
    codec: Codec = Codec.ZSTD,
    scale: int = 16,
    downsample: int = 1,
    flags: int = 0,
    level: int = 1,
    obstacles: Sequence[Obstacle] = (),
    ahead_index: int = -1,
    ledge_m: float = math.nan,
    camera_height_m: float = math.nan,
) -> bytes:
    """Encode an OpenCV fixed-point disparity map (CV_16S, 1/16 px) and its header into one message.

    ``scale`` (16, 8, 4, 2 or 1) is the disparity resolution carried, codes per px: 16 is exact, smaller
    values round the disparity down to a multiple of 1/scale px. ``level`` is the zstd compression level (1
    is fastest; higher levels gain little on disparity maps). ``nearest`` and the position in it are in
    full-resolution pixels whatever ``downsample`` is. ``obstacles`` (at most :data:`MAX_OBSTACLES`, nearest
    first), ``ahead_index``, ``ledge_m`` and ``camera_height_m`` are the floor-relative findings
    (:class:`MapHeader`). Raises :class:`MapCodecError` for input it cannot represent.
    """
    raw = np.asarray(disparity)
    if raw.ndim != 2 or raw.shape[0] < 1 or raw.shape[1] < 1:
        raise MapCodecError(f"disparity must be a non-empty 2-D array, got shape {raw.shape}")
    codec = Codec(codec)
    _check_int("downsample", downsample, 1, MAX_DOWNSAMPLE)
    _check_int("min_disparity", min_disparity, -4096, 4096)
    _check_int("num_disparities", num_disparities, 1, 4095)
    _check_int("sequence", sequence, 0, 2**64 - 1)
    _check_int("flags", flags, 0, _KNOWN_FLAGS)
    if codec is Codec.U8_ZSTD and num_disparities * scale > 254:
        raise MapCodecError(f"U8_ZSTD carries at most 254 codes, num_disparities x scale = {num_disparities * scale}")
    codes = disparity_codes(raw, min_disparity, num_disparities, scale)
    if downsample > 1:
        codes = _max_pool(codes, downsample)
    height, width = codes.shape
    if height > MAX_SIDE or width > MAX_SIDE:
        raise MapCodecError(f"map {height}x{width} exceeds {MAX_SIDE} px a side")
    valid_fraction = float(np.count_nonzero(codes)) / codes.size
    payload = _compress(codes, codec, level)
    if nearest is None:
        nearest = Nearest(math.nan, math.nan, math.nan)
    header = MapHeader(
        sequence=int(sequence), capture_time=float(capture_time), height=height, width=width, codec=codec,
        scale=scale, downsample=int(downsample), focal_px=float(focal_px), baseline_m=float(baseline_m),
        min_disparity=int(min_disparity), num_disparities=int(num_disparities),
        nearest_m=float(nearest.distance_m), nearest_x=float(nearest.x), nearest_y=float(nearest.y),
        valid_fraction=valid_fraction, flags=int(flags), obstacles=tuple(obstacles), ahead_index=int(ahead_index),
        ledge_m=float(ledge_m), camera_height_m=float(camera_height_m),
    )  # fmt: skip
    _check_header(header)
    return _pack_header(header, payload) + payload


def decode_map(message: bytes | bytearray | memoryview) -> tuple[MapHeader, NDArray[np.float32]]:
    """Decode a message into its header and the disparity map (float32 px, NaN where invalid).

    Raises :class:`MapCodecError` if anything about the message is wrong.
    """
    header, codes = decode_codes(message)
    return header, codes_to_disparity(header, codes)


def decode_codes(message: bytes | bytearray | memoryview) -> tuple[MapHeader, NDArray[np.uint16]]:
    """Decode a message into its header and the raw codes (uint16; 0 invalid), validating everything."""
    data = bytes(message)
    header, start = _read_header(data)
    codes = _decompress(data[start:], header)
    top = header.num_disparities * header.scale
    if codes.size and int(codes.max()) > top:
        raise MapCodecError(f"code {int(codes.max())} exceeds the largest valid code {top}")
    return header, codes


def read_header(message: bytes | bytearray | memoryview) -> MapHeader:
    """The header of a message, validated (magic, version, every field, the header's and the payload's CRC-32
    and length) without decompressing the pixels. Raises :class:`MapCodecError`."""
    return _read_header(bytes(message))[0]


def _read_header(data: bytes) -> tuple[MapHeader, int]:
    """The header and the payload's offset; everything but the payload's contents checked."""
    if len(data) < 6:
        raise MapCodecError(f"message of {len(data)} bytes is too short for a map header")
    magic, version = data[:4], data[4]
    if magic != MAGIC:
        raise MapCodecError(f"not a disparity map message (magic {magic!r}, expected {MAGIC!r})")
    if version != VERSION:
        older = " (from an older edge: update it)" if version < VERSION else " (update this console)"
        raise MapCodecError(f"map message version {version}, this decoder reads version {VERSION}{older}")
    if len(data) < header_size(0):
        raise MapCodecError(f"message of {len(data)} bytes is shorter than the {header_size(0)}-byte header")
    fields = struct.unpack_from(HEADER_FORMAT, data, 0)
    (_magic, _version, codec_id, scale, downsample, flags, height, width, sequence, capture_time, focal_px,
     baseline_m, min_disparity, num_disparities, nearest_m, nearest_x, nearest_y, valid_fraction,
     length, crc, count, ahead_index, reserved, ledge_m, camera_height_m) = fields  # fmt: skip
    if count > MAX_OBSTACLES:
        raise MapCodecError(f"{count} obstacle records, at most {MAX_OBSTACLES}")
    end = header_size(count)
    if len(data) < end:
        raise MapCodecError(f"message of {len(data)} bytes is shorter than its {end}-byte header")
    (header_crc,) = struct.unpack_from(HEADER_CRC_FORMAT, data, end - 4)
    if zlib.crc32(data[: end - 4]) != header_crc:
        raise MapCodecError("header CRC-32 mismatch (corrupt message)")
    if reserved != 0:
        raise MapCodecError(f"reserved header field is {reserved}, expected 0")
    try:
        codec = Codec(codec_id)
    except ValueError:
        raise MapCodecError(f"unknown codec id {codec_id}") from None
    obstacles = tuple(
        Obstacle(*struct.unpack_from(OBSTACLE_FORMAT, data, HEADER_SIZE + i * OBSTACLE_SIZE)) for i in range(count)
    )
    header = MapHeader(
        sequence=sequence, capture_time=capture_time, height=height, width=width, codec=codec, scale=scale,
        downsample=downsample, focal_px=focal_px, baseline_m=baseline_m, min_disparity=min_disparity,
        num_disparities=num_disparities, nearest_m=nearest_m, nearest_x=nearest_x, nearest_y=nearest_y,
        valid_fraction=valid_fraction, flags=flags, obstacles=obstacles, ahead_index=ahead_index,
        ledge_m=ledge_m, camera_height_m=camera_height_m,
    )  # fmt: skip
    _check_header(header)
    payload = data[end:]
    if len(payload) != length:
        raise MapCodecError(f"payload is {len(payload)} bytes, header says {length} (truncated or padded)")
    if zlib.crc32(payload) != crc:
        raise MapCodecError("payload CRC-32 mismatch (corrupt message)")
    return header, end


def codes_to_disparity(header: MapHeader, codes: NDArray[np.uint16]) -> NDArray[np.float32]:
    """Disparity in px (float32; NaN where the code is 0) for the codes of a map with ``header``."""
    d = (codes.astype(np.float32) - np.float32(1.0)) / np.float32(header.scale) + np.float32(header.min_disparity)
    d[codes == 0] = np.nan
    return d


def depth_m(header: MapHeader, disparity: NDArray[np.float32]) -> NDArray[np.float32]:
    """Metric depth Z = f B / d (m) of a decoded map; NaN where the disparity is invalid or not positive."""
    fb = np.float32(header.focal_px * header.baseline_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = fb / disparity
    z[~(disparity > 0)] = np.nan
    return z.astype(np.float32, copy=False)


DEPTH_MAX_MM: Final = 65535
"""The largest depth a 16-bit image in mm can carry (65.5 m, far beyond the camera's range)."""


def depth_image_mm(header: MapHeader, codes: NDArray[np.uint16]) -> NDArray[np.uint16]:
    """The map's depth Z = f B / d as uint16 millimetres (rounded), 0 where there is no disparity: the 16UC1
    depth image of REP 118 that Foxglove and RViz colour-map (the Foxglove bridge and recordings send it).

    Depths beyond 65.535 m saturate at :data:`DEPTH_MAX_MM`; the stereo pair resolves far less than 1 mm at
    any depth it measures, so the rounding loses nothing it knows.
    """
    z = depth_m(header, codes_to_disparity(header, codes))
    mm = np.rint(np.nan_to_num(z, nan=0.0) * 1000.0)
    out: NDArray[np.uint16] = np.clip(mm, 0.0, DEPTH_MAX_MM).astype(np.uint16)
    out[(mm < 1.0) & (mm > 0.0)] = 1  # a valid depth never reads as "no data"
    return out


# -- internals ---------------------------------------------------------------------------------------


def _check_int(name: str, value: int, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= int(value) <= hi:
        raise MapCodecError(f"{name} = {value!r}: expected an integer in [{lo}, {hi}]")


def _check_header(h: MapHeader) -> None:
    """Raise MapCodecError unless every header field is in range (shared by encoder and decoder)."""
    if not (1 <= h.height <= MAX_SIDE and 1 <= h.width <= MAX_SIDE):
        raise MapCodecError(f"map shape {h.height}x{h.width}: each side must be in [1, {MAX_SIDE}]")
    if h.scale not in SCALES:
        raise MapCodecError(f"disparity scale {h.scale}: expected one of {SCALES}")
    if not 1 <= h.downsample <= MAX_DOWNSAMPLE:
        raise MapCodecError(f"downsample {h.downsample}: expected 1..{MAX_DOWNSAMPLE}")
    if h.flags & ~_KNOWN_FLAGS:
        raise MapCodecError(f"unknown flag bits {h.flags:#x}")
    if not math.isfinite(h.capture_time):
        raise MapCodecError(f"capture_time {h.capture_time!r} is not finite")
    if not (math.isfinite(h.focal_px) and h.focal_px > 0):
        raise MapCodecError(f"focal_px {h.focal_px!r}: expected a positive finite number")
    if not (math.isfinite(h.baseline_m) and h.baseline_m > 0):
        raise MapCodecError(f"baseline_m {h.baseline_m!r}: expected a positive finite number")
    if not 1 <= h.num_disparities <= 4095 or h.num_disparities * h.scale + 1 > 0xFFFF:
        raise MapCodecError(f"num_disparities {h.num_disparities} out of range for scale {h.scale}")
    if h.codec is Codec.U8_ZSTD and h.num_disparities * h.scale > 254:
        raise MapCodecError(f"U8_ZSTD with num_disparities x scale = {h.num_disparities * h.scale} > 254")
    if not -4096 <= h.min_disparity <= 4096:
        raise MapCodecError(f"min_disparity {h.min_disparity} out of range")
    if math.isnan(h.nearest_m):
        if not (math.isnan(h.nearest_x) and math.isnan(h.nearest_y)):
            raise MapCodecError("nearest obstacle position given without a distance")
    elif not (h.nearest_m > 0 and math.isfinite(h.nearest_m) and math.isfinite(h.nearest_x)
              and math.isfinite(h.nearest_y)):  # fmt: skip
        raise MapCodecError(f"nearest obstacle ({h.nearest_m!r} m at {h.nearest_x!r}, {h.nearest_y!r}) is not valid")
    if not 0.0 <= h.valid_fraction <= 1.0:
        raise MapCodecError(f"valid_fraction {h.valid_fraction!r}: expected [0, 1]")
    if len(h.obstacles) > MAX_OBSTACLES:
        raise MapCodecError(f"{len(h.obstacles)} obstacles: at most {MAX_OBSTACLES} fit a message")
    if not -1 <= h.ahead_index < len(h.obstacles):
        raise MapCodecError(f"ahead_index {h.ahead_index} with {len(h.obstacles)} obstacles")
    full_w, full_h = (h.width + 1) * h.downsample, (h.height + 1) * h.downsample
    for i, o in enumerate(h.obstacles):
        if not isinstance(o, Obstacle):
            raise MapCodecError(f"obstacle {i} is a {type(o).__name__}, expected an Obstacle")
        if not (math.isfinite(o.distance_m) and o.distance_m >= 0 and math.isfinite(o.bearing_rad)
                and abs(o.bearing_rad) <= math.pi + 1e-6 and math.isfinite(o.width_m) and o.width_m >= 0
                and math.isfinite(o.height_m) and o.height_m >= 0):  # fmt: skip
            raise MapCodecError(f"obstacle {i} ({o.distance_m!r} m, {o.bearing_rad!r} rad, {o.width_m!r} x "
                                f"{o.height_m!r} m) is not valid")  # fmt: skip
        box = (o.x0, o.y0, o.x1, o.y1)
        if not (all(isinstance(v, int) for v in box) and 0 <= o.x0 < o.x1 <= min(full_w, 0xFFFF)
                and 0 <= o.y0 < o.y1 <= min(full_h, 0xFFFF)):  # fmt: skip
            raise MapCodecError(f"obstacle {i} box {box} is not inside the {full_w}x{full_h} px image")
    if h.flags & FLAG_LEDGE:
        if not (math.isfinite(h.ledge_m) and h.ledge_m > 0):
            raise MapCodecError(f"ledge flag with ledge_m {h.ledge_m!r}: expected a positive distance")
    elif not math.isnan(h.ledge_m):
        raise MapCodecError(f"ledge_m {h.ledge_m!r} without the ledge flag")
    if (h.obstacles or h.flags & (FLAG_FLOOR_SEEN | FLAG_LEDGE)) and not h.flags & FLAG_FLOOR:
        raise MapCodecError("obstacles, floor or ledge without the floor-model flag")
    if not (math.isnan(h.camera_height_m) or (math.isfinite(h.camera_height_m) and h.camera_height_m > 0)):
        raise MapCodecError(f"camera_height_m {h.camera_height_m!r}: expected a positive height or NaN")


def _pack_header(h: MapHeader, payload: bytes) -> bytes:
    fixed = struct.pack(
        HEADER_FORMAT, MAGIC, VERSION, int(h.codec), h.scale, h.downsample, h.flags, h.height, h.width,
        h.sequence, h.capture_time, h.focal_px, h.baseline_m, h.min_disparity, h.num_disparities, h.nearest_m,
        h.nearest_x, h.nearest_y, h.valid_fraction, len(payload), zlib.crc32(payload), len(h.obstacles),
        h.ahead_index, 0, h.ledge_m, h.camera_height_m,
    )  # fmt: skip
    records = b"".join(
        struct.pack(OBSTACLE_FORMAT, o.distance_m, o.bearing_rad, o.width_m, o.height_m, o.x0, o.y0, o.x1, o.y1)
        for o in h.obstacles
    )
    head = fixed + records
    return head + struct.pack(HEADER_CRC_FORMAT, zlib.crc32(head))


def _max_pool(codes: NDArray[np.uint16], k: int) -> NDArray[np.uint16]:
    """Largest code (nearest surface; 0 = invalid is the smallest) of each k x k block; edges cropped."""
    h, w = codes.shape[0] // k, codes.shape[1] // k
    if h < 1 or w < 1:
        raise MapCodecError(f"map {codes.shape} is smaller than one {k}x{k} block")
    blocks = codes[: h * k, : w * k].reshape(h, k, w, k)
    return np.ascontiguousarray(blocks.max(axis=(1, 3)))


def _zigzag(delta: NDArray[np.uint16]) -> NDArray[np.uint16]:
    """Map wrapped int16 differences to uint16 so that 0, -1, 1, -2, ... become 0, 1, 2, 3, ..."""
    s = delta.view(np.int16)
    return ((s << np.int16(1)) ^ (s >> np.int16(15))).view(np.uint16)


def _unzigzag(z: NDArray[np.uint16]) -> NDArray[np.uint16]:
    one = np.uint16(1)
    return (z >> one) ^ (np.uint16(0) - (z & one))  # wraps in uint16: 0 - 1 = 0xFFFF, all ones


def _planes(values: NDArray[np.uint16]) -> bytes:
    """Low bytes then high bytes: the high plane of small numbers is almost all zeros, which zstd loves."""
    b = np.ascontiguousarray(values, dtype="<u2").view(np.uint8).reshape(-1, 2)
    return b.T.tobytes()


def _unplanes(data: bytes, n: int) -> NDArray[np.uint16]:
    b = np.frombuffer(data, dtype=np.uint8, count=2 * n).reshape(2, n)
    return np.ascontiguousarray(b.T).view("<u2").reshape(n).astype(np.uint16, copy=False)


def _compress(codes: NDArray[np.uint16], codec: Codec, level: int) -> bytes:
    flat = np.ascontiguousarray(codes, dtype=np.uint16)
    if codec is Codec.RAW:
        return flat.astype("<u2").tobytes()
    zc = zstandard.ZstdCompressor(level=level)
    if codec is Codec.ZSTD:
        return zc.compress(flat.astype("<u2").tobytes())
    if codec is Codec.U8_ZSTD:
        return zc.compress(flat.astype(np.uint8).tobytes())
    if codec is Codec.PLANES_ZSTD:
        return zc.compress(_planes(flat.ravel()))
    if codec is Codec.DELTA_ZSTD:
        delta = np.empty_like(flat)
        delta[:, 0] = flat[:, 0]
        np.subtract(flat[:, 1:], flat[:, :-1], out=delta[:, 1:])  # wraps mod 2^16, undone by a wrapping cumsum
        return zc.compress(_planes(_zigzag(delta).ravel()))
    # RVL_ZSTD: runs of (invalid, valid, invalid, ...) pixels over the flattened map, then valid codes' deltas
    v = flat.ravel()
    valid = v > 0
    edges = np.flatnonzero(np.diff(valid.astype(np.int8))) + 1
    bounds = np.concatenate(([0], edges, [v.size]))
    runs = np.diff(bounds).astype(np.uint32)
    if valid[0]:
        runs = np.concatenate((np.zeros(1, np.uint32), runs))  # runs always start with an invalid run
    vals = v[valid]
    deltas = np.empty_like(vals)
    if vals.size:
        deltas[0] = vals[0]
        np.subtract(vals[1:], vals[:-1], out=deltas[1:])
    body = struct.pack("<I", runs.size) + runs.astype("<u4").tobytes() + _planes(_zigzag(deltas))
    return zc.compress(body)


def _decompress(payload: bytes, h: MapHeader) -> NDArray[np.uint16]:
    n = h.height * h.width
    if h.codec is Codec.RAW:
        if len(payload) != 2 * n:
            raise MapCodecError(f"RAW payload of {len(payload)} bytes for a {h.height}x{h.width} map")
        return np.frombuffer(payload, dtype="<u2").astype(np.uint16).reshape(h.height, h.width)
    expected = {Codec.ZSTD: 2 * n, Codec.DELTA_ZSTD: 2 * n, Codec.PLANES_ZSTD: 2 * n, Codec.U8_ZSTD: n}.get(h.codec)
    # RVL: at most n + 1 runs of 4 bytes, a count, and 2 bytes per valid pixel
    limit = expected if expected is not None else 4 + 4 * (n + 1) + 2 * n
    raw = _zstd_decompress(payload, limit, exact=expected is not None)
    if h.codec is Codec.ZSTD:
        return np.frombuffer(raw, dtype="<u2").astype(np.uint16).reshape(h.height, h.width)
    if h.codec is Codec.U8_ZSTD:
        return np.frombuffer(raw, dtype=np.uint8).astype(np.uint16).reshape(h.height, h.width)
    if h.codec is Codec.PLANES_ZSTD:
        return _unplanes(raw, n).reshape(h.height, h.width)
    if h.codec is Codec.DELTA_ZSTD:
        delta = _unzigzag(_unplanes(raw, n)).reshape(h.height, h.width)
        return np.cumsum(delta, axis=1, dtype=np.uint16)
    # RVL_ZSTD
    if len(raw) < 4:
        raise MapCodecError("RVL payload too short for its run count")
    (count,) = struct.unpack_from("<I", raw, 0)
    if count < 1 or count > n + 1 or len(raw) < 4 + 4 * count:
        raise MapCodecError(f"RVL run count {count} does not fit the payload")
    runs = np.frombuffer(raw, dtype="<u4", count=count, offset=4).astype(np.int64)
    if int(runs.sum()) != n:
        raise MapCodecError(f"RVL runs cover {int(runs.sum())} pixels, the map has {n}")
    n_valid = int(runs[1::2].sum())
    rest = raw[4 + 4 * count :]
    if len(rest) != 2 * n_valid:
        raise MapCodecError(f"RVL has {len(rest)} value bytes for {n_valid} valid pixels")
    vals = np.cumsum(_unzigzag(_unplanes(rest, n_valid)), dtype=np.uint16)
    if n_valid and int(vals.min()) == 0:
        raise MapCodecError("RVL valid run holds an invalid code")
    out = np.zeros(n, dtype=np.uint16)
    labels = np.repeat(np.arange(count) % 2 == 1, runs)
    out[labels] = vals
    return out.reshape(h.height, h.width)


def _zstd_decompress(payload: bytes, limit: int, *, exact: bool) -> bytes:
    try:
        size = zstandard.frame_content_size(payload)
    except zstandard.ZstdError as exc:
        raise MapCodecError(f"payload is not a zstd frame ({exc})") from exc
    if size < 0 or size > limit or (exact and size != limit):
        raise MapCodecError(f"zstd frame declares {size} bytes, expected {'exactly' if exact else 'at most'} {limit}")
    try:
        raw = zstandard.ZstdDecompressor().decompress(payload, max_output_size=limit)
    except zstandard.ZstdError as exc:
        raise MapCodecError(f"corrupt zstd payload ({exc})") from exc
    if len(raw) != size:
        raise MapCodecError(f"zstd payload decompressed to {len(raw)} bytes, frame said {size}")
    return raw
