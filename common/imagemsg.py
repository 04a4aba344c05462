"""The camera image message (``tetra/<id>/image``) and the console's receipt report (``tetra/<id>/image/feedback``).

Pure: this module packs and checks the bytes around an image; it never encodes or decodes pixels (the edge
encodes with OpenCV in robot_edge/vision/image_feed.py, the console decodes with Pillow, so the console never
loads OpenCV). Every field is in docs/protocol.md ("Camera image").

An image message is a 44-byte little-endian header followed by the encoded image (a complete JPEG, WebP or PNG
file)::

    <4sBBBBBBHHHQdIII
    magic "TIMG", version, codec, quality, layout, channels, flags, width, height, rate (cHz),
    sequence, capture_time, index, payload length, payload CRC-32   (then the payload)

``sequence`` and ``capture_time`` are those of the camera frame the image was taken from, which are also the
ones in the header of the disparity map made from that frame (common/mapcodec.py): a console pairs an image with
its map by ``sequence``. ``index`` counts the images this feed has published (0, 1, 2, ...), so a receiver knows
how many it missed (the feedback below) without comparing clocks.

The feedback message is msgpack ``{schema, console, received, expected, decode_ms}``: over the console's last
report window it received ``received`` images of the ``expected`` ones (the span of ``index`` it saw), which the
edge's adaptation (robot_edge/vision/image_feed.py) turns into a loss fraction.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import Final

import msgpack

MAGIC: Final = b"TIMG"
VERSION: Final = 1
HEADER = struct.Struct("<4sBBBBBBHHHQdIII")
HEADER_SIZE: Final = HEADER.size  # 44
MAX_PAYLOAD: Final = 8 * 1024 * 1024
"""bytes. Largest encoded image accepted (a 1280x960 PNG of noise is about 3.7 MB)."""
MAX_SIDE: Final = 4096
"""px. Largest width or height accepted."""

CODEC_JPEG: Final = 1
CODEC_WEBP: Final = 2
CODEC_PNG: Final = 3
CODECS: Final = {"jpeg": CODEC_JPEG, "webp": CODEC_WEBP, "png": CODEC_PNG}
CODEC_NAMES: Final = {v: k for k, v in CODECS.items()}
MIME_TYPES: Final = {CODEC_JPEG: "image/jpeg", CODEC_WEBP: "image/webp", CODEC_PNG: "image/png"}
"""The Zenoh encoding of a bare image of each codec (the message itself is ``application/x-tetra-image``)."""

LAYOUT_LEFT_RECTIFIED: Final = 0
LAYOUT_LEFT_RAW: Final = 1
LAYOUT_STEREO_RAW: Final = 2
LAYOUTS: Final = {"left_rectified": LAYOUT_LEFT_RECTIFIED, "left_raw": LAYOUT_LEFT_RAW, "stereo_raw": LAYOUT_STEREO_RAW}
LAYOUT_NAMES: Final = {v: k for k, v in LAYOUTS.items()}

FLAG_REDUCED: Final = 1
"""The edge's adaptation has lowered the rate or quality below the configured ones (the link is congested)."""
FLAG_SCALED: Final = 2
"""The image was downscaled from the eye's size (``image.max_width``); pixel positions need scaling."""
_KNOWN_FLAGS: Final = FLAG_REDUCED | FLAG_SCALED

FEEDBACK_SCHEMA: Final = 1
FEEDBACK_FIELDS: Final = ("schema", "console", "received", "expected", "decode_ms")


class ImageMessageError(ValueError):
    """A malformed image or feedback message (the text says which field and why)."""


