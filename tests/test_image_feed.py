"""The camera feed on the edge: the image message and its header, the [image] table, the encoder, the rate,
the adaptation to the consoles' loss reports, the vision worker's hook, and an in-process edge over loopback."""

from __future__ import annotations

import dataclasses
import io
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import msgpack
import numpy as np
import pytest
from PIL import Image

from common import keys
from common.config import ConfigError
from common.imagemsg import (
    CODEC_JPEG,
    CODEC_PNG,
    FLAG_REDUCED,
    FLAG_SCALED,
    HEADER_SIZE,
    LAYOUT_LEFT_RAW,
    LAYOUT_LEFT_RECTIFIED,
    LAYOUT_STEREO_RAW,
    ImageFeedback,
    ImageHeader,
    ImageMessageError,
    decode_feedback,
    encode_feedback,
    pack_image,
    unpack_image,
)
from common.mapcodec import decode_map
from robot_edge.camera.base import Frame
from robot_edge.config import EdgeConfig
from robot_edge.vision.calibration import StereoCalibration
from robot_edge.vision.image_config import ImageFeedConfig
from robot_edge.vision.image_feed import Adaptation, ImageFeed, encode_image
from robot_edge.vision.pipeline import VisionWorker
from robot_edge.vision.stereo import Rectifier
from tests.support import free_port, loopback_peer_config, wait_until


def scene(seq: int = 0, width: int = 640, height: int = 240) -> np.ndarray:
    """A merged BGR frame with smooth shading and a few textured boxes (JPEG-friendly, like a camera's)."""
    rng = np.random.default_rng(seq)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    image = np.stack([60 + 0.3 * x % 160, 80 + 0.5 * y, 120 + 0.2 * (x + y) % 100], axis=-1)
    for _ in range(4):
        x0, y0 = int(rng.integers(0, width - 60)), int(rng.integers(0, height - 60))
        image[y0 : y0 + 50, x0 : x0 + 50] = rng.integers(0, 255, 3)
        image[y0 : y0 + 50 : 4, x0 : x0 + 50] = 250
    return np.clip(image, 0, 255).astype(np.uint8)


def frame(seq: int, t: float, image: np.ndarray | None = None) -> Frame:
    return Frame(image=scene(seq) if image is None else image, capture_time=t, sequence=seq, drops=0)


def header(**changes: Any) -> ImageHeader:
    base = ImageHeader(codec=CODEC_JPEG, quality=60, layout=LAYOUT_LEFT_RECTIFIED, channels=3, width=320,
                       height=240, rate=15.0, sequence=42, capture_time=12.5, index=7, flags=0)  # fmt: skip
    return dataclasses.replace(base, **changes)


# -- the message -------------------------------------------------------------------------------------------
def test_image_message_round_trips_every_header_field() -> None:
    h = header(flags=FLAG_REDUCED | FLAG_SCALED, rate=7.5, sequence=2**40 + 3, index=2**32 - 1)
    message = pack_image(h, b"\xff\xd8payload")
    assert len(message) == HEADER_SIZE + 9 and HEADER_SIZE == 44
    got, payload = unpack_image(message)
    assert got == h and payload == b"\xff\xd8payload"
    assert got.codec_name == "jpeg" and got.layout_name == "left_rectified" and got.reduced


@pytest.mark.parametrize(
    ("change", "text"),
    [
        ({"codec": 9}, "codec"), ({"quality": 0}, "quality"), ({"quality": 101}, "quality"),
        ({"codec": CODEC_PNG, "quality": 10}, "quality"), ({"layout": 5}, "layout"), ({"channels": 2}, "channels"),
        ({"width": 0}, "size"), ({"height": 5000}, "size"), ({"rate": float("nan")}, "rate"),
        ({"capture_time": float("inf")}, "capture_time"), ({"index": 2**32}, "index"), ({"flags": 8}, "flags"),
        ({"sequence": -1}, "sequence"),
    ],
)  # fmt: skip
def test_pack_refuses_bad_header_fields(change: dict[str, Any], text: str) -> None:
    with pytest.raises(ImageMessageError, match=text):
        pack_image(header(**change), b"x")


def test_unpack_refuses_malformed_messages() -> None:
    good = pack_image(header(), b"abcdef")
    cases = {
        "shorter than": good[:20],
        "magic": b"XIMG" + good[4:],
        "version": good[:4] + b"\x02" + good[5:],
        "payload length": good + b"!",
        "CRC": good[:-1] + b"g",
        "codec": good[:5] + b"\x09" + good[6:],
        "expected bytes": "text",
    }
    for text, bad in cases.items():
        with pytest.raises(ImageMessageError, match=text):
            unpack_image(bad)  # type: ignore[arg-type]
    with pytest.raises(ImageMessageError, match="payload of 0 bytes"):
        pack_image(header(), b"")


