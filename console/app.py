"""``tetra console``: the operator's Textual TUI (Sec. V: drive the robot from its depth map).

The app is a thin view over a :class:`console.link.Link`: the link sends intents at a fixed rate from
its own thread and keeps the newest state and map; the app polls it on two timers (maps at
``console.map_fps``, default 40 Hz; text panels at 10 Hz), so Zenoh never calls into Textual and a burst of maps never
queues up: only the newest is decoded and drawn. Key presses change the operator's levels
(``console.controls.OperatorControls``) or push the keyboard stick; nothing here blocks.

The app takes its link as a parameter so tests run it against an in-process edge over loopback Zenoh,
or against a scripted fake for snapshots.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

from rich.text import Text
from textual import events
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.widgets import Footer, Static

from common.config import DEFAULT_CONFIG, RobotConfig
from common.keys import check_robot_id
from console.config import INPUT_KINDS, ConsoleConfig, ConsoleConfigError
from console.endpoints import probe_all
from console.input.keyboard import KeyboardStick
from console.link import Link, LinkStatus
from console.screens import HelpScreen, ManoeuvreScreen, RemapScreen
from console.trail import Trail
from console.widgets.camera_view import LAYOUTS, VIEW_MODES, CameraPanel, DepthHint, detect_graphics
from console.widgets.depth_view import DepthFrame, DepthPanel, obstacle_marks
from console.widgets.pressure_bars import PressureBars
from console.widgets.status import LinkPanel, RobotPanel, online, safety_line
from console.widgets.stick_view import StickView
from console.widgets.trail_view import TrailView

DRAWN_WINDOW = 2.0
"""s. Window over which the drawn-map rate is measured."""
MIN_SIZE = (100, 30)
"""Cells. The smallest terminal the console is laid out for; below it the screen says so."""
STICK_ROWS = ((38, 11), (33, 9), (0, 7))
"""(terminal height at least, rows of the stick square): a shorter terminal gets a smaller stick."""
PROBE_INTERVAL = 2.0
"""s. How often the connect endpoints are probed while no Zenoh peer is connected (console/endpoints.py)."""


class TetraConsole(App[int]):
    """The operator console. ``link`` is started on mount and closed on exit."""

    CSS_PATH = "app.tcss"
    ENABLE_COMMAND_PALETTE = False
    TITLE = "tetra console"

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("up,w", "stick('up')", "stick", key_display="↑↓←→"),
        Binding("down,s", "stick('down')", "stick", show=False),
        Binding("left,a", "stick('left')", "stick", show=False),
        Binding("right,d", "stick('right')", "stick", show=False),
        Binding("space", "stop", "stop"),
        Binding("e", "estop", "E-STOP"),
        Binding("r", "reset", "reset"),
        Binding("t", "control", "control"),
        Binding("c", "cog_shift", "CoG"),
        Binding("k", "closed_loop", "closed loop", show=False),
        Binding("m", "remap", "remap"),
        Binding("o", "manoeuvre", "correct"),
        Binding("g", "colormap", "colours", show=False),
        Binding("v", "layout", "view", show=False),
        Binding("question_mark,f1", "help", "help", key_display="?"),
        Binding("q", "quit", "quit"),
    ]

    def __init__(
        self,
        link: Link,
        *,
        robot_id: str,
        settings: ConsoleConfig | None = None,
        robot_config: RobotConfig | None = None,
        map_poll_hz: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        camera_graphics: str | None = None,
        layout: str = "auto",
        driver_class: type | None = None,
    ) -> None:
        super().__init__(driver_class=driver_class)
        self.link = link
        self.robot_id = robot_id
        self.settings = settings or ConsoleConfig()
        self.robot_config = robot_config or DEFAULT_CONFIG
        self.map_poll_hz = map_poll_hz or self.settings.console.map_fps
        self.clock = clock
        self._drawn: deque[float] = deque(maxlen=256)
        self._configured_from_robot = False
        self.last_status: LinkStatus | None = None
        self.maps_drawn = 0
        c = self.settings.console
        self.depth = DepthPanel(max_range=c.max_range, colormap=c.colormap, near_warning=c.near_warning, id="depth")
        self.stick_view = StickView(self.robot_config.joystick, self.robot_config.gait, id="stick")
        self.pressures = PressureBars(
            p_max=self.robot_config.pressure.p_max, rest=self.robot_config.pressure.offset, id="pressures"
        )
        self.robot_panel = RobotPanel(id="robot")
        self.link_panel = LinkPanel(id="link")
        self.trail = Trail(period=self.robot_config.gait.period)
        self.trail_view = TrailView(self.trail, id="trail")
        self.trail_box = Vertical(id="trail-box", classes="panel")
        self._trail_titles: tuple[str, str] | None = None
        self.too_small = Static(id="too-small")
        self._probe: str | None = None
        self._probed_at = -math.inf
        # the camera feed (Fig. 7A): "auto" shows depth only until the first image, then both side by side
        self.camera = CameraPanel(graphics=camera_graphics, id="camera")
        self.layout_name = layout
        self._layout_chosen = layout != "auto"

    # -- layout --------------------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Static(f"tetra console · robot [b]{self.robot_id}[/b]", id="title")
        with Horizontal(id="body"):
            with Horizontal(id="views"):
                yield self.depth
                yield self.camera
            with Vertical(id="right"):
                with Vertical(id="stick-box", classes="panel"):
                    yield self.stick_view
                with Vertical(id="pressure-box", classes="panel"):
                    yield self.pressures
                with self.trail_box:
                    yield self.trail_view
        with Vertical(id="status", classes="panel"):
            yield self.robot_panel
            yield self.link_panel
        yield self.too_small
        yield Footer()

    def on_mount(self) -> None:
        self.query_one("#depth").border_title = "depth map (left eye)"
        self.camera.border_title = "camera (left eye)"
        self.apply_layout("depth" if self.layout_name == "auto" else self.layout_name)
        self.query_one("#stick-box").border_title = "stick (Fig. 5)"
        self.query_one("#pressure-box").border_title = "pressures (bar) by limb · role"
        self.query_one("#status").border_title = "robot · link"
        self.fit_to(self.size.width, self.size.height)
        self.stick_view.input_name = self.link.stick.name
        self.depth.clear()
        self.link.start()
        self.set_interval(1.0 / self.map_poll_hz, self.poll_map)
        if hasattr(self.link, "take_image"):
            self.set_interval(1.0 / 30.0, self.poll_image)
        self.set_interval(0.1, self.poll_status)
        self.poll_status()

    def on_unmount(self) -> None:
        self.link.close()

    def on_resize(self, event: events.Resize) -> None:
        self.fit_to(event.size.width, event.size.height)

    def fit_to(self, width: int, height: int) -> None:
        """Size the stick to the terminal's height; below MIN_SIZE show only the too-small notice."""
        small = width < MIN_SIZE[0] or height < MIN_SIZE[1]
        self.set_class(small, "-too-small")
        if small:
            self._show_too_small(width, height)
        self.stick_view.set_rows(next(rows for at_least, rows in STICK_ROWS if height >= at_least))

    def _show_too_small(self, width: int, height: int) -> None:
        text = Text(f"terminal too small: needs {MIN_SIZE[0]}x{MIN_SIZE[1]}, have {width}x{height}\n\n", style="bold")
        text.append_text(safety_line(self.last_status))
        text.append("\n\nq quits · e is still the E-STOP", style="dim")
        self.too_small.update(text)

    # -- polling the link (UI thread) ----------------------------------------------------------------
    def poll_map(self) -> None:
        """Draw the newest map if one arrived (only the newest: no backlog)."""
        frame = self.link.take_map()
        if frame is None:
            return
        h = frame.header
        hint = DepthHint.of_map(frame)
        self.depth.show(
            DepthFrame(
                frame.depth,
                frame.nearest,
                h.sequence,
                h.valid_fraction,
                h.calibrated,
                obstacle_marks(h),
                marker=hint.marker_in_map,
            ),
            self.clock(),
        )
        self.camera.note_map(hint)
        self.maps_drawn += 1
        self._drawn.append(self.clock())

    def poll_image(self) -> None:
        """Draw the newest camera image if one arrived; the first one brings up the camera (layout "auto")."""
        frame = self.link.take_image()  # type: ignore[attr-defined]
        if frame is None:
            return
        if not self._layout_chosen:
            self._layout_chosen = True
            self.apply_layout("side")
        self.camera.show(frame)

    def apply_layout(self, name: str) -> None:
        """Show "depth", "camera", "side" (both, Fig. 7) or "overlay" (the camera tinted by depth)."""
        self.layout_name = name
        self.depth.display = name in ("depth", "side")
        self.camera.display = name in ("camera", "side", "overlay")
        self.camera.set_overlay(name == "overlay")

    def action_layout(self) -> None:
        self._layout_chosen = True
        current = self.layout_name if self.layout_name in LAYOUTS else "depth"
        self.apply_layout(LAYOUTS[(LAYOUTS.index(current) + 1) % len(LAYOUTS)])
        self.notify(f"view: {self.layout_name}", timeout=2)

    def drawn_rate(self) -> float:
        """Hz. Maps drawn per second over the last DRAWN_WINDOW."""
        cutoff = self.clock() - DRAWN_WINDOW
        return sum(1 for t in self._drawn if t >= cutoff) / DRAWN_WINDOW

    def poll_status(self) -> None:
        """Refresh the text panels, the stick and the pressures from one link snapshot."""
        status = self.link.status()
        self.last_status = status
        robot_config = getattr(self.link, "robot_config", None)
        if robot_config is not None and not self._configured_from_robot:
            self._configured_from_robot = True
            self.robot_config = robot_config
            self.stick_view.configure(robot_config.joystick, robot_config.gait)
            self.pressures.p_max = robot_config.pressure.p_max
            self.trail.period = robot_config.gait.period
        self.stick_view.show(status.stick, self.link.stick.name)  # a web page's stick changes name with its pad
        self.robot_panel.show(status)
        self._maybe_probe(status)
        self.link_panel.show(status, self.drawn_rate(), self._probe)
        state = status.state
        if status.pose is not None:
            self.trail.add_pose(*status.pose)
        if state is not None and online(status):
            self.trail.add_gait(
                state.time, state.gait.mode, state.gait.rho3, state.gait.rho4, self.robot_config.gait.rho_max
            )
        self.trail_view.show(self.clock())
        titles = self.trail_view.titles()
        if titles != self._trail_titles:  # a new border repaints the whole box: only when the words change
            self._trail_titles = titles
            self.trail_box.border_title, self.trail_box.border_subtitle = titles
        if self.has_class("-too-small"):
            self._show_too_small(self.size.width, self.size.height)
        fresh = online(status)
        if state is None:
            self.pressures.show(None, (1, 2, 3, 4), stale=True)
        else:
            self.pressures.show(state.pressures, state.gait.roles, stale=not fresh)
        if not status.robot_alive and self.depth.warning.has_map:
            self.depth.clear()
        images = getattr(self.link, "images", None)
        if images is not None:
            feed = images.status()
            camera = state.devices.camera if state is not None else {}
            connected = camera.get("connected")
            self.camera.tick(
                self.clock(),
                age=feed.age,
                rate=feed.rate,
                robot_alive=status.robot_alive,
                camera_connected=connected if isinstance(connected, bool) else None,
            )
        self.set_class(not fresh, "-offline")
        self.set_class(state is not None and state.safety.estop_latched, "-estop")

    def _maybe_probe(self, status: LinkStatus) -> None:
        """While Zenoh has no peer, probe the connect endpoints now and then (in a thread: it waits)."""
        if status.peers > 0 or not status.endpoints:
            self._probe = None
            return
        now = time.monotonic()
        if now - self._probed_at < PROBE_INTERVAL:
            return
        self._probed_at = now
        endpoints = status.endpoints

        def run() -> None:
            self._probe = probe_all(endpoints)

        self.run_worker(run, thread=True, exclusive=True, group="probe", exit_on_error=False)

    # -- actions -------------------------------------------------------------------------------------
    def action_stick(self, key: str) -> None:
        stick = self.link.stick
        if isinstance(stick, KeyboardStick):
            stick.press(key, time.monotonic())
        else:
            self.notify(f"the stick is the {stick.name}; keys do not move it", timeout=2)

    def action_stop(self) -> None:
        stick = self.link.stick
        if isinstance(stick, KeyboardStick):
            stick.stop(time.monotonic())
        self.link.controls.stop()

    def action_estop(self) -> None:
        self.link.controls.engage_estop()
        self.action_stop()
        self.notify("E-STOP sent: latched until reset (r)", severity="error", timeout=4)

    def action_reset(self) -> None:
        self.action_stop()  # the edge resets only with the stick centred
        self.link.controls.reset()
        status = self.last_status
        if status is not None and not status.holds_control:
            self.notify("only the console holding control can reset (t to take it)", severity="warning")

    def action_control(self) -> None:
        want = not self.link.controls.view().want_control
        self.link.controls.set_want_control(want)
        self.notify("asking for control" if want else "releasing control", timeout=2)

    def action_cog_shift(self) -> None:
        mode = self.link.controls.cycle_cog_shift()
        self.notify(f"CoG shift: {mode}", timeout=2)

    def action_closed_loop(self) -> None:
        mode = self.link.controls.cycle_closed_loop()
        self.notify(f"closed loop: {mode}", timeout=2)

    def action_colormap(self) -> None:
        c = self.depth
        name = "turbo" if c.legend.colormap == "grey" else "grey"
        c.legend.colormap = name
        c.legend.refresh()
        c.image.set_colormap(name)

    def action_help(self) -> None:
        self.push_screen(HelpScreen())

    def action_remap(self) -> None:
        status = self.last_status
        state = status.state if status is not None else None
        current = state.gait.orientation if state is not None else self.link.controls.view().orientation
        suggested = state.pose.suggested_orientation if state is not None else None
        top = state.pose.top_limb if state is not None else None

        def chosen(index: int | None) -> None:
            if index is None:
                return
            self.link.controls.set_orientation(index)
            latest = self.last_status
            if latest is None or not latest.holds_control:
                self.notify("remap is applied only by the console holding control (t)", severity="warning")
            else:
                self.notify(f"remapped to orientation {index}", timeout=3)

        self.push_screen(RemapScreen(current, suggested, top), chosen)

    def action_manoeuvre(self) -> None:
        def chosen(name: str | None) -> None:
            if name is None:
                return
            self.link.controls.set_manoeuvre(name or None)
            self.notify(f"manoeuvre: {name or 'stopped'}", timeout=2)

        self.push_screen(ManoeuvreScreen(), chosen)