@dataclass(frozen=True, slots=True)
class ImageHeader:
    """The fields of an image message's header (units in docs/protocol.md)."""

    codec: int
    """CODEC_JPEG, CODEC_WEBP or CODEC_PNG."""
    quality: int
    """JPEG or WebP quality 1-100 as encoded; for PNG the compression level 0-9."""
    layout: int
    """LAYOUT_LEFT_RECTIFIED, LAYOUT_LEFT_RAW or LAYOUT_STEREO_RAW (both raw eyes side by side)."""
    channels: int
    """1 (grey) or 3 (colour)."""
    width: int
    """px of the encoded image."""
    height: int
    """px of the encoded image."""
    rate: float
    """Hz. The rate the edge is sending at now (after adaptation), 0.01 Hz resolution."""
    sequence: int
    """The camera frame's sequence number (the same as the map made from that frame)."""
    capture_time: float
    """s, edge monotonic clock: the frame's capture time (the same as that map's)."""
    index: int
    """Images published by this feed before this one (gaps are images lost on the way)."""
    flags: int = 0
    """FLAG_REDUCED, FLAG_SCALED."""

    @property
    def codec_name(self) -> str:
        """ "jpeg", "webp" or "png"."""
        return CODEC_NAMES[self.codec]

    @property
    def layout_name(self) -> str:
        """ "left_rectified", "left_raw" or "stereo_raw"."""
        return LAYOUT_NAMES[self.layout]

    @property
    def reduced(self) -> bool:
        """The edge is sending below its configured rate or quality."""
        return bool(self.flags & FLAG_REDUCED)


def _check_header(h: ImageHeader) -> None:
    if h.codec not in CODEC_NAMES:
        raise ImageMessageError(f"codec {h.codec}: allowed {sorted(CODEC_NAMES)}")
    top = 9 if h.codec == CODEC_PNG else 100
    low = 0 if h.codec == CODEC_PNG else 1
    if not low <= h.quality <= top:
        raise ImageMessageError(f"quality {h.quality}: allowed {low}..{top} for {CODEC_NAMES[h.codec]}")
    if h.layout not in LAYOUT_NAMES:
        raise ImageMessageError(f"layout {h.layout}: allowed {sorted(LAYOUT_NAMES)}")
    if h.channels not in (1, 3):
        raise ImageMessageError(f"channels {h.channels}: allowed 1, 3")
    if not (1 <= h.width <= MAX_SIDE and 1 <= h.height <= MAX_SIDE):
        raise ImageMessageError(f"size {h.width}x{h.height}: each side must be 1..{MAX_SIDE} px")
    if not (math.isfinite(h.rate) and 0.0 <= h.rate <= 655.35):
        raise ImageMessageError(f"rate {h.rate!r}: allowed 0..655.35 Hz")
    if not 0 <= h.sequence < 2**64:
        raise ImageMessageError(f"sequence {h.sequence}: must fit in 64 bits")
    if not math.isfinite(h.capture_time):
        raise ImageMessageError(f"capture_time {h.capture_time!r}: must be finite")
    if not 0 <= h.index < 2**32:
        raise ImageMessageError(f"index {h.index}: must fit in 32 bits")
    if h.flags & ~_KNOWN_FLAGS:
        raise ImageMessageError(f"flags {h.flags:#x}: unknown bits")


def pack_image(header: ImageHeader, payload: bytes) -> bytes:
    """The wire message: header (checked, ImageMessageError otherwise) + ``payload`` (the encoded image)."""
    _check_header(header)
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ImageMessageError(f"payload: expected bytes, got {type(payload).__name__}")
    if not 0 < len(payload) <= MAX_PAYLOAD:
        raise ImageMessageError(f"payload of {len(payload)} bytes: allowed 1..{MAX_PAYLOAD}")
    h = header
    head = HEADER.pack(
        MAGIC, VERSION, h.codec, h.quality, h.layout, h.channels, h.flags, h.width, h.height, round(h.rate * 100),
        h.sequence, h.capture_time, h.index, len(payload), zlib.crc32(payload),
    )  # fmt: skip
    return head + bytes(payload)


