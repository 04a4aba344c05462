"""Replay of a recording on Zenoh: the same messages in the same order, paced, seekable, safe by default."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from common import keys, protocol
from recording import Recorder
from recording.replay import Replayer, ReplayError, main
from tests.sessions import ROBOT, T0_NS, Collector, record_timed, session_messages
from tests.support import free_port, wait_for
from tests.support import loopback_peer_config as loopback_config


def test_replay_reproduces_the_message_sequence_at_the_recorded_pace(
    tmp_path: Path, network: tuple[Any, Any, Collector]
) -> None:
    replay_session, _, collector = network
    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=1.0)
    record_timed(path, messages)
    published: list[tuple[str, bytes, float]] = []
    speed = 4.0
    replayer = Replayer(
        path,
        replay_session,
        speed=speed,
        include_commands=True,
        block=True,
        on_publish=lambda m, k, p: published.append((k, p, time.monotonic())),
    )
    before = time.monotonic()
    stats = replayer.run()
    expected = [(k, p) for _, k, p in messages]
    # publication order and payloads are exactly the recording's
    assert [(k, p) for k, p, _ in published] == expected
    assert stats.published == len(messages) and stats.summary.complete
    # the watcher receives all of it; keys of equal priority keep their relative order
    assert wait_for(lambda: len(collector.without("tetra/probe/x")) >= len(expected))
    got = collector.without("tetra/probe/x")
    for key in {k for k, _ in expected}:
        assert [p for k, p in got if k == key] == [p for k, p in expected if k == key]
    assert sorted(got) == sorted(expected)
    # pacing (lower bounds only: a loaded machine can be late, never early)
    for (t, _, _), (_, _, when) in zip(messages, published, strict=True):
        assert when - before >= (t - messages[0][0]) / speed - 1e-3
    assert stats.elapsed >= stats.span / speed - 2e-3
    assert stats.span == pytest.approx(messages[-1][0] - messages[0][0], abs=1e-6)


def test_seeking_and_end_select_a_window(tmp_path: Path, network: tuple[Any, Any, Collector]) -> None:
    replay_session, _, _ = network
    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=2.0)
    record_timed(path, messages)  # time zero is the first message (t = 0)
    published: list[int] = []
    Replayer(
        path,
        replay_session,
        speed=None,
        include_commands=True,
        start=0.5,
        end=1.25,
        on_publish=lambda m, k, p: published.append(m.log_time),
    ).run()
    inside = [T0_NS + int(t * 1e9) for t, _, _ in messages if 0.5e9 <= int(t * 1e9) < 1.25e9]
    assert published == inside and len(inside) > 100


def test_intents_are_not_replayed_unless_asked(tmp_path: Path, network: tuple[Any, Any, Collector]) -> None:
    replay_session, _, _ = network
    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=0.5)
    record_timed(path, messages)
    keys_published: list[str] = []
    stats = Replayer(path, replay_session, speed=None, on_publish=lambda m, k, p: keys_published.append(k)).run()
    assert keys.intent(ROBOT, "op") not in keys_published
    assert stats.skipped == sum(1 for _, k, _ in messages if k == keys.intent(ROBOT, "op"))
    assert stats.published + stats.skipped == len(messages)


def test_replay_under_another_id_rewrites_keys_and_robot_fields(
    tmp_path: Path, network: tuple[Any, Any, Collector]
) -> None:
    replay_session, _, collector = network
    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=0.3)
    record_timed(path, messages)
    stats = Replayer(path, replay_session, speed=None, robot_id="ghost").run()
    assert wait_for(lambda: len(collector.without("tetra/probe/x")) >= stats.published)
    got = collector.without("tetra/probe/x")
    assert got and all(k.startswith("tetra/ghost/") for k, _ in got)
    states = [protocol.decode_state(p) for k, p in got if k == keys.state("ghost")]
    assert states and all(s.robot_id == "ghost" for s in states)
    assert len(states) == sum(1 for _, k, _ in messages if k == keys.state(ROBOT))


def test_console_can_watch_a_replay_as_if_live(tmp_path: Path, network: tuple[Any, Any, Collector]) -> None:
    """Liveliness token, recorded info reply and state stream, seen from a second session."""
    replay_session, watcher, _ = network
    info = protocol.InfoReply(
        robot_id=ROBOT,
        software="test",
        schema=protocol.SCHEMA_VERSION,
        regulator="sim",
        camera="sim",
        control_rate=100.0,
        state_rate=20.0,
        watchdog=0.3,
        sigma_max=0.12,
    )
    path = tmp_path / "run.mcap"
    # Record through Zenoh so that the recorder asks the (stand-in) edge for its info, as it does live.
    queryable = replay_session.declare_queryable(
        keys.info_query(ROBOT), lambda q: q.reply(keys.info_query(ROBOT), protocol.encode_info(info))
    )
    # A declaration takes a moment to reach the other session; a busy machine once lost the first query.
    assert wait_for(lambda: any(r.ok is not None for r in watcher.get(keys.info_query(ROBOT), timeout=1.0)))
    recorder = Recorder(path, ROBOT, flush_interval=0.05).start(watcher)
    assert wait_for(lambda: recorder.counters.flushes > 0)  # the queries are done before the first flush
    states = [p for _, k, p in session_messages(seconds=0.3) if k == keys.state(ROBOT)]
    for payload in states:
        recorder.offer(keys.state(ROBOT), payload)
    recorder.close()
    queryable.undeclare()

    seen: dict[str, Any] = {}
    watched = threading.Event()

    def watch_once(message: Any, key: str, payload: bytes) -> None:
        # Called after the first publication; the replay waits here while the "console" looks at it.
        if watched.is_set():
            return
        try:
            seen["alive"] = wait_for(
                lambda: bool(list(watcher.liveliness().get(keys.robot_liveliness(ROBOT), timeout=1.0)))
            )
            replies = [r.ok for r in watcher.get(keys.info_query(ROBOT), timeout=5.0) if r.ok is not None]
            seen["info"] = protocol.decode_info(replies[0].payload.to_bytes()) if replies else None
        finally:
            watched.set()

    stats = Replayer(path, replay_session, speed=None, on_publish=watch_once).run()
    assert seen == {"alive": True, "info": info}
    assert stats.published == len(states)
    # and the token goes away with the replay
    assert wait_for(lambda: not list(watcher.liveliness().get(keys.robot_liveliness(ROBOT), timeout=0.5)))


def test_replay_refuses_a_robot_id_that_is_alive(tmp_path: Path, network: tuple[Any, Any, Collector]) -> None:
    replay_session, watcher, _ = network
    path = tmp_path / "run.mcap"
    record_timed(path, session_messages(seconds=0.2))
    token = watcher.liveliness().declare_token(keys.robot_liveliness(ROBOT))
    try:
        assert wait_for(lambda: bool(list(replay_session.liveliness().get(keys.robot_liveliness(ROBOT), timeout=1.0))))
        with pytest.raises(ReplayError, match="alive"):
            Replayer(path, replay_session, speed=None).run()
        assert Replayer(path, replay_session, speed=None, robot_id="other").run().published > 0
    finally:
        token.undeclare()


def test_a_truncated_recording_replays_its_complete_chunks(tmp_path: Path, network: tuple[Any, Any, Collector]) -> None:
    replay_session, _, _ = network
    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=1.0)
    record_timed(path, messages, chunk_size=8192)
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) * 2 // 3])
    published: list[bytes] = []
    stats = Replayer(
        path, replay_session, speed=None, include_commands=True, on_publish=lambda m, k, p: published.append(p)
    ).run()
    assert not stats.summary.complete and 0 < len(published) < len(messages)
    assert published == [p for _, _, p in messages[: len(published)]]


def test_bad_options_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record_timed(path, session_messages(seconds=0.1))
    for kwargs in ({"speed": 0.0}, {"speed": float("inf")}, {"start": -1.0}, {"end": 0.0}, {"robot_id": "a/b"}):
        with pytest.raises((ReplayError, ValueError)):
            Replayer(path, None, **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ReplayError, match="no such"):
        Replayer(tmp_path / "missing.mcap", None)
    assert main([str(tmp_path / "missing.mcap"), "--no-multicast", "-q"]) == 2


def test_replay_cli_publishes_the_recording(tmp_path: Path) -> None:
    import zenoh

    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=1.0)
    record_timed(path, messages)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    collector = Collector()
    with zenoh.open(loopback_config(listen=endpoint)) as watcher:
        sub = watcher.declare_subscriber(keys.robot_prefix(ROBOT) + "/**", collector)
        assert main([str(path), "--connect", endpoint, "--no-multicast", "-q", "--block"]) == 0
        sub.undeclare()
    states = [p for _, k, p in messages if k == keys.state(ROBOT)]
    got = [p for k, p, _ in collector.items if k == keys.state(ROBOT)]
    # States published before the new link was routed may be missed; what arrives is the recording's tail.
    assert got and got == states[len(states) - len(got) :]
    assert all(k != keys.intent(ROBOT, "op") for k, _, _ in collector.items)  # intents are not replayed by default
