"""The console's real screen, as the operator sees it: the app run headless at several sizes, with the
robot's state arriving only after the first layout and then changing the panels' heights, asserting on
the text of the composed screen (not on a widget's render)."""

from __future__ import annotations

import dataclasses
import socket

import pytest

from common.protocol import RobotState
from console.app import TetraConsole
from console.input.base import StickSample
from console.link import LinkStatus
from tests.test_console_app import ScriptedLink, frozen_app, scripted_state

SIZES = [(100, 30), (120, 40), (160, 50)]


def screen_text(app: TetraConsole) -> str:
    """The whole screen as text, one line per terminal row (what a terminal would show, without colour)."""
    return "\n".join(strip.text for strip in app.screen._compositor.render_strips())


class LateLink(ScriptedLink):
    """A scripted link whose state, stick, endpoints and peers a test changes while the app runs."""

    def __init__(self) -> None:
        super().__init__(None)
        self.sample = StickSample()
        self.endpoints: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
        self.peers = 1

    def status(self) -> LinkStatus:
        return dataclasses.replace(super().status(), stick=self.sample, endpoints=self.endpoints, peers=self.peers)


def latched(notice: str | None = None, error: str | None = None) -> RobotState:
    state = scripted_state(estop=True)
    safety = dataclasses.replace(state.safety, notice=notice)
    return dataclasses.replace(state, safety=safety, errors=(error,) if error else ())


async def wait_for(pilot, app: TetraConsole, *words: str, timeout: float = 5.0) -> str:  # type: ignore[no-untyped-def]
    """Let the app poll its link until every one of ``words`` is on the screen; the screen text."""
    text = ""
    for _ in range(int(timeout / 0.05)):
        await pilot.pause(0.05)
        text = screen_text(app)
        if all(w in text for w in words):
            return text
    missing = [w for w in words if w not in text]
    raise AssertionError(f"not on the screen: {missing}\n{text}")


@pytest.mark.parametrize("size", SIZES, ids=[f"{w}x{h}" for w, h in SIZES])
async def test_a_state_that_arrives_after_the_first_layout_is_shown_whole(size: tuple[int, int]) -> None:
    link = LateLink()
    app = frozen_app(link)
    async with app.run_test(size=size) as pilot:
        await wait_for(pilot, app, "no state received yet", "safety unknown")
        # the e-stop latches, with a notice and an error: the robot panel grows from two lines to five
        link.state = latched(notice="reset refused: stick not centred", error="regulator 2 timed out")
        text = await wait_for(
            pilot,
            app,
            "E-STOP LATCHED by op1",
            "watchdog TRIPPED",
            "control this console",
            "notice: reset refused: stick not centred",
            "error: regulator 2 timed out",
            "top limb L1",
            "ONLINE",
            "cmd round trip",
        )
        rows = text.split("\n")
        assert len(rows) == size[1]
        assert "q quit" in rows[-1]  # the footer is still on the last row: nothing pushed off the screen
        assert "L4 right" in text  # the pressures still fit
        # another console takes over and the notice and error go: the panel shrinks again
        state = scripted_state()
        link.state = dataclasses.replace(state, safety=dataclasses.replace(state.safety, lease_holder="op2"))
        text = await wait_for(pilot, app, "e-stop off", "control op2: watching only")
        assert "notice:" not in text and "error:" not in text and "E-STOP LATCHED" not in text
        assert "q quit" in text.split("\n")[-1]


async def test_a_fault_is_shown_in_words() -> None:
    link = LateLink()
    app = frozen_app(link)
    async with app.run_test(size=(100, 30)) as pilot:
        state = scripted_state(estop=True)
        link.state = dataclasses.replace(
            state, safety=dataclasses.replace(state.safety, state="fault", estop_source="edge", lease_holder=None)
        )
        await wait_for(pilot, app, "E-STOP LATCHED by edge", "safety  FAULT", "control free")


@pytest.mark.parametrize("size", [(100, 30), (120, 40)], ids=["100x30", "120x40"])
async def test_the_stick_mode_label_never_wraps(size: tuple[int, int]) -> None:
    link = LateLink()
    link.state = scripted_state()
    app = frozen_app(link)
    async with app.run_test(size=size) as pilot:
        link.sample = StickSample(sigma_x=0.06, sigma_y=0.10)  # forward while turning right (rho3 > rho4)
        text = await wait_for(pilot, app, "→ forward", "turning right")
        rows = text.split("\n")
        forward = next(i for i, row in enumerate(rows) if "→ forward" in row)
        assert "turning right" in rows[forward + 1]  # on the next line, by design, not wrapped anywhere
        # the square keeps its labels above and below: nothing pushed the drawing down or cut it off
        top = next(i for i, row in enumerate(rows) if "stick (Fig. 5)" in row)
        assert "forward" in rows[top + 1] and "σx +0.060" in rows[top + 1]
        right = [row[size[0] - 50 :] for row in rows]  # the right column is 50 cells wide (console/app.tcss)
        bottom = next(i for i in range(top + 1, len(rows)) if right[i].startswith("╰"))
        assert "backward" in rows[bottom - 1] and forward < bottom - 1


async def test_too_small_a_terminal_says_so_and_the_notice_goes_on_resize() -> None:
    link = LateLink()
    link.state = latched()
    app = frozen_app(link)
    async with app.run_test(size=(90, 25)) as pilot:
        text = await wait_for(pilot, app, "terminal too small: needs 100x30, have 90x25", "E-STOP LATCHED by op1")
        assert "robot · link" not in text
        await pilot.resize_terminal(99, 40)
        await wait_for(pilot, app, "have 99x40")
        await pilot.resize_terminal(120, 40)
        text = await wait_for(pilot, app, "robot · link", "E-STOP LATCHED by op1", "q quit")
        assert "too small" not in text


def closed_port() -> int:
    """A loopback port nothing listens on (bound and released: a connect there is refused)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


async def test_the_link_line_names_the_endpoint_and_says_refused_then_connected() -> None:
    link = LateLink()
    endpoint = f"tcp/127.0.0.1:{closed_port()}"
    link.endpoints, link.peers, link.alive = (endpoint,), 0, False
    app = frozen_app(link)
    async with app.run_test(size=(120, 40)) as pilot:
        await wait_for(pilot, app, f"zenoh {endpoint}: refused, retrying", "OFFLINE")
        assert "session open" not in screen_text(app)
        link.peers, link.alive = 1, True
        link.state = scripted_state()
        await wait_for(pilot, app, f"zenoh {endpoint} connected", "ONLINE")
