"""Pilot tests of the console's main flows against an edge in this process over loopback Zenoh,
and snapshot tests of its screens against a scripted link (time frozen)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from common.config import JoystickConfig
from common.mapcodec import FLAG_CALIBRATED, Nearest, decode_map, depth_m, encode_map
from common.protocol import GaitStatus, PoseStatus, RobotState, SafetyStatus
from common.remap import ORIENTATIONS, orientation_for
from console.app import TetraConsole, build_parser, main, settings_from_args
from console.controls import OperatorControls
from console.input.keyboard import KeyboardStick
from console.link import LinkStatus, MapFrame, ZenohLink
from console.screens import HelpScreen, RemapScreen
from robot_edge.service import EdgeService
from tests.support import press
from tests.test_console_link import ROBOT, edge_config, free_port, link_settings

pytestmark = pytest.mark.slow


async def settle(pilot, predicate: Callable[[], object], what: str, timeout: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    """Let the app run until ``predicate()`` holds (the timeout only bounds a failing test)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        await pilot.pause(0.05)
    raise AssertionError(f"timed out waiting for {what}")


async def hold(pilot, key: str, predicate: Callable[[], object], what: str, timeout: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    """Hold ``key`` (the terminal auto-repeats it) until ``predicate()`` holds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        await press(pilot, key)
        if predicate():
            return
        await pilot.pause(0.03)
    raise AssertionError(f"timed out holding {key!r} waiting for {what}")


@pytest.fixture
def rig() -> Iterator[tuple[int, EdgeService]]:
    # Keys go through tests.support.press (App.simulate_key): Pilot.press would wait for a process that, with
    # the edge's control thread in it, never looks idle.
    port = free_port()
    edge = EdgeService(edge_config(port))
    edge.start()
    yield port, edge
    edge.stop()


def live_app(port: int, console_id: str = "op1") -> TetraConsole:
    link = ZenohLink(ROBOT, console_id, link_settings(port), KeyboardStick(JoystickConfig()))
    return TetraConsole(link, robot_id=ROBOT)


def robot(app: TetraConsole) -> RobotState | None:
    return app.last_status.state if app.last_status is not None else None


def holds(app: TetraConsole) -> bool:
    return app.last_status is not None and app.last_status.holds_control


def panel_text(app: TetraConsole, selector: str) -> str:
    widget = app.query_one(selector)
    return str(widget.render())


async def test_stick_keys_move_the_robots_commanded_rho(rig: tuple[int, EdgeService]) -> None:
    port, _ = rig
    app = live_app(port)
    async with app.run_test(size=(120, 40)) as pilot:
        await settle(pilot, lambda: holds(app), "control")
        await hold(
            pilot,
            "up",
            lambda: (s := robot(app)) is not None and s.gait.mode == "forward" and s.gait.rho3 > 0.03,
            "the robot to crawl forward",
        )
        assert app.last_status is not None and app.last_status.stick.sigma_y > 0
        assert "forward" in panel_text(app, "#stick")
        await press(pilot, "space")
        await settle(pilot, lambda: (s := robot(app)) is not None and s.gait.rho3 == 0.0, "the robot to stop")
        await hold(
            pilot, "d", lambda: (s := robot(app)) is not None and s.gait.mode == "turn_right", "an in-place right turn"
        )


async def test_estop_latches_until_reset(rig: tuple[int, EdgeService]) -> None:
    port, _ = rig
    app = live_app(port)
    async with app.run_test(size=(120, 40)) as pilot:
        await settle(pilot, lambda: holds(app), "control")
        await press(pilot, "e")
        await settle(pilot, lambda: (s := robot(app)) is not None and s.safety.estop_latched, "the latch")
        await settle(pilot, lambda: "E-STOP LATCHED" in panel_text(app, "#robot"), "the e-stop shown")
        assert app.has_class("-estop")
        for _ in range(10):
            await press(pilot, "up")
            await pilot.pause(0.03)
        await pilot.pause(0.3)
        state = robot(app)
        assert state is not None and state.safety.estop_latched and state.gait.rho3 == 0.0  # still latched
        await press(pilot, "r")
        await settle(pilot, lambda: (s := robot(app)) is not None and not s.safety.estop_latched, "the reset")
        await settle(pilot, lambda: not app.has_class("-estop"), "the display to clear")


async def test_remap_changes_the_roles_shown(rig: tuple[int, EdgeService]) -> None:
    port, _ = rig
    app = live_app(port)
    target = orientation_for(4, 2)
    async with app.run_test(size=(120, 40)) as pilot:
        await settle(pilot, lambda: holds(app), "control")
        assert "L1 body/top" in panel_text(app, "#pressures")
        await press(pilot, "m")
        await settle(pilot, lambda: isinstance(app.screen, RemapScreen), "the remap screen")
        await press(pilot, "4", "2")
        await settle(
            pilot, lambda: (s := robot(app)) is not None and s.gait.orientation == target.index, "the robot to remap"
        )
        state = robot(app)
        assert state is not None and state.gait.roles == target.roles
        text = panel_text(app, "#pressures")
        assert "L4→body/top" in text and "L2 front" in text
        assert f"orientation {target.index}" in panel_text(app, "#robot")


async def test_the_robot_going_away_shows_offline_and_coming_back_online(rig: tuple[int, EdgeService]) -> None:
    port, edge = rig
    app = live_app(port)
    async with app.run_test(size=(100, 30)) as pilot:
        await settle(pilot, lambda: "ONLINE" in panel_text(app, "#link"), "online")
        edge.stop()
        await settle(pilot, lambda: "OFFLINE" in panel_text(app, "#link"), "offline")
        assert app.has_class("-offline") and "last known" in panel_text(app, "#robot")
        again = EdgeService(edge_config(port))
        again.start()
        try:
            await settle(pilot, lambda: "ONLINE" in panel_text(app, "#link") and holds(app), "online again")
            assert not app.has_class("-offline")
        finally:
            again.stop()


async def test_maps_are_drawn_and_a_near_obstacle_warns(rig: tuple[int, EdgeService]) -> None:
    port, edge = rig
    app = live_app(port)
    async with app.run_test(size=(120, 40)) as pilot:
        await settle(pilot, lambda: app.last_status is not None and app.last_status.robot_alive, "online")
        transport = edge.transport
        assert transport is not None

        async def publish_until_drawn(payload: bytes, count: int) -> None:
            # maps go out with congestion control DROP, as the edge sends them: repeat until one is drawn
            end = time.monotonic() + 10.0
            while app.maps_drawn < count and time.monotonic() < end:
                transport.publish_disparity(payload)
                await pilot.pause(0.1)
            assert app.maps_drawn >= count, "no map drawn"

        await publish_until_drawn(synthetic_message(nearest=0.2), 1)
        assert "OBSTACLE 0.20 m" in str(app.depth.warning.render())
        assert app.depth.warning.has_class("-near")
        assert "map 7" in str(app.depth.border_subtitle) and "UNCALIBRATED" not in str(app.depth.border_subtitle)
        await publish_until_drawn(synthetic_message(nearest=1.4, seq=8, calibrated=False), app.maps_drawn + 1)
        assert "1.40 m" in str(app.depth.warning.render()) and not app.depth.warning.has_class("-near")
        assert "UNCALIBRATED" in str(app.depth.border_subtitle)


# -- snapshots, against a scripted link with a frozen clock ----------------------------------------------
def synthetic_message(nearest: float = 0.36, seq: int = 7, calibrated: bool = True) -> bytes:
    """A 320x240 map: floor getting nearer towards the bottom, a box in the middle, no data at the top."""
    h, w = 240, 320
    rows = np.arange(h, dtype=np.float32)[:, None] * np.ones((1, w), np.float32)
    disparity = 8.0 + 40.0 * rows / h
    disparity[80:160, 120:200] = 50.0
    d16 = np.round(disparity * 16).astype(np.int16)
    d16[:24, :] = -16  # invalid
    return encode_map(
        d16,
        sequence=seq,
        capture_time=1.0,
        focal_px=300.0,
        baseline_m=0.06,
        min_disparity=0,
        num_disparities=64,
        nearest=Nearest(nearest, 160.0, 120.0),
        flags=FLAG_CALIBRATED if calibrated else 0,
    )


def scripted_state(*, estop: bool = False, orientation: int = 0, suggested: int | None = None) -> RobotState:
    roles = ORIENTATIONS[orientation].roles
    return RobotState(
        robot_id=ROBOT, seq=5, time=10.0,
        pressures=(0.5, 0.5, 0.5, 1.2, 0.3, 2.9, 0.9, 0.1, 0.5, 0.5, 1.6, 0.4),
        gait=GaitStatus(mode="forward", rho3=0.08, rho4=0.06, phase=0.3, orientation=orientation, roles=roles),
        pose=PoseStatus(top_limb=1 if suggested is None else ORIENTATIONS[suggested].top_limb,
                        suggested_orientation=suggested),
        safety=SafetyStatus(state="estop" if estop else "running", watchdog_tripped=estop, estop_latched=estop,
                            estop_source="op1" if estop else None, lease_holder="op1"),
        rejected={"stale": 2},
    )  # fmt: skip


class ScriptedLink:
    """A link that returns fixed values: nothing on screen depends on the clock."""

    def __init__(self, state: RobotState | None, *, alive: bool = True, with_map: bool = True) -> None:
        self.controls = OperatorControls()
        self.stick = KeyboardStick(JoystickConfig())
        self.state = state
        self.alive = alive
        self._map: MapFrame | None = None
        self._map_seen = with_map
        if with_map:
            header, disparity = decode_map(synthetic_message())
            self._map = MapFrame(header, depth_m(header, disparity), 0.0)
        self.robot_config = None

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass

    def take_map(self) -> MapFrame | None:
        frame, self._map = self._map, None
        return frame

    def status(self) -> LinkStatus:
        return LinkStatus(
            console_id="op1", session="open", robot_alive=self.alive, robot_seen=True, state=self.state,
            endpoints=("tcp/127.0.0.1:7447",), peers=1 if self.alive else 0,
            state_age=0.02 if self.alive else 3.0, map_age=0.01, map_rate=59.5 if self.alive else 0.0,
            round_trip=0.004, map_latency=0.012, stick=self.stick.read(0.0), controls=self.controls.view(),
            intents_sent=1234, counters={"map_malformed": 1, "state_malformed": 0},
        )  # fmt: skip


def frozen_app(link: ScriptedLink) -> TetraConsole:
    return TetraConsole(link, robot_id=ROBOT, clock=lambda: 100.0)  # type: ignore[arg-type]


async def drawn(pilot) -> None:  # type: ignore[no-untyped-def]
    """Before a snapshot: the scripted map and state are on the screen (on a loaded machine the first map
    poll and the panels' re-layout can come after the first frame)."""
    app = pilot.app
    await settle(
        pilot,
        lambda: app.last_status is not None and (app.maps_drawn > 0 or not app.link._map_seen),
        "the first map and state",
    )
    await pilot.pause(0.2)
    await pilot.pause()


def test_snapshot_main_screen_120x40(snap_compare) -> None:  # type: ignore[no-untyped-def]
    assert snap_compare(frozen_app(ScriptedLink(scripted_state())), terminal_size=(120, 40), run_before=drawn)


def test_snapshot_main_screen_100x30(snap_compare) -> None:  # type: ignore[no-untyped-def]
    assert snap_compare(frozen_app(ScriptedLink(scripted_state())), terminal_size=(100, 30), run_before=drawn)


def test_snapshot_offline_estop_and_remap_suggestion(snap_compare) -> None:  # type: ignore[no-untyped-def]
    state = scripted_state(estop=True, orientation=orientation_for(4, 2).index, suggested=orientation_for(3, 1).index)
    assert snap_compare(
        frozen_app(ScriptedLink(state, alive=False, with_map=False)), terminal_size=(120, 40), run_before=drawn
    )


def test_snapshot_help_screen(snap_compare) -> None:  # type: ignore[no-untyped-def]
    async def open_help(pilot) -> None:  # type: ignore[no-untyped-def]
        await drawn(pilot)
        await press(pilot, "question_mark")
        await pilot.pause()
        assert isinstance(pilot.app.screen, HelpScreen)

    assert snap_compare(frozen_app(ScriptedLink(scripted_state())), terminal_size=(120, 40), run_before=open_help)


def test_snapshot_remap_screen(snap_compare) -> None:  # type: ignore[no-untyped-def]
    state = scripted_state(suggested=orientation_for(4, 2).index)

    async def open_remap(pilot) -> None:  # type: ignore[no-untyped-def]
        await drawn(pilot)
        await press(pilot, "m")
        await pilot.pause()

    assert snap_compare(frozen_app(ScriptedLink(state)), terminal_size=(120, 40), run_before=open_remap)


# -- command line --------------------------------------------------------------------------------------------
def test_command_line_overrides_the_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "console.toml"
    path.write_text('[console]\nrobot = "fromfile"\n[zenoh]\nconnect = ["tcp/10.0.0.1:7447"]\n')
    args = build_parser().parse_args(
        [
            "--config",
            str(path),
            "--robot",
            "bot7",
            "--connect",
            "tcp/127.0.0.1:1",
            "--input",
            "replay",
            "--track",
            "t.csv",
            "--watch",
        ]
    )
    settings = settings_from_args(args)
    assert settings.console.robot == "bot7" and not settings.console.take_control
    assert settings.zenoh.connect == ("tcp/127.0.0.1:1",)
    assert settings.input.kind == "replay" and settings.input.replay.path == "t.csv"


def test_robot_config_comes_from_a_robot_toml(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from pathlib import Path

    from console.app import load_robot_config

    repo = Path(__file__).resolve().parent.parent
    for name in ("robot.example.toml", "robot.sim.toml"):
        assert load_robot_config(repo / "deploy" / name).joystick.sigma_max > 0
    path = tmp_path / "r.toml"
    path.write_text('robot_id = "x"\n[joystick]\ndead_zone = 0.02\n[edge]\ncontrol_rate = 50\n')
    assert load_robot_config(path).joystick.dead_zone == 0.02
    assert main(["--robot-config", str(tmp_path / "missing.toml")]) == 2


def test_main_reports_bad_settings_without_a_traceback(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--robot", "bad/id"]) == 2
    assert "robot id" in capsys.readouterr().err
    assert main(["--input", "replay"]) == 2  # replay without a track
    assert "track" in capsys.readouterr().err


async def test_orientation_correction_manoeuvre_runs_and_space_stops_it(rig: tuple[int, EdgeService]) -> None:
    port, _ = rig
    app = live_app(port)
    async with app.run_test(size=(120, 40)) as pilot:
        await settle(pilot, lambda: holds(app), "control")
        await press(pilot, "o")
        await press(pilot, "r")  # correct right: the robot toppled to its left side (Fig. 8)
        await settle(
            pilot, lambda: (s := robot(app)) is not None and s.gait.mode == "correct_right", "the correction manoeuvre"
        )
        assert "manoeuvre correct_right" in panel_text(app, "#robot")
        await press(pilot, "space")
        await settle(
            pilot, lambda: (s := robot(app)) is not None and s.gait.mode != "correct_right", "the manoeuvre to stop"
        )
