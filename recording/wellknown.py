"""The maps and camera images of a recording in Foxglove's well-known schemas, beside their wire bytes.

A recording keeps the compact map and the camera image exactly as they were on the wire (``tetra-mapcodec``,
``tetra-image``: formats of this project that no generic tool decodes). ``tetra record`` adds next to each map
its depth image as ``foxglove.RawImage`` (16UC1 in mm, REP 118) on ``<key>#depth``, and next to each camera
image its encoded picture as ``foxglove.CompressedImage`` on ``<key>#compressed`` (the JPEG as it came, not
re-encoded), so that Foxglove and any MCAP tool show them (docs/recording.md gives the bytes and the CPU this
costs). The live bridge sends the same messages (viewer/foxglove_messages.py uses :func:`raw_depth_image` and
:func:`compressed_image`). The foxglove-sdk (the ``foxglove`` extra) is imported only when a message is made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Final

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from common.mapcodec import MapHeader

CAMERA_FRAME: Final = "camera"
"""The frame of a depth image: the left eye, optical convention (x right, y down, z ahead; viewer/scene.py)."""
DEPTH_SCHEMA_NAME: Final = "foxglove.RawImage"
"""Schema of the ``<key>#depth`` channel (protobuf, from the foxglove-sdk package)."""
COMPRESSED_SCHEMA_NAME: Final = "foxglove.CompressedImage"
"""Schema of the ``<key>#compressed`` channel."""
MESSAGE_ENCODING: Final = "protobuf"
"""MCAP message encoding of both channels."""


def available() -> bool:
    """True when the foxglove-sdk (the ``foxglove`` extra) is installed, without importing it."""
    import importlib.util

    return importlib.util.find_spec("foxglove") is not None


def raw_depth_image(header: MapHeader, depth_mm: NDArray[np.uint16], ns: int) -> Any:
    """A ``foxglove.messages.RawImage`` of a map's depth in mm (0 = no data) in the camera frame, stamped ``ns``
    (ns since the epoch). ``header`` is the map's (its size is ``depth_mm``'s)."""
    import numpy as np
    from foxglove.messages import RawImage, Timestamp

    h, w = depth_mm.shape
    data = np.ascontiguousarray(depth_mm, dtype="<u2").tobytes()
    return RawImage(
        timestamp=Timestamp(ns // 1_000_000_000, ns % 1_000_000_000),
        frame_id=CAMERA_FRAME,
        width=w,
        height=h,
        encoding="16UC1",
        step=2 * w,
        data=data,
    )


def depth_image_message(payload: bytes, log_time: int) -> bytes | None:
    """A map message's depth image as protobuf ``foxglove.RawImage`` bytes, or None if the map does not decode.

    It decompresses the map (common/mapcodec.py validates it in full) and converts Z = f B / d to mm: about a
    millisecond per 320x240 map (docs/benchmarks.md), which is why the edge's own ``--record`` leaves it out.
    """
    from common.mapcodec import MapCodecError, decode_codes, depth_image_mm

    try:
        header, codes = decode_codes(payload)
    except MapCodecError:
        return None
    data: bytes = raw_depth_image(header, depth_image_mm(header, codes), log_time).encode()
    return data


def compressed_image(data: bytes, fmt: str, ns: int) -> Any:
    """A ``foxglove.messages.CompressedImage`` of an encoded picture (``fmt`` jpeg, png or webp) in the camera
    frame, stamped ``ns`` (ns since the epoch)."""
    from foxglove.messages import CompressedImage, Timestamp

    return CompressedImage(
        timestamp=Timestamp(ns // 1_000_000_000, ns % 1_000_000_000), frame_id=CAMERA_FRAME, data=data, format=fmt
    )


def compressed_image_message(payload: bytes, log_time: int) -> bytes | None:
    """A camera-image message's picture as protobuf ``foxglove.CompressedImage`` bytes (common/imagemsg.py's
    header checked and stripped, the picture copied as it is), or None if the message is malformed."""
    from common.imagemsg import ImageMessageError, unpack_image

    try:
        header, picture = unpack_image(payload)
    except ImageMessageError:
        return None
    data: bytes = compressed_image(picture, header.codec_name, log_time).encode()
    return data


def schema_record(name: str) -> tuple[str, bytes]:
    """(encoding, data) of the schema record of :data:`DEPTH_SCHEMA_NAME` or :data:`COMPRESSED_SCHEMA_NAME`
    (a protobuf FileDescriptorSet from the foxglove-sdk)."""
    from foxglove.messages import CompressedImage, RawImage

    message: Any = {DEPTH_SCHEMA_NAME: RawImage, COMPRESSED_SCHEMA_NAME: CompressedImage}[name]
    schema = message.get_schema()
    return schema.encoding, bytes(schema.data)
