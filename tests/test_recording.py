"""Recording to MCAP: every message in order, exact payloads, crash and full-disk tolerance, schemas.

The synthetic session comes from tests/sessions.py, the loopback Zenoh pair from tests/conftest.py.
"""

from __future__ import annotations

import errno
import io
import json
import random
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from common import keys, mapcodec, protocol
from recording import (
    KIND_LIVELINESS,
    KIND_MAP,
    KIND_MAP_HEADER,
    KIND_RAW,
    KIND_STATE,
    MAP_ENCODING,
    Recorder,
    RecordingError,
    RecordingSummary,
    convert,
    json_schemas,
    read_recording,
    restore_payload,
)
from tests.sessions import ROBOT, map_payload, session_messages, sim_pose_payload
from tests.support import free_port, wait_for, write_loopback_edge_config
from tests.support import loopback_peer_config as loopback_config


def record_directly(path: Path, messages: list[tuple[float, str, bytes]], **options: Any) -> dict[str, Any]:
    """Record ``messages`` through Recorder.offer (no Zenoh); returns the recorder's final status."""
    recorder = Recorder(path, ROBOT, **options).open()
    for _, key, payload in messages:
        assert recorder.offer(key, payload)
    return recorder.close()


def read_all(path: Path) -> tuple[list[Any], RecordingSummary]:
    summary = RecordingSummary()
    return list(read_recording(path, summary=summary)), summary


# ---------------------------------------------------------------------------------------------------
# tests


def test_zenoh_session_is_recorded_completely_and_in_order(tmp_path: Path, zenoh_pair: tuple[Any, Any]) -> None:
    publisher, recorder_session = zenoh_pair
    path = tmp_path / "run.mcap"
    recorder = Recorder(path, ROBOT, flush_interval=0.1).start(recorder_session)
    probe = f"{keys.robot_prefix(ROBOT)}/probe"
    # Wait until the subscription has reached the publisher's side before the real traffic starts.
    assert wait_for(lambda: (publisher.put(probe, b"\x80"), recorder.counters.received > 0)[1])
    token = publisher.liveliness().declare_token(keys.robot_liveliness(ROBOT))
    messages = session_messages(seconds=1.0)
    for i, (_, key, payload) in enumerate(messages):
        publisher.put(key, payload)
        if i % 20 == 0:
            time.sleep(0.002)  # let the loopback link drain; loss would be Zenoh's, not ours to test
    garbage = b"\xc1 not msgpack"
    publisher.put(keys.state(ROBOT), garbage)
    assert wait_for(lambda: any(k == KIND_RAW for k in recorder.counters.by_kind))
    token.undeclare()
    assert wait_for(lambda: recorder.counters.by_kind.get(KIND_LIVELINESS, 0) >= 2)
    status = recorder.close()
    assert status["error"] is None and status["dropped"] == 0

    recorded, summary = read_all(path)
    assert summary.complete and summary.error is None
    data = [(m.key, m.payload()) for m in recorded if m.key != probe and m.on_wire]
    assert data == [(k, p) for _, k, p in messages] + [(keys.state(ROBOT), garbage)]
    assert [m.kind for m in recorded if m.on_wire and m.payload() == garbage] == [KIND_RAW]
    alive = [m.json()["alive"] for m in recorded if m.kind == KIND_LIVELINESS]
    assert alive == [True, False]
    times = [m.log_time for m in recorded]
    assert times == sorted(times)
    assert [m.sequence for m in recorded] == list(range(len(recorded)))
    # every map is followed by its decoded header
    maps = [i for i, m in enumerate(recorded) if m.kind == KIND_MAP]
    assert maps and all(recorded[i + 1].kind == KIND_MAP_HEADER and recorded[i + 1].json()["header"] for i in maps)
    encodings = {m.key: m.encoding for m in recorded}
    assert encodings[keys.state(ROBOT)]  # the Zenoh encoding travels with the channel


