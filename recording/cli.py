"""``tetra record``, the ``--record`` hook of the edge and the console, their Zenoh options, the progress bar."""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from common import keys
from recording import wellknown
from recording.format import RecordingError
from recording.writer import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_INTERVAL, DEFAULT_QUEUE_BYTES, Recorder

log = logging.getLogger("tetra.record")


# ---------------------------------------------------------------------------------------------------
# a progress bar for long files (replay, report)


class Progress:
    """A one-line progress bar on a terminal, or a line every few seconds elsewhere (logs, CI)."""

    def __init__(
        self, label: str, *, stream: IO[str] | None = None, enabled: bool = True, unit: str = "MB", scale: float = 1e6
    ) -> None:
        self._label = label
        self._stream = stream if stream is not None else sys.stderr
        self._enabled = enabled
        self._tty = bool(getattr(self._stream, "isatty", lambda: False)())
        self._unit = unit
        self._scale = scale
        self._last = 0.0
        self._t0 = time.monotonic()
        self._shown = False
        self.extra = ""

    def __call__(self, done: float, total: float) -> None:
        """Show ``done`` of ``total`` (at most 10 times a second on a terminal, every 5 s elsewhere)."""
        if not self._enabled:
            return
        now = time.monotonic()
        if not self._shown and self._last == 0.0:
            self._t0 = now  # count from the first update, not from construction (imports come between)
        if now - self._last < (0.1 if self._tty else 5.0) and done < total:
            return
        self._last = now
        frac = min(1.0, done / total) if total > 0 else 1.0
        text = (
            f"{self._label} {frac * 100:5.1f}% {done / self._scale:.1f}/{total / self._scale:.1f} {self._unit}"
            f" {now - self._t0:.0f} s{(' ' + self.extra) if self.extra else ''}"
        )
        if self._tty:
            width = 24
            filled = int(frac * width)
            self._stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}\x1b[K")
        else:
            self._stream.write(text + "\n")
        self._stream.flush()
        self._shown = True

    def close(self) -> None:
        """End the bar's line."""
        if self._enabled and self._tty and self._shown:
            self._stream.write("\n")
            self._stream.flush()


# ---------------------------------------------------------------------------------------------------
# the --record hook for the edge and the console


def add_record_argument(parser: argparse.ArgumentParser) -> None:
    """``--record FILE.mcap``: the option the edge and the console offer (see :func:`start_recording`)."""
    parser.add_argument(
        "--record",
        metavar="FILE.mcap",
        default=None,
        help="record every message of this robot to an MCAP file (tetra replay / tetra report)",
    )


def start_recording(path: str | os.PathLike[str] | None, robot_id: str, session: Any) -> Recorder | None:
    """A started :class:`Recorder` on ``session``, or None if ``path`` is None or recording cannot start.

    A recording that cannot start (file exists, no space, no ``mcap`` package) is logged as an error and
    the caller runs on without it: recording must never stop a robot from running. Close the recorder
    before the session (``recorder.close()``); ``recorder.error`` says if it stopped on its own.
    """
    if path is None:
        return None
    try:
        return Recorder(path, robot_id).start(session)
    except (RecordingError, ValueError) as exc:
        log.error("not recording: %s", exc)
        return None


def open_recording(
    path: str | os.PathLike[str] | None, robot_id: str, metadata: Mapping[str, str] | None = None
) -> Recorder | None:
    """An opened :class:`Recorder` subscribed to nothing, or None if ``path`` is None or it cannot open.

    The ``tetra edge --record`` hook: the edge feeds it its own traffic in-process (every state, map and
    ground-truth pose it puts, every intent and console liveliness change it receives, its own token),
    through :meth:`Recorder.offer`, :meth:`Recorder.offer_liveliness` and :meth:`Recorder.add_query_reply`
    (robot_edge/transport.py :class:`~robot_edge.transport.EdgeTransport` ``recorder``). That saves the
    second delivery of every sample to a subscriber in the same process. Errors as :func:`start_recording`.
    """
    if path is None:
        return None
    try:
        return Recorder(path, robot_id, metadata=metadata).open()
    except (RecordingError, ValueError) as exc:
        log.error("not recording: %s", exc)
        return None


# ---------------------------------------------------------------------------------------------------
# Zenoh configuration shared by tetra record and tetra replay


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """--config, --connect, --listen, --mode: how tetra record / replay join the network."""
    parser.add_argument("--config", type=Path, help="Zenoh JSON5 configuration (see deploy/zenoh/)")
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/192.0.2.10:7447 (repeatable)",
    )
    parser.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT", help="endpoint to listen on (repeatable)"
    )
    parser.add_argument("--mode", choices=("peer", "client"), help="Zenoh mode (default: the file's, else peer)")
    parser.add_argument(
        "--no-multicast", action="store_true", help="disable multicast scouting (use with --connect/--listen)"
    )


