"""``tetra pilot``: the planner and the pilot's decisions step by step, then the pilot process against an edge over
loopback Zenoh (taking the lease, giving it back to an operator who asks, stopping for any console's e-stop)."""

from __future__ import annotations

import argparse
import functools
import math
import threading
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import pytest

from common.config import JoystickConfig
from common.mapcodec import MapHeader, Obstacle
from common.protocol import AssistStatus, GaitStatus, PoseStatus, RobotState, SafetyStatus
from console.input.base import StickInput, StickSample
from console.link import ZenohLink
from kit.zenoh import ConsoleZenohSettings
from pilot.brain import PilotBrain, goal_point
from pilot.main import PilotControls, PilotLink, PlannerStick, parse_goal, role_heading, run
from pilot.planner import FORGET_AFTER, Planner, PlannerConfig, Pose, wrap
from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService
from tests.support import free_port, wait_until

CONFIG = PlannerConfig()
ORIGIN = Pose(0.0, 0.0, 0.0)
ROBOT = "tpilot"


def header(*obstacles: Obstacle, seq: int = 1, ledge_m: float = math.nan) -> MapHeader:
    """A map header with these obstacles (only the fields the planner reads matter)."""
    from common.mapcodec import Codec

    return MapHeader(sequence=seq, capture_time=0.0, height=240, width=320, codec=Codec.ZSTD, scale=4,
                     downsample=1, focal_px=178.0, baseline_m=0.06, min_disparity=0, num_disparities=64,
                     nearest_m=math.nan, nearest_x=math.nan, nearest_y=math.nan, valid_fraction=0.5, flags=4,
                     obstacles=tuple(obstacles), ledge_m=ledge_m, camera_height_m=0.3)  # fmt: skip


def crate(distance: float, bearing_deg: float = 0.0, width: float = 0.25) -> Obstacle:
    return Obstacle(distance, math.radians(bearing_deg), width, 0.2, 0, 0, 10, 10)


# -- the planner ----------------------------------------------------------------------------------------


def test_a_clear_way_to_a_goal_ahead_is_a_forward_crawl() -> None:
    d = Planner(CONFIG, (2.0, 0.0)).step(ORIGIN, 0.0)
    assert (d.activity, d.sigma_y) == ("crawl", CONFIG.stick) and abs(d.sigma_x) <= CONFIG.steer_max
    assert d.direction == pytest.approx(0.0, abs=2 * math.pi / CONFIG.sectors)


@pytest.mark.parametrize(("goal", "sign"), [((0.0, 2.0), -1.0), ((0.0, -2.0), 1.0)])
def test_a_goal_to_the_side_turns_in_place_towards_it(goal: tuple[float, float], sign: float) -> None:
    d = Planner(CONFIG, goal).step(ORIGIN, 0.0)
    # stick x right (+) turns clockwise: a goal on the left (+y) is a negative stick x
    assert d.activity == "turn" and d.sigma_y == 0.0 and math.copysign(1.0, d.sigma_x) == sign


def test_a_small_heading_error_steers_the_crawl_towards_the_goal() -> None:
    d = Planner(CONFIG, (2.0, 0.3)).step(ORIGIN, 0.0)  # 8.5 degrees to the left
    assert d.activity == "crawl" and d.sigma_x < -0.01


def test_an_obstacle_ahead_turns_the_chosen_direction_away_from_it() -> None:
    planner = Planner(CONFIG, (2.0, 0.0))
    planner.observe(ORIGIN, header(crate(0.8)), 0.0)
    d = planner.step(ORIGIN, 0.0)
    grown = math.asin((CONFIG.robot_radius_m + CONFIG.clearance_m) / 0.8)
    assert d.direction is not None and abs(wrap(d.direction)) > grown
    assert d.activity == "turn"  # more than the 20 degree window: it turns first


def test_an_obstacle_beyond_the_goal_does_not_block_it() -> None:
    planner = Planner(CONFIG, (0.5, 0.0))
    planner.observe(ORIGIN, header(crate(1.1)), 0.0)
    assert planner.step(ORIGIN, 0.0).activity == "crawl"