def test_recorder_started_before_the_robot_asks_for_its_info_when_it_appears(
    tmp_path: Path, zenoh_pair: tuple[Any, Any]
) -> None:
    edge, recorder_session = zenoh_pair
    path = tmp_path / "early.mcap"
    recorder = Recorder(path, ROBOT, flush_interval=0.05).start(recorder_session)
    assert wait_for(lambda: recorder.counters.flushes > 0)  # first queries asked, nobody answered
    info = msgpack.packb({"robot": ROBOT, "software": "late"})
    queryable = edge.declare_queryable(keys.info_query(ROBOT), lambda q: q.reply(keys.info_query(ROBOT), info))
    token = edge.liveliness().declare_token(keys.robot_liveliness(ROBOT))
    try:
        assert wait_for(lambda: recorder.status()["replies"] == ["tetra.info"])
    finally:
        token.undeclare()
        queryable.undeclare()
    assert recorder.close()["error"] is None
    _, summary = read_all(path)
    assert json.loads(summary.metadata["tetra.info"]["json"]) == {"robot": ROBOT, "software": "late"}
    assert "tetra.config" not in summary.metadata  # never answered: absent, not invented


def test_writer_steps_aside_when_a_control_tick_is_due(tmp_path: Path) -> None:
    """With step_aside_for(pacer.next_deadline) the writer asks before every message and never starts one
    within _STEP_ASIDE of a due tick; a failing deadline source does not stop the recording."""
    from recording import writer

    asked: list[tuple[float, float]] = []  # (time asked, the deadline answered)
    period = 0.002

    def next_deadline() -> float:
        now = time.monotonic()
        deadline = (now // period + 1) * period  # a 500 Hz pacer's grid
        asked.append((now, deadline))
        return deadline

    messages = session_messages(seconds=0.3)
    recorder = Recorder(tmp_path / "aside.mcap", ROBOT, flush_interval=0.05).open()
    starts: list[float] = []
    write = recorder._write

    def timed_write(item: Any) -> None:
        starts.append(time.monotonic())
        write(item)

    recorder._write = timed_write  # type: ignore[method-assign]
    recorder.step_aside_for(next_deadline)
    for _, key, payload in messages:
        assert recorder.offer(key, payload)
    assert wait_for(lambda: recorder.counters.written == len(messages))
    assert len(asked) >= len(messages)
    assert any(d - t < writer._STEP_ASIDE for t, d in asked)  # it did meet due ticks on the 500 Hz grid
    # Without stepping aside, about 30 % of the writes (0.6 of every 2 ms) would start that close to a tick;
    # a few may still, if the writer is preempted between its check and the write on a busy machine.
    close = [t for t in starts if (t // period + 1) * period - t < writer._STEP_ASIDE - 0.0001]
    assert len(close) <= 0.1 * len(starts), f"{len(close)} of {len(starts)} writes started just before a tick"

    def broken() -> float:
        raise RuntimeError("pacer gone")

    recorder.step_aside_for(broken)
    for _, key, payload in messages[:20]:
        assert recorder.offer(key, payload)
    status = recorder.close()
    assert status["error"] is None and status["written"] == len(messages) + 20
    recorded, summary = read_all(tmp_path / "aside.mcap")
    assert summary.complete and [m.payload() for m in recorded if m.on_wire][: len(messages)] == [
        p for _, _, p in messages
    ]


def test_recorder_moves_to_a_new_session_and_keeps_one_file(tmp_path: Path) -> None:
    """A console that reconnects hands the recorder its new session: one file, both sessions' traffic."""
    import zenoh

    path = tmp_path / "moved.mcap"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(loopback_config(listen=endpoint)) as publisher:
        recorder = Recorder(path, ROBOT, flush_interval=0.05)
        for round_ in range(2):
            with zenoh.open(loopback_config(connect=endpoint)) as session:
                recorder.start(session)
                key = f"{keys.robot_prefix(ROBOT)}/round{round_}"
                before = recorder.counters.received
                assert wait_for(
                    lambda key=key, before=before: (
                        publisher.put(key, msgpack.packb({"r": 1})),
                        recorder.counters.received > before,
                    )[1]
                )
        status = recorder.close()
    assert status["error"] is None
    recorded, summary = read_all(path)
    assert summary.complete
    assert {m.key for m in recorded if m.on_wire} == {
        f"{keys.robot_prefix(ROBOT)}/round0",
        f"{keys.robot_prefix(ROBOT)}/round1",
    }


def test_standard_mcap_reader_opens_the_file_with_schemas(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=0.5)
    record_directly(path, messages)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n_maps = sum(1 for _, k, _ in messages if k == keys.disparity(ROBOT))
        assert summary.statistics.message_count == len(messages) + n_maps  # a header record per map
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {
            keys.intent(ROBOT, "op"),
            keys.state(ROBOT),
            keys.disparity(ROBOT),
            keys.sim_pose(ROBOT),
            keys.disparity(ROBOT) + "#header",
        }
        for channel in summary.channels.values():
            if channel.topic == keys.disparity(ROBOT):
                assert channel.message_encoding == MAP_ENCODING and channel.schema_id == 0
                continue
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            json.loads(schema.data)
        n = sum(1 for _ in reader.iter_messages())
    assert n == len(messages) + n_maps


def _conforms(value: Any, schema: dict[str, Any]) -> bool:
    """A small JSON Schema check (type, properties, required, items): enough for our inferred schemas."""
    kinds = schema.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else kinds
        actual = ("null" if value is None else "boolean" if isinstance(value, bool) else "integer"
                  if isinstance(value, int) else "number" if isinstance(value, float) else "string"
                  if isinstance(value, str) else "array" if isinstance(value, list) else "object")  # fmt: skip
        if actual not in kinds and not (actual == "integer" and "number" in kinds):
            return False
    if isinstance(value, dict):
        props = schema.get("properties", {})
        if any(k not in value for k in schema.get("required", [])):
            return False
        if props and any(k not in props for k in value):
            return False
        return all(_conforms(v, props[k]) for k, v in value.items() if k in props)
    if isinstance(value, list) and "items" in schema:
        return all(_conforms(v, schema["items"]) for v in value)
    return True


def test_recorded_json_conforms_to_the_channel_schemas(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record_directly(path, session_messages(seconds=0.5))
    schemas = {name: json.loads(data) for name, data in json_schemas().items()}
    by_kind = {
        "intent": "tetra.Intent",
        "state": "tetra.RobotState",
        "map_header": "tetra.MapHeader",
        "sim_pose": "tetra.SimPose",
    }
    recorded, _ = read_all(path)
    assert {m.kind for m in recorded} == {*by_kind, KIND_MAP}
    for m in recorded:
        if m.kind == KIND_MAP:
            continue
        assert _conforms(m.json(), schemas[by_kind[m.kind]]), (m.kind, m.json())
    # and the schema is not vacuous: a state with a wrong field type does not conform
    state = next(m.json() for m in recorded if m.kind == KIND_STATE)
    state["pressures"] = "high"
    assert not _conforms(state, schemas["tetra.RobotState"])


def test_only_a_valid_sim_pose_goes_on_the_sim_pose_channel() -> None:
    """The channel's schema is tetra.SimPose: a pose in another form (an older or foreign publisher) is kept exactly
    on the generic channel instead, so every message on the SimPose channel validates."""
    good = sim_pose_payload(1.0, 0.1, 0.2, 0.3, 1)
    partial = msgpack.packb({"schema": 1, "time": 1.0, "position": [0.0, 0.0, 0.1], "top_limb": 1})
    [(kind, data)] = convert("sim_pose", good)
    assert kind == "sim_pose" and restore_payload(kind, data) == good
    [(kind, data)] = convert("sim_pose", partial)
    assert kind == "msgpack" and restore_payload(kind, data) == partial


def test_map_header_is_decoded_and_payload_kept_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    payload = map_payload(42, 12.5, rng)
    (kind, data), (header_kind, header_data) = convert(KIND_MAP, payload)
    assert (kind, header_kind) == (KIND_MAP, KIND_MAP_HEADER)
    obj = json.loads(header_data)
    header, _ = mapcodec.decode_map(payload)
    assert obj["header"]["sequence"] == header.sequence == 42
    assert obj["header"]["nearest_m"] == pytest.approx(header.nearest_m)
    assert obj["header"]["valid_fraction"] == pytest.approx(header.valid_fraction)
    assert obj["size"] == len(payload)
    assert restore_payload(kind, data) == payload
    # a corrupt map keeps its bytes and says why its header was not read
    broken = payload[:-3] + bytes([payload[-3] ^ 0xFF]) + payload[-2:]
    (kind, data), (_, header_data) = convert(KIND_MAP, broken)
    assert json.loads(header_data)["header"] is None and "CRC" in json.loads(header_data)["header_error"]
    assert restore_payload(kind, data) == broken


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",
        msgpack.packb([1, 2]),
        msgpack.packb({"schema": 99}),
        msgpack.packb({"schema": 1, "seq": float("nan")}),
        msgpack.packb({"b": b"\x00bytes"}, use_bin_type=True),
        msgpack.packb({"x": 1.5}, use_single_float=True),
    ],
)
def test_malformed_or_inexact_messages_are_kept_byte_for_byte(payload: bytes) -> None:
    for kind in ("state", "intent", "msgpack"):
        [(written, data)] = convert(kind, payload)
        if written != KIND_RAW:
            # only a valid generic map may be written as JSON, and then it must restore exactly
            assert kind == "msgpack"
        assert restore_payload(written, data) == payload


def test_json_safe_maps_are_kept_as_json_and_restore_exactly() -> None:
    """Floats in every notation, extreme integers, nesting and unicode stay readable JSON (not raw)."""
    obj = {
        "tiny": 1e-5,
        "third": 1 / 3,
        "neg_zero": -0.0,
        "big": 1.7976931348623157e308,
        "sub": 5e-324,
        "u64": 2**64 - 1,
        "i64": -(2**63),
        "nested": [{"a": [0.1, None, True]}, "\u00e9\u6f22"],
        "empty": {},
    }
    payload = msgpack.packb(obj, use_bin_type=True)
    [(written, data)] = convert("msgpack", payload)
    assert written == "msgpack"
    assert json.loads(data) == obj
    assert restore_payload(written, data) == payload


def test_states_of_the_wrong_shape_go_to_the_raw_channel() -> None:
    good = next(p for _, k, p in session_messages(seconds=0.05) if k == keys.state(ROBOT))
    [(kind, data)] = convert(KIND_STATE, good)
    assert kind == KIND_STATE and json.loads(data) == msgpack.unpackb(good)
    obj = msgpack.unpackb(good)
    for broken in (
        {**obj, "extra": 1},
        {k: v for k, v in obj.items() if k != "loop"},
        {**obj, "gait": []},
        {**obj, "pressures": [0.5] * 11},
        {**obj, "schema": 99},
    ):
        payload = msgpack.packb(broken, use_bin_type=True)
        [(kind, data)] = convert(KIND_STATE, payload)
        assert kind == KIND_RAW and json.loads(data)["reason"] == "shape"
        assert restore_payload(kind, data) == payload


class _FullDisk(io.RawIOBase):
    """A file that accepts ``capacity`` bytes and then fails every write with ENOSPC, like a full disk."""

    def __init__(self, capacity: int) -> None:
        self.data = bytearray()
        self.capacity = capacity
        self.failures = 0

    def writable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        room = self.capacity - len(self.data)
        chunk = bytes(b)
        if room <= 0:
            self.failures += 1
            raise OSError(errno.ENOSPC, "No space left on device")
        self.data += chunk[:room]
        return min(room, len(chunk))

    def tell(self) -> int:
        return len(self.data)


def test_full_disk_is_reported_never_raised_and_the_file_keeps_its_complete_chunks(tmp_path: Path) -> None:
    disk = _FullDisk(capacity=60_000)
    recorder = Recorder(disk, ROBOT, chunk_size=4096, flush_interval=0.05).open()  # type: ignore[arg-type]
    messages = session_messages(seconds=1.0)
    accepted = [recorder.offer(key, payload) for _, key, payload in messages]
    assert wait_for(lambda: recorder.error is not None)
    assert all(recorder.offer(keys.state(ROBOT), b"x") is False for _ in range(3))  # still never raises
    status = recorder.close()
    assert status["disk_full"] and "disk full" in status["error"]
    assert disk.failures >= 1
    assert status["written"] + status["lost"] + status["dropped"] == status["received"]
    assert status["written"] < sum(accepted)
    path = tmp_path / "full.mcap"
    path.write_bytes(bytes(disk.data))
    recorded, summary = read_all(path)
    assert not summary.complete and summary.messages > 0
    wire = [(m.key, m.payload()) for m in recorded if m.on_wire]
    assert wire == [(k, p) for _, k, p in messages[: len(wire)]]


class _SlowDisk(io.RawIOBase):
    """A file whose writes block until released: a stalled disk behind the writer thread."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.release = threading.Event()
        self.blocked = threading.Event()

    def writable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        if not self.release.is_set():
            self.blocked.set()
            self.release.wait()
        self.data += bytes(b)
        return len(b)

    def tell(self) -> int:
        return len(self.data)


def test_a_stalled_disk_fills_the_bounded_queue_then_drops_and_counts(tmp_path: Path) -> None:
    disk = _SlowDisk()
    disk.release.set()
    recorder = Recorder(disk, ROBOT, queue_items=50, chunk_size=1024, flush_interval=0.01).open()  # type: ignore[arg-type]
    disk.release.clear()
    messages = session_messages(seconds=1.0)
    recorder.offer(*messages[0][1:])
    assert disk.blocked.wait(20.0)  # the writer thread is now stuck in write()
    results = [recorder.offer(key, payload) for _, key, payload in messages[1:]]
    assert results.count(True) == 50  # the queue's bound, while nothing leaves it
    assert recorder.counters.dropped == results.count(False)
    disk.release.set()
    status = recorder.close()
    assert status["error"] is None
    path = tmp_path / "slow.mcap"
    path.write_bytes(bytes(disk.data))
    recorded, summary = read_all(path)
    assert summary.complete
    kept = [messages[0][1:]] + [m[1:] for m, ok in zip(messages[1:], results, strict=True) if ok]
    assert [(m.key, m.payload()) for m in recorded if m.on_wire] == kept


def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset, last log time) of each chunk, from the mcap library's own index (the oracle)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset + c.chunk_length, c.message_end_time) for c in summary.chunk_indexes)


def test_a_file_cut_at_random_bytes_reads_back_to_its_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    messages = session_messages(seconds=1.5)
    record_directly(path, messages, chunk_size=8192)
    full, _ = read_all(path)
    ends = _chunk_ends(path)
    assert len(ends) >= 8
    blob = path.read_bytes()
    rng = random.Random(20261213)
    cuts = sorted({rng.randrange(0, len(blob)) for _ in range(40)} | {0, 7, 8, 9, ends[0][0], ends[0][0] - 1})
    cut_path = tmp_path / "cut.mcap"
    for cut in cuts:
        cut_path.write_bytes(blob[:cut])
        try:
            recorded, summary = read_all(cut_path)
        except Exception as exc:  # pragma: no cover - the assertion says which cut broke the reader
            raise AssertionError(f"reader raised at cut {cut}: {exc!r}") from exc
        complete = [t for end, t in ends if end <= cut]
        expected = sum(1 for m in full if complete and m.log_time <= complete[-1])
        assert len(recorded) == expected, f"cut at {cut} of {len(blob)}"
        assert [(m.key, m.data) for m in recorded] == [(m.key, m.data) for m in full[:expected]]
        assert not summary.complete


def test_a_killed_recorder_process_leaves_a_readable_file(tmp_path: Path) -> None:
    """kill -9 of a process that records: everything up to the last flushed chunk reads back."""
    import os
    import signal
    import subprocess
    import sys

    path = tmp_path / "killed.mcap"
    code = f"""
import sys, time
sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})
from tests.sessions import session_messages
from recording import Recorder
messages = session_messages(seconds=1.0)
r = Recorder({str(path)!r}, {ROBOT!r}, flush_interval=0.05).open()
for _, k, p in messages:
    r.offer(k, p)