def zenoh_config(args: argparse.Namespace) -> Any:
    """A zenoh.Config from the arguments of :func:`add_zenoh_arguments`; ValueError for a missing file."""
    import zenoh

    if args.config is not None:
        if not Path(args.config).is_file():
            raise ValueError(f"Zenoh config {str(args.config)!r} does not exist")
        config = zenoh.Config.from_file(str(args.config))
    else:
        config = zenoh.Config()
    if args.mode:
        config.insert_json5("mode", json.dumps(args.mode))
    if args.connect:
        config.insert_json5("connect/endpoints", json.dumps(list(args.connect)))
    if args.listen:
        config.insert_json5("listen/endpoints", json.dumps(list(args.listen)))
    if args.no_multicast:
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "false")
    return config


# ---------------------------------------------------------------------------------------------------
# tetra record


def main(argv: list[str]) -> int:
    """Entry point of ``tetra record --robot <id> -o run.mcap``."""
    parser = argparse.ArgumentParser(
        prog="tetra record", description="Record a robot's Zenoh traffic (tetra/<id>/**) to an MCAP file."
    )
    parser.add_argument("--robot", required=True, help="robot id (records tetra/<id>/**)")
    parser.add_argument("-o", "--output", required=True, type=Path, help="MCAP file to write")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    parser.add_argument(
        "--chunk-size",
        type=int,
        default=DEFAULT_CHUNK_SIZE // 1024,
        metavar="KiB",
        help=f"close a chunk at this size (default {DEFAULT_CHUNK_SIZE // 1024})",
    )
    parser.add_argument(
        "--flush-interval",
        type=float,
        default=DEFAULT_FLUSH_INTERVAL,
        metavar="S",
        help=f"close a chunk after this long: the most a crash loses (default {DEFAULT_FLUSH_INTERVAL})",
    )
    parser.add_argument("--no-fsync", action="store_true", help="do not fsync after each flush")
    parser.add_argument(
        "--queue-mb",
        type=float,
        default=DEFAULT_QUEUE_BYTES / 2**20,
        metavar="MB",
        help="bound of the receive queue; beyond it messages are dropped and counted",
    )
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    parser.add_argument(
        "--no-foxglove-images",
        action="store_true",
        help="do not add, beside each map and camera image, its depth image (foxglove.RawImage) and "
        "picture (foxglove.CompressedImage) that Foxglove shows: about 1 ms of CPU per map",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no periodic status line")
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        keys.check_robot_id(args.robot)
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise ValueError(f"--duration {args.duration}: expected a positive number of seconds")
        config = zenoh_config(args)
        well_known = not args.no_foxglove_images
        if well_known and not wellknown.available():  # an optional extra missing must not stop a recording
            print(
                "tetra record: foxglove-sdk is not installed: recording without Foxglove images "
                "(pip install 'tetra-teleop[foxglove]' to add them)",
                file=sys.stderr,
            )
            well_known = False
        recorder = Recorder(
            args.output,
            args.robot,
            overwrite=args.overwrite,
            chunk_size=args.chunk_size * 1024,
            flush_interval=args.flush_interval,
            fsync=not args.no_fsync,
            queue_bytes=int(args.queue_mb * 2**20),
            compression=args.compression,
            metadata={"command": "tetra record " + " ".join(argv)},
            well_known=well_known,
        )
        recorder.open()  # file errors before touching the network
    except (ValueError, RecordingError) as exc:
        print(f"tetra record: {exc}", file=sys.stderr)
        return 2

    import zenoh

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    t0 = time.monotonic()
    with zenoh.open(config) as session:
        try:
            recorder.start(session)
        except RecordingError as exc:
            print(f"tetra record: {exc}", file=sys.stderr)
            return 1
        try:
            while not stop.wait(
                1.0 if args.duration is None else min(1.0, max(0.0, args.duration - (time.monotonic() - t0)))
            ):
                if args.duration is not None and time.monotonic() - t0 >= args.duration:
                    break
                st = recorder.status()
                if st["error"]:
                    print(f"tetra record: {st['error']}; stopping", file=sys.stderr)
                    break
                if not args.quiet:
                    print(
                        f"\r{time.monotonic() - t0:7.1f} s  {st['written']} messages  "
                        f"{st['bytes_in'] / 1e6:.1f} MB  dropped {st['dropped']}",
                        end="",
                        file=sys.stderr,
                        flush=True,
                    )
        finally:
            status = recorder.close()
    if not args.quiet:
        print(file=sys.stderr)
    print(
        f"tetra record: {status['written']} messages to {args.output} ({status['dropped']} dropped, "
        f"{status['lost']} lost){'; ' + status['error'] if status['error'] else ''}",
        file=sys.stderr,
    )
    return 1 if status["error"] else 0