# -- command line ----------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tetra console",
        description="The operator console: drive a tetra robot over Zenoh from its depth map (Textual TUI).",
    )
    parser.add_argument("--robot", help="robot id (its Zenoh namespace tetra/<id>/); default from the config")
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/192.168.1.20:7447 (repeatable)",
    )
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="Zenoh endpoint to listen on")
    parser.add_argument("--mode", choices=("peer", "client"), help="Zenoh mode (default peer)")
    parser.add_argument("--config", type=Path, help="console TOML file (see docs/console.md)")
    parser.add_argument("--robot-config", type=Path, help="robot TOML (stick range, dead zone) until the robot answers")
    parser.add_argument("--input", choices=INPUT_KINDS, help="stick input")
    parser.add_argument("--track", help="stick track CSV for --input replay")
    parser.add_argument("--console-id", help="this console's id (default <hostname>-<pid>)")
    parser.add_argument("--rate", type=float, help="intent rate in Hz (default 50)")
    parser.add_argument("--watch", action="store_true", help="do not ask for control at start")
    parser.add_argument(
        "--headless",
        action="store_true",
        help="no TUI: run the link and print one status line a second (see console/headless.py)",
    )
    parser.add_argument("--duration", type=float, help="s, with --headless: stop after this long")
    parser.add_argument(
        "--camera-view",
        choices=VIEW_MODES,
        default="auto",
        help="draw the camera with the terminal's graphics protocol if it has one (auto, the "
        "default), or force half-block cells, Kitty's protocol or Sixel",
    )
    parser.add_argument(
        "--layout",
        choices=("auto", *LAYOUTS),
        default="auto",
        help="views at start (v switches): depth, camera, side by side, overlay; auto = depth "
        "until the first camera image, then side by side",
    )
    parser.add_argument(
        "--record",
        metavar="FILE.mcap",
        default=None,
        help="record every message of this robot to an MCAP file (docs/recording.md)",
    )
    parser.add_argument(
        "--web",
        action="store_true",
        help="serve the console to a browser instead (console/web.py): one console per page, behind an access token",
    )
    parser.add_argument(
        "--web-host",
        default="127.0.0.1",
        metavar="ADDRESS",
        help="with --web: address to bind (default 127.0.0.1, this machine only)",
    )
    parser.add_argument(
        "--web-port", type=int, default=8470, metavar="PORT", help="with --web: TCP port (default 8470)"
    )
    # set by the web server on each page's console process: the page's gamepad arrives through the web driver
    parser.add_argument("--web-page", action="store_true", help=argparse.SUPPRESS)
    return parser


