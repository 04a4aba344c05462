"""A gamepad plugged into the browser of a ``tetra console --web`` page, as the console's stick.

The path, end to end (every hop checks what it gets; none trusts the one before):

1. The page (console/web_templates/console_index.html) polls ``navigator.getGamepads()`` every 20 ms while the
   page is visible and focused, and sends the first connected pad's left stick and its left shoulder button
   (the deadman) as JSON over a second WebSocket, ``/gamepad/<page>``, to the web server. When no pad is
   connected, or the page is hidden or loses focus, it sends ``{"connected": false}`` once and then nothing.
2. The web server (console/web.py) accepts that socket only with the access-token cookie and the server's own
   Origin, exactly as the console's own WebSocket, and only for a page id it handed out with the page and whose
   console process is running. It parses each message with :func:`parse_pad` (anything else is dropped and
   counted), keeps at most one message per ``MIN_INTERVAL``, and passes it to that page's console process as a
   Textual web-driver meta packet of type ``GAMEPAD_META``. When the socket closes it sends "not connected".
3. The page's console process (``tetra console --web-page``, started by the server) reads meta packets in its
   web driver (:func:`page_driver`), which hands them to :class:`BrowserPadStick`, the process's stick.

The stick is the keyboard (arrows/WASD work as in a terminal) until a pad reports; while readings keep coming
(within ``PAD_TIMEOUT``) the pad drives, and only while its deadman is held. A pad that stops reporting (unplugged,
the tab hidden, the socket or the server gone) centres the stick within ``PAD_TIMEOUT`` and the keyboard is back.
A pad without the browser's "standard" mapping is not used (its axes could be anything) and the stick view says so.

Standard mapping (W3C Gamepad, "standard"): ``axes[0]`` left stick x (right +), ``axes[1]`` left stick y (down +,
so forward is ``-axes[1]``), ``buttons[4]`` the left shoulder button, the same deadman as the evdev pad's default
(BTN_TL, console/input/gamepad.py).
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Final

from common.config import JoystickConfig
from console.config import KeyboardConfig
from console.input.base import StickSample
from console.input.keyboard import KeyboardStick

GAMEPAD_META: Final = "tetra_gamepad"
"""Type of the web-driver meta packet that carries a pad reading from the server to the page's console process."""
PAD_TIMEOUT: Final = 0.3
"""s. A pad whose last reading is older no longer drives: the stick is centred (the page sends every 20 ms)."""
MIN_INTERVAL: Final = 0.005
"""s. The server passes on at most one reading per this interval (200 Hz) per page; the rest are dropped."""
FLAT: Final = 0.05
"""Normalised band about the centre read as zero: a pad at rest is a few hundredths off centre."""
MAX_MESSAGE: Final = 1024
"""Bytes. A longer message is not a pad reading."""


@dataclass(frozen=True, slots=True)
class PadReading:
    """One reading of the page's pad, validated."""

    connected: bool
    x: float = 0.0
    """Left stick, normalised, right +, in [-1, 1]."""
    y: float = 0.0
    """Left stick, normalised, forward + (the browser's -axes[1]), in [-1, 1]."""
    deadman: bool = False
    standard: bool = False
    """The browser maps the pad to the W3C standard layout (otherwise it is not used)."""
    name: str = ""
    """The pad's id string from the browser, cut to 64 characters."""

    def meta(self) -> dict[str, Any]:
        """As the meta packet the server sends to the page's console process."""
        return {"type": GAMEPAD_META, "connected": self.connected, "x": self.x, "y": self.y,
                "deadman": self.deadman, "standard": self.standard, "name": self.name}  # fmt: skip


def _axis(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return max(-1.0, min(1.0, float(value)))


def parse_pad(message: str | bytes | dict[str, Any]) -> PadReading | None:
    """A pad reading from the page's JSON message (or the meta packet's dict); None if it is not one.

    The page sends ``{"connected": true, "id": ..., "mapping": "standard", "x": axes[0], "y": axes[1],
    "deadman": bool}`` or ``{"connected": false}``; the meta packet carries the fields of :class:`PadReading`
    (y already forward-positive, ``standard`` instead of ``mapping``).
    """
    if isinstance(message, str | bytes):
        if len(message) > MAX_MESSAGE:
            return None
        try:
            data = json.loads(message)
        except ValueError:
            return None
        from_page = True
    else:
        data = message
        from_page = False
    if not isinstance(data, dict) or not isinstance(data.get("connected"), bool):
        return None
    if not data["connected"]:
        return PadReading(connected=False)
    x, y, deadman = _axis(data.get("x")), _axis(data.get("y")), data.get("deadman")
    if x is None or y is None or not isinstance(deadman, bool):
        return None
    name = data.get("id" if from_page else "name", "")
    standard = data.get("mapping") == "standard" if from_page else data.get("standard") is True
    return PadReading(connected=True, x=x, y=-y if from_page else y, deadman=deadman, standard=standard,
                      name=name[:64] if isinstance(name, str) else "")  # fmt: skip


class BrowserPadStick(KeyboardStick):
    """The keyboard, or the page's pad while it reports (see the module docstring).

    ``feed`` comes from the web driver's input thread, ``read`` from the link's sender thread: a lock guards the
    reading.
    """

    def __init__(self, joystick: JoystickConfig, config: KeyboardConfig | None = None) -> None:
        super().__init__(joystick, config)
        self._pad_lock = threading.Lock()
        self._pad: PadReading | None = None
        self._pad_at = -math.inf
        self.readings = 0
        """Pad readings fed (the tests and the stick view's name use it)."""

    def feed(self, payload: dict[str, Any], now: float) -> bool:
        """A meta packet from the server at monotonic ``now`` (s); False (and ignored) if it is not a reading."""
        reading = parse_pad(payload)
        if reading is None:
            return False
        with self._pad_lock:
            self._pad, self._pad_at = reading, now
            self.readings += 1
        return True

    def _live_pad(self, now: float) -> PadReading | None:
        with self._pad_lock:
            pad, at = self._pad, self._pad_at
        if pad is None or not pad.connected or not 0.0 <= now - at <= PAD_TIMEOUT:
            return None
        return pad

    @property
    def name(self) -> str:  # type: ignore[override]
        pad = self._live_pad(time.monotonic())
        if pad is None:
            return "keyboard"
        return "browser gamepad" if pad.standard else "keyboard (pad not standard)"

    def read(self, now: float) -> StickSample:
        pad = self._live_pad(now)
        if pad is None or not pad.standard:
            return super().read(now)
        x = 0.0 if abs(pad.x) < FLAT else pad.x
        y = 0.0 if abs(pad.y) < FLAT else pad.y
        if pad.deadman:
            return self.sample_from_unit(x, y)
        return self.sample_from_unit(x, y, enabled=False, status="hold the left shoulder button to drive")


def page_driver() -> type:
    """Textual's web driver, passing the server's pad readings to the app's stick (a :class:`BrowserPadStick`)."""
    from textual.drivers.web_driver import WebDriver

    class PadWebDriver(WebDriver):
        def on_meta(self, packet_type: str, payload: dict[str, object]) -> None:
            if packet_type == GAMEPAD_META:
                stick = getattr(getattr(self._app, "link", None), "stick", None)
                if isinstance(stick, BrowserPadStick):
                    stick.feed(payload, time.monotonic())
                return
            super().on_meta(packet_type, payload)

    return PadWebDriver