def test_boxed_in_it_turns_in_place() -> None:
    planner = Planner(CONFIG, (2.0, 0.0))
    for k in range(12):  # obstacles all round, 0.4 m away
        planner.observe(Pose(0.0, 0.0, math.radians(30 * k)), header(crate(0.4, width=0.3), seq=k), 0.0)
    d = planner.step(ORIGIN, 0.0)
    assert d.activity == "boxed_in" and d.sigma_y == 0.0 and d.sigma_x != 0.0 and d.free == 0


def test_a_remembered_obstacle_out_of_view_still_blocks_and_one_seen_gone_is_forgotten() -> None:
    planner = Planner(CONFIG, (2.0, 0.0))
    planner.observe(ORIGIN, header(crate(0.8)), 0.0)
    # turned 90 degrees left: the crate is out of view, the new map shows nothing; it is kept
    planner.observe(Pose(0.0, 0.0, math.pi / 2), header(seq=2), 1.0)
    assert planner.blocked(ORIGIN)[0]
    # looking at it again, and the maps show nothing there: kept while fewer than FORGET_AFTER in a row miss it
    # (the vision misses a real object now and then), then forgotten as a false detection
    for k in range(FORGET_AFTER):
        assert planner.blocked(ORIGIN)[0], k
        planner.observe(ORIGIN, header(seq=3 + k), 2.0 + k)
    assert not planner.blocked(ORIGIN).any()


def test_memory_is_forgotten_after_memory_s() -> None:
    planner = Planner(CONFIG.replace(memory_s=10.0), (2.0, 0.0))
    planner.observe(ORIGIN, header(crate(0.8)), 0.0)
    planner.observe(Pose(0.0, 0.0, math.pi), header(seq=2), 11.0)
    assert not planner.points


def test_no_progress_while_crawling_backs_off_then_goes_on() -> None:
    config = CONFIG.replace(stuck_s=5.0, backoff_s=2.0)
    planner = Planner(config, (2.0, 0.0))
    t = 0.0
    while planner.step(ORIGIN, t).activity == "crawl":  # the robot does not move
        t += 0.1
        assert t < 10.0
    assert t == pytest.approx(5.0, abs=0.11)
    d = planner.step(ORIGIN, t + 1.0)
    assert (d.activity, d.sigma_y) == ("backing_off", -config.stick)
    assert planner.step(ORIGIN, t + 2.1).activity != "backing_off"
    assert planner.backoffs == 1


def test_crawling_and_turning_by_turns_without_progress_is_stuck_too() -> None:
    config = CONFIG.replace(stuck_s=5.0)
    planner = Planner(config, (2.0, 0.0))
    t, activities = 0.0, set()
    while (d := planner.step(Pose(0.0, 0.0, math.radians(25.0 if int(t) % 2 else 0.0)), t)).activity != "backing_off":
        activities.add(d.activity)  # the heading swings across the turn threshold: crawl, turn, crawl ...
        t += 0.1
        assert t < 10.0
    assert activities == {"crawl", "turn"} and t == pytest.approx(5.0, abs=0.11)


def test_the_guard_stopping_the_crawl_puts_an_obstacle_ahead() -> None:
    planner = Planner(CONFIG, (2.0, 0.0))
    stop = AssistStatus(engaged=True, action="stop", cause="obstacle", scale=0.0, obstacle_m=0.45)
    planner.step(ORIGIN, 0.0, stop)
    assert planner.blocked(ORIGIN)[0]


def test_arrived_within_the_tolerance_stops() -> None:
    d = Planner(CONFIG, (0.1, 0.0)).step(ORIGIN, 0.0)
    assert (d.activity, d.sigma_x, d.sigma_y) == ("arrived", 0.0, 0.0)


def test_goal_point_is_relative_to_the_start_pose() -> None:
    assert goal_point(Pose(1.0, 1.0, math.pi / 2), 90.0, 2.0) == pytest.approx((-1.0, 1.0))
    assert parse_goal("-30,1.5") == (-30.0, 1.5)
    for bad in ("1", "0,-1", "0,nan", "a,b"):
        with pytest.raises(ValueError):
            parse_goal(bad)


