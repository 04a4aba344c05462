"""The vision worker end to end: frames in, decodable maps out; degraded modes; never raising."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from common.config import ConfigError
from common.mapcodec import FLAG_CALIBRATED, FLAG_FILLED, decode_map
from robot_edge.camera.base import Camera, Frame
from robot_edge.vision.calibration import StereoCalibration
from robot_edge.vision.pipeline import STAGES, VisionWorker
from robot_edge.vision.synthetic import obstacle_scene

BOX_D = 32.0  # disparity (px) of obstacle_scene's big box, the nearest thing in the forward window

FLAT = {"floor_removal": False}
"""The synthetic scenes here are fronto-parallel layers, not a floor seen by the robot's camera: their tests
measure the nearest surface in the window (floor removal off); tests/test_floor.py tests the floor model."""


class ScriptedCamera(Camera):
    """Hands out the given frames (or raises the given exceptions) in order, then times out."""

    driver = "scripted"

    def __init__(self, items: list) -> None:
        super().__init__()
        self.items = list(items)
        self.lock = threading.Lock()

    def _connect(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _read(self, timeout: float) -> Frame | None:
        with self.lock:
            item = self.items.pop(0) if self.items else None
        if item is None:
            time.sleep(min(timeout, 0.01))
            return None
        if isinstance(item, BaseException):
            raise item
        return item


@pytest.fixture(scope="module")
def scene():
    return obstacle_scene(seed=21)


def frame(image: np.ndarray, seq: int = 0) -> Frame:
    return Frame(image=image, capture_time=time.monotonic(), sequence=seq, drops=0)


def run(worker: VisionWorker, frames: list[Frame]) -> list[bytes | None]:
    return [worker.process(f) for f in frames]


def test_nominal_mode_without_calibration(scene):
    out: list[bytes] = []
    worker = VisionWorker(ScriptedCamera([]), FLAT, out.append)
    message = worker.process(frame(scene.merged(), 5))
    assert message is not None and out == [message]
    header, disparity = decode_map(message)
    status = worker.status()
    assert status["calibration"] == "nominal" and any("nominal" in w for w in status["warnings"])
    assert not header.flags & FLAG_CALIBRATED
    f = 2.0 / 3.6 * 320  # the paper's 2 mm lens on the nominal sensor, 60 mm baseline
    assert header.focal_px == pytest.approx(f) and header.baseline_m == pytest.approx(0.06)
    assert header.sequence == 5 and (header.height, header.width) == (240, 320)
    assert header.nearest_m == pytest.approx(f * 0.06 / BOX_D, rel=0.03)
    assert status["nearest"]["distance_m"] == pytest.approx(header.nearest_m)
    # the map itself: visible, reachable pixels decode to the true disparity
    reach = scene.visible.copy()
    reach[:, :80] = False
    ok = reach & ~np.isnan(disparity)
    assert ok.sum() > 0.7 * reach.sum()
    assert np.median(np.abs(disparity[ok] - scene.disparity[ok])) < 0.3


def test_calibration_file_is_used(scene, tmp_path):
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(320, 240, 200.0, 0.05).save(path)
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "calibration": "cal.yaml"}, lambda b: None, base_dir=tmp_path)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    assert header.flags & FLAG_CALIBRATED and header.focal_px == 200.0 and header.baseline_m == pytest.approx(0.05)
    assert header.nearest_m == pytest.approx(200.0 * 0.05 / BOX_D, rel=0.03)
    status = worker.status()
    assert status["calibration"] == f"file:{path}" and status["warnings"] == []


def test_calibration_for_a_larger_image_is_rescaled(scene, tmp_path):
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(640, 480, 400.0, 0.06).save(path)
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "calibration": str(path)}, lambda b: None)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    assert header.focal_px == pytest.approx(200.0) and header.flags & FLAG_CALIBRATED
    status = worker.status()
    assert "scaled" in status["calibration"] and any("rescaled" in w for w in status["warnings"])


def test_calibration_of_another_shape_falls_back_to_nominal(scene, tmp_path):
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(640, 360, 400.0, 0.06).save(path)
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "calibration": str(path)}, lambda b: None)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    assert not header.flags & FLAG_CALIBRATED
    assert worker.status()["calibration"] == "nominal"
    assert any("aspect" in w for w in worker.status()["warnings"])


@pytest.mark.parametrize("content", [None, "format: nonsense\n", "%YAML:1.0\n---\nformat: [broken"])
def test_missing_or_bad_calibration_file_is_a_warning_not_a_crash(scene, tmp_path, content):
    path = tmp_path / "cal.yaml"
    if content is not None:
        path.write_text(content)
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "calibration": str(path)}, lambda b: None)
    assert worker.process(frame(scene.merged())) is not None
    status = worker.status()
    assert status["calibration"] == "nominal" and status["errors"] == 1 and status["last_error"]
    assert any("calibration not loaded" in w for w in status["warnings"])


def test_bad_vision_table_is_a_clear_error_at_construction():
    with pytest.raises(ConfigError, match="block_size"):
        VisionWorker(ScriptedCamera([]), {**FLAT, "block_size": 4}, lambda b: None)


def test_corrupt_frames_are_dropped_and_counted(scene):
    good = scene.merged()
    bad = [
        good.astype(np.float32),  # not uint8
        good[:, :-1],  # odd width
        good[:, :100],  # too narrow for 64 disparities and a 21 block
        np.zeros((240, 640, 4), np.uint8),  # four channels
        np.zeros((0, 640), np.uint8),  # empty
        np.zeros(640, np.uint8),  # 1-D
    ]
    worker = VisionWorker(ScriptedCamera([]), FLAT, lambda b: None)
    results = run(worker, [frame(b, i) for i, b in enumerate(bad)])
    assert results == [None] * len(bad)
    results.append(worker.process(Frame(image=None, capture_time=0.0, sequence=99, drops=0)))  # type: ignore[arg-type]
    results.append(worker.process(Frame(image=good, capture_time=float("nan"), sequence=98, drops=0)))
    results.append(worker.process(Frame(image=good, capture_time=1.0, sequence=-3, drops=0)))
    assert results[-3:] == [None, None, None]
    assert worker.process(frame(good, 100)) is not None  # and the next good frame goes through
    status = worker.status()
    assert status["bad_frames"] == len(bad) + 3 and status["frames"] == 1 and status["errors"] == 0


def test_grey_frames_and_other_sizes_work(scene):
    out: list[bytes] = []
    worker = VisionWorker(ScriptedCamera([]), FLAT, out.append)
    assert worker.process(frame(scene.merged(bgr=False))) is not None
    big = np.repeat(np.repeat(scene.merged(bgr=False), 2, axis=0), 2, axis=1)  # 1280x480: eyes of 640x480
    header, _ = decode_map(worker.process(frame(big)))
    assert (header.height, header.width) == (480, 640) and header.focal_px == pytest.approx(2 / 3.6 * 640)


def test_publish_failures_are_counted(scene):
    def publish(_: bytes) -> None:
        raise ConnectionError("link down")

    worker = VisionWorker(ScriptedCamera([]), FLAT, publish)
    assert worker.process(frame(scene.merged())) is not None
    status = worker.status()
    assert status["publish_errors"] == 1 and status["published"] == 0 and "link down" in status["last_error"]


def test_thread_runs_survives_camera_errors_and_stops(scene):
    frames = [frame(scene.merged(), i) for i in range(6)]
    items = [frames[0], RuntimeError("usb hiccup"), frames[1], frames[2], frames[4], frames[5]]
    out: list[bytes] = []
    camera = ScriptedCamera(items)
    camera.connect()
    worker = VisionWorker(camera, {**FLAT, "read_timeout": 0.05}, out.append)
    worker.start()
    deadline = time.monotonic() + 30
    while (len(out) < 5 or worker.status()["stalls"] < 1) and time.monotonic() < deadline:
        time.sleep(0.01)
    worker.stop()
    assert not worker.running
    status = worker.status()
    assert len(out) == 5 and status["camera_errors"] == 1 and status["sequence_gaps"] == 1
    assert [decode_map(m)[0].sequence for m in out] == [0, 1, 2, 4, 5]
    assert set(status["stage_ms"]) == set(STAGES) and all(v is not None for v in status["stage_ms"].values())
    assert status["fps"] > 0 and status["bytes_per_map"] > 0 and status["camera"]["driver"] == "scripted"
    assert status["stalls"] >= 1  # the scripted camera timed out once it ran dry


def test_an_unconnected_camera_is_reported_not_fatal():
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "read_timeout": 0.05}, lambda b: None)
    worker.start()
    deadline = time.monotonic() + 10
    while worker.status()["camera_errors"] < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    worker.stop()
    status = worker.status()
    assert status["camera_errors"] >= 2 and "connect" in status["last_error"] and not worker.running


def test_sgbm_and_flags(scene):
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "matcher": "sgbm"}, lambda b: None)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    assert not header.flags & FLAG_FILLED  # no edge matcher interpolates any more
    assert header.nearest_m == pytest.approx(2 / 3.6 * 320 * 0.06 / BOX_D, rel=0.03)


def test_downsampled_quarter_pixel_maps(scene):
    worker = VisionWorker(ScriptedCamera([]), {**FLAT, "downsample": 2, "map_scale": 4}, lambda b: None)
    message = worker.process(frame(scene.merged()))
    header, disparity = decode_map(message)
    assert (header.height, header.width, header.scale, header.downsample) == (120, 160, 4, 2)
    valid = disparity[~np.isnan(disparity)]
    assert np.all(valid * 4 == np.round(valid * 4))  # quarter-pixel steps
    assert len(message) < 8000


def test_maps_cross_zenoh_loopback_and_decode(scene):
    """The worker's bytes as the edge publishes them (DROP) and a console decodes them, over tcp/127.0.0.1."""
    import json
    import socket

    import zenoh

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"

    def conf(key: str) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("scouting/multicast/enabled", "false")
        c.insert_json5("scouting/gossip/enabled", "false")
        c.insert_json5(key, json.dumps([endpoint]))
        return c

    received: list[bytes] = []
    frames = [frame(scene.merged(), i) for i in range(20)]
    with zenoh.open(conf("listen/endpoints")) as edge, zenoh.open(conf("connect/endpoints")) as console:
        sub = console.declare_subscriber("test/vision/disparity", lambda s: received.append(s.payload.to_bytes()))
        pub = edge.declare_publisher("test/vision/disparity", congestion_control=zenoh.CongestionControl.DROP)
        deadline = time.monotonic() + 10
        camera = ScriptedCamera([])
        worker = VisionWorker(camera, FLAT, lambda b: pub.put(b))
        i = 0
        while not received and time.monotonic() < deadline:  # until the subscription has propagated
            worker.process(frames[i % len(frames)])
            i += 1
            time.sleep(0.05)
        for k in range(5):
            worker.process(frame(scene.merged(), 100 + k))
        while 104 not in [decode_map(m)[0].sequence for m in received] and time.monotonic() < deadline:
            time.sleep(0.01)
        sub.undeclare()
        pub.undeclare()
    sequences = [decode_map(m)[0].sequence for m in received]
    batch = [q for q in sequences if q >= 100]
    assert batch[-1] == 104 and batch == sorted(set(batch))  # in order (DROP may drop, never reorders)
    header, disparity = decode_map(received[-1])
    assert disparity.shape == (240, 320)
    assert header.nearest_m == pytest.approx(2 / 3.6 * 320 * 0.06 / BOX_D, rel=0.03)


