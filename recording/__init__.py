"""Recordings of a robot's traffic (MCAP): the format, the writer, the reader, the replay and ``tetra record``.

Recording stands apart from both sides: the edge (``tetra edge --record``), the console (``tetra console
--record``, ``tetra report``), the viewer and the tools import it; it imports neither ``robot_edge`` nor
``console`` (tests/test_layout.py checks both rules).

- :mod:`recording.format`: kinds, channels, JSON schemas, the conversion of one sample and back;
- :mod:`recording.writer`: the :class:`~recording.writer.Recorder`;
- :mod:`recording.reader`: :func:`~recording.reader.read_recording` (tolerant of cut-off files);
- :mod:`recording.cli`: ``tetra record``, the ``--record`` hook, the Zenoh options, the progress bar;
- :mod:`recording.replay`: ``tetra replay``.

docs/recording.md describes the file. The names below are the package's public API; ``mcap`` (the ``record``
extra) is imported only when a file is opened, so importing this package is light.
"""

from recording.cli import (
    Progress,
    add_record_argument,
    add_zenoh_arguments,
    open_recording,
    start_recording,
    zenoh_config,
)
from recording.format import (
    FORMAT_VERSION,
    IMAGE_ENCODING,
    KIND_COMPRESSED,
    KIND_DEPTH,
    KIND_IMAGE,
    KIND_IMAGE_HEADER,
    KIND_INTENT,
    KIND_LIVELINESS,
    KIND_MAP,
    KIND_MAP_HEADER,
    KIND_MSGPACK,
    KIND_RAW,
    KIND_SIM_POSE,
    KIND_STATE,
    MAP_ENCODING,
    NOT_WIRE_KINDS,
    PROFILE,
    RecordingError,
    channel_of,
    convert,
    image_header_json,
    json_schemas,
    kind_of_key,
    map_header_json,
    restore_payload,
)
from recording.reader import (
    RecordedMessage,
    RecordingSummary,
    describe_damage,
    not_a_recording,
    read_recording,
    recorded_robot,
)
from recording.writer import (
    DEFAULT_CHUNK_SIZE,
    DEFAULT_FLUSH_INTERVAL,
    DEFAULT_QUEUE_BYTES,
    DEFAULT_QUEUE_ITEMS,
    Recorder,
)

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_FLUSH_INTERVAL",
    "DEFAULT_QUEUE_BYTES",
    "DEFAULT_QUEUE_ITEMS",
    "FORMAT_VERSION",
    "IMAGE_ENCODING",
    "KIND_COMPRESSED",
    "KIND_DEPTH",
    "KIND_IMAGE",
    "KIND_IMAGE_HEADER",
    "KIND_INTENT",
    "KIND_LIVELINESS",
    "KIND_MAP",
    "KIND_MAP_HEADER",
    "KIND_MSGPACK",
    "KIND_RAW",
    "KIND_SIM_POSE",
    "KIND_STATE",
    "MAP_ENCODING",
    "NOT_WIRE_KINDS",
    "PROFILE",
    "Progress",
    "RecordedMessage",
    "Recorder",
    "RecordingError",
    "RecordingSummary",
    "add_record_argument",
    "add_zenoh_arguments",
    "channel_of",
    "convert",
    "describe_damage",
    "image_header_json",
    "json_schemas",
    "kind_of_key",
    "map_header_json",
    "not_a_recording",
    "open_recording",
    "read_recording",
    "recorded_robot",
    "restore_payload",
    "start_recording",
    "zenoh_config",
]
