"""The camera feed in recordings: `tetra record` keeps the images byte for byte (and their headers as JSON),
`tetra replay` publishes them again with their encoding, and `tetra report --contact-sheet` draws each recorded
frame beside the depth map of the same frame."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from common import keys
from common.imagemsg import ImageFeedback, encode_feedback, unpack_image
from common.mapcodec import Nearest, decode_map, encode_map
from console.contact_sheet import CAPTION, GAP, pair_frames, pick, write_contact_sheet
from recording import KIND_IMAGE, KIND_IMAGE_HEADER, Recorder, read_recording
from recording.replay import Replayer
from tests.sessions import T0_NS
from tests.support import wait_for
from tests.test_image_feed import scene
from tests.test_image_feed_console import camera_picture

ROBOT = "tetra1"


def feed_messages(n: int = 6) -> list[tuple[float, str, bytes]]:
    """(t, key, payload): a map every frame, an image every second frame (the image's frame has a map)."""
    from robot_edge.camera.base import Frame
    from robot_edge.vision.image_config import ImageFeedConfig
    from robot_edge.vision.image_feed import ImageFeed

    images: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(rate=30.0, codec="png", quality=1), images.append)
    out: list[tuple[float, str, bytes]] = []
    for i in range(n):
        t = i / 60
        merged = np.hstack([camera_picture()[:, :, ::-1], scene(i)[:, 320:]])  # left eye BGR as a camera gives it
        d16 = np.full((240, 320), 16 * (10 + i), np.int16)
        d16[80:160, 120:200] = 16 * 50
        out.append((t, keys.disparity(ROBOT), encode_map(
            d16, sequence=i, capture_time=t, focal_px=178.0, baseline_m=0.06, min_disparity=0, num_disparities=64,
            nearest=Nearest(0.21, 160.0, 120.0))))  # fmt: skip
        if feed.offer(Frame(merged, capture_time=t, sequence=i, drops=0)) is not None:
            out.append((t + 0.001, keys.image(ROBOT), images[-1]))
    out.append((0.2, keys.image_feedback(ROBOT), encode_feedback(ImageFeedback("op1", 3, 3))))
    return out


def record(path: Path, messages: list[tuple[float, str, bytes]]) -> None:
    recorder = Recorder(path, ROBOT).open()
    for t, key, payload in messages:
        encoding = "application/x-tetra-image" if key == keys.image(ROBOT) else ""
        assert recorder.offer(key, payload, encoding=encoding, log_time=T0_NS + int(t * 1e9))
    assert recorder.close()["error"] is None


def test_images_are_recorded_byte_for_byte_with_their_header_as_json(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    messages = feed_messages()
    broken = bytearray(messages[1][2])
    broken[-1] ^= 0xFF  # a corrupted image is still kept as it came, with the reason
    messages.append((0.3, keys.image(ROBOT), bytes(broken)))
    record(path, messages)
    recorded = list(read_recording(path))
    images = [m for m in recorded if m.kind == KIND_IMAGE]
    headers = [m for m in recorded if m.kind == KIND_IMAGE_HEADER]
    sent = [p for _, k, p in messages if k == keys.image(ROBOT)]
    assert [m.payload() for m in images] == sent and len(sent) == 4
    assert all(m.on_wire and m.encoding == "application/x-tetra-image" for m in images)
    first = json.loads(headers[0].data)
    assert first["header"]["sequence"] == 0 and first["header"]["codec"] == "png"
    assert first["header"]["layout"] == "left_raw" and first["size"] == len(sent[0])
    last = json.loads(headers[-1].data)
    assert last["header"] is None and "CRC" in last["header_error"]
    assert not any(m.on_wire for m in headers)
    feedback = [m for m in recorded if m.key == keys.image_feedback(ROBOT)]
    assert len(feedback) == 1 and feedback[0].json()["received"] == 3  # a msgpack map: JSON


@pytest.mark.slow
def test_replay_publishes_the_images_again(tmp_path: Path, network: tuple[Any, Any, Any]) -> None:
    replay_session, _watcher, collector = network
    path = tmp_path / "run.mcap"
    messages = feed_messages()
    record(path, messages)
    stats = Replayer(path, replay_session, speed=None, block=True).run()
    sent = [p for _, k, p in messages if k == keys.image(ROBOT)]
    assert wait_for(lambda: len([1 for k, _ in collector.without("") if k == keys.image(ROBOT)]) >= len(sent))
    got = [p for k, p in collector.without("") if k == keys.image(ROBOT)]
    assert got == sent and stats.published >= len(messages) - 1
    h, _ = unpack_image(got[0])
    assert h.sequence == 0


def test_contact_sheet_puts_each_frame_beside_the_depth_of_the_same_frame(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, feed_messages(8))
    out = write_contact_sheet(path, tmp_path / "sheet.png", count=4, columns=2)
    with Image.open(out) as im:
        sheet = np.asarray(im.convert("RGB"))
    w, h = 320, 240
    assert sheet.shape == (2 * (h + CAPTION) + 3 * GAP, 2 * (2 * w + GAP) + 3 * GAP, 3)
    # the first cell: the camera image itself, then its depth map (grey, the box near = bright)
    np.testing.assert_array_equal(sheet[GAP + 10, GAP + 10], camera_picture()[10, 10])
    depth_box = sheet[GAP + 100, GAP + w + GAP + 140]
    depth_floor = sheet[GAP + 20, GAP + w + GAP + 20]
    assert depth_box[0] > depth_floor[0]  # the box (50 px disparity) is nearer than the background
    # the marker is drawn on both at the nearest obstacle (160, 120)
    assert tuple(sheet[GAP + 120, GAP + 155]) == (255, 220, 0)
    assert tuple(sheet[GAP + 120, GAP + w + GAP + 155]) == (255, 220, 0)


def test_frames_are_paired_by_sequence_and_picked_evenly() -> None:
    messages = [(k, t, p) for t, k, p in feed_messages(8)]
    frames = pair_frames(messages, ROBOT)
    assert [f.sequence for f in frames] == [0, 2, 4, 6]
    maps = {decode_map(p)[0].sequence for k, _, p in messages if k == keys.disparity(ROBOT)}
    assert all(f.sequence in maps for f in frames)
    assert [f.sequence for f in pick(frames, 2)] == [0, 6] and len(pick(frames, 10)) == 4
    lone = [m for m in messages if not (m[0] == keys.disparity(ROBOT) and decode_map(m[2])[0].sequence == 2)]
    assert [f.sequence for f in pair_frames(lone, ROBOT)] == [0, 4, 6]  # an image without its map is left out
    with Image.open(io.BytesIO(unpack_image(messages[1][2])[1])) as im:
        assert im.size == (320, 240)


@pytest.mark.slow
def test_tetra_report_writes_the_contact_sheet(tmp_path: Path) -> None:
    from console.report import main

    path = tmp_path / "run.mcap"
    record(path, feed_messages(6))
    assert main([str(path), "-o", str(tmp_path / "report"), "-q", "--contact-sheet", str(tmp_path / "s.png")]) == 0
    with Image.open(tmp_path / "s.png") as im:
        assert im.format == "PNG" and im.size[0] == 2 * (2 * 320 + GAP) + 3 * GAP
    empty = tmp_path / "empty.mcap"
    record(empty, [(0.0, keys.image_feedback(ROBOT), encode_feedback(ImageFeedback("op1", 1, 1)))])
    assert main([str(empty), "-o", str(tmp_path / "r2"), "-q", "--contact-sheet", str(tmp_path / "e.png")]) == 1