def test_feedback_round_trips_and_bad_reports_are_refused() -> None:
    fb = ImageFeedback(console="op1", received=12, expected=15, decode_ms=1.25)
    assert decode_feedback(encode_feedback(fb)) == fb
    assert fb.loss == pytest.approx(0.2) and ImageFeedback("c", 0, 0).loss == 0.0
    good = {"schema": 1, "console": "op1", "received": 3, "expected": 4, "decode_ms": 0.5}
    cases = [({**good, "extra": 1}, "unknown field"), ({k: v for k, v in good.items() if k != "expected"}, "missing"),
             ({**good, "received": 3.0}, "integer"), ({**good, "received": 5}, "received 5 > expected 4"),
             ({**good, "schema": 2}, "schema"), ({**good, "console": ""}, "console"),
             ({**good, "decode_ms": -1.0}, "decode_ms")]  # fmt: skip
    for data, text in cases:
        with pytest.raises(ImageMessageError, match=text):
            decode_feedback(msgpack.packb(data))
    for raw, text in ((b"\xc1", "undecodable"), (msgpack.packb([1]), "a map"), (b"x" * 2000, "1024")):
        with pytest.raises(ImageMessageError, match=text):
            decode_feedback(raw)


# -- the [image] table -------------------------------------------------------------------------------------
def test_image_table_defaults_and_the_adaptation_ladder() -> None:
    c = ImageFeedConfig()
    assert (c.codec, c.quality, c.rate, c.source) == ("jpeg", 50, 15.0, "left_rectified")
    assert c.ladder() == ((50, 15.0), (40, 15.0), (30, 15.0), (25, 15.0), (25, 7.5), (25, 3.75), (25, 2.0))
    # PNG adapts only its rate
    assert ImageFeedConfig(codec="png", quality=3, rate=8.0, min_rate=2.0).ladder() == ((3, 8.0), (3, 4.0), (3, 2.0))


@pytest.mark.parametrize(
    ("table", "text"),
    [({"qualty": 50}, "unknown key 'image.qualty'"), ({"codec": "gif"}, "image.codec"),
     ({"quality": 0}, "image.quality"), ({"codec": "png", "quality": 12}, "image.quality"),
     ({"rate": 0.0}, "image.rate"), ({"min_rate": 20.0}, "image.min_rate"), ({"source": "right"}, "image.source"),
     ({"max_width": 8}, "image.max_width"), ({"loss_low": 0.5}, "image.loss_low"), ({"enabled": 1}, "image.enabled")],
)  # fmt: skip
def test_bad_image_tables_are_config_errors_naming_the_key(table: dict[str, Any], text: str) -> None:
    with pytest.raises(ConfigError, match=text):
        EdgeConfig.from_mapping({"robot_id": "r1", "image": table})


def test_a_typo_in_the_image_table_names_the_key_meant(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "robot.toml"
    path.write_text('robot_id = "r1"\n[image]\nrate = 10.0\nqualty = 40\n')
    with pytest.raises(ConfigError, match=r"unknown key 'image.qualty' in \[image\] \(did you mean 'quality'\?\)"):
        EdgeConfig.load(path)


def test_the_image_table_is_checked_however_it_is_made() -> None:
    import typing

    from common.imagemsg import CODECS, LAYOUTS
    from robot_edge.vision.image_config import Codec, Source

    assert set(typing.get_args(Codec)) == set(CODECS) and set(typing.get_args(Source)) == set(LAYOUTS)
    with pytest.raises(ConfigError, match=r"image.rate = -1.0: allowed range is \(0.0, 120.0\]"):
        ImageFeedConfig(rate=-1.0)
    with pytest.raises(ConfigError, match=r"image\.min_quality"):
        ImageFeedConfig().replace(quality=20)  # below min_quality 25: a replace is checked too
    assert ImageFeedConfig.from_mapping(None) == ImageFeedConfig()  # no table: the defaults


def test_the_edge_config_carries_the_image_table() -> None:
    config = EdgeConfig.from_mapping({"robot_id": "r1", "image": {"rate": 5.0, "quality": 40}})
    assert config.image == ImageFeedConfig(rate=5.0, quality=40)


# -- the encoder and the feed ------------------------------------------------------------------------------
def decode(message: bytes) -> tuple[ImageHeader, np.ndarray]:
    h, payload = unpack_image(message)
    with Image.open(io.BytesIO(payload)) as im:
        return h, np.asarray(im)


def test_jpeg_of_the_left_eye_decodes_close_to_it_and_pairs_with_the_frame() -> None:
    sent: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(), sent.append)
    f = frame(9, 3.25)
    message = feed.offer(f)
    assert message is not None and sent == [message]
    h, rgb = decode(message)
    assert (h.sequence, h.capture_time, h.index) == (9, 3.25, 0)
    assert (h.width, h.height, h.channels, h.codec_name, h.quality) == (320, 240, 3, "jpeg", 50)
    assert h.layout == LAYOUT_LEFT_RAW  # no rectifier given: what is sent is the raw eye, and the header says so
    left_rgb = f.image[:, :320, ::-1].astype(np.int16)
    error = np.abs(rgb.astype(np.int16) - left_rgb)
    assert error.mean() < 4.0, error.mean()  # JPEG q50 on smooth shading: a few grey levels
    assert len(message) < 20_000


