"""Reading a recording back (replay, report, tests): every complete record in file order, tolerant of damage.

A file cut off at any byte (kill -9, power loss, a full disk) reads up to its last complete chunk; the
:class:`RecordingSummary` says where and why reading stopped. The ``mcap`` library is imported when a file is read.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any

from common import keys
from recording.format import KIND_RAW, NOT_WIRE_KINDS, RecordingError, restore_payload


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One recorded message."""

    key: str
    """The Zenoh key it was received on."""
    kind: str
    """intent | state | map | msgpack | raw (messages that were on the wire) | liveliness | map_header."""
    log_time: int
    """ns since the Unix epoch (recorder's clock, see module docstring)."""
    sequence: int
    """Arrival order in the recording."""
    data: bytes
    """The JSON message as recorded."""
    encoding: str = ""
    """The Zenoh encoding the key's first sample carried ("" if unknown)."""

    @property
    def on_wire(self) -> bool:
        """True for a message that was received on Zenoh (not a liveliness change or a map header)."""
        return self.kind not in NOT_WIRE_KINDS

    def payload(self) -> bytes:
        """The exact bytes that were received on Zenoh."""
        return restore_payload(self.kind, self.data)

    def json(self) -> Any:
        """The JSON message, parsed."""
        return json.loads(self.data)


@dataclass
class RecordingSummary:
    """What :func:`read_recording` found, filled in as it reads."""

    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: int = 0
    chunks: int = 0
    complete: bool = False
    """True when the file ended with a footer (closed cleanly)."""
    truncated_at: int | None = None
    """Byte offset of the first incomplete or corrupt record, if any."""
    error: str | None = None
    """Why reading stopped early."""
    size: int = 0
    """bytes. File size."""


class _Counted:
    """A read-only stream wrapper that counts bytes, for progress and the truncation offset."""

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self.offset = 0

    def read(self, n: int = -1) -> bytes:
        data = self._stream.read(n)
        self.offset += len(data)
        return data


def describe_damage(exc: BaseException, offset: int, size: int) -> str:
    """Why a recording stops being readable at byte ``offset`` of ``size``, in words (not the parser's own).

    The mcap library reports a file cut inside a record as a bare struct or end-of-file error; this says what
    happened: nothing at all, not an MCAP file, or cut off with so many bytes unreadable.
    """
    detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if size == 0:
        return "the file is empty (0 bytes): not a recording"
    if offset == 0 and type(exc).__name__ == "InvalidMagic":
        return "not an MCAP file (it does not start with the MCAP magic bytes)"
    if isinstance(exc, struct.error | EOFError) or type(exc).__name__ in ("EndOfFile", "UnexpectedEOF"):
        return (
            f"the file is cut off: its last {size - offset} bytes (from byte {offset} of {size}) are an "
            "incomplete record, as when writing stopped mid-way; everything before them was read"
        )
    return f"damaged at byte {offset} of {size} ({detail}); everything before it was read"


def not_a_recording(path: str | os.PathLike[str], summary: RecordingSummary) -> RecordingError:
    """The error for a file read to its end (``summary``) without finding a robot: empty or not a recording."""
    why = f": {summary.error}" if summary.error else ""
    return RecordingError(f"{os.fspath(path)}: no robot id in the recording (empty or not a tetra recording){why}")


def recorded_robot(path: str | os.PathLike[str]) -> tuple[str, int]:
    """(robot id, time zero in ns since the epoch) of a recording, reading only its start.

    The robot id is the recorder's metadata, else the first message's key; time zero is the earlier of the
    recording's start and its first message. Raises :class:`RecordingError` for a file that is not a tetra
    recording (empty, not MCAP, no robot), saying why in words: ``tetra replay``, ``tetra report`` and
    ``tetra report --foxglove`` refuse it with this message.
    """
    summary = RecordingSummary()
    first = next(iter(read_recording(path, summary=summary)), None)
    meta = summary.metadata.get("tetra.recording", {})
    robot = meta.get("robot_id") or (keys.robot_id_from_key(first.key) if first is not None else None)
    if robot is None:
        raise not_a_recording(path, summary)
    candidates = [int(meta["started_ns"])] if meta.get("started_ns", "").isdigit() else []
    if first is not None:
        candidates.append(first.log_time)
    return robot, min(candidates, default=0)


def read_recording(
    path: str | os.PathLike[str],
    *,
    summary: RecordingSummary | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[RecordedMessage]:
    """Every message of a recording in arrival order; works on files cut off at any byte.

    Reads the data section sequentially with the mcap library's stream reader, chunk by chunk, checking
    each chunk's CRC; it stops at the first record that is incomplete or corrupt and so yields every
    message of every complete chunk (the state of ``summary`` says where and why it stopped). Only messages
    with ``start_ns <= log_time < end_ns`` are yielded. ``progress(done, total)`` is called in bytes.
    """
    from mcap.records import Channel, Chunk, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader, breakup_chunk

    summary = summary if summary is not None else RecordingSummary()
    try:
        stream = open(path, "rb")  # noqa: SIM115 (closed in finally)
    except OSError as exc:
        raise RecordingError(f"cannot open {os.fspath(path)}: {exc.strerror or exc}") from None
    try:
        summary.size = os.fstat(stream.fileno()).st_size
        counted = _Counted(stream)
        reader = StreamReader(counted, emit_chunks=True, validate_crcs=True, record_size_limit=1 << 30)  # type: ignore[arg-type]
        channels: dict[int, Channel] = {}
        sequence = 0
        records = reader.records
        last_good = 0
        footer = False
        while True:
            try:
                record = next(records)
                # Channels are defined inside chunks, so every chunk is opened even when seeking.
                inner: list[Any] = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            except StopIteration:
                summary.complete = footer
                break
            except Exception as exc:  # any damage (short read, CRC, zstd, struct) ends the readable part
                summary.truncated_at = last_good
                summary.error = describe_damage(exc, last_good, summary.size)
                break
            last_good = counted.offset
            if isinstance(record, Chunk):
                summary.chunks += 1
            if progress is not None:
                progress(counted.offset, summary.size)
            for rec in inner:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    channel = channels.get(rec.channel_id)
                    if channel is None:
                        continue
                    seq = sequence
                    sequence += 1
                    if start_ns is not None and rec.log_time < start_ns:
                        continue
                    if end_ns is not None and rec.log_time >= end_ns:
                        continue
                    summary.messages += 1
                    meta = channel.metadata
                    yield RecordedMessage(
                        key=meta.get("key", channel.topic),
                        kind=meta.get("kind", KIND_RAW),
                        log_time=rec.log_time,
                        sequence=seq,
                        data=bytes(rec.data),
                        encoding=meta.get("zenoh_encoding", ""),
                    )
                elif isinstance(rec, Metadata):
                    summary.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    footer = True
        if progress is not None:
            progress(summary.size if summary.complete else last_good, summary.size)
    finally:
        stream.close()
