"""The USB side-by-side stereo camera through OpenCV's ``cv2.VideoCapture`` (V4L2 on Linux).

The paper's camera (Sec. V-C) is a UVC device that delivers one merged 640x240 frame at 60 fps, usually as
MJPG (raw YUYV at that rate needs more USB bandwidth than such modules offer). A reader thread grabs frames
as fast as the device delivers them and keeps only the newest, so a slow consumer always gets a fresh frame
(never one queued in a driver buffer) and the frames it skipped are counted as drops.

When the device disappears (cable pulled, USB reset) reads fail; after ``read_failures_before_reconnect``
consecutive failures the capture is released and re-opened every ``reconnect_interval`` s until the device is
back. ``read()`` meanwhile just times out, and ``status()`` says ``connected: False`` with the reason.

A frame's ``capture_time`` is taken when ``grab()`` returns, i.e. when the driver hands over the buffer: the
exposure itself was earlier by the USB transfer and at most one frame period (17 ms at 60 fps). V4L2's own buffer
timestamps (``CAP_PROP_POS_MSEC``) are not used because their clock differs between drivers and backends.

cv2 is imported when the camera connects, not when this module is imported.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robot_edge.camera.base import MERGED_HEIGHT, MERGED_WIDTH, Camera, CameraError, Frame

CaptureFactory = Callable[[int | str, int], Any]
"""Builds a capture object with the cv2.VideoCapture API from (device, api_preference)."""

_BACKENDS = {"any": 0, "v4l2": 200, "gstreamer": 1800, "ffmpeg": 1900}
"""``camera.backend`` -> cv2.CAP_* API preference (CAP_ANY = 0, CAP_V4L2 = 200, CAP_GSTREAMER = 1800,
CAP_FFMPEG = 1900); numeric so that the table needs no cv2 import."""


class OpenCVCamera(Camera):
    """A merged side-by-side stereo camera read by ``cv2.VideoCapture`` in a reader thread.

    ``device`` is a V4L2 index (0 for /dev/video0) or a path (a stable /dev/v4l/by-id/... link is best).
    ``width`` x ``height`` at ``fps`` with ``fourcc`` is asked of the device; what it really delivers is in
    ``status()["negotiated"]``. ``grey`` converts frames to one channel in the reader thread.
    ``capture_factory`` replaces ``cv2.VideoCapture`` (tests use tests/fakes/fake_capture.py).
    """

    driver = "opencv"

    def __init__(
        self,
        device: int | str = 0,
        *,
        width: int = MERGED_WIDTH,
        height: int = MERGED_HEIGHT,
        fps: float = 60.0,
        fourcc: str | None = "MJPG",
        grey: bool = False,
        backend: str = "v4l2",
        reconnect_interval: float = 1.0,
        read_failures_before_reconnect: int = 5,
        buffer_size: int = 1,
        capture_factory: CaptureFactory | None = None,
    ) -> None:
        super().__init__()
        if isinstance(device, str) and device.isdigit():
            device = int(device)
        if isinstance(device, bool) or not isinstance(device, int | str) or device == "":
            raise CameraError(f"camera.device = {device!r}: expected an index (0, 1, ...) or a device path")
        for key, value, lo, hi in (("width", width, 2, 8192), ("height", height, 1, 8192)):
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise CameraError(f"camera.{key} = {value!r}: expected an integer in [{lo}, {hi}]")
        if width % 2:
            raise CameraError(f"camera.width = {width}: a side-by-side frame needs an even width")
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps <= 1000:
            raise CameraError(f"camera.fps = {fps!r}: expected a number in (0, 1000]")
        if fourcc is not None and (not isinstance(fourcc, str) or len(fourcc) != 4):
            raise CameraError(f"camera.fourcc = {fourcc!r}: expected four characters such as 'MJPG', or none")
        if backend not in _BACKENDS:
            raise CameraError(f"camera.backend = {backend!r}: known backends are {', '.join(_BACKENDS)}")
        if not isinstance(reconnect_interval, int | float) or not 0 < reconnect_interval <= 60:
            raise CameraError(f"camera.reconnect_interval = {reconnect_interval!r}: expected (0, 60] s")
        if not isinstance(read_failures_before_reconnect, int) or not 1 <= read_failures_before_reconnect <= 1000:
            raise CameraError(f"camera.read_failures_before_reconnect = {read_failures_before_reconnect!r}: 1..1000")
        if not isinstance(buffer_size, int) or not 0 <= buffer_size <= 32:
            raise CameraError(f"camera.buffer_size = {buffer_size!r}: expected 0 (driver default) .. 32")
        self.device = device
        self.width, self.height, self.fps = width, height, float(fps)
        self.fourcc = fourcc
        self.grey = bool(grey)
        self.backend = backend
        self.reconnect_interval = float(reconnect_interval)
        self.read_failures_before_reconnect = read_failures_before_reconnect
        self.buffer_size = buffer_size
        self._factory = capture_factory
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._latest_taken = True
        self._last_returned = -1
        self._sequence = 0
        self._connected = False
        self._negotiated: dict[str, Any] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- Camera --------------------------------------------------------------------------------------

    def _connect(self) -> None:
        if self._factory is None:
            import cv2

            self._factory = cv2.VideoCapture  # type: ignore[assignment]  # (a class whose stub is overloaded)
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"camera-{self.device}", daemon=True)
        self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0 + self.reconnect_interval)

    def _read(self, timeout: float) -> Frame | None:
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._latest is None or self._latest_taken:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._stop.is_set():
                    return None
                self._cond.wait(remaining)
            frame = self._latest
            self._latest_taken = True
            return frame

    def _is_connected(self) -> bool:
        return self._connected

    def status(self) -> dict[str, Any]:
        """Base status plus ``device``, ``negotiated`` (what the device accepted: width, height, fps, fourcc);
        ``frame_age`` is that of the newest frame captured, whether or not it was read."""
        status = super().status()
        with self._cond:
            latest = self._latest
        if latest is not None:  # the newest frame captured, read or not: a stalled device shows here
            status["frame_age"] = max(0.0, time.monotonic() - latest.capture_time)
        status["device"] = self.device
        status["negotiated"] = dict(self._negotiated)
        return status

    # -- reader thread ---------------------------------------------------------------------------------

    def _open(self) -> Any | None:
        assert self._factory is not None
        try:
            cap = self._factory(self.device, _BACKENDS[self.backend])
        except Exception as exc:  # some backends raise instead of returning a closed capture
            self._record_error(f"cannot open {self.device!r}: {exc}")
            return None
        if not cap.isOpened():
            cap.release()
            self._record_error(f"camera {self.device!r} is not available")
            return None
        # FOURCC first: V4L2 drivers pick the frame sizes they offer from the pixel format.
        if self.fourcc is not None:
            code = sum(ord(ch) << (8 * i) for i, ch in enumerate(self.fourcc))  # cv2.VideoWriter_fourcc
            cap.set(6, code)  # CAP_PROP_FOURCC
        cap.set(3, self.width)  # CAP_PROP_FRAME_WIDTH
        cap.set(4, self.height)  # CAP_PROP_FRAME_HEIGHT
        cap.set(5, self.fps)  # CAP_PROP_FPS
        if self.buffer_size:
            cap.set(38, self.buffer_size)  # CAP_PROP_BUFFERSIZE: fewer queued frames, lower latency
        code = int(cap.get(6))
        self._negotiated = {
            "width": int(cap.get(3)),
            "height": int(cap.get(4)),
            "fps": float(cap.get(5)),
            "fourcc": "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4)) if code > 0 else None,
        }
        return cap

    def _reader(self) -> None:
        cap: Any | None = None
        failures = 0
        ever_opened = False
        while not self._stop.is_set():
            if cap is None:
                cap = self._open()
                if cap is None:
                    self._stop.wait(self.reconnect_interval)
                    continue
                if ever_opened:
                    self._record_reconnect()
                ever_opened = True
                failures = 0
                self._connected = True
            try:
                ok = cap.grab()
                capture_time = time.monotonic()  # right after the grab, before the (MJPG) decode
                image = cap.retrieve()[1] if ok else None
            except Exception as exc:
                ok, image = False, None
                self._record_error(f"read failed: {exc}")
            if not ok or image is None or not isinstance(image, np.ndarray) or image.size == 0:
                failures += 1
                if failures >= self.read_failures_before_reconnect:
                    self._record_error(f"camera {self.device!r} lost after {failures} failed reads; reconnecting")
                    self._connected = False
                    with self._cond:  # a frame from before the loss is not handed out after it
                        if not self._latest_taken:
                            self._record_drops(1)
                        self._latest_taken = True
                    _release(cap)
                    cap = None
                    self._stop.wait(self.reconnect_interval)
                else:
                    self._stop.wait(0.005)  # a failing device returns at once: do not spin
                continue
            failures = 0
            if self.grey and image.ndim == 3:
                import cv2

                image = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), np.uint8)
            with self._cond:
                if not self._latest_taken:
                    self._record_drops(1)
                self._latest = Frame(image=image, capture_time=capture_time, sequence=self._sequence,
                                     drops=self.drops)  # fmt: skip
                self._latest_taken = False
                self._sequence += 1
                self._cond.notify_all()
        self._connected = False
        if cap is not None:
            _release(cap)


def _release(cap: Any) -> None:
    with contextlib.suppress(Exception):  # releasing a vanished device may fail; nothing left to do with it
        cap.release()