def settings_from_args(args: argparse.Namespace) -> ConsoleConfig:
    """The console settings: the TOML file (if any) with the command-line options on top."""

    config = ConsoleConfig.load(args.config) if args.config else ConsoleConfig()
    c, z, i = config.console, config.zenoh, config.input
    if args.robot:
        c = c.replace(robot=args.robot)
    if args.console_id:
        c = c.replace(console_id=args.console_id)
    if args.rate is not None:
        c = c.replace(rate_hz=args.rate)
    if args.watch:
        c = c.replace(take_control=False)
    if args.connect:
        z = z.replace(connect=tuple(args.connect))
    if args.listen:
        z = z.replace(listen=tuple(args.listen))
    if args.mode:
        z = z.replace(mode=args.mode)
    if args.input:
        i = i.replace(kind=args.input)
    if args.track:
        i = i.replace(replay=i.replay.replace(path=args.track))
    # the dataclasses validate themselves again on replace
    return ConsoleConfig(console=c, zenoh=z, input=i)


def load_robot_config(path: Path) -> RobotConfig:
    """The robot part of a robot TOML (deploy/robot.*.toml): its [robot] table, or the robot tables
    ([module] [pressure] [body] [gait] [joystick]) at the top level; the edge's own tables are ignored."""
    with open(path, "rb") as f:
        data = tomllib.load(f)
    return RobotConfig.from_document(data)  # the edge reads them by the same rule