def test_left_rectified_is_the_maps_rectification_exactly() -> None:
    ideal = StereoCalibration.ideal(320, 240, 200.0, 0.06)
    cal = dataclasses.replace(ideal, D1=np.array([[-0.2, 0.05, 0.0, 0.0, 0.0]]))
    rectifier = Rectifier(cal)
    assert not rectifier.identity
    feed = ImageFeed(ImageFeedConfig(codec="png", quality=1), lambda _m: None)
    f = frame(1, 0.0)
    h, rgb = decode(feed.offer(f, rectifier) or b"")
    assert h.layout == LAYOUT_LEFT_RECTIFIED
    expected = rectifier.rectify_left(np.ascontiguousarray(f.image[:, :320]))
    np.testing.assert_array_equal(rgb, expected[:, :, ::-1])  # PNG: lossless
    assert not np.array_equal(expected, f.image[:, :320])  # the rectification did move pixels


def test_stereo_raw_grey_and_shrunk_views() -> None:
    f = frame(2, 0.0)
    h, img = decode(ImageFeed(ImageFeedConfig(source="stereo_raw"), lambda _m: None).offer(f) or b"")
    assert (h.layout, h.width, h.height) == (LAYOUT_STEREO_RAW, 640, 240)
    h, img = decode(ImageFeed(ImageFeedConfig(colour=False), lambda _m: None).offer(f) or b"")
    assert h.channels == 1 and img.ndim == 2
    h, img = decode(ImageFeed(ImageFeedConfig(max_width=160), lambda _m: None).offer(f) or b"")
    assert (h.width, h.height, h.flags & FLAG_SCALED) == (160, 120, FLAG_SCALED) and img.shape == (120, 160, 3)


def test_webp_and_png_encode_too() -> None:
    left = np.ascontiguousarray(scene()[:, :320])
    for codec, quality in (("webp", 60), ("png", 3)):
        with Image.open(io.BytesIO(encode_image(left, codec, quality))) as im:
            assert im.format == codec.upper() and im.size == (320, 240)
    with pytest.raises(ValueError, match="codec"):
        encode_image(left, "gif", 1)


def test_the_feed_keeps_its_rate_on_a_faster_camera() -> None:
    sent: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(rate=15.0), sent.append)
    rng = np.random.default_rng(0)
    image = scene()
    for i in range(240):  # 4 s of a 60 fps camera with 1 ms of capture jitter
        feed.offer(frame(i, i / 60 + rng.uniform(-0.001, 0.001), image))
    headers = [unpack_image(m)[0] for m in sent]
    assert len(headers) == 60  # 15 Hz
    assert [h.sequence for h in headers] == list(range(0, 240, 4))
    assert [h.index for h in headers] == list(range(60))


def test_after_a_pause_the_feed_does_not_burst_to_catch_up() -> None:
    sent: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(rate=10.0), sent.append)
    image = scene()
    feed.offer(frame(0, 0.0, image))
    for i in range(30):  # the camera comes back 5 s later at 60 fps
        feed.offer(frame(1 + i, 5.0 + i / 60, image))
    assert len(sent) == 1 + 5  # 0.5 s at 10 Hz, not a burst of the 50 images "missed"


def test_a_bad_frame_is_counted_never_raised() -> None:
    feed = ImageFeed(ImageFeedConfig(), lambda _m: None)
    assert feed.offer(Frame(np.zeros((4, 4), np.float32), 0.0, 0, 0)) is None  # type: ignore[arg-type]

    def broken(_m: bytes) -> None:
        raise RuntimeError("link down")

    failing = ImageFeed(ImageFeedConfig(), broken)
    assert failing.offer(frame(1, 1.0)) is not None
    assert feed.status()["errors"] == 1 and failing.status()["errors"] == 1
    assert "link down" in failing.status()["last_error"]


