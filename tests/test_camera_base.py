"""The camera interface: frames, splitting, the shared lifecycle and status of every driver."""

from __future__ import annotations

import time

import numpy as np
import pytest

from robot_edge.camera.base import MERGED_HEIGHT, MERGED_WIDTH, STATUS_KEYS, Camera, CameraError, Frame, split_stereo


class CountingCamera(Camera):
    driver = "counting"

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[str] = []
        self.n = 0

    def _connect(self) -> None:
        self.calls.append("connect")

    def _close(self) -> None:
        self.calls.append("close")

    def _read(self, timeout: float) -> Frame | None:
        self.n += 1
        image = np.zeros((MERGED_HEIGHT, MERGED_WIDTH, 3), np.uint8)
        return Frame(image, time.monotonic(), self.n, 0) if self.n % 2 else None


def test_split_gives_views_of_the_halves():
    image = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    left, right = split_stereo(image)
    assert left.shape == right.shape == (4, 3, 3)
    assert np.shares_memory(left, image) and np.shares_memory(right, image)
    assert np.array_equal(np.hstack([left, right]), image)
    frame = Frame(image, 0.0, 0, 0)
    assert np.array_equal(frame.left, left) and np.array_equal(frame.right, right)
    grey = image[:, :, 0]
    assert split_stereo(grey)[1].shape == (4, 3)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((4, 5), np.uint8), "odd"),
        (np.zeros((4, 6, 4), np.uint8), "channels"),
        (np.zeros(6, np.uint8), "2-D or 3-D"),
        (np.zeros((0, 6), np.uint8), "2-D or 3-D"),
        ("not an image", "str"),
    ],
)
def test_split_refuses_what_is_not_a_merged_frame(bad, match):
    with pytest.raises(ValueError, match=match):
        split_stereo(bad)


def test_lifecycle_and_status():
    cam = CountingCamera()
    with pytest.raises(CameraError, match="connect"):
        cam.read(0.0)
    with cam as same:
        assert same is cam
        cam.connect()  # idempotent
        results = [cam.read(0.0) for _ in range(4)]
        assert [r is not None for r in results] == [True, False, True, False]
        status = cam.status()
        assert tuple(status)[: len(STATUS_KEYS)] == STATUS_KEYS
        assert status["frames"] == 2 and status["connected"] and status["frame_age"] >= 0.0
        assert status["driver"] == "counting" and status["errors"] == 0 and status["last_error"] is None
    assert cam.calls == ["connect", "close"]
    assert not cam.status()["connected"]
    cam.close()  # idempotent
    assert cam.calls == ["connect", "close"]
    with pytest.raises(CameraError):
        cam.connect()


def test_driver_counters():
    cam = CountingCamera()
    cam._record_error("boom")
    cam._record_drops(3)
    cam._record_reconnect()
    status = cam.status()
    assert (status["errors"], status["last_error"], status["drops"], status["reconnects"]) == (1, "boom", 3, 1)
    assert status["frame_age"] is None and cam.drops == 3
