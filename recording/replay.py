"""``tetra replay run.mcap``: publish a recording on Zenoh at its recorded pace, so a console can watch it.

Every recorded message is published again on its own key with its exact wire bytes
(recording/format.py restores them), at the recorded pace divided by ``--speed`` (or as fast as
possible with ``--unpaced``), from ``--start`` seconds into the recording to ``--end``. While it runs, the
replay holds the robot's liveliness token and answers the info and config queries with the recorded
replies, so a console cannot tell it from the live robot. Paced, publishers use the edge's quality of
service (congestion control DROP, maps at low priority); unpaced, or with ``--block``, they block
instead so nothing is lost.

Safety: recorded operator intents (``cmd/``) are not published unless ``--include-commands`` is given,
and the replay refuses to start when a robot with the same id is alive on the network (a real edge would
take the replayed state for another robot's and a replayed intent would drive it). ``--robot NEW_ID``
publishes under another id (keys and the ``robot`` field of states and info are rewritten).
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack

from common import keys
from recording.cli import Progress, add_zenoh_arguments, zenoh_config
from recording.format import KIND_IMAGE, KIND_INTENT, KIND_MAP, KIND_STATE, RecordingError
from recording.reader import RecordedMessage, RecordingSummary, read_recording, recorded_robot

log = logging.getLogger("tetra.replay")


class ReplayError(RuntimeError):
    """A replay cannot start (bad file, bad options, the robot id is live on the network)."""


@dataclass
class ReplayStats:
    """What a replay did."""

    published: int = 0
    skipped: int = 0
    """Recorded messages not published: intents without include_commands (liveliness and map-header
    records are not messages and are not counted)."""
    by_kind: dict[str, int] = field(default_factory=dict)
    elapsed: float = 0.0
    """s. Wall time from the first to the last publication."""
    span: float = 0.0
    """s. Recorded time from the first to the last published message."""
    max_lag: float = 0.0
    """s. Largest delay of a publication behind its schedule (the machine could not keep up)."""
    stopped: bool = False
    """True if the replay was stopped before the end."""
    summary: RecordingSummary = field(default_factory=RecordingSummary)


def _rename(key: str, old: str, new: str) -> str:
    prefix = keys.robot_prefix(old) + "/"
    return keys.robot_prefix(new) + "/" + key[len(prefix) :] if key.startswith(prefix) else key


def _rename_payload(payload: bytes, new_id: str, field_name: str) -> bytes:
    obj = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    if isinstance(obj, dict) and field_name in obj:
        obj[field_name] = new_id
    return bytes(msgpack.packb(obj, use_bin_type=True))


class Replayer:
    """Publishes one recording on an open Zenoh session (the session stays the caller's).

    ``speed`` > 0 divides the recorded gaps; ``None`` publishes as fast as possible. ``start`` and ``end``
    are seconds from the start of the recording. ``block`` chooses congestion control BLOCK (every
    message delivered, the publisher waits) over DROP (the edge's: a slow link loses messages, never
    delays them); by default BLOCK only when unpaced. ``on_publish(message, key, payload)`` is called
    after each publication (tests, progress).
    """

    def __init__(
        self,
        path: str | Path,
        session: Any,
        *,
        speed: float | None = 1.0,
        start: float = 0.0,
        end: float | None = None,
        robot_id: str | None = None,
        include_commands: bool = False,
        check_live: bool = True,
        block: bool | None = None,
        progress: Callable[[int, int], None] | None = None,
        on_publish: Callable[[RecordedMessage, str, bytes], None] | None = None,
    ) -> None:
        if speed is not None and not (math.isfinite(speed) and speed > 0):
            raise ReplayError(f"speed = {speed}: expected a positive number (or unpaced)")
        if not (math.isfinite(start) and start >= 0):
            raise ReplayError(f"start = {start}: expected seconds >= 0 from the start of the recording")
        if end is not None and not (math.isfinite(end) and end > start):
            raise ReplayError(f"end = {end}: expected seconds after start ({start})")
        if robot_id is not None:
            keys.check_robot_id(robot_id)
        self.path = Path(path)
        if not self.path.is_file():
            raise ReplayError(f"{self.path}: no such recording")
        self.session = session
        self.speed = speed
        self.start = start
        self.end = end
        self.target_id = robot_id
        self.include_commands = include_commands
        self.check_live = check_live
        self.progress = progress
        self.on_publish = on_publish
        self.block = speed is None if block is None else block
        self._publishers: dict[str, Any] = {}
        self._queryables: list[Any] = []
        self._token: Any = None

    # -- helpers ----------------------------------------------------------------------------------------

    def _origin(self) -> tuple[str, int]:
        """(recorded robot id, time zero in ns): :func:`recording.reader.recorded_robot`."""
        try:
            return recorded_robot(self.path)
        except RecordingError as exc:
            raise ReplayError(str(exc)) from None

    def _publisher(self, message: RecordedMessage, key: str) -> Any:
        pub = self._publishers.get(key)
        if pub is None:
            import zenoh

            # Paced, the edge's congestion control by default (DROP: never queue stale data); unpaced,
            # BLOCK, because whoever replays as fast as possible wants every message.
            congestion = zenoh.CongestionControl.BLOCK if self.block else zenoh.CongestionControl.DROP
            options: dict[str, Any] = {"congestion_control": congestion}
            # The quality of service the edge uses (robot_edge/transport.py): maps low, never queued.
            if message.kind == KIND_MAP:
                options["priority"] = zenoh.Priority.DATA_LOW
            elif message.kind == KIND_IMAGE:
                options["priority"] = zenoh.Priority.BACKGROUND
            else:
                options.update(priority=zenoh.Priority.INTERACTIVE_HIGH, express=True)
            # The recorded sample's encoding; the documented one of its key if the recording has none.
            encoding = message.encoding or keys.encoding_of(message.key)
            pub = self.session.declare_publisher(key, encoding=zenoh.Encoding(encoding), **options)
            self._publishers[key] = pub
        return pub

    def _serve(self, name: str, meta: dict[str, str], source: str, target: str) -> None:
        """Answer the info / config query with the recorded reply."""
        import base64

        try:
            payload = base64.b64decode(meta["payload"])
        except (KeyError, ValueError):
            return
        if source != target:
            payload = _rename_payload(payload, target, "robot" if name == "tetra.info" else "robot_id")
        selector = keys.info_query(target) if name == "tetra.info" else keys.config_query(target)

        def reply(query: Any) -> None:
            try:
                query.reply(selector, payload, encoding=keys.MSGPACK_ENCODING)
            except Exception as exc:  # a query that went away; never let Zenoh swallow it silently
                log.debug("reply to %s failed: %s", selector, exc)

        self._queryables.append(self.session.declare_queryable(selector, reply))

    # -- the replay -------------------------------------------------------------------------------------

    def run(self, stop: threading.Event | None = None) -> ReplayStats:
        """Publish the recording; returns when it ends or ``stop`` is set."""
        stop = stop or threading.Event()
        source, zero = self._origin()
        target = self.target_id or source
        if self.check_live:
            for reply in self.session.liveliness().get(keys.robot_liveliness(target), timeout=0.5):
                if getattr(reply, "ok", None) is not None:
                    raise ReplayError(
                        f"robot {target!r} is alive on this network; replay under another id with --robot NEW_ID"
                    )
        stats = ReplayStats()
        start_ns = zero + int(self.start * 1e9)
        end_ns = None if self.end is None else zero + int(self.end * 1e9)
        served: set[str] = set()
        t_wall0: float | None = None
        t_rec0 = 0
        last_rec = 0
        try:
            for message in read_recording(
                self.path, summary=stats.summary, start_ns=start_ns, end_ns=end_ns, progress=self.progress
            ):
                for name in ("tetra.info", "tetra.config"):
                    if name not in served and name in stats.summary.metadata:
                        served.add(name)
                        self._serve(name, stats.summary.metadata[name], source, target)
                if not message.on_wire:
                    continue
                if self._token is None:
                    # Declared after the queryables (whose metadata records precede the first chunk), so
                    # that a console which sees the robot alive can already ask it for info and config.
                    self._token = self.session.liveliness().declare_token(keys.robot_liveliness(target))
                if message.kind == KIND_INTENT and not self.include_commands:
                    stats.skipped += 1
                    continue
                if stop.is_set():
                    stats.stopped = True
                    break
                if t_wall0 is None:
                    t_wall0, t_rec0 = time.monotonic(), message.log_time
                if self.speed is not None:
                    due = t_wall0 + (message.log_time - t_rec0) / 1e9 / self.speed
                    wait = due - time.monotonic()
                    if wait > 0 and stop.wait(wait):
                        stats.stopped = True
                        break
                    stats.max_lag = max(stats.max_lag, time.monotonic() - due)
                key, payload = message.key, message.payload()
                if target != source:
                    key = _rename(key, source, target)
                    if message.kind == KIND_STATE:
                        payload = _rename_payload(payload, target, "robot")
                self._publisher(message, key).put(payload)
                stats.published += 1
                stats.by_kind[message.kind] = stats.by_kind.get(message.kind, 0) + 1
                last_rec = message.log_time
                if isinstance(self.progress, Progress):  # the bar also shows where in the recording we are
                    self.progress.extra = f"at {(message.log_time - zero) / 1e9:.1f} s"
                if self.on_publish is not None:
                    self.on_publish(message, key, payload)
        finally:
            stats.elapsed = 0.0 if t_wall0 is None else time.monotonic() - t_wall0
            stats.span = 0.0 if t_wall0 is None else (last_rec - t_rec0) / 1e9
            self.close()
        return stats

    def close(self) -> None:
        """Undeclare publishers, queryables and the liveliness token."""
        for entity in [*self._publishers.values(), *self._queryables, self._token]:
            if entity is None:
                continue
            try:
                entity.undeclare()
            except Exception as exc:  # already gone with the session
                log.debug("undeclare: %s", exc)
        self._publishers.clear()
        self._queryables.clear()
        self._token = None


def main(argv: list[str]) -> int:
    """Entry point of ``tetra replay run.mcap``."""
    parser = argparse.ArgumentParser(prog="tetra replay", description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="MCAP file written by tetra record / --record")
    parser.add_argument("--speed", type=float, default=1.0, help="playback speed (2 = twice as fast)")
    parser.add_argument("--unpaced", action="store_true", help="publish as fast as possible")
    parser.add_argument("--start", type=float, default=0.0, metavar="S", help="start S seconds into the recording")
    parser.add_argument("--end", type=float, default=None, metavar="S", help="stop S seconds into the recording")
    parser.add_argument("--robot", default=None, metavar="ID", help="publish under this robot id instead")
    parser.add_argument(
        "--include-commands",
        action="store_true",
        help="also publish the recorded operator intents (cmd/): a live edge would act on them",
    )
    parser.add_argument("--loop", action="store_true", help="start again at the end, until interrupted")
    parser.add_argument(
        "--block", action="store_true", help="congestion control BLOCK: deliver every message even if the link is slow"
    )
    parser.add_argument("--force", action="store_true", help="replay even if the robot id is alive on the network")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_zenoh_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")

    import zenoh

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        config = zenoh_config(args)
    except ValueError as exc:
        print(f"tetra replay: {exc}", file=sys.stderr)
        return 2
    check_live = not args.force
    with zenoh.open(config) as session:
        while True:
            progress = Progress(f"replay {args.recording.name}", enabled=not args.quiet)
            try:
                replayer = Replayer(
                    args.recording,
                    session,
                    speed=None if args.unpaced else args.speed,
                    start=args.start,
                    end=args.end,
                    robot_id=args.robot,
                    include_commands=args.include_commands,
                    check_live=check_live,
                    block=True if args.block else None,
                    progress=progress,
                )
                stats = replayer.run(stop)
            except (ReplayError, RecordingError, ValueError) as exc:
                progress.close()
                print(f"tetra replay: {exc}", file=sys.stderr)
                return 2
            progress.close()
            s = stats.summary
            print(
                f"tetra replay: {stats.published} messages in {stats.elapsed:.1f} s "
                f"(recorded span {stats.span:.1f} s, {stats.skipped} skipped, "
                f"largest lag {stats.max_lag * 1e3:.1f} ms)"
                + ("" if s.complete else f"; recording incomplete, read to byte {s.truncated_at} ({s.error})"),
                file=sys.stderr,
            )
            if not args.loop or stop.is_set() or stats.published == 0:
                break
            check_live = False  # the token seen now is our own
    return 0
