"""``tetra console --web``: the same console in a browser (textual-serve), for a tablet on the robot's network.

A small aiohttp server (textual-serve's ``Server``) serves one page: xterm.js in the browser, talking over a
WebSocket to a ``tetra console`` process that the server starts for each page (Textual's web driver: the
very same app, keys and screen as in a terminal). Each page is its own console: its own Zenoh session,
console id, liveliness token and control request, so the robot's lease decides who drives, exactly as with
two terminal consoles.

Who may drive. The page drives the robot, so the port is never open:

- it binds to 127.0.0.1 unless ``--web-host`` says otherwise (reach it from a tablet over an SSH tunnel, or
  bind to the robot network's address on a trusted network);
- every page and WebSocket needs the access token: the URL printed at start carries it as ``?token=``; the
  page then holds it in a cookie (HttpOnly, SameSite=Strict) that the WebSocket handshake must present,
  and the handshake's Origin must be this server. Without them: 403, no console process is started. The
  token is random per start (``secrets.token_urlsafe``) or ``TETRA_WEB_TOKEN`` from the environment;
- the console processes reach the robot with the same Zenoh settings (``--config``: TLS, user/password in
  the Zenoh JSON5 file, deploy/zenoh/) as a terminal console: the web adds no way around Zenoh's access
  control.

A gamepad in the browser (console/input/browser.py): the page sends its readings over a second WebSocket,
``/gamepad/<page>``, under the same token and Origin rules and only for a page whose console runs; the server
checks and passes them to that page's console process as web-driver meta packets (:func:`relay_gamepad`).

The HTTP is plain (textual-serve has no TLS): the token crosses the network in clear when bound to a
non-loopback address. On an untrusted network use an SSH tunnel (``ssh -L 8470:127.0.0.1:8470 robot-pc``).
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import logging
import math
import os
import secrets
import shlex
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

DEFAULT_PORT = 8470
"""TCP port of the web console (``--web-port``)."""
TOKEN_ENV = "TETRA_WEB_TOKEN"
"""Environment variable that sets the access token (else a random one per start)."""
COOKIE = "tetra_console_token"
MAX_PAGES = 64
"""Page ids handed out and not yet connected that the server keeps (a page reloaded many times)."""
WEB_OPTIONS = {"--web": 0, "--web-host": 1, "--web-port": 1}
"""The web server's own options and how many values each takes: not passed on to the console processes."""


def console_argv(argv: Sequence[str]) -> list[str]:
    """The ``tetra console`` arguments for each page's process: ``argv`` without the web server's options."""
    out: list[str] = []
    skip = 0
    for arg in argv:
        if skip:
            skip -= 1
            continue
        name = arg.split("=", 1)[0]
        if name in WEB_OPTIONS:
            skip = 0 if "=" in arg else WEB_OPTIONS[name]
            continue
        out.append(arg)
    return out