def unpack_image(message: bytes) -> tuple[ImageHeader, bytes]:
    """(header, encoded image) of a wire message; ImageMessageError for anything malformed (never decodes the
    image: that is the receiver's codec's job, and the CRC has already said the bytes are the sent ones)."""
    if not isinstance(message, (bytes, bytearray, memoryview)):
        raise ImageMessageError(f"expected bytes, got {type(message).__name__}")
    data = bytes(message)
    if len(data) < HEADER_SIZE:
        raise ImageMessageError(f"{len(data)} bytes: shorter than the {HEADER_SIZE}-byte header")
    (magic, version, codec, quality, layout, channels, flags, width, height, rate_chz, sequence, capture_time,
     index, length, crc) = HEADER.unpack_from(data)  # fmt: skip
    if magic != MAGIC:
        raise ImageMessageError(f"magic {magic!r}: not an image message")
    if version != VERSION:
        raise ImageMessageError(f"version {version}: this reader knows version {VERSION}")
    header = ImageHeader(codec=codec, quality=quality, layout=layout, channels=channels, width=width, height=height,
                         rate=rate_chz / 100.0, sequence=sequence, capture_time=capture_time, index=index,
                         flags=flags)  # fmt: skip
    _check_header(header)
    if length != len(data) - HEADER_SIZE:
        raise ImageMessageError(f"payload length {length} in the header, {len(data) - HEADER_SIZE} bytes present")
    if length == 0 or length > MAX_PAYLOAD:
        raise ImageMessageError(f"payload of {length} bytes: allowed 1..{MAX_PAYLOAD}")
    payload = data[HEADER_SIZE:]
    if zlib.crc32(payload) != crc:
        raise ImageMessageError("payload CRC-32 mismatch")
    return header, payload


@dataclass(frozen=True, slots=True)
class ImageFeedback:
    """What a console received of the image feed over its last report window."""

    console: str
    """The console's id."""
    received: int
    """Images received in the window."""
    expected: int
    """Images the edge published in the window, as the span of ``index`` seen (received + lost)."""
    decode_ms: float = 0.0
    """ms. The console's median time to decode one image (informative)."""

    @property
    def loss(self) -> float:
        """Fraction of the window's images that never arrived (0 when nothing was expected)."""
        return 0.0 if self.expected <= 0 else max(0.0, 1.0 - self.received / self.expected)


def encode_feedback(feedback: ImageFeedback) -> bytes:
    """msgpack of a feedback report (checked first)."""
    _check_feedback(feedback)
    f = feedback
    packed: bytes = msgpack.packb({"schema": FEEDBACK_SCHEMA, "console": f.console, "received": f.received,
                                   "expected": f.expected, "decode_ms": float(f.decode_ms)})  # fmt: skip
    return packed


def decode_feedback(payload: bytes) -> ImageFeedback:
    """A feedback report from msgpack; ImageMessageError for anything malformed or out of range."""
    if not isinstance(payload, (bytes, bytearray, memoryview)) or len(payload) > 1024:
        raise ImageMessageError("feedback: expected at most 1024 bytes")
    try:
        data = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as exc:
        raise ImageMessageError(f"feedback: undecodable ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise ImageMessageError("feedback: expected a map")
    unknown = sorted(set(data) - set(FEEDBACK_FIELDS))
    if unknown:
        raise ImageMessageError(f"feedback: unknown field {unknown[0]!r}")
    missing = [k for k in FEEDBACK_FIELDS if k not in data]
    if missing:
        raise ImageMessageError(f"feedback: missing field {missing[0]!r}")
    if data["schema"] != FEEDBACK_SCHEMA:
        raise ImageMessageError(f"feedback: schema {data['schema']!r}, this reader knows {FEEDBACK_SCHEMA}")
    for name in ("received", "expected"):
        if type(data[name]) is not int:
            raise ImageMessageError(f"feedback.{name}: expected an integer")
    if not isinstance(data["console"], str):
        raise ImageMessageError("feedback.console: expected a string")
    if type(data["decode_ms"]) not in (int, float):
        raise ImageMessageError("feedback.decode_ms: expected a number")
    feedback = ImageFeedback(console=data["console"], received=data["received"], expected=data["expected"],
                             decode_ms=float(data["decode_ms"]))  # fmt: skip
    _check_feedback(feedback)
    return feedback


def _check_feedback(f: ImageFeedback) -> None:
    if not 1 <= len(f.console) <= 64:
        raise ImageMessageError(f"feedback.console {f.console!r}: 1..64 characters")
    if not 0 <= f.received <= 100_000 or not 0 <= f.expected <= 100_000:
        raise ImageMessageError(f"feedback: received {f.received}, expected {f.expected}: allowed 0..100000")
    if f.received > f.expected:
        raise ImageMessageError(f"feedback: received {f.received} > expected {f.expected}")
    if not (math.isfinite(f.decode_ms) and 0.0 <= f.decode_ms <= 1e4):
        raise ImageMessageError(f"feedback.decode_ms {f.decode_ms!r}: allowed 0..10000")
