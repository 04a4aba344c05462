"""viewer/export.py: a recording turned into the Foxglove channels, read back with the `mcap` package and every
message decoded and validated against the schema its channel names (protobuf from the recorded
FileDescriptorSet, JSON against its JSON Schema)."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from common import keys
from tests.test_recording import ROBOT, session_messages
from tests.test_replay import record_timed
from viewer.export import export_messages


def decoders(schema: Any, channel: Any) -> Any:
    """A payload -> message function for one MCAP channel, from its schema record alone."""
    if channel.message_encoding == "protobuf":
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        assert schema.encoding == "protobuf"
        pool = descriptor_pool.DescriptorPool()
        for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(f)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).FromString
    assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
    import jsonschema

    validator = jsonschema.Draft202012Validator(json.loads(schema.data))

    def decode(data: bytes) -> Any:
        obj = json.loads(data)
        validator.validate(obj)
        return obj

    return decode


def read_back(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, str]]:
    """Every message of an MCAP file by topic, decoded and validated; and each topic's schema name."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, Any]]] = {}
    names: dict[str, str] = {}
    cache: dict[int, Any] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None, f"{channel.topic} has no schema"
            if channel.id not in cache:
                cache[channel.id] = decoders(schema, channel)
            names[channel.topic] = schema.name
            out.setdefault(channel.topic, []).append((message.log_time, cache[channel.id](message.data)))
    return out, names


def full_sim_poses(messages: list[tuple[float, str, bytes]]) -> list[tuple[float, str, bytes]]:
    """The recording tests' drive with each sim pose in the full form of docs/protocol.md SimPose (they carry
    only position, rotation and top limb): quaternion and heading from the rotation."""
    from viewer.scene import quaternion_xyzw

    out = []
    for t, key, payload in messages:
        if key == keys.sim_pose(ROBOT):
            obj = msgpack.unpackb(payload)
            r = np.array(obj["rotation"])
            x, y, z, w = quaternion_xyzw(r)
            obj |= {"quaternion": [w, x, y, z], "heading": math.atan2(r[1, 0], r[0, 0])}
            payload = msgpack.packb(obj)
        out.append((t, key, payload))
    return out


DRIVE = full_sim_poses(session_messages(seconds=2.0))


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("export") / "run.mcap"
    record_timed(path, DRIVE)
    return path


def test_a_recording_exports_to_decodable_foxglove_channels(recording: Path, tmp_path: Path) -> None:
    from recording import RecordingSummary, read_recording

    summary = RecordingSummary()
    out = tmp_path / "scene.mcap"
    result = export_messages(read_recording(recording, summary=summary), lambda: summary.metadata, out, ROBOT)
    assert result.stats.errors == 0, result.stats.last_error
    topics, names = read_back(out)
    assert names["/tetra/scene"] == "foxglove.SceneUpdate" and names["/tf"] == "foxglove.FrameTransforms"
    assert names["/tetra/depth"] == "foxglove.RawImage" and names["/tetra/state"] == "tetra.State"
    assert names["/tetra/sim_pose"] == "tetra.SimPose"
    recorded = Counter(key for _, key, _ in DRIVE)
    # one scene and one plot message per recorded state, one depth image per map, one sim pose per pose
    assert len(topics["/tetra/state"]) == len(topics["/tetra/scene"]) == recorded[keys.state(ROBOT)]
    assert len(topics["/tetra/depth"]) == len(topics["/tetra/depth/calibration"]) == recorded[keys.disparity(ROBOT)]
    assert len(topics["/tetra/sim_pose"]) == recorded[keys.sim_pose(ROBOT)]
    assert len(topics["/tetra/stick"]) == sum(n for key, n in recorded.items() if "/cmd/intent" in key)
    # log times are the recording's, in order
    times = [t for t, _ in topics["/tetra/state"]]
    assert times == sorted(times) and times[0] > 1_000_000_000 * 1_000_000_000
    image = topics["/tetra/depth"][-1][1]
    assert image.encoding == "16UC1" and len(image.data) == image.width * image.height * 2
    assert np.any(np.frombuffer(image.data, "<u2") > 0)
    # after the recorded topple the scene uses the true pose: world -> robot follows sim/pose
    world = [tr for _, m in topics["/tf"] for tr in m.transforms if tr.child_frame_id == "robot"]
    last_pose = topics["/tetra/sim_pose"][-1][1]
    assert [world[-1].translation.x, world[-1].translation.y, world[-1].translation.z] == pytest.approx(
        last_pose["position"]
    )


def test_export_refuses_to_overwrite(recording: Path, tmp_path: Path) -> None:
    from recording import RecordingSummary, read_recording

    out = tmp_path / "scene.mcap"
    out.write_bytes(b"keep me")
    summary = RecordingSummary()
    with pytest.raises(FileExistsError):
        export_messages(read_recording(recording, summary=summary), lambda: summary.metadata, out, ROBOT)
    assert out.read_bytes() == b"keep me"
