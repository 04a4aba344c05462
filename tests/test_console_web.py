"""``tetra console --web`` in a real headless browser: Debian's chromium driven by Playwright.

The page loads (only with the token), shows the robot online, and a key press in the page drives the
robot: checked on the edge's own state. A gamepad in the browser (``navigator.getGamepads`` replaced by a
fake in the page: Playwright cannot plug one in) drives it too, only while its deadman is held. What the
page shows is read by feeding the bytes its xterm.js receives over the WebSocket (captured in the page) to a
VT emulator (pyte): the same stream, the same screen. A screenshot of the page is saved
(``TETRA_WEB_SCREENSHOT`` names a PNG to write as well).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from robot_edge.service import EdgeService
from tests.support import wait_until
from tests.test_console_link import ROBOT, edge_config, free_port
from tests.web_page import CAPTURE, PageScreen

pytestmark = pytest.mark.slow

TOKEN = "test-token-0123456789abcdef"


def chromium() -> str:
    """The system's chromium (apt-get install chromium: .ci/run installs it); never a downloaded build."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        message = "the web console test needs Debian's chromium (apt-get install chromium)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture
def web_console() -> Iterator[tuple[EdgeService, str]]:
    port, web_port = free_port(), free_port()
    edge = EdgeService(edge_config(port))
    edge.start()
    server = subprocess.Popen(
        [sys.executable, "-m", "tetra", "console", "--web", "--web-port", str(web_port), "--robot", ROBOT,
         "--connect", f"tcp/127.0.0.1:{port}", "--console-id", "web1"],
        env={**os.environ, "TETRA_WEB_TOKEN": TOKEN}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        assert server.stdout is not None
        line = ""
        for line in server.stdout:  # the server prints its URL once it listens
            if "open http" in line:
                break
        assert f"http://127.0.0.1:{web_port}/?token={TOKEN}" in line, line
        yield edge, f"http://127.0.0.1:{web_port}/"
    finally:
        server.terminate()
        try:
            server.wait(20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        edge.stop()


def status_of(url: str) -> int:
    """The HTTP status of ``url``. The server prints its URL from aiohttp's start-up hook, just before it listens:
    a refused connection is retried (for 20 s at most: that bounds a failing run only)."""
    end = time.monotonic() + 20
    while True:
        try:
            with urllib.request.urlopen(url, timeout=10) as response:
                return int(response.status)
        except urllib.error.HTTPError as exc:
            return exc.code
        except urllib.error.URLError as exc:
            if not isinstance(exc.reason, ConnectionRefusedError) or time.monotonic() > end:
                raise
            time.sleep(0.1)


def test_the_console_in_a_browser_shows_the_robot_and_a_key_drives_it(web_console, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from playwright.sync_api import sync_playwright

    edge, url = web_console
    executable = chromium()
    # no token, a wrong token, the WebSocket without the cookie: refused, and no console is started
    assert status_of(url) == 403
    assert status_of(url + "?token=wrong-token-0123456789") == 403
    assert status_of(url + "ws") == 403
    assert edge.loop is not None
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.add_init_script(CAPTURE)
            response = page.goto(url + f"?token={TOKEN}")
            assert response is not None and response.status == 200
            screen = PageScreen(page)
            text = screen.wait_for("ONLINE", "control this console", "e-stop off", timeout=90)
            assert "terminal too small" not in text
            loop = edge.loop

            def edge_state():  # type: ignore[no-untyped-def]
                return loop.snapshot(time.monotonic(), None)

            assert edge_state().safety.lease_holder == "web1"
            page.locator(".textual-terminal").click()
            end = time.monotonic() + 120
            driven = False
            screen.watched["→ forward"] = False
            while time.monotonic() < end and not (driven and screen.watched["→ forward"]):
                for _ in range(50):  # a key held for 1.5 s or more: the browser repeats it every ~30 ms
                    page.keyboard.press("ArrowUp")
                    page.wait_for_timeout(30)
                    state = edge_state()
                    driven = driven or (state.gait.mode == "forward" and state.gait.rho3 > 0.02)
                screen.text()
            assert driven, (edge_state().gait, screen.text())  # the robot crawled forward: the key drove it
            assert screen.watched["→ forward"], screen.text()  # and the page showed the stick forward
            page.keyboard.press("e")
            wait_until(lambda: edge_state().safety.estop_latched, "the e-stop latched on the edge", timeout=20)
            text = screen.wait_for("E-STOP LATCHED by web1")
            shot = page.screenshot(path=str(tmp_path / "console-web.png"))
            assert len(shot) > 10_000
            if os.environ.get("TETRA_WEB_SCREENSHOT"):
                Path(os.environ["TETRA_WEB_SCREENSHOT"]).write_bytes(shot)
        finally:
            browser.close()


FAKE_PAD = """
(() => {
  window.__pad = {x: 0, y: 0, deadman: false, connected: true};
  const button = (pressed) => ({pressed, touched: pressed, value: pressed ? 1 : 0});
  navigator.getGamepads = () => {
    const s = window.__pad;
    if (!s.connected) return [null, null, null, null];
    const buttons = Array.from({length: 17}, (_, i) => button(i === 4 && s.deadman));
    return [{id: "Fake pad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
             timestamp: performance.now(), axes: [s.x, s.y, 0, 0], buttons}, null, null, null];
  };
})();
"""
"""Script for ``page.add_init_script``: a standard-mapping pad whose stick and deadman the test sets in
``window.__pad`` (browser y: up is negative)."""


def test_a_gamepad_in_the_browser_drives_the_robot_only_with_its_deadman_held(web_console) -> None:  # type: ignore[no-untyped-def]
    from playwright.sync_api import sync_playwright

    edge, url = web_console
    executable = chromium()
    assert status_of(url + "gamepad/made-up-page") == 403  # no cookie: the pad's socket is refused too
    assert edge.loop is not None
    loop = edge.loop

    def edge_state():  # type: ignore[no-untyped-def]
        return loop.snapshot(time.monotonic(), None)

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=executable, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.add_init_script(CAPTURE)
            page.add_init_script(FAKE_PAD)
            page.goto(url + f"?token={TOKEN}")
            screen = PageScreen(page)
            screen.wait_for("ONLINE", "control this console", "e-stop off", timeout=90)
            page.locator(".textual-terminal").click()  # focused: the page sends the pad
            # stick full forward, deadman not held: the console says so and the robot stays at rest
            page.evaluate("Object.assign(window.__pad, {x: 0, y: -1, deadman: false})")
            screen.wait_for("[browser gamepad]", "deadman released", timeout=30)
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                assert edge_state().gait.mode == "rest", edge_state().gait
                page.wait_for_timeout(100)
            # the deadman held: the robot crawls forward
            page.evaluate("window.__pad.deadman = true")
            wait_until(
                lambda: edge_state().gait.mode == "forward" and edge_state().gait.rho3 > 0.02,
                "the edge crawling forward from the browser's pad",
                timeout=60,
            )
            screen.wait_for("→ forward", timeout=30)
            # the pad unplugged while pushed forward: the stick centres, the keyboard is back
            page.evaluate("window.__pad.connected = false")
            wait_until(lambda: edge_state().gait.mode == "rest", "the robot at rest once the pad went", timeout=30)
            screen.wait_for("[keyboard]", timeout=30)
        finally:
            browser.close()
