"""The browser's gamepad as the web console's stick (console/input/browser.py) and the server's relay of it
(console/web.py ``relay_gamepad``). The whole path in a real browser is in tests/test_console_web.py."""

from __future__ import annotations

import asyncio
import json
import math
from types import SimpleNamespace

import pytest

from common.config import JoystickConfig
from console.input.browser import (
    GAMEPAD_META,
    PAD_TIMEOUT,
    BrowserPadStick,
    PadReading,
    page_driver,
    parse_pad,
)
from console.web import relay_gamepad

JOY = JoystickConfig()
S = JOY.sigma_max


def page(**fields: object) -> str:
    return json.dumps({"connected": True, "id": "pad", "mapping": "standard", "x": 0.0, "y": 0.0,
                       "deadman": True, **fields})  # fmt: skip


def test_a_reading_from_the_page_is_forward_positive_and_clipped() -> None:
    r = parse_pad(page(x=0.5, y=-3.0))
    assert r == PadReading(connected=True, x=0.5, y=1.0, deadman=True, standard=True, name="pad")
    assert parse_pad(r.meta()) == r  # the meta packet the server sends reads back the same (y not flipped again)
    assert r.meta()["type"] == GAMEPAD_META
    assert parse_pad('{"connected": false}') == PadReading(connected=False)


@pytest.mark.parametrize("message", [
    "not json", "[1, 2]", '{"x": 0}', page(x="0.5"), page(y=None), page(x=True), page(deadman=1),
    json.dumps({"connected": True, "x": math.nan, "y": 0, "deadman": True}),  # NaN: json.loads takes it
    page(x=0.1) + " " * 2000, '{"connected": "yes"}',
])  # fmt: skip
def test_anything_else_is_not_a_reading(message: str) -> None:
    assert parse_pad(message) is None


def test_a_long_pad_name_is_cut_and_a_non_standard_pad_is_marked() -> None:
    r = parse_pad(page(id="x" * 300, mapping=""))
    assert r is not None and len(r.name) == 64 and not r.standard


def feed(stick: BrowserPadStick, now: float, **fields: object) -> None:
    reading = parse_pad(page(**fields))
    assert reading is not None
    assert stick.feed(reading.meta(), now)


def test_the_pad_drives_only_with_its_deadman_held_and_only_while_it_reports() -> None:
    stick = BrowserPadStick(JOY)
    assert stick.read(0.0).active == (0.0, 0.0)
    feed(stick, 1.0, x=0.0, y=-1.0, deadman=False)  # stick forward, deadman released
    sample = stick.read(1.01)
    assert sample.sigma_y == pytest.approx(S) and not sample.enabled and sample.active == (0.0, 0.0)
    feed(stick, 1.02, x=0.0, y=-1.0, deadman=True)
    assert stick.read(1.03).active == pytest.approx((0.0, S))
    assert stick.read(1.02 + PAD_TIMEOUT + 0.01).active == (0.0, 0.0)  # no reading for too long: centred
    feed(stick, 2.0, x=0.5, y=-1.0, deadman=True)
    assert stick.feed(PadReading(connected=False).meta(), 2.01)  # unplugged: centred at once
    assert stick.read(2.02).active == (0.0, 0.0)
    assert not stick.feed({"type": GAMEPAD_META, "connected": True, "x": "far"}, 2.03)  # junk is refused


def test_the_keyboard_works_until_a_pad_reports_and_a_non_standard_pad_is_not_used() -> None:
    stick = BrowserPadStick(JOY)
    stick.press("up", 0.0)
    assert stick.read(0.3).sigma_y > 0  # the keyboard, as in a terminal
    stick.stop(0.3)
    feed(stick, 0.4, x=1.0, y=-1.0, mapping="")  # axes of a pad the browser does not map: ignored
    assert stick.read(0.41).active == (0.0, 0.0)


def test_a_small_offset_at_rest_is_read_as_centre() -> None:
    stick = BrowserPadStick(JOY)
    feed(stick, 0.0, x=0.03, y=-0.04)
    assert stick.read(0.01).active == (0.0, 0.0)


def test_the_web_driver_hands_the_meta_packet_to_the_stick() -> None:
    stick = BrowserPadStick(JOY)
    driver = page_driver().__new__(page_driver())  # only on_meta is exercised: no terminal, no input thread
    driver._app = SimpleNamespace(link=SimpleNamespace(stick=stick))
    reading = parse_pad(page(y=-1.0))
    assert reading is not None
    driver.on_meta(GAMEPAD_META, reading.meta())
    assert stick.readings == 1


class FakeSocket:
    """An aiohttp WebSocket's messages, as ``async for`` gives them."""

    def __init__(self, texts: list[str]) -> None:
        from aiohttp import WSMsgType

        self.messages = [SimpleNamespace(type=WSMsgType.TEXT, data=t) for t in texts]

    def __aiter__(self):  # type: ignore[no-untyped-def]
        return self._gen()

    async def _gen(self):  # type: ignore[no-untyped-def]
        for m in self.messages:
            yield m


class FakeService:
    def __init__(self) -> None:
        self.sent: list[dict[str, object]] = []

    async def send_meta(self, data: dict[str, object]) -> bool:
        self.sent.append(data)
        return True


def test_the_server_passes_readings_drops_junk_and_says_not_connected_when_the_socket_closes() -> None:
    clock = iter([10.0, 10.001, 10.1])  # the second reading comes 1 ms after the first: faster than any pad
    service = FakeService()
    texts = [page(y=-1.0), "junk", page(y=-0.5), page(y=-0.5, x="bad"), page(y=-0.2)]
    rejected = asyncio.run(relay_gamepad(FakeSocket(texts), lambda: service, clock=lambda: next(clock)))
    assert rejected == 2
    assert [(m["connected"], m["y"]) for m in service.sent] == [(True, 1.0), (True, 0.2), (False, 0.0)]


def test_the_server_stops_relaying_when_the_page_console_has_gone() -> None:
    service = FakeService()
    alive = iter([service])
    rejected = asyncio.run(relay_gamepad(FakeSocket([page(), page(), page()]), lambda: next(alive, None)))
    assert rejected == 0 and len(service.sent) == 1  # the first reading, then the console was gone: nothing more
