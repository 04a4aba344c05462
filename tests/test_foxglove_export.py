"""viewer/export.py: a recording turned into the Foxglove channels, read back with the `mcap` package and every
message decoded and validated against the schema its channel names (protobuf from the recorded
FileDescriptorSet, JSON against its JSON Schema)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common import keys
from tests.sessions import ROBOT, record_timed, session_messages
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


def jpeg(k: int) -> bytes:
    """A small real JPEG (32x24 grey, brightness k), encoded with Pillow."""
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.new("L", (32, 24), color=(40 + 7 * k) % 256).save(out, format="JPEG", quality=80)
    return out.getvalue()


def camera_images(seconds: float) -> list[tuple[float, str, bytes]]:
    """Camera-image messages (common/imagemsg.py) at 15 fps, as the edge's image feed puts them."""
    from common.imagemsg import CODEC_JPEG, LAYOUT_LEFT_RECTIFIED, ImageHeader, pack_image

    return [(k / 15 + 0.004, keys.image(ROBOT), pack_image(
        ImageHeader(codec=CODEC_JPEG, quality=80, layout=LAYOUT_LEFT_RECTIFIED, channels=1, width=32, height=24,
                    rate=15.0, sequence=k, capture_time=50.0 + k / 15, index=k), jpeg(k)))
        for k in range(int(seconds * 15))]  # fmt: skip


def legacy_intents(seconds: float) -> list[tuple[float, str, bytes]]:
    """Intents of an old (protocol 1) console on the shared key tetra/<id>/cmd/intent: no edge acts on them."""
    from common import protocol

    intent = protocol.Intent(seq=0, sent=0.0, console_id="old", epoch=1, sigma_y=-0.1)
    payload = protocol.encode_intent(intent)
    return [(k / 10 + 0.002, keys.legacy_intent(ROBOT), payload) for k in range(int(seconds * 10))]


DRIVE = sorted(session_messages(seconds=2.0) + camera_images(2.0) + legacy_intents(2.0), key=lambda m: m[0])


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
    assert len(topics["/tetra/image"]) == recorded[keys.image(ROBOT)]
    # sticks: the intents of protocol 2's per-console keys; the old shared key's are not plotted
    assert len(topics["/tetra/stick"]) == recorded[keys.intent(ROBOT, "op")] > 0
    assert {m["console"] for _, m in topics["/tetra/stick"]} == {"op"} and recorded[keys.legacy_intent(ROBOT)] > 0
    # log times are the recording's, in order
    times = [t for t, _ in topics["/tetra/state"]]
    assert times == sorted(times) and times[0] > 1_000_000_000 * 1_000_000_000
    frame = topics["/tetra/image"][-1][1]
    assert (frame.format, frame.data, frame.frame_id) == ("jpeg", jpeg(len(topics["/tetra/image"]) - 1), "camera")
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


def test_tetra_record_files_decode_on_every_channel_with_their_schemas(tmp_path: Path) -> None:
    """A recording with Foxglove images (tetra record's default) read back with the `mcap` package: every channel
    but the two wire formats' own has a schema and each message decodes and validates against it; the depth image
    of each map is Z = f B / d of that map in mm, the compressed image is the JPEG that came, and the sim pose
    channel is a real tetra.SimPose."""
    from mcap.reader import make_reader

    from common.imagemsg import unpack_image
    from common.mapcodec import decode_codes, depth_image_mm
    from recording import IMAGE_ENCODING, MAP_ENCODING

    path = tmp_path / "run.mcap"
    record_timed(path, DRIVE, well_known=True)
    by_topic: dict[str, list[Any]] = {}
    names: dict[str, str] = {}
    cache: dict[int, Any] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding in (MAP_ENCODING, IMAGE_ENCODING):  # the wire formats: documented, no schema
                assert schema is None
                continue
            assert schema is not None and schema.name, channel.topic
            if channel.id not in cache:
                cache[channel.id] = decoders(schema, channel)
            by_topic.setdefault(channel.topic, []).append(cache[channel.id](message.data))  # validated
            names[channel.topic] = schema.name
    disparity, image = keys.disparity(ROBOT), keys.image(ROBOT)
    assert names[f"{disparity}#depth"] == "foxglove.RawImage"
    assert names[f"{image}#compressed"] == "foxglove.CompressedImage"
    assert names[keys.sim_pose(ROBOT)] == "tetra.SimPose" and names[keys.state(ROBOT)] == "tetra.RobotState"
    assert names[keys.legacy_intent(ROBOT)] == "tetra.Message"  # not an intent of protocol 2: the generic channel
    maps = [p for _, k, p in DRIVE if k == disparity]
    assert len(by_topic[f"{disparity}#depth"]) == len(maps)
    for depth, payload in zip(by_topic[f"{disparity}#depth"], maps, strict=True):
        header, codes = decode_codes(payload)
        assert (depth.encoding, depth.width, depth.height, depth.frame_id) == (
            "16UC1",
            header.width,
            header.height,
            "camera",
        )
        assert np.array_equal(
            np.frombuffer(depth.data, "<u2").reshape(header.height, header.width), depth_image_mm(header, codes)
        )
    pictures = [unpack_image(p)[1] for _, k, p in DRIVE if k == image]
    assert [(c.format, c.data) for c in by_topic[f"{image}#compressed"]] == [("jpeg", p) for p in pictures]