while r.counters.written < len(messages):
    time.sleep(0.01)
flushes = r.counters.flushes
while r.counters.flushes < flushes + 2:  # a flush that began after the last message was written
    time.sleep(0.01)
print("flushed", r.counters.written, flush=True)
time.sleep(60)
"""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        assert line.startswith("flushed"), line
        written = int(line.split()[1])
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)
    recorded, summary = read_all(path)
    assert not summary.complete
    messages = session_messages(seconds=1.0)
    wire = [(m.key, m.payload()) for m in recorded if m.on_wire]
    assert len(wire) == written == len(messages)
    assert wire == [(k, p) for _, k, p in messages]


def test_refuses_to_overwrite_and_rejects_bad_options(tmp_path: Path) -> None:
    path = tmp_path / "exists.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="exists"):
        Recorder(path, ROBOT).open()
    assert path.read_bytes() == b"precious"
    with pytest.raises(RecordingError, match="cannot create"):
        Recorder(tmp_path / "no" / "dir.mcap", ROBOT).open()
    with pytest.raises(RecordingError, match="chunk_size"):
        Recorder(tmp_path / "a.mcap", ROBOT, chunk_size=10)
    with pytest.raises(RecordingError, match="flush_interval"):
        Recorder(tmp_path / "a.mcap", ROBOT, flush_interval=float("nan"))
    with pytest.raises(ValueError, match="robot id"):
        Recorder(tmp_path / "a.mcap", "bad/id")
    with pytest.raises(RecordingError, match="cannot open"):
        list(read_recording(tmp_path / "missing.mcap"))


def test_empty_recording_is_a_valid_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    status = Recorder(path, ROBOT).open().close()
    assert status["written"] == 0
    recorded, summary = read_all(path)
    assert recorded == [] and summary.complete
    assert summary.metadata["tetra.recording"]["robot_id"] == ROBOT


def test_record_cli_records_until_duration(tmp_path: Path) -> None:
    from recording.cli import main

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path = tmp_path / "cli.mcap"
    stop = threading.Event()

    def publish() -> None:
        import zenoh

        state = next(p for _, k, p in session_messages(seconds=0.05) if k == keys.state(ROBOT))
        with zenoh.open(loopback_config(connect=endpoint)) as s:
            while not stop.is_set():
                s.put(keys.state(ROBOT), state)
                time.sleep(0.01)

    thread = threading.Thread(target=publish)
    thread.start()
    try:
        rc = main(
            ["--robot", ROBOT, "-o", str(path), "--duration", "1.5", "--listen", endpoint, "--no-multicast", "-q"]
        )
    finally:
        stop.set()
        thread.join()
    assert rc == 0
    recorded, summary = read_all(path)
    assert summary.complete and len(recorded) > 0
    assert summary.metadata["tetra.recording"]["command"].startswith("tetra record --robot")
    assert main(["--robot", ROBOT, "-o", str(path), "--duration", "1", "-q", "--no-multicast"]) == 2  # exists


@pytest.mark.slow
def test_a_real_edge_driven_over_loopback_is_recorded_through_the_record_hook(tmp_path: Path) -> None:
    """The edge service in this process, the recorder on its session (the --record hook), a console peer."""
    import zenoh

    from recording import start_recording
    from robot_edge.config import EdgeConfig
    from robot_edge.service import EdgeService

    robot = "edgerec"
    port = free_port()
    config = EdgeConfig.from_mapping(
        {
            "robot_id": robot,
            "edge": {"control_rate": 100.0, "state_rate": 50.0, "watchdog": 0.3},
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
            "regulator": {"driver": "lag", "tau": 0.0},
        }
    )
    path = tmp_path / "edge.mcap"
    service = EdgeService(config)
    service.start()
    try:
        assert service.transport is not None
        recorder = start_recording(path, robot, service.transport.session)
        assert recorder is not None
        with zenoh.open(loopback_config(connect=f"tcp/127.0.0.1:{port}")) as console:
            token = console.liveliness().declare_token(keys.console_liveliness(robot, "op"))
            states: list[bytes] = []
            sub = console.declare_subscriber(keys.state(robot), lambda s: states.append(s.payload.to_bytes()))
            pub = console.declare_publisher(keys.intent(robot, "op"))
            sent: list[bytes] = []
            seq = 0

            def send(**fields: Any) -> None:
                nonlocal seq
                payload = protocol.encode_intent(
                    protocol.Intent(seq=seq, sent=time.time(), console_id="op", epoch=9, **fields)
                )
                pub.put(payload)
                sent.append(payload)
                seq += 1
                time.sleep(0.02)

            assert wait_for(lambda: (send(control="take"), recorder.counters.by_kind.get("intent", 0) > 0)[1])
            first = len(sent) - 1  # the first intent that reached the recorder; all later ones must be there
            for _ in range(50):
                send(sigma_y=0.1)
            assert wait_for(lambda: any(protocol.decode_state(p).gait.rho3 > 0 for p in list(states)))
            assert wait_for(lambda: recorder.counters.by_kind.get("intent", 0) >= len(sent) - first)
            sub.undeclare()
            token.undeclare()
        status = recorder.close()
    finally:
        service.stop()
    assert status["error"] is None and status["dropped"] == 0
    recorded, summary = read_all(path)
    assert summary.complete
    assert "tetra.info" in summary.metadata and "tetra.config" in summary.metadata  # asked from the edge
    intents = [m.payload() for m in recorded if m.kind == "intent"]
    assert intents[-(len(sent) - first) :] == sent[first:]
    recorded_states = [m.payload() for m in recorded if m.kind == KIND_STATE]
    # Every state the console received (it subscribed after the recorder started) is in the recording, in
    # the same order. (The edge publishes the newest state only, so its seq numbers may skip.)
    position = {p: i for i, p in enumerate(recorded_states)}
    assert states and all(p in position for p in states)
    assert [position[p] for p in states] == sorted(position[p] for p in states)
    decoded = [protocol.decode_state(p) for p in recorded_states]
    assert [st.seq for st in decoded] == sorted({st.seq for st in decoded})
    assert any(st.gait.rho3 > 0 for st in decoded)
    assert any(m.kind == KIND_LIVELINESS and m.key == keys.console_liveliness(robot, "op") for m in recorded)


def _msgpack_values() -> Any:
    from hypothesis import strategies as st

    leaf = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(min_value=-(2**63), max_value=2**64 - 1),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=20),
        st.binary(max_size=20),
    )
    return st.recursive(
        leaf,
        lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
        max_leaves=12,
    )


@pytest.mark.slow
def test_any_msgpack_map_round_trips_exactly_through_the_recording_format() -> None:
    """Property: whatever map arrives on a key, the recording gives back the very same bytes."""
    from hypothesis import assume, given, settings
    from hypothesis import strategies as st

    @settings(max_examples=200, deadline=None, derandomize=True)
    @given(st.dictionaries(st.text(max_size=8), _msgpack_values(), max_size=6), st.booleans())
    def check(obj: dict[str, Any], single_float: bool) -> None:
        try:  # float32 packing (another language's encoder) cannot hold every double
            payload = msgpack.packb(obj, use_bin_type=True, use_single_float=single_float)
        except OverflowError:
            assume(False)
        for kind in ("msgpack", "state", "intent"):
            records = convert(kind, payload)
            assert len(records) == 1
            written, data = records[0]
            assert written in (kind, KIND_RAW)
            assert restore_payload(written, data) == payload

    check()


def test_progress_bar_on_a_terminal_and_in_a_log() -> None:
    from recording import Progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    bar = Progress("reading", stream=tty)
    bar(5e6, 10e6)
    bar(10e6, 10e6)
    bar.close()
    text = tty.getvalue()
    assert text.startswith("\r[") and "100.0%" in text and text.endswith("\n")
    log_stream = io.StringIO()
    bar = Progress("reading", stream=log_stream)
    bar(1e6, 10e6)
    bar(2e6, 10e6)  # within 5 s of the last line: not repeated in a log
    bar(10e6, 10e6)  # the end is always shown
    lines = log_stream.getvalue().splitlines()
    assert len(lines) == 2 and "10.0%" in lines[0] and "100.0%" in lines[1] and "\r" not in log_stream.getvalue()
    quiet = io.StringIO()
    Progress("x", stream=quiet, enabled=False)(1, 2)
    assert quiet.getvalue() == ""


@pytest.mark.slow
def test_tetra_edge_record_option_writes_a_complete_file(tmp_path: Path) -> None:
    """`tetra edge --record` in its own process: SIGINT ends the edge at rest and the file is complete."""
    import os
    import signal
    import subprocess
    import sys

    port = free_port()
    config = write_loopback_edge_config(
        tmp_path / "edge.toml",
        "clirec",
        port,
        edge={"control_rate": 100.0, "state_rate": 20.0},
        regulator={"driver": "lag"},
    )
    path = tmp_path / "edge.mcap"
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tetra.cli", "edge", "--config", str(config), "--record", str(path)],
        cwd=root,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert wait_for(lambda: path.exists() and path.stat().st_size > 2000, timeout=60.0)
    finally:
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    recorded, summary = read_all(path)
    assert summary.complete and "tetra.info" in summary.metadata
    states = [protocol.decode_state(m.payload()) for m in recorded if m.kind == KIND_STATE]
    assert states and states[-1].robot_id == "clirec"
    assert [s.seq for s in states] == sorted(s.seq for s in states)


@pytest.mark.slow
def test_tetra_console_record_option_records_its_own_intents_and_the_robot(tmp_path: Path) -> None:
    """`tetra console --headless --record` against an edge in this process: the console's intents (local
    to its session) and the edge's states are in the file."""
    import contextlib
    import io as _io

    from console.app import main as console_main
    from robot_edge.config import EdgeConfig
    from robot_edge.service import EdgeService

    robot = "conrec"
    port = free_port()
    config = EdgeConfig.from_mapping(
        {
            "robot_id": robot,
            "edge": {"control_rate": 100.0, "state_rate": 20.0},
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
            "regulator": {"driver": "lag", "tau": 0.0},
        }
    )
    path = tmp_path / "console.mcap"
    with EdgeService(config), contextlib.redirect_stdout(_io.StringIO()):
        rc = console_main(
            [
                "--robot",
                robot,
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--headless",
                "--duration",
                "3",
                "--record",
                str(path),
            ]
        )
    assert rc == 0
    recorded, summary = read_all(path)
    assert summary.complete
    kinds = {m.kind for m in recorded}
    assert {"intent", KIND_STATE} <= kinds
    intents = [protocol.decode_intent(m.payload()) for m in recorded if m.kind == "intent"]
    assert [i.seq for i in intents] == sorted(i.seq for i in intents) and len(intents) > 20
    assert console_main(["--robot", robot, "--headless", "--record", str(path)]) == 2  # the file exists
