"""The camera feed: the operator sees what the robot sees (paper Sec. V-C, Fig. 7A), beside the depth map.

The vision worker hands every frame it has turned into a map to :meth:`ImageFeed.offer`, on its own thread,
*after* the map is published (so the map never waits for an image). The feed keeps its own rate
(``image.rate``): a frame that is not due is skipped at the cost of one comparison. A due frame is cut to the
configured view (the left eye rectified with the map's own rectifier, the raw left eye, or both raw eyes side
by side), optionally shrunk (``image.max_width``), encoded with OpenCV (JPEG by default; WebP and PNG measured in
docs/benchmarks.md), wrapped in the small header of :mod:`common.imagemsg` (the frame's sequence and capture time,
the same as the map's, so a console pairs them) and handed to ``publish``: the edge puts it on
``tetra/<id>/image`` with congestion control DROP, so a slow link loses images, never queues them.

Adaptation (``image.adaptive``): consoles report, about once a second, how many of the images published in that
window reached them (``tetra/<id>/image/feedback``, :class:`common.imagemsg.ImageFeedback`). A report losing more
than ``image.loss_high`` steps the feed down one level of its ladder, a report losing at most ``image.loss_low``
counts towards stepping back up (after ``image.recover_reports`` good ones in a row). The ladder lowers the JPEG
or WebP quality first (in steps of ``image.quality_step`` down to ``image.min_quality``), then halves the rate
(down to ``image.min_rate``). A console can only report images it sees, so when reports that were coming stop
while images are sent (a link that carries nothing), the edge steps down by itself, one step a second
(:data:`SILENCE`). The map stream is never touched by it: the image, the lesser stream, always gives way first.
Zenoh's Python API does not tell a publisher that DROP discarded a sample, so the edge cannot see its own drops;
the consoles' reports (and their silence) are the signal.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any, Final

import cv2
import numpy as np
from numpy.typing import NDArray

from common.imagemsg import (
    CODECS,
    FLAG_REDUCED,
    FLAG_SCALED,
    LAYOUT_LEFT_RAW,
    LAYOUT_LEFT_RECTIFIED,
    LAYOUT_STEREO_RAW,
    LAYOUTS,
    ImageFeedback,
    ImageHeader,
    ImageMessageError,
    decode_feedback,
    pack_image,
)
from robot_edge.camera.base import Frame
from robot_edge.vision.image_config import ImageFeedConfig

log = logging.getLogger(__name__)

_HISTORY: Final = 120
"""Images of history behind the medians in the status (8 s at 15 Hz)."""
_EXTENSIONS: Final = {"jpeg": ".jpg", "webp": ".webp", "png": ".png"}


def encode_image(image: NDArray[np.uint8], codec: str, quality: int) -> bytes:
    """``image`` (grey or BGR uint8) as a complete JPEG / WebP / PNG file, by OpenCV. ValueError if it fails."""
    if codec == "jpeg":
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    elif codec == "webp":
        params = [cv2.IMWRITE_WEBP_QUALITY, int(quality)]
    elif codec == "png":
        params = [cv2.IMWRITE_PNG_COMPRESSION, int(quality)]
    else:
        raise ValueError(f"codec {codec!r}: allowed jpeg, webp, png")
    ok, buffer = cv2.imencode(_EXTENSIONS[codec], image, params)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {image.shape} image as {codec}")
    return buffer.tobytes()


SILENCE: Final = 3.0
"""s. Reports that stop for this long while images are sent (after some did come: a console is watching) mean the
link carries nothing: the console cannot report losses of a feed it no longer sees, so the edge steps down itself,
one step a second, up to ``_WATCHED`` s after the last report."""
_WATCHED: Final = 30.0


class Adaptation:
    """The feed's level on its ladder, moved by the consoles' loss reports (thread-safe, microseconds)."""

    def __init__(self, config: ImageFeedConfig, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self.clock = clock
        self._last_report: float | None = None
        self._last_silence_step = -math.inf
        self.silence_steps = 0
        self.ladder = config.ladder()
        self._lock = threading.Lock()
        self.level = 0
        self._good = 0
        self.reports = 0
        self.steps_down = 0
        self.steps_up = 0
        self.last_loss: float | None = None

    @property
    def setting(self) -> tuple[int, float]:
        """(quality, rate Hz) now."""
        return self.ladder[self.level]

    def report(self, feedback: ImageFeedback) -> None:
        """Take one console's report (ignored with ``image.adaptive`` off or fewer than 2 images expected)."""
        c = self.config
        if not c.adaptive or feedback.expected < 2:
            return
        loss = feedback.loss
        with self._lock:
            self._last_report = self.clock()
            self.reports += 1
            self.last_loss = loss
            if loss > c.loss_high:
                self._good = 0
                if self.level < len(self.ladder) - 1:
                    self.level += 1
                    self.steps_down += 1
            elif loss <= c.loss_low:
                self._good += 1
                if self._good >= c.recover_reports and self.level > 0:
                    self.level -= 1
                    self.steps_up += 1
                    self._good = 0
            else:
                self._good = 0

    def check_silence(self) -> None:
        """Step down if the consoles went quiet while images are being sent (see :data:`SILENCE`)."""
        if not self.config.adaptive or self._last_report is None:
            return
        now = self.clock()
        quiet = now - self._last_report
        if SILENCE <= quiet <= _WATCHED and now - self._last_silence_step >= 1.0:
            with self._lock:
                self._last_silence_step = now
                self._good = 0
                if self.level < len(self.ladder) - 1:
                    self.level += 1
                    self.steps_down += 1
                    self.silence_steps += 1