def test_role_heading_follows_the_orientation() -> None:
    from common.remap import ORIENTATIONS

    identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert role_heading(identity, 0) == pytest.approx(0.0)
    o = ORIENTATIONS[1]  # top limb 1, another front limb: the role frame is turned about Z
    g = o.rotation
    assert role_heading(identity, 1) == pytest.approx(math.atan2(g[1][0], g[0][0]))


# -- the pilot's decisions ----------------------------------------------------------------------------------


def state(**safety: Any) -> RobotState:
    fields = {"state": "running", "watchdog_tripped": False, "lease_holder": "pilot", **safety}
    return RobotState(robot_id="r", seq=1, time=0.0, pressures=(0.5,) * 12, safety=SafetyStatus(**fields))


def brain() -> PilotBrain:
    return PilotBrain(CONFIG, (2.0, 0.0), "pilot")


def test_the_brain_drives_with_fresh_inputs_and_the_lease() -> None:
    step = brain().step(0.0, state(), 0.05, header(), 0.1, ORIGIN)
    assert (step.activity, step.sigma_y, step.keep_lease, step.finished) == ("crawl", CONFIG.stick, True, None)


def test_any_estop_ends_the_pilot_and_gives_the_lease_back() -> None:
    step = brain().step(0.0, state(estop_latched=True, estop_source="op2", state="estop"), 0.05, header(), 0.1,
                        ORIGIN)  # fmt: skip
    assert (step.sigma_x, step.sigma_y, step.keep_lease) == (0.0, 0.0, False)
    assert step.finished == "estop (op2)"


def test_an_operator_asking_for_control_gets_it_at_once() -> None:
    step = brain().step(0.0, state(), 0.05, header(), 0.1, ORIGIN, other_takes="op1")
    assert (step.sigma_y, step.keep_lease, step.finished) == (0.0, False, "operator (op1)")


@pytest.mark.parametrize(("state_age", "map_age"), [(None, 0.1), (0.6, 0.1), (0.05, None), (0.05, 1.5)])
def test_stale_inputs_stop_the_robot(state_age: float | None, map_age: float | None) -> None:
    step = brain().step(0.0, state(), state_age, header(), map_age, ORIGIN)
    assert (step.activity, step.sigma_x, step.sigma_y, step.keep_lease) == ("waiting", 0.0, 0.0, True)


def test_without_the_lease_it_waits() -> None:
    step = brain().step(0.0, state(lease_holder="op1"), 0.05, header(), 0.1, ORIGIN)
    assert (step.activity, step.sigma_y) == ("lease", 0.0)


def test_a_topple_applies_the_suggested_orientation_and_waits_for_it() -> None:
    b = brain()
    b.planner.observe(ORIGIN, header(crate(0.8)), 0.0)
    toppled = replace(state(), pose=PoseStatus(top_limb=3, suggested_orientation=7))
    step = b.step(0.0, toppled, 0.05, header(seq=2), 0.1, ORIGIN)
    assert (step.orientation, step.activity, step.sigma_y) == (7, "remap", 0.0)
    assert not b.planner.points  # the camera moved with its limb: the memory is gone
    remapped = replace(toppled, gait=GaitStatus(orientation=7))
    assert b.step(0.1, remapped, 0.05, header(seq=3), 0.1, ORIGIN).activity == "crawl"
    assert b.remaps == 1


def test_the_pilots_intents_ask_for_the_guards_and_a_silent_planner_centres_the_stick() -> None:
    controls = PilotControls()
    intent = controls.build(seq=0, sent=0.0, console_id="pilot", epoch=1, stick=StickSample(0.0, 0.1),
                            state=state())  # fmt: skip
    assert intent.assist is True
    t = [0.0]
    stick = PlannerStick(JoystickConfig(), clock=lambda: t[0])
    stick.set(0.0, 0.12)
    assert stick.read(0.1).active == (0.0, 0.12)
    assert stick.read(0.7).active == (0.0, 0.0)  # the planner stopped setting it: centred