def test_well_known_images_leave_the_wire_bytes_exact_and_are_not_replayed(tmp_path: Path) -> None:
    """The derived images are not wire messages: a reader (replay, report) sees the same wire messages with
    and without them, byte for byte."""
    from recording import KIND_COMPRESSED, KIND_DEPTH, read_recording

    plain, rich = tmp_path / "plain.mcap", tmp_path / "rich.mcap"
    record_timed(plain, DRIVE)
    record_timed(rich, DRIVE, well_known=True)
    wire = [[(m.key, m.payload()) for m in read_recording(p) if m.on_wire] for p in (plain, rich)]
    assert wire[0] == wire[1] == [(k, p) for _, k, p in DRIVE]
    kinds = Counter(m.kind for m in read_recording(rich))
    assert kinds[KIND_DEPTH] == sum(1 for _, k, _ in DRIVE if k == keys.disparity(ROBOT))
    assert kinds[KIND_COMPRESSED] == sum(1 for _, k, _ in DRIVE if k == keys.image(ROBOT))


def test_the_edge_recorder_leaves_foxglove_images_out_by_default(tmp_path: Path) -> None:
    from recording import KIND_COMPRESSED, KIND_DEPTH, read_recording

    path = tmp_path / "edge.mcap"
    record_timed(path, DRIVE)  # Recorder() defaults: what the edge's --record uses
    kinds = Counter(m.kind for m in read_recording(path))
    assert kinds[KIND_DEPTH] == kinds[KIND_COMPRESSED] == 0
    assert kinds["map"] == sum(1 for _, k, _ in DRIVE if k == keys.disparity(ROBOT))


def test_a_malformed_map_or_image_gets_no_foxglove_image_and_is_kept(tmp_path: Path) -> None:
    from recording import KIND_COMPRESSED, KIND_DEPTH, read_recording

    path = tmp_path / "bad.mcap"
    bad = [(0.0, keys.disparity(ROBOT), b"TDMP not a map"), (0.1, keys.image(ROBOT), b"TIMG not an image")]
    record_timed(path, bad, well_known=True)
    messages = list(read_recording(path))
    assert [(m.key, m.payload()) for m in messages if m.on_wire] == [(k, p) for _, k, p in bad]
    assert not {KIND_DEPTH, KIND_COMPRESSED} & {m.kind for m in messages}
    headers = [m.json() for m in messages if m.kind.endswith("header")]
    assert len(headers) == 2 and all(h["header"] is None and h["header_error"] for h in headers)


def test_tetra_record_writes_foxglove_images_unless_told_not_to(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The CLI's switch reaches the recorder: --no-foxglove-images leaves them out (the Zenoh side of tetra record
    is tested in test_recording.py; here the recorder is stopped as it opens)."""
    from recording import Recorder, cli

    made: list[Recorder] = []

    class Stop(Exception):
        pass

    def opened(self: Recorder) -> Recorder:
        made.append(self)
        raise Stop

    monkeypatch.setattr(Recorder, "open", opened)
    for extra in ([], ["--no-foxglove-images"]):
        with pytest.raises(Stop):
            cli.main(["--robot", ROBOT, "-o", str(tmp_path / "x.mcap"), *extra])
    assert [r.well_known for r in made] == [True, False]
    # without the foxglove extra, tetra record says so and records all the rest rather than refusing to start
    monkeypatch.setattr(cli.wellknown, "available", lambda: False)
    with pytest.raises(Stop):
        cli.main(["--robot", ROBOT, "-o", str(tmp_path / "x.mcap")])
    assert made[-1].well_known is False
    assert "foxglove-sdk is not installed" in capsys.readouterr().err


def test_tetra_report_foxglove_writes_the_scene_and_refuses_what_is_not_a_recording(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from console.report import main

    out = tmp_path / "scene.mcap"
    assert main([str(recording), "--foxglove", str(out), "-q"]) == 0
    topics, names = read_back(out)
    assert names["/tetra/scene"] == "foxglove.SceneUpdate" and topics["/tetra/depth"] and topics["/tetra/image"]
    assert main([str(recording), "--foxglove", str(out), "-q"]) == 1  # exists: kept
    assert "exists" in capsys.readouterr().err
    for content in (b"", b"not a recording"):
        junk = tmp_path / "junk.mcap"
        junk.write_bytes(content)
        assert main([str(junk), "--foxglove", str(tmp_path / "x.mcap"), "-q"]) == 2
        assert "not a tetra recording" in capsys.readouterr().err and not (tmp_path / "x.mcap").exists()