# -- adaptation ----------------------------------------------------------------------------------------------
def report(a: Adaptation, received: int, expected: int) -> None:
    a.report(ImageFeedback("op1", received, expected))


def test_losses_lower_quality_first_then_rate_and_good_reports_restore_them() -> None:
    a = Adaptation(ImageFeedConfig(quality=60))
    report(a, 15, 15)
    assert a.setting == (60, 15.0)
    for expected_setting in ((50, 15.0), (40, 15.0), (30, 15.0), (25, 15.0), (25, 7.5), (25, 3.75), (25, 2.0),
                             (25, 2.0)):  # fmt: skip
        report(a, 5, 10)
        assert a.setting == expected_setting
    report(a, 1, 1)  # too few images to judge
    report(a, 19, 20)  # 5 % lost: neither bad nor good, resets the good run
    assert a.setting == (25, 2.0)
    for _ in range(2):
        report(a, 20, 20)
    assert a.setting == (25, 2.0)  # needs recover_reports (3) good ones in a row
    report(a, 20, 20)
    assert a.setting == (25, 3.75) and a.steps_up == 1 and a.steps_down == 7


def test_reports_that_stop_while_images_are_sent_step_the_feed_down_once_a_second() -> None:
    now = [0.0]
    a = Adaptation(ImageFeedConfig(), clock=lambda: now[0])
    a.check_silence()
    assert a.level == 0  # no console has ever reported: nobody is watching, nothing to judge
    report(a, 15, 15)
    for t in (1.0, 2.9):
        now[0] = t
        a.check_silence()
    assert a.level == 0  # quiet for less than SILENCE
    for t in (3.0, 3.5, 4.0, 5.0):
        now[0] = t
        a.check_silence()
    assert a.level == 3 and a.silence_steps == 3  # at 3, 4 and 5 s: one step a second
    now[0] = 40.0
    a.check_silence()
    assert a.level == 3  # quiet for longer than _WATCHED: the console has gone, not the link


def test_adaptation_off_holds_the_configured_setting() -> None:
    a = Adaptation(ImageFeedConfig(adaptive=False))
    report(a, 0, 20)
    assert a.setting == (50, 15.0) and a.reports == 0


def test_feedback_from_the_link_steps_the_feed_down_and_the_header_says_reduced() -> None:
    sent: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(), sent.append)
    feed.on_feedback(encode_feedback(ImageFeedback("op1", 2, 10)))
    feed.on_feedback(b"garbage")
    feed.offer(frame(0, 0.0))
    h, _ = unpack_image(sent[0])
    assert h.quality == 40 and h.reduced and feed.status()["errors"] == 1


# -- the vision worker's hook --------------------------------------------------------------------------------
class ListCamera:
    """Serves a list of frames, then times out."""

    driver = "list"

    def __init__(self, frames: list[Frame]) -> None:
        self.frames = list(frames)

    def read(self, timeout: float) -> Frame | None:
        if self.frames:
            return self.frames.pop(0)
        time.sleep(timeout)
        return None

    def status(self) -> dict[str, Any]:
        return {"driver": self.driver, "connected": bool(self.frames)}

    def calibration(self) -> StereoCalibration:
        return StereoCalibration.ideal(320, 240, 200.0, 0.06)


def test_the_worker_publishes_each_map_then_the_due_image_of_the_same_frame() -> None:
    order: list[tuple[str, bytes]] = []
    feed = ImageFeed(ImageFeedConfig(rate=15.0), lambda m: order.append(("image", m)))
    frames = [frame(i, i / 60) for i in range(8)]
    worker = VisionWorker(ListCamera(frames), {}, lambda m: order.append(("map", m)), image_feed=feed)
    for f in frames:
        worker.process(f)
    kinds = [k for k, _ in order]
    assert kinds == ["map", "image", "map", "map", "map", "map", "image", "map", "map", "map"]
    maps = {decode_map(m)[0].sequence: decode_map(m)[0] for k, m in order if k == "map"}
    for k, m in order:
        if k == "image":
            h, _ = unpack_image(m)
            assert h.capture_time == maps[h.sequence].capture_time  # same frame: a console pairs them
    assert worker.status()["published"] == 8


def test_a_camera_that_disappears_stops_the_feed_and_the_worker_goes_on() -> None:
    sent: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(rate=60.0), sent.append)
    camera = ListCamera([frame(i, i / 60) for i in range(3)])
    worker = VisionWorker(camera, {"read_timeout": 0.02}, lambda _m: None, image_feed=feed)
    worker.start()
    try:
        wait_until(lambda: worker.status()["stalls"] >= 3, "the worker to see the camera gone")
        assert len(sent) == 3 and worker.running
        assert feed.status()["age"] is not None and feed.status()["sent"] == 3
    finally:
        worker.stop()