def test_banded_matching_publishes_the_same_maps(scene, tmp_path):
    """vision.match_bands = 2 (rectification fused into the band threads) changes no byte of a map."""
    import dataclasses

    ideal = StereoCalibration.ideal(320, 240, 178.0, 0.06)
    path = tmp_path / "distorted.yaml"
    dataclasses.replace(ideal, D1=np.array([[-0.05, 0.01, 0.0, 0.0, 0.0]])).save(path)
    maps = {}
    frames = [frame(scene.merged(), seq) for seq in range(3)]  # one capture time each, for both runs
    for bands in (1, 2):
        worker = VisionWorker(
            ScriptedCamera([]), {**FLAT, "calibration": str(path), "match_bands": bands}, lambda m: None
        )
        maps[bands] = [worker.process(f) for f in frames]
        assert worker.status()["calibration"] != "nominal"
        worker._matcher.close()
    assert all(m is not None for m in maps[1]) and maps[1] == maps[2]


class CalibratedCamera(ScriptedCamera):
    """A driver that knows its own calibration, as the simulated camera does (or fails to tell it)."""

    def __init__(self, calibration) -> None:
        super().__init__([])
        self._own = calibration

    def calibration(self):
        if isinstance(self._own, BaseException):
            raise self._own
        return self._own


def test_a_camera_that_knows_its_calibration_is_used_without_a_file(scene, tmp_path):
    own = StereoCalibration.ideal(320, 240, 250.0, 0.06)
    worker = VisionWorker(CalibratedCamera(own), FLAT, lambda m: None)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    status = worker.status()
    assert status["calibration"] == "camera:scripted" and not any("nominal" in w for w in status["warnings"])
    assert header.flags & FLAG_CALIBRATED and header.focal_px == pytest.approx(250.0)
    # a calibration file named in the configuration wins over the camera's own
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(320, 240, 200.0, 0.05).save(path)
    worker = VisionWorker(CalibratedCamera(own), {**FLAT, "calibration": str(path)}, lambda m: None)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    assert header.focal_px == pytest.approx(200.0) and worker.status()["calibration"].startswith("file:")
    # a driver that fails to tell its calibration: the nominal camera, the error counted, never a crash
    worker = VisionWorker(CalibratedCamera(RuntimeError("no calibration today")), FLAT, lambda m: None)
    header, _ = decode_map(worker.process(frame(scene.merged())))
    status = worker.status()
    assert not header.flags & FLAG_CALIBRATED and status["calibration"] == "nominal"
    assert "no calibration today" in (status["last_error"] or "")