def main(argv: list[str]) -> int:
    """``tetra console --robot <id> [--connect <endpoint>]``: run the TUI until the operator quits."""
    args = build_parser().parse_args(argv)
    try:
        settings = settings_from_args(args)
        check_robot_id(settings.console.robot)
        robot_config = load_robot_config(args.robot_config) if args.robot_config else DEFAULT_CONFIG
    except (ConsoleConfigError, ValueError, OSError, tomllib.TOMLDecodeError) as exc:
        print(f"tetra console: {exc}", file=sys.stderr)
        return 2

    if args.web:
        if args.headless or args.record:
            print("tetra console: --web serves the TUI; it does not go with --headless or --record", file=sys.stderr)
            return 2
        from console.web import serve

        return serve(argv, args.web_host, args.web_port)

    from console.controls import OperatorControls
    from console.input import StickInput, open_input
    from console.link import ZenohLink

    driver_class = None
    stick: StickInput
    try:
        if args.web_page and settings.input.kind == "keyboard":  # a browser's page: its keys, and its gamepad
            from console.input.browser import BrowserPadStick, page_driver

            stick = BrowserPadStick(robot_config.joystick, settings.input.keyboard)
            driver_class = page_driver()
        else:
            stick = open_input(settings.input, robot_config.joystick)
    except ValueError as exc:
        print(f"tetra console: {exc}", file=sys.stderr)
        return 2
    recorder = None
    if args.record:
        from recording import Recorder, RecordingError  # light: mcap is imported on open

        try:
            recorder = Recorder(args.record, settings.console.robot).open()
        except RecordingError as exc:
            print(f"tetra console: {exc}", file=sys.stderr)
            return 2
    link = ZenohLink(
        settings.console.robot,
        settings.console.resolved_console_id,
        settings.zenoh,
        stick,
        rate_hz=settings.console.rate_hz,
        controls=OperatorControls(want_control=settings.console.take_control),
        recorder=recorder,  # the link moves it onto each session it opens (console/link.py)
    )
    try:
        if args.headless:
            from console.headless import run_headless

            return run_headless(link, sys.stdout, duration=args.duration)
        # before Textual owns the terminal: textual-image asks it which graphics protocol it speaks
        graphics = detect_graphics(args.camera_view)
        app = TetraConsole(
            link,
            robot_id=settings.console.robot,
            settings=settings,
            robot_config=robot_config,
            camera_graphics=graphics,
            layout=args.layout,
            driver_class=driver_class,
        )
        try:
            app.run()
        finally:
            link.close()  # idempotent: the app closed it already unless it failed to start
        return 0
    finally:
        if recorder is not None:
            recorder.close()
