"""The recorder: a robot's Zenoh traffic to an MCAP file (``tetra record``, ``--record``).

A :class:`Recorder` started on a session (``tetra record``, ``tetra console --record``) subscribes to
everything under ``tetra/<robot>/**`` (intents, state, disparity maps,
the simulation's ground-truth pose, anything added later) and to the robot's liveliness tokens. Its
Zenoh callback only stamps the sample and appends it to a bounded queue; a writer thread decodes,
converts and writes. When the queue is full, samples are dropped and counted: recording never holds up
the Zenoh threads, and so never the edge's control loop (docs/recording.md, bench/bench_recording.py).
``tetra edge --record`` does not subscribe: the edge's transport offers the recorder the very bytes it
puts and receives, in-process (:func:`open_recording`), which saves Zenoh a second delivery of every
sample inside the edge.

The file layout (MCAP, https://mcap.dev; opens in Foxglove and the ``mcap`` CLI) and the conversion of one
sample are :mod:`recording.format`'s.

Log times are nanoseconds on the wall clock read once at start and advanced by the monotonic clock, so
they never go backwards (an NTP step cannot reorder a recording) and still read as dates in Foxglove.


Crash safety: chunks are closed every ``chunk_size`` bytes or ``flush_interval`` seconds, whichever comes
first, flushed to the OS and (by default) fsynced, so a recording cut off by kill -9, power loss or a full
disk reads back up to its last complete chunk with :func:`recording.reader.read_recording` (which reads the
data section sequentially and stops at the first incomplete or corrupt record). A full disk (ENOSPC) or any
other write error stops the recording, is reported in :meth:`Recorder.status` and the log, and never raises
into the edge.

The ``mcap`` library is imported only when a recording is opened (it is the optional ``record`` extra).
"""

from __future__ import annotations

import errno
import io
import logging
import math
import os
import random
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import IO, Any, BinaryIO, Final

import msgpack

from common import keys, protocol
from recording.format import (
    FORMAT_VERSION,
    KIND_LIVELINESS,
    KIND_RAW,
    PROFILE,
    RecordingError,
    _b64,
    _dumps,
    channel_of,
    convert,
    json_schemas,
    kind_of_key,
)
from recording.wellknown import COMPRESSED_SCHEMA_NAME, DEPTH_SCHEMA_NAME, schema_record

log = logging.getLogger("tetra.record")

DEFAULT_CHUNK_SIZE: Final = 256 * 1024
"""bytes. Uncompressed size at which a chunk is closed (see docs/recording.md for the choice)."""
DEFAULT_FLUSH_INTERVAL: Final = 1.0
"""s. Longest time a message stays in an open chunk: the most a kill -9 can lose."""
DEFAULT_QUEUE_BYTES: Final = 32 * 1024 * 1024
"""bytes. Bound of the callback -> writer queue (about 30 s of 60 maps/s at 15 kB)."""
DEFAULT_QUEUE_ITEMS: Final = 20000
"""messages. Bound of the same queue in messages."""
_POLL: Final = 0.05
"""s. The writer looks at the queue this often (the callback never wakes it: appending is all it does). 50 ms
batches about 13 messages at 60 maps/s and 100 Hz state; polling every 10 ms cost a third more CPU in
wake-ups (docs/benchmarks.md). The queue bound, not the poll, limits what a burst can hold."""
_YIELD: Final = 0.0001
"""s. The writer sleeps this long after each :data:`_SLICE` of work on a batch: a real sleep releases the GIL
and leaves it free, so a control thread that wakes up meanwhile takes it at once instead of waiting up to an
interpreter switch interval (5 ms)."""
_STEP_ASIDE: Final = 0.0006
"""s. With :meth:`Recorder.step_aside_for`, the writer starts no message this close before a control tick is
due: a 0.2 ms slice, one message (<= 0.1 ms), the pacer's spin margin (0.2 ms) and a wake-up (0.1 ms)."""
_AFTER_TICK: Final = 0.0002
"""s. How long after the deadline the writer sleeps when it stepped aside: the tick has started by then."""
_SLICE: Final = 0.0002
"""s. Longest stretch the writer works on queued messages without yielding the GIL (messages cost 10-40 us
each, so a 50 ms batch yields a few times; sleeping after every message cost more CPU in wake-ups than the
writing itself)."""

_QUERIES: Final = (("tetra.info", keys.info_query), ("tetra.config", keys.config_query))
"""The robot's queryables whose replies a recording keeps: metadata record name, key of a robot id."""