# -- the process against an edge -----------------------------------------------------------------------------


class Idle(StickInput):
    name = "idle"

    def __init__(self) -> None:
        super().__init__(JoystickConfig())

    def read(self, now: float) -> StickSample:
        return StickSample()


@pytest.fixture
def edge_port() -> Iterator[int]:
    port = free_port()
    service = EdgeService(EdgeConfig.from_mapping({
        "robot_id": ROBOT, "regulator": {"driver": "lag"},
        "zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False,
                  "gossip_scouting": False, "link_lease": 1.0},
    }))  # fmt: skip
    service.start()
    yield port
    service.stop()


def _pilot(port: int, *more: int) -> tuple[threading.Thread, dict[str, Any], threading.Event, PilotLink]:
    endpoints = tuple(f"tcp/127.0.0.1:{p}" for p in (port, *more))
    settings = ConsoleZenohSettings(mode="peer", connect=endpoints, link_lease=1.0)
    stick = PlannerStick(JoystickConfig())
    link = PilotLink(ROBOT, "pilot", settings, stick, controls=PilotControls())
    args = argparse.Namespace(localisation="auto", console_id="pilot", quiet=True, timeout=60.0)
    stop = threading.Event()
    out: dict[str, Any] = {}
    thread = threading.Thread(target=lambda: out.update(code=run(link, stick, 0.0, 1.0, args, stop)), daemon=True)
    thread.start()
    return thread, out, stop, link


wait = functools.partial(wait_until, timeout=20.0)


def test_the_pilot_takes_the_lease_and_an_operator_takes_it_back_with_one_request(edge_port: int) -> None:
    # The pilot must see the operator's intents: here it connects to the operator's session too (peers in
    # peer-to-peer mode do not forward each other's samples; a router or a LAN with scouting does it in use).
    console_port = free_port()
    settings = ConsoleZenohSettings(
        mode="peer", connect=(f"tcp/127.0.0.1:{edge_port}",), listen=(f"tcp/127.0.0.1:{console_port}",), link_lease=1.0
    )
    from console.controls import OperatorControls

    operator = ZenohLink(ROBOT, "op1", settings, Idle(), controls=OperatorControls(want_control=False))
    operator.start()
    thread, out, stop, _ = _pilot(edge_port, console_port)
    try:
        wait(lambda: (s := operator.status().state) is not None and s.safety.lease_holder == "pilot",
             "the pilot to hold the lease")  # fmt: skip
        operator.controls.set_want_control(True)  # the console's 't'
        wait(lambda: (s := operator.status().state) is not None and s.safety.lease_holder == "op1",
             "the operator to hold the lease")  # fmt: skip
        thread.join(10.0)
        assert not thread.is_alive() and out["code"] == 0
    finally:
        stop.set()
        thread.join(5.0)
        operator.close()


def test_any_consoles_estop_stops_the_pilot_and_frees_the_lease(edge_port: int) -> None:
    thread, out, stop, _ = _pilot(edge_port)
    settings = ConsoleZenohSettings(mode="peer", connect=(f"tcp/127.0.0.1:{edge_port}",), link_lease=1.0)
    from console.controls import OperatorControls

    watcher = ZenohLink(ROBOT, "op2", settings, Idle(), controls=OperatorControls(want_control=False))
    watcher.start()
    try:
        wait(lambda: (s := watcher.status().state) is not None and s.safety.lease_holder == "pilot",
             "the pilot to hold the lease")  # fmt: skip
        watcher.controls.engage_estop()
        thread.join(15.0)
        assert not thread.is_alive() and out["code"] == 3
        wait(lambda: (s := watcher.status().state) is not None and s.safety.estop_latched
             and s.safety.lease_holder is None, "the e-stop latched and the lease free")  # fmt: skip
    finally:
        stop.set()
        thread.join(5.0)
        watcher.close()