class ImageFeed:
    """Encodes frames for ``tetra/<id>/image`` at ``image.rate`` and hands the messages to ``publish``.

    ``offer`` runs on the vision worker's thread; ``on_feedback`` on a Zenoh callback thread (it decodes and
    updates the level, nothing else). Nothing here raises into its caller: failures are counted in
    :meth:`status`.
    """

    def __init__(self, config: ImageFeedConfig, publish: Callable[[bytes], None], *,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.config = config
        self._publish = publish
        self.adaptation = Adaptation(config, clock)
        self._lock = threading.Lock()
        self._next_due = -math.inf
        self._index = 0
        self._encode_ms: collections.deque[float] = collections.deque(maxlen=_HISTORY)
        self._bytes: collections.deque[int] = collections.deque(maxlen=_HISTORY)
        self._sent_times: collections.deque[float] = collections.deque(maxlen=_HISTORY)
        self._errors = 0
        self._publish_errors = 0
        self._feedback_errors = 0
        self._skipped = 0
        self._last_error: str | None = None
        self._last_sent: float | None = None

    # -- the worker's side -------------------------------------------------------------------------------

    def due(self, capture_time: float) -> bool:
        """Whether a frame captured at ``capture_time`` (s) is due at the current rate (a tenth of a period early
        counts, so capture jitter never skips the frame that is due: a 60 fps camera gives every 4th at 15 Hz)."""
        _quality, rate = self.adaptation.setting
        return capture_time >= self._next_due - 0.1 / rate

    def offer(self, frame: Frame, rectifier: Any = None) -> bytes | None:
        """Encode and publish ``frame`` if it is due; return the message, or None (not due, or failed: counted).

        ``rectifier`` is the vision pipeline's :class:`robot_edge.vision.stereo.Rectifier` for this frame's eye
        size (needed for ``left_rectified``; without one the raw left eye is sent). Never raises."""
        try:
            if not self.due(frame.capture_time):
                self._skipped += 1
                return None
            self.adaptation.check_silence()
            quality, rate = self.adaptation.setting
            period = 1.0 / rate
            # keep the cadence, but after a pause start afresh instead of catching up on a backlog
            behind = frame.capture_time - self._next_due > period
            self._next_due = frame.capture_time + period if behind else self._next_due + period
            t0 = time.perf_counter()
            image, layout, scaled = self._view(frame, rectifier)
            payload = encode_image(image, self.config.codec, quality)
            flags = (FLAG_REDUCED if self.adaptation.level > 0 else 0) | (FLAG_SCALED if scaled else 0)
            header = ImageHeader(
                codec=CODECS[self.config.codec], quality=quality, layout=layout,
                channels=1 if image.ndim == 2 else 3, width=image.shape[1], height=image.shape[0], rate=rate,
                sequence=frame.sequence, capture_time=frame.capture_time, index=self._index % 2**32, flags=flags,
            )  # fmt: skip
            message = pack_image(header, payload)
            encode_ms = (time.perf_counter() - t0) * 1e3
        except (ValueError, ImageMessageError, cv2.error) as exc:
            with self._lock:
                self._errors += 1
                self._last_error = f"frame {getattr(frame, 'sequence', '?')}: {type(exc).__name__}: {exc}"
            return None
        self._index += 1
        try:
            self._publish(message)
        except Exception as exc:
            with self._lock:
                self._publish_errors += 1
                self._last_error = f"publish: {type(exc).__name__}: {exc}"
        now = time.monotonic()
        with self._lock:
            self._encode_ms.append(encode_ms)
            self._bytes.append(len(message))
            self._sent_times.append(now)
            self._last_sent = now
        return message

    def _view(self, frame: Frame, rectifier: Any) -> tuple[NDArray[np.uint8], int, bool]:
        """The image to send (uint8, grey or BGR), its layout code, and whether it was shrunk."""
        c = self.config
        image = frame.image
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim not in (2, 3):
            raise ValueError(f"frame image must be a 2-D or 3-D uint8 array, got {getattr(image, 'shape', image)}")
        layout = LAYOUTS[c.source]
        if layout != LAYOUT_STEREO_RAW:
            image = image[:, : image.shape[1] // 2]
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if image.ndim == 3 and not c.colour:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if layout == LAYOUT_LEFT_RECTIFIED:
            if rectifier is None:  # nothing to rectify with (a bench or test feeding frames directly)
                layout = LAYOUT_LEFT_RAW
            elif not rectifier.identity:
                image = rectifier.rectify_left(image)
        scaled = False
        if c.max_width and image.shape[1] > c.max_width:
            h = max(1, round(image.shape[0] * c.max_width / image.shape[1]))
            image = cv2.resize(image, (c.max_width, h), interpolation=cv2.INTER_AREA)
            scaled = True
        return np.ascontiguousarray(image), layout, scaled

    # -- the consoles' side (Zenoh callback) ---------------------------------------------------------------

    def on_feedback(self, payload: bytes) -> None:
        """One console's report (raw msgpack): decoded and given to the adaptation; a bad one is counted."""
        try:
            feedback = decode_feedback(payload)
        except ImageMessageError as exc:
            with self._lock:
                self._feedback_errors += 1
                self._last_error = f"feedback: {exc}"
            return
        self.adaptation.report(feedback)

    # -- status ----------------------------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """Scalars for the state's ``devices.camera`` (prefixed ``image.`` there). Never raises."""
        a = self.adaptation
        quality, rate = a.setting
        with self._lock:
            times = list(self._sent_times)
            fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) >= 2 and times[-1] > times[0] else 0.0
            return {
                "sent": self._index,
                "fps": fps,
                "rate": rate,
                "quality": quality,
                "level": a.level,
                "encode_ms": float(np.median(self._encode_ms)) if self._encode_ms else None,
                "bytes": float(np.median(self._bytes)) if self._bytes else None,
                "loss": a.last_loss,
                "errors": self._errors + self._publish_errors + self._feedback_errors,
                "last_error": self._last_error,
                "age": None if self._last_sent is None else time.monotonic() - self._last_sent,
            }