class _Clock:
    """ns since the Unix epoch: the wall clock read once, then advanced by the monotonic clock."""

    def __init__(self) -> None:
        self._wall0 = time.time_ns()
        self._mono0 = time.monotonic_ns()

    def __call__(self) -> int:
        return self._wall0 + (time.monotonic_ns() - self._mono0)


@dataclass
class _Counters:
    received: int = 0
    written: int = 0
    dropped: int = 0
    """Dropped because the queue was full."""
    lost: int = 0
    """Accepted into the queue but never written (after a write error, or not drained at close)."""
    raw: int = 0
    """Written to a raw channel (invalid or not exactly JSON-convertible)."""
    flushes: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)


_Item = tuple[int, str, str, bytes, str]
"""(log time ns, kind, key, payload, Zenoh encoding or "")."""


class Recorder:
    """Records every message on ``tetra/<robot_id>/**`` to an MCAP file.

    Use from the console or a tool (docs/recording.md)::

        recorder = Recorder(path, robot_id).start(session)   # session: an open zenoh.Session

    The edge instead opens it without subscribing (:func:`open_recording`) and has its transport feed
    it through :meth:`offer`, :meth:`offer_liveliness` and :meth:`add_query_reply`.
        ...
        recorder.close()                                     # or: with Recorder(...).start(s): ...

    ``output`` is a path (refused if it exists, unless ``overwrite``) or an open binary stream (tests).
    ``chunk_size`` (bytes of records) and ``flush_interval`` (s) close a chunk, whichever comes first;
    ``fsync`` syncs the file at each time-limit flush; ``queue_bytes`` / ``queue_items`` bound the
    callback -> writer queue (beyond: dropped and counted); ``compression`` is the chunk compression
    (zstd, lz4, none); ``metadata`` (str -> str) goes into the ``tetra.recording`` metadata record.

    :meth:`offer` is the callback body and may be called directly to record without Zenoh. Nothing here
    raises into the caller after :meth:`start`: write errors (a full disk) stop the recording and show in
    :meth:`status`.
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | BinaryIO,
        robot_id: str,
        *,
        overwrite: bool = False,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval: float = DEFAULT_FLUSH_INTERVAL,
        fsync: bool = True,
        queue_bytes: int = DEFAULT_QUEUE_BYTES,
        queue_items: int = DEFAULT_QUEUE_ITEMS,
        compression: str = "zstd",
        metadata: Mapping[str, str] | None = None,
        well_known: bool = False,
    ) -> None:
        self.robot_id = keys.check_robot_id(robot_id)
        if not 1024 <= chunk_size <= 64 * 1024 * 1024:
            raise RecordingError(f"chunk_size = {chunk_size}: allowed range is [1024, 67108864] bytes")
        if not (math.isfinite(flush_interval) and 0.01 <= flush_interval <= 60.0):
            raise RecordingError(f"flush_interval = {flush_interval}: allowed range is [0.01, 60] s")
        if queue_bytes < 1024 or queue_items < 1:
            raise RecordingError(f"queue bounds {queue_bytes} bytes / {queue_items} items are too small")
        if compression not in ("zstd", "lz4", "none"):
            raise RecordingError(f"compression = {compression!r}: allowed values are zstd, lz4, none")
        self._output = output
        self._overwrite = overwrite
        self._chunk_size = chunk_size
        self._flush_interval = flush_interval
        self._fsync = fsync
        self._queue_bytes_max = queue_bytes
        self._queue_items_max = queue_items
        self._compression = compression
        self._metadata = dict(metadata or {})
        self.well_known = bool(well_known)
        """Also write each map's depth image and each camera image's picture in Foxglove's schemas (see
        :func:`recording.format.convert`): ``tetra record`` does by default, the edge's ``--record`` does not."""
        self.path: str | None = None if hasattr(output, "write") else os.fspath(output)

        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._queue: deque[_Item] = deque()
        self._queued_bytes = 0
        self._clock = _Clock()
        self.counters = _Counters()
        self._error: str | None = None
        self._disk_full = False
        self._closing = False
        self._accepting = False
        self._thread: threading.Thread | None = None
        self._stream: IO[bytes] | None = None
        self._owns_stream = False
        self._writer: Any = None
        self._channels: dict[tuple[str, str], int] = {}
        self._schema_ids: dict[str, int] = {}
        self._subscribers: list[Any] = []
        self._session: Any = None
        self._bytes_written = 0
        self._started_ns = 0
        self._callback_errors = 0
        self._next_tick: Callable[[], float | None] | None = None
        self._queries_pending = False
        self._queries_answered: set[str] = set()  # metadata names already recorded from a reply
        self._replies_pending: list[tuple[str, str, bytes]] = []
        self._chunk_bytes = 0
        self._delete_kind: Any = None

    # -- life cycle ---------------------------------------------------------------------------------

    def open(self) -> Recorder:
        """Open the file, write the header, schemas and metadata, start the writer thread.

        Raises :class:`RecordingError` if the file cannot be created (exists, no directory, no
        permission) or the ``mcap`` library is missing. Call :meth:`start` instead to also subscribe.
        """
        if self._thread is not None:
            return self
        if self._closing:
            raise RecordingError("this recorder was closed; make a new one")
        try:
            from mcap.writer import CompressionType, Writer
        except ImportError as exc:
            raise RecordingError(
                f"recording needs the 'mcap' package (pip install 'tetra-teleop[record]'): {exc}"
            ) from None
        if self.well_known:
            try:
                import foxglove.messages  # noqa: F401
            except ImportError as exc:
                raise RecordingError(
                    "Foxglove images in the recording need foxglove-sdk (pip install "
                    f"'tetra-teleop[foxglove]'), or leave them out: {exc}"
                ) from None
        if self.path is not None:
            try:
                self._stream = open(self.path, "wb" if self._overwrite else "xb")  # noqa: SIM115 (kept open)
            except FileExistsError:
                raise RecordingError(f"{self.path} exists; choose another name or pass --overwrite") from None
            except OSError as exc:
                raise RecordingError(f"cannot create {self.path}: {exc.strerror or exc}") from None
            self._owns_stream = True
        elif isinstance(self._output, io.RawIOBase):
            # Buffered here rather than inside mcap's Writer, so that flush() reaches the raw stream.
            self._stream = io.BufferedWriter(self._output)
        else:
            self._stream = self._output  # type: ignore[assignment]
        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
            self._compression
        ]
        try:
            # Chunks are closed here (see _write), not by the library, so that the records of one sample
            # (a map and its header) always share a chunk and a time limit applies too.
            assert self._stream is not None
            self._writer = Writer(self._stream, chunk_size=1 << 40, compression=compression, enable_crcs=True)
            self._writer.start(profile=PROFILE, library=f"tetra-teleop recorder {FORMAT_VERSION}")
            for name, data in json_schemas().items():
                self._schema_ids[name] = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            if self.well_known:
                for name in (DEPTH_SCHEMA_NAME, COMPRESSED_SCHEMA_NAME):
                    encoding, data = schema_record(name)
                    self._schema_ids[name] = self._writer.register_schema(name=name, encoding=encoding, data=data)
            self._started_ns = self._clock()
            meta = {
                "format_version": str(FORMAT_VERSION),
                "robot_id": self.robot_id,
                "started_ns": str(self._started_ns),
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self._started_ns / 1e9)),
                "clock": "log_time: ns since the Unix epoch, wall clock at start advanced by the monotonic clock",
                "host": os.uname().nodename,
                "protocol_schema": str(protocol.SCHEMA_VERSION),
                "chunk_size": str(self._chunk_size),
                "flush_interval": str(self._flush_interval),
            }
            meta.update({str(k): str(v) for k, v in self._metadata.items()})
            self._writer.add_metadata("tetra.recording", meta)
            self._writer.flush()
        except OSError as exc:
            self._close_stream()
            raise RecordingError(f"cannot write {self.path or 'the stream'}: {exc.strerror or exc}") from None
        self._accepting = True
        self._thread = threading.Thread(target=self._run, name="tetra-recorder", daemon=True)
        self._thread.start()
        log.info("recording %s to %s", keys.robot_prefix(self.robot_id), self.path or "a stream")
        return self

    def start(self, session: Any) -> Recorder:
        """:meth:`open`, then subscribe to the robot's keys and liveliness tokens on ``session``.

        The session stays the caller's: :meth:`close` undeclares the subscribers but does not close it.
        Calling it again with a new session (a console that reconnected) moves the subscriptions there and
        keeps writing the same file.
        """
        import zenoh

        self.open()
        self._undeclare()
        self._session = session
        self._delete_kind = zenoh.SampleKind.DELETE
        prefix = keys.robot_prefix(self.robot_id)
        try:
            self._subscribers.append(session.declare_subscriber(f"{prefix}/**", self._on_sample))
            self._subscribers.append(
                session.liveliness().declare_subscriber(f"{prefix}/alive/**", self._on_liveliness, history=True)
            )
        except Exception as exc:  # a closed session or a refused key: report, keep the file valid
            self.close()
            raise RecordingError(f"cannot subscribe to {prefix}/**: {exc}") from exc
        # The robot's info and configuration, for the report and for replay's queryables; asked from the
        # writer thread so that start() never waits on the network.
        self._queries_pending = True
        self._wake.set()
        return self

    def close(self, timeout: float = 10.0) -> dict[str, Any]:
        """Stop receiving, write what is queued, finish the file (summary, footer) and close it.

        Returns :meth:`status`. Safe to call twice and after a write error.
        """
        with self._lock:
            self._closing = True
        self._undeclare()
        self._accepting = False
        self._closing = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.error("recorder writer did not finish within %.1f s; the file keeps its complete chunks", timeout)
        return self.status()

    @property
    def next_tick(self) -> Callable[[], float | None] | None:
        """What :meth:`step_aside_for` was given: when the next control tick is due, or None."""
        return self._next_tick

    def step_aside_for(self, next_deadline: Callable[[], float | None] | None) -> None:
        """Keep the writer off the GIL when a control tick is due: before each message it asks
        ``next_deadline()`` (a time on ``time.monotonic``, e.g. :meth:`robot_edge.pacing.Pacer.next_deadline`)
        and, within :data:`_STEP_ASIDE` of it, sleeps until just after it. The edge's ``--record`` sets its
        control loop's pacer here, so the writer never holds the GIL when the control thread wakes. None
        turns it off."""
        self._next_tick = next_deadline

    def _step_aside(self) -> None:
        next_deadline = self._next_tick
        if next_deadline is None:
            return
        # Asked again after each sleep: a sleep that overshoots (a busy machine) may end just before the next tick.
        for _ in range(3):
            try:
                deadline = next_deadline()
            except Exception:  # a pacer being torn down: just write
                return
            if deadline is None:
                return
            until = deadline - time.monotonic()
            if not 0.0 < until < _STEP_ASIDE:
                return
            time.sleep(until + _AFTER_TICK)

    def _undeclare(self) -> None:
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception as exc:  # the session may already be closed; the file matters more
                log.debug("undeclare failed: %s", exc)
        self._subscribers.clear()

    def __enter__(self) -> Recorder:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- producer side (Zenoh threads) ---------------------------------------------------------------

    def offer(
        self, key: str, payload: bytes, kind: str | None = None, encoding: str = "", log_time: int | None = None
    ) -> bool:
        """Queue one message (never blocks, never raises); False if it was dropped (queue full or stopped).

        ``log_time`` (ns) overrides the recorder's clock, for importing messages with known times; the
        caller then keeps them in order.
        """
        if kind is None:
            kind = kind_of_key(key, self.robot_id)
        with self._lock:
            if self._closing:  # a callback still in flight while close() undeclares: not part of the run
                return False
            self.counters.received += 1
            if not self._accepting:
                self.counters.dropped += 1
                return False
            if len(self._queue) >= self._queue_items_max or self._queued_bytes + len(payload) > self._queue_bytes_max:
                self.counters.dropped += 1
                return False
            # The stamp is taken under the lock so queue order and log-time order are the same.
            self._queue.append((self._clock() if log_time is None else log_time, kind, key, payload, encoding))
            self._queued_bytes += len(payload)
        return True

    def offer_liveliness(self, key: str, alive: bool) -> bool:
        """Queue a liveliness change of token ``key`` (appeared: ``alive``); as :meth:`offer`."""
        return self.offer(key, b"\x01" if alive else b"\x00", KIND_LIVELINESS)

    def add_query_reply(self, name: str, key: str, payload: bytes) -> None:
        """Record a queryable's reply as metadata record ``name`` (``tetra.info``, ``tetra.config``).

        For a recorder fed in-process by the process that answers the query (the edge's ``--record``),
        which has the reply at hand instead of asking for it over Zenoh as :meth:`start` does. Written by
        the writer thread, in the same layout as the asked-for replies; never blocks, never raises.
        """
        with self._lock:
            if not self._closing:
                self._replies_pending.append((name, key, bytes(payload)))
        self._wake.set()

    def _on_sample(self, sample: Any) -> None:
        try:
            if sample.kind == self._delete_kind:
                return
            self.offer(str(sample.key_expr), sample.payload.to_bytes(), encoding=str(sample.encoding))
        except Exception:  # Zenoh swallows callback exceptions: count them instead
            self._callback_errors += 1

    def _on_liveliness(self, sample: Any) -> None:
        try:
            key, alive = str(sample.key_expr), sample.kind != self._delete_kind
            self.offer_liveliness(key, alive)
            if alive and key == keys.robot_liveliness(self.robot_id) and len(self._queries_answered) < len(_QUERIES):
                # The robot (re)appeared after the recorder started, or its queryables were not reachable
                # yet when we first asked: ask again for whatever is still missing.
                self._queries_pending = True
                self._wake.set()
        except Exception:
            self._callback_errors += 1

    # -- writer thread --------------------------------------------------------------------------------

    def _run(self) -> None:
        last_flush = time.monotonic()
        dither = random.Random()
        while True:
            if self._queries_pending:
                self._queries_pending = False
                self._record_queries()
            if self._replies_pending:
                self._write_pending_replies()
            # Poll rather than be woken per message: the producer (a Zenoh callback) then only appends,
            # and the writer handles what arrived in a batch, 20 wake-ups a second whatever the rate. The
            # poll is dithered (+-25 %) so that its batches never lock in phase with a periodic control loop
            # (50 ms is a multiple of 10 ms: undithered, every fifth tick could wake under a batch).
            poll = _POLL * (0.75 + 0.5 * dither.random())
            self._wake.wait(timeout=min(poll, max(0.0, self._flush_interval - (time.monotonic() - last_flush))))
            self._wake.clear()
            slice_start = time.perf_counter()
            while True:
                with self._lock:
                    item = self._queue.popleft() if self._queue else None
                    if item is not None:
                        self._queued_bytes -= len(item[3])
                    more = bool(self._queue)
                if item is None:
                    break
                self._step_aside()
                self._write(item)
                if more and time.perf_counter() - slice_start >= _SLICE:
                    time.sleep(_YIELD)
                    slice_start = time.perf_counter()
            now = time.monotonic()
            if self._closing:
                break
            if now - last_flush >= self._flush_interval:
                self._flush()
                last_flush = now
        self._finish()

    def _record_queries(self) -> None:
        """Store the robot's info and config replies as metadata (best effort, 1 s each).

        Asked when the recorder starts, and again whenever the robot's liveliness token appears while a
        reply is still missing (a recorder started before the robot, or before its queryables reached us).
        """
        for name, key_of in _QUERIES:
            if name in self._queries_answered:
                continue
            selector = key_of(self.robot_id)
            try:
                for reply in self._session.get(selector, timeout=1.0):
                    ok = getattr(reply, "ok", None)
                    if ok is None:
                        continue
                    self._record_reply(name, str(ok.key_expr), ok.payload.to_bytes())
                    break
            except Exception as exc:  # no edge yet, or a closed session: the recording goes on
                log.debug("query %s failed: %s", selector, exc)

    def _write_pending_replies(self) -> None:
        """Write the replies handed over by :meth:`add_query_reply`."""
        with self._lock:
            replies, self._replies_pending = self._replies_pending, []
        for name, key, payload in replies:
            self._record_reply(name, key, payload)

    def _record_reply(self, name: str, key: str, payload: bytes) -> None:
        self._queries_answered.add(name)
        self._metadata_record(name, _reply_metadata(key, payload))

    def _metadata_record(self, name: str, data: dict[str, str]) -> None:
        if self._error is not None:
            return
        try:
            self._writer.add_metadata(name, data)
        except OSError as exc:
            self._fail(exc)

    def _channel(self, kind: str, key: str, encoding: str) -> int:
        ident = self._channels.get((kind, key))
        if ident is None:
            topic, message_encoding, schema_name = channel_of(kind, key)
            schema = 0 if schema_name is None else self._schema_ids[schema_name]
            # The Zenoh encoding of the key's first sample, so a replay publishes with the same one.
            ident = self._writer.register_channel(
                topic=topic,
                message_encoding=message_encoding,
                schema_id=schema,
                metadata={"key": key, "kind": kind, "zenoh_encoding": encoding},
            )
            self._channels[(kind, key)] = ident
        return int(ident)

    def _write(self, item: _Item) -> None:
        log_time, kind, key, payload, encoding = item
        if self._error is not None:
            self.counters.lost += 1
            return
        alive = kind == KIND_LIVELINESS
        records = (
            [(kind, _dumps({"alive": payload == b"\x01"}))]
            if alive
            else convert(kind, payload, well_known=self.well_known, log_time=log_time)
        )
        try:
            for written_kind, data in records:
                channel = self._channel(written_kind, key, encoding)
                self._writer.add_message(
                    channel_id=channel,
                    log_time=log_time,
                    publish_time=log_time,
                    data=data,
                    sequence=self.counters.written & 0xFFFFFFFF,
                )
                self._bytes_written += len(data)
        except OSError as exc:
            self.counters.lost += 1
            self._fail(exc)
            return
        self._chunk_bytes += sum(len(data) for _, data in records)
        if self._chunk_bytes >= self._chunk_size:
            self._flush(sync=False)
        self.counters.written += 1
        main_kind = records[0][0]
        self.counters.by_kind[main_kind] = self.counters.by_kind.get(main_kind, 0) + 1
        if main_kind == KIND_RAW:
            self.counters.raw += 1

    def _flush(self, *, sync: bool = True) -> None:
        """Close the open chunk and hand it to the OS; fsync too when ``sync`` (on the time limit)."""
        if self._error is not None:
            return
        self._chunk_bytes = 0
        try:
            self._writer.flush()
            if sync and self._fsync and self._stream is not None:
                try:
                    os.fsync(self._stream.fileno())
                except (AttributeError, OSError, ValueError) as exc:
                    if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
                        raise
                    # streams without a file descriptor (tests, pipes): nothing to sync
            self.counters.flushes += 1
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self._disk_full = exc.errno == errno.ENOSPC
        self._error = f"{'disk full' if self._disk_full else 'write error'}: {exc.strerror or exc}"
        log.error(
            "recording to %s stopped: %s (the file keeps its complete chunks)", self.path or "stream", self._error
        )
        with self._lock:
            # Nothing more can be written; keep accepting calls (cheaply) but count what is lost.
            self.counters.lost += len(self._queue)
            self._queue.clear()
            self._queued_bytes = 0
            self._accepting = False

    def _finish(self) -> None:
        with self._lock:
            self.counters.lost += len(self._queue)
            self._queue.clear()
            self._queued_bytes = 0
        self._write_pending_replies()  # handed over just before close(): still part of the run
        if self._error is None:
            try:
                self._writer.add_metadata(
                    "tetra.recording.end",
                    {
                        "stopped_ns": str(self._clock()),
                        "received": str(self.counters.received),
                        "written": str(self.counters.written),
                        "dropped": str(self.counters.dropped),
                        "callback_errors": str(self._callback_errors),
                    },
                )
                self._writer.finish()
                self._stream.flush()  # type: ignore[union-attr]
                if self._fsync and self._owns_stream:
                    os.fsync(self._stream.fileno())  # type: ignore[union-attr]
            except OSError as exc:
                self._fail(exc)
        self._close_stream()
        log.info(
            "recording closed: %d messages written, %d dropped, %d lost%s",
            self.counters.written,
            self.counters.dropped,
            self.counters.lost,
            f" ({self._error})" if self._error else "",
        )

    def _close_stream(self) -> None:
        if self._owns_stream and self._stream is not None:
            try:
                self._stream.close()
            except OSError as exc:  # the final flush of a full disk fails again: already reported
                log.debug("close: %s", exc)
        self._stream = None

    # -- status ---------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """Scalars for logs, the edge's state and tests: counts, queue fill, bytes and the error if any."""
        c = self.counters
        return {
            "path": self.path,
            "recording": self._accepting,
            "received": c.received,
            "written": c.written,
            "dropped": c.dropped,
            "lost": c.lost,
            "raw": c.raw,
            "flushes": c.flushes,
            "queue": len(self._queue),
            "queue_bytes": self._queued_bytes,
            "bytes_in": self._bytes_written,
            "callback_errors": self._callback_errors,
            "disk_full": self._disk_full,
            "error": self._error,
            "replies": sorted(self._queries_answered),
        }

    @property
    def error(self) -> str | None:
        """The error that stopped the recording, or None."""
        return self._error


def _reply_metadata(key: str, payload: bytes) -> dict[str, str]:
    """The metadata record of a query reply: its key, the payload in base64 and as JSON (if it is)."""
    return {"key": key, "payload": _b64(payload), "json": _json_or_empty(payload)}


def _json_or_empty(payload: bytes) -> str:
    try:
        return _dumps(msgpack.unpackb(payload, raw=False, strict_map_key=False), non_str_keys=True).decode()
    except Exception:  # not msgpack or not JSON-able: the base64 copy is enough
        return ""
