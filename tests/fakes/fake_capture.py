"""A fake of ``cv2.VideoCapture`` for the OpenCV camera driver's tests: a device that can vanish and return.

It mimics what V4L2 capture does when a USB camera is unplugged: reads on the open handle fail from then on
(even after the device comes back, the old handle stays dead), and opening the device fails until it is
plugged in again. Each frame carries its number in its first pixels so tests can tell frames apart.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

CAP_PROP_FRAME_WIDTH = 3
CAP_PROP_FRAME_HEIGHT = 4
CAP_PROP_FPS = 5
CAP_PROP_FOURCC = 6
CAP_PROP_BUFFERSIZE = 38


class FakeDevice:
    """The device behind the captures: present or not, its native format, and a frame counter."""

    def __init__(
        self, width: int = 640, height: int = 240, fps: float = 200.0, *, sizes: list[tuple[int, int]] | None = None
    ) -> None:
        self.width, self.height, self.fps = width, height, fps
        self.sizes = sizes if sizes is not None else [(640, 240), (1280, 480)]
        self.present = True
        self.generation = 0  # bumped on every unplug: handles opened before it are dead
        self.frames = 0
        self.opens = 0
        self.lock = threading.Lock()

    def unplug(self) -> None:
        with self.lock:
            self.present = False
            self.generation += 1

    def plug(self) -> None:
        with self.lock:
            self.present = True

    def make_frame(self, width: int, height: int) -> np.ndarray:
        """A BGR merged frame whose first pixel holds the frame number mod 256, plus a gradient."""
        with self.lock:
            n = self.frames
            self.frames += 1
        img = np.empty((height, width, 3), np.uint8)
        img[:] = (np.arange(width, dtype=np.uint16) % 256).astype(np.uint8)[None, :, None]
        img[0, 0] = n % 256
        img[0, 1] = (n // 256) % 256
        return img


class FakeVideoCapture:
    """The subset of cv2.VideoCapture the driver uses: isOpened, set, get, grab, retrieve, read, release."""

    def __init__(self, device: FakeDevice | None, api: int = 0) -> None:
        self._device = device
        self.api = api
        self._opened = device is not None and device.present
        self._generation = device.generation if device is not None else -1
        self.props: dict[int, float] = {}
        self._grabbed = False
        self._last_grab = 0.0
        if self._opened and device is not None:
            device.opens += 1
            self._width, self._height, self._fps = device.width, device.height, device.fps
            self.props = {CAP_PROP_FRAME_WIDTH: device.width, CAP_PROP_FRAME_HEIGHT: device.height,
                          CAP_PROP_FPS: device.fps, CAP_PROP_FOURCC: 0}  # fmt: skip

    def isOpened(self) -> bool:
        return self._opened

    def _alive(self) -> bool:
        d = self._device
        return self._opened and d is not None and d.present and d.generation == self._generation

    def set(self, prop: int, value: float) -> bool:
        if not self._opened:
            return False
        if prop == CAP_PROP_FRAME_WIDTH:
            ok = any(w == int(value) for w, _ in self._device.sizes)  # type: ignore[union-attr]
            if ok:
                self._width = int(value)
                self.props[prop] = int(value)
            return ok
        if prop == CAP_PROP_FRAME_HEIGHT:
            ok = any(h == int(value) for _, h in self._device.sizes)  # type: ignore[union-attr]
            if ok:
                self._height = int(value)
                self.props[prop] = int(value)
            return ok
        self.props[prop] = value
        if prop == CAP_PROP_FPS:
            self._fps = float(value) if value > 0 else self._fps
        return True

    def get(self, prop: int) -> float:
        return float(self.props.get(prop, 0.0))

    def grab(self) -> bool:
        if not self._alive():
            time.sleep(0.001)
            self._grabbed = False
            return False
        # pace like a real device: one frame per 1/fps of the device's own rate
        period = 1.0 / self._device.fps  # type: ignore[union-attr]
        wait = self._last_grab + period - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self._last_grab = time.monotonic()
        self._grabbed = True
        return True

    def retrieve(self) -> tuple[bool, Any]:
        if not self._grabbed or not self._alive():
            return False, None
        self._grabbed = False
        return True, self._device.make_frame(self._width, self._height)  # type: ignore[union-attr]

    def read(self) -> tuple[bool, Any]:
        return self.retrieve() if self.grab() else (False, None)

    def release(self) -> None:
        self._opened = False


class FakeCaptureFactory:
    """Stands in for the ``cv2.VideoCapture`` constructor: ``factory(device, api) -> FakeVideoCapture``."""

    def __init__(self, devices: dict[int | str, FakeDevice]) -> None:
        self.devices = devices
        self.calls: list[tuple[int | str, int]] = []
        self.captures: list[FakeVideoCapture] = []

    def __call__(self, device: int | str, api: int = 0) -> FakeVideoCapture:
        self.calls.append((device, api))
        capture = FakeVideoCapture(self.devices.get(device), api)
        self.captures.append(capture)
        return capture