# -- an in-process edge over loopback Zenoh -----------------------------------------------------------------
def write_frames(folder: Path, n: int = 6) -> Path:
    folder.mkdir()
    for i in range(n):
        cv2.imwrite(str(folder / f"frame{i:02d}.png"), scene(i))
    return folder


def replay_edge_config(port: int, folder: Path, image: dict[str, Any] | None = None) -> EdgeConfig:
    return EdgeConfig.from_mapping({
        "robot_id": "imgbot",
        "regulator": {"driver": "lag"},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
        "camera": {"driver": "replay", "path": str(folder), "fps": 30.0, "loop": True, "preload": True},
        "vision": {"read_timeout": 0.1},
        "image": image or {"rate": 10.0},
    })  # fmt: skip


class Watcher:
    """A Zenoh peer that keeps every image and map message (with the sample's encoding)."""

    def __init__(self, session: Any, robot: str) -> None:
        self.images: list[tuple[bytes, str]] = []
        self.maps: list[bytes] = []
        self.lock = threading.Lock()
        session.declare_subscriber(keys.image(robot), self._image)
        session.declare_subscriber(keys.disparity(robot), self._map)

    def _image(self, sample: Any) -> None:
        with self.lock:
            self.images.append((sample.payload.to_bytes(), str(sample.encoding)))

    def _map(self, sample: Any) -> None:
        with self.lock:
            self.maps.append(sample.payload.to_bytes())


@pytest.mark.slow
def test_edge_publishes_images_paired_with_maps_and_adapts_to_reported_loss(tmp_path: Path) -> None:
    import zenoh

    from robot_edge.service import EdgeService

    port = free_port()
    service = EdgeService(replay_edge_config(port, write_frames(tmp_path / "frames")))
    service.start()
    try:
        with zenoh.open(loopback_peer_config(connect=port)) as session:
            watcher = Watcher(session, "imgbot")
            wait_until(lambda: len(watcher.images) >= 5 and len(watcher.maps) >= 10, "images and maps", 30.0)
            with watcher.lock:
                images, maps = list(watcher.images), list(watcher.maps)
            assert {encoding for _, encoding in images} == {"application/x-tetra-image"}
            map_times = {decode_map(m)[0].sequence: decode_map(m)[0].capture_time for m in maps}
            paired = [h for h in (unpack_image(m)[0] for m, _ in images) if h.sequence in map_times]
            assert paired and all(h.capture_time == map_times[h.sequence] for h in paired)
            assert unpack_image(images[-1][0])[0].quality == 50
            # a console reporting heavy loss: the edge lowers the image quality; the maps keep coming
            publisher = session.declare_publisher(keys.image_feedback("imgbot"))
            for _ in range(2):
                publisher.put(encode_feedback(ImageFeedback("op1", 3, 10)))
            wait_until(lambda: service.image_feed is not None and service.image_feed.adaptation.level == 2,
                       "two steps down")  # fmt: skip
            count = len(watcher.images)

            def images_after_step_down() -> bool:
                # a report that is neither bad nor good holds the level (and keeps the edge from hearing silence)
                publisher.put(encode_feedback(ImageFeedback("op1", 19, 20)))
                return len(watcher.images) >= count + 3

            wait_until(images_after_step_down, "images after the step down", interval=0.2)
            with watcher.lock:
                last = unpack_image(watcher.images[-1][0])[0]
                maps_now = len(watcher.maps)
            assert (last.quality, last.rate, last.reduced) == (30, 10.0, True)
            wait_until(lambda: len(watcher.maps) >= maps_now + 5, "maps after the step down")
            devices = service._devices()
            assert devices.camera["image.quality"] == 30 and devices.camera["image.sent"] >= count
    finally:
        service.stop()


@pytest.mark.slow
def test_image_enabled_false_publishes_no_images(tmp_path: Path) -> None:
    import zenoh

    from robot_edge.service import EdgeService

    port = free_port()
    service = EdgeService(replay_edge_config(port, write_frames(tmp_path / "frames"), {"enabled": False}))
    service.start()
    try:
        with zenoh.open(loopback_peer_config(connect=port)) as session:
            watcher = Watcher(session, "imgbot")
            wait_until(lambda: len(watcher.maps) >= 10, "maps")
            assert watcher.images == [] and service.image_feed is None
    finally:
        service.stop()