def is_loopback(host: str) -> bool:
    """True for a loopback address or "localhost"."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


async def relay_gamepad(
    websocket: Any, service_of: Callable[[], Any], clock: Callable[[], float] = time.monotonic
) -> int:
    """Pass a page's gamepad readings from its WebSocket (aiohttp) to its console process (``service_of()``,
    textual-serve's AppService; None once it has gone) until either closes; the number of messages dropped as
    not readings. At most one reading per ``MIN_INTERVAL``; "not connected" when the socket closes."""
    from aiohttp import WSMsgType

    from console.input.browser import MIN_INTERVAL, PadReading, parse_pad

    rejected = 0
    last = -math.inf
    try:
        async for message in websocket:
            service = service_of()
            if service is None:
                break  # the page's console has gone
            if message.type != WSMsgType.TEXT:
                continue
            reading = parse_pad(message.data)
            if reading is None:
                rejected += 1
                continue
            now = clock()
            if reading.connected and now - last < MIN_INTERVAL:
                continue  # faster than any pad: dropped ("not connected" always goes through)
            last = now
            await service.send_meta(reading.meta())
    finally:
        service = service_of()
        if service is not None:  # the pad's socket went: the console centres the stick at once
            await service.send_meta(PadReading(connected=False).meta())
    return rejected


def make_server(argv: Sequence[str], host: str, port: int, token: str) -> Any:
    """The textual-serve server for ``tetra console argv`` (imported here: only ``--web`` needs aiohttp)."""
    import aiohttp_jinja2
    from aiohttp import web
    from textual_serve.app_service import AppService
    from textual_serve.server import Server, to_int

    command = shlex.join([sys.executable, "-m", "tetra", "console", *console_argv(argv), "--web-page"])

    class ConsoleServer(Server):  # type: ignore[misc]
        """textual-serve's server with the token check, its own page, and URLs from the request's host."""

        def __init__(self) -> None:
            super().__init__(command, host=host, port=port, title="tetra console")
            self.templates_path = Path(__file__).parent / "web_templates"
            self.token = token
            self.pages: dict[str, Any] = {}
            """Page id -> its console process (textual-serve's AppService), None until its WebSocket opens."""
            self.pad_rejected = 0
            """Gamepad messages dropped: not a reading (console/input/browser.py)."""

        async def _make_app(self) -> web.Application:
            app = await super()._make_app()
            app.middlewares.append(self.check_token)
            app.add_routes([web.get("/ws/{page}", self.handle_page_websocket, name="page_websocket"),
                            web.get("/gamepad/{page}", self.handle_gamepad, name="gamepad")])  # fmt: skip
            return app

        def _token_ok(self, value: str | None) -> bool:
            return value is not None and hmac.compare_digest(value.encode(), self.token.encode())

        @web.middleware
        async def check_token(
            self, request: web.Request, handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
        ) -> web.StreamResponse:
            if request.path.startswith("/static/"):
                return await handler(request)  # the page's script, styles and font: nothing that drives
            if request.path == "/":
                if not (self._token_ok(request.query.get("token")) or self._token_ok(request.cookies.get(COOKIE))):
                    raise web.HTTPForbidden(text="tetra console: open the URL with its ?token= (printed at start)\n")
                response = await handler(request)
                response.set_cookie(COOKIE, self.token, httponly=True, samesite="Strict")
                return response
            origin = request.headers.get("Origin")
            foreign = origin is not None and origin != self._origin(request)  # another site's page
            if foreign or not self._token_ok(request.cookies.get(COOKIE)):
                raise web.HTTPForbidden(text="tetra console: no valid token\n")
            return await handler(request)

        @staticmethod
        def _origin(request: web.Request) -> str:
            return f"{request.scheme}://{request.host}"

        @aiohttp_jinja2.template("console_index.html")
        async def handle_index(self, request: web.Request) -> dict[str, Any]:
            base = self._origin(request)  # the host the browser used, so the cookie goes with the WebSocket
            static = base + str(request.app.router["static"].url_for(filename="/")).rstrip("/") + "/"
            page = secrets.token_urlsafe(16)  # this page's console and its gamepad socket find each other by it
            while len(self.pages) >= MAX_PAGES:  # pages loaded and never connected: forget the oldest
                stale = next((k for k, v in self.pages.items() if v is None), None)
                if stale is None:
                    break
                del self.pages[stale]
            self.pages[page] = None
            ws_base = "ws" + base.removeprefix("http")
            ws = ws_base + str(request.app.router["page_websocket"].url_for(page=page))
            return {
                "font_size": to_int(request.query.get("fontsize", "16"), 16),
                "app_websocket_url": ws,
                "gamepad_websocket_url": ws_base + str(request.app.router["gamepad"].url_for(page=page)),
                "config": {"static": {"url": static}},
                "application": {"name": self.title},
            }

        async def handle_page_websocket(self, request: web.Request) -> web.WebSocketResponse:
            """The page's terminal: textual-serve's own handler, with its console process known by the page id."""
            page = request.match_info["page"]
            if page not in self.pages or self.pages[page] is not None:
                raise web.HTTPForbidden(text="tetra console: unknown page, or its console runs already\n")
            websocket = web.WebSocketResponse(heartbeat=15)
            width = to_int(request.query.get("width", "80"), 80)
            height = to_int(request.query.get("height", "24"), 24)
            service = None
            try:
                await websocket.prepare(request)
                service = AppService(
                    self.command,
                    write_bytes=websocket.send_bytes,
                    write_str=websocket.send_str,
                    close=websocket.close,
                    download_manager=self.download_manager,
                    debug=self.debug,
                )
                self.pages[page] = service
                await service.start(width, height)
                await self._process_messages(websocket, service)
            except asyncio.CancelledError:
                await websocket.close()
            except Exception:
                log.exception("tetra console --web: page %s", page)
            finally:
                self.pages.pop(page, None)
                if service is not None:
                    await service.stop()
            return websocket

        async def handle_gamepad(self, request: web.Request) -> web.WebSocketResponse:
            """The page's gamepad readings, passed to its console process (console/input/browser.py)."""
            page = request.match_info["page"]
            if self.pages.get(page) is None:
                raise web.HTTPForbidden(text="tetra console: no console runs for this page\n")
            websocket = web.WebSocketResponse(heartbeat=15, max_msg_size=4096)
            await websocket.prepare(request)
            self.pad_rejected += await relay_gamepad(websocket, lambda: self.pages.get(page))
            return websocket

        async def on_startup(self, app: web.Application) -> None:
            shown = f"[{host}]" if ":" in host else host
            print(f"tetra console --web: open http://{shown}:{port}/?token={self.token}", flush=True)
            if not is_loopback(host):
                print(
                    "tetra console --web: bound to a network address; plain HTTP, the token crosses it in clear "
                    "(use a trusted network or an SSH tunnel)",
                    file=sys.stderr,
                    flush=True,
                )

    return ConsoleServer()


def serve(argv: Sequence[str], host: str, port: int) -> int:
    """Serve the console on ``host:port`` until SIGINT/SIGTERM."""
    token = os.environ.get(TOKEN_ENV) or secrets.token_urlsafe(24)
    if len(token) < 16:
        print(f"tetra console: {TOKEN_ENV} must be at least 16 characters", file=sys.stderr)
        return 2
    try:
        server = make_server(argv, host, port, token)
    except ImportError as exc:
        print(f"tetra console: --web needs textual-serve ({exc})", file=sys.stderr)
        return 2
    server.serve()
    return 0
