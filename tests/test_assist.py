"""Assisted teleoperation: the speed and ledge guards (robot_edge/assist.py, docs/safety.md section 14).

Tick by tick on a fake clock, with fake maps handed to the guards through their :class:`HazardHolder` as the vision
worker would: what the gait core is asked for (its mode and crawl radii once slewed) is the oracle, so each test
fails when the guard is taken out of the control loop. The whole edge with the simulated robot and camera, over
loopback Zenoh, is in tests/test_assist_sim.py.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import msgpack
import pytest

from common.config import ConfigError, RobotConfig
from common.mapcodec import Obstacle
from common.protocol import AssistStatus, Intent, decode_intent, decode_state, encode_intent, encode_state
from robot_edge.assist import AssistConfig, AssistGuard, HazardHolder, ramp
from robot_edge.config import EdgeConfig
from robot_edge.regulators.base import FloatArray, RegulatorDriver
from robot_edge.vision.floor import FloorPose, FloorResult
from tests.support import FAKE_CLOCK_PERIOD, fake_clock_loop

PERIOD = FAKE_CLOCK_PERIOD
DZ = RobotConfig().joystick.dead_zone
POSE = FloorPose(normal=(0.0, -1.0, 0.0), height_m=0.3, forward=(0.0, 0.0, 1.0))
SETTLE = 300
"""Ticks for the gait's radii to reach their targets (rho_rate) from rest: 3 s."""


class NullDriver(RegulatorDriver):
    name = "null"

    def __init__(self, section: Mapping[str, Any], robot: RobotConfig, shared: dict[str, object]) -> None:
        super().__init__(section, robot, shared)

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    def _send(self, pressures: FloatArray) -> None:
        pass


def floor(ahead_m: float | None = None, ledge_m: float = math.nan, side_m: float | None = None) -> FloorResult:
    """A map's floor analysis: an obstacle in the corridor at ``ahead_m`` and/or one outside it at ``side_m``."""
    obstacles = []
    if side_m is not None:
        obstacles.append(Obstacle(side_m, 0.9, 0.2, 0.2, 0, 0, 10, 10))
    ahead = -1
    if ahead_m is not None:
        obstacles.append(Obstacle(ahead_m, 0.0, 0.2, 0.2, 100, 100, 120, 120))
        ahead = len(obstacles) - 1
    obstacles.sort(key=lambda o: o.distance_m)
    if ahead >= 0:
        ahead = next(i for i, o in enumerate(obstacles) if o.bearing_rad == 0.0)
    return FloorResult(tuple(obstacles), ahead, ledge_m, POSE, True, 1000)


class Rig:
    """A control loop with the guards on a fake clock; ``see`` hands the guards a map captured now."""

    def __init__(self, **assist: Any) -> None:
        _config, _driver, self.inbox, self.loop = fake_clock_loop(NullDriver, watchdog=0.3, lease_timeout=1.0)
        self.config = AssistConfig(enabled=True, **assist)
        self.hazards = HazardHolder()
        self.loop.assist = AssistGuard(self.config, self.hazards, DZ)
        self.t = 0.0
        self.seq = 0
        self.inbox.liveliness("op1", True, self.t)

    def see(self, result: FloorResult | None, calibrated: bool = True, age: float = 0.0) -> None:
        self.hazards.publish(self.t - age, result, calibrated)

    def drive(
        self, ticks: int, *, see: FloorResult | str | None = "keep", calibrated: bool = True, **fields: Any
    ) -> Any:
        report = None
        for _ in range(ticks):
            if see != "keep":
                self.see(see, calibrated)  # type: ignore[arg-type]
            fields.setdefault("control", "take")
            self.inbox.offer(
                encode_intent(Intent(seq=self.seq, sent=self.t, console_id="op1", epoch=1, **fields)), self.t
            )
            self.seq += 1
            self.t += PERIOD
            report = self.loop.tick(self.t)
        return report

    def state(self) -> AssistStatus:
        status = decode_state(encode_state(self.loop.snapshot(self.t, 0.0))).assist
        assert status is not None
        return status


def test_ramp_is_one_beyond_slow_creep_beyond_stop_zero_at_stop_and_linear_between() -> None:
    assert ramp(2.0, 0.45, 0.9, 0.5) == 1.0 and ramp(0.9, 0.45, 0.9, 0.5) == 1.0
    assert ramp(0.45, 0.45, 0.9, 0.5) == 0.0 and ramp(0.1, 0.45, 0.9, 0.5) == 0.0
    assert ramp(0.675, 0.45, 0.9, 0.5) == pytest.approx(0.75)
    assert ramp(0.4501, 0.45, 0.9, 0.5) == pytest.approx(0.5, abs=1e-3)
    assert ramp(0.675, 0.45, 0.9, 0.0) == pytest.approx(0.5)


@pytest.mark.parametrize(("distance", "fraction"), [(1.2, 1.0), (0.9, 1.0), (0.675, 0.775), (0.54, 0.64)])
def test_forward_speed_scales_down_as_the_obstacle_ahead_comes_closer(distance: float, fraction: float) -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=distance), sigma_y=0.1)
    assert report.output.mode.value == "forward"
    # eq. (10) on a straight stick: rho = sigma_y - D, scaled by the guard's factor
    assert report.output.rho3 == pytest.approx((0.1 - DZ) * fraction, abs=1e-9)
    assert report.output.rho4 == pytest.approx((0.1 - DZ) * fraction, abs=1e-9)
    status = rig.state()
    assert status.scale == pytest.approx(fraction) and status.obstacle_m == pytest.approx(distance)
    assert status.action == ("none" if fraction == 1.0 else "slow")


@pytest.mark.parametrize("distance", [0.45, 0.40, 0.2])
def test_forward_crawl_stops_at_the_stop_distance_and_the_state_says_why(distance: float) -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=distance), sigma_y=0.12)
    assert report.output.mode.value == "rest" and report.output.rho3 == 0.0 and report.output.rho4 == 0.0
    status = rig.state()
    assert (status.engaged, status.action, status.cause, status.scale) == (True, "stop", "obstacle", 0.0)
    assert status.reason is not None and "stopped" in status.reason


def test_a_stopped_crawl_stays_stopped_while_the_obstacle_scatters_about_the_stop_distance() -> None:
    """The vision's distance scatters by a centimetre or two and the gait sways the camera: a robot stopped at full
    stick must not creep on each time a map puts the obstacle just beyond the stop distance (the resume margin)."""
    rig = Rig()
    rig.drive(SETTLE, see=floor(ahead_m=0.7), sigma_y=0.12)
    assert rig.drive(50, see=floor(ahead_m=0.44), sigma_y=0.12).output.mode.value == "rest"
    margin = rig.config.resume_margin_m
    for distance in (0.46, 0.45 + margin / 2, 0.45 + margin - 1e-3, 0.452):
        report = rig.drive(20, see=floor(ahead_m=distance), sigma_y=0.12)
        assert report.output.rho3 == 0.0 and rig.state().action == "stop", distance
    # clearly beyond the margin (the operator backed away, or the obstacle moved): the crawl resumes, slowly
    report = rig.drive(SETTLE, see=floor(ahead_m=0.45 + margin + 0.05), sigma_y=0.12)
    assert report.output.rho3 > 0.0 and rig.state().action == "slow"


def test_an_obstacle_outside_the_corridor_does_not_slow_the_robot() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(side_m=0.35), sigma_y=0.1)
    assert report.output.rho3 == pytest.approx(0.1 - DZ)
    assert rig.state().action == "none"


def test_a_crawl_stopped_at_an_obstacle_resumes_once_the_obstacle_is_gone() -> None:
    rig = Rig()
    assert rig.drive(SETTLE, see=floor(ahead_m=0.7), sigma_y=0.1).output.rho3 > 0.0
    assert rig.drive(SETTLE, see=floor(ahead_m=0.4), sigma_y=0.1).output.mode.value == "rest"
    # the operator turned the robot away (the corridor is clear from far away: nothing is held)
    rig.drive(SETTLE, see=floor(ahead_m=0.7), sigma_x=0.1)
    assert rig.drive(SETTLE, see=floor(), sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)


@pytest.mark.parametrize(("fields", "mode", "rho"), [
    ({"sigma_x": 0.1}, "turn_right", 0.1),
    ({"sigma_x": -0.1}, "turn_left", 0.1),
    ({"sigma_y": -0.1}, "backward", 0.1 - DZ),
])  # fmt: skip
def test_turning_in_place_and_backing_away_stay_free_at_an_obstacle(fields: dict[str, float], mode: str,
                                                                    rho: float) -> None:  # fmt: skip
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=0.35), **fields)
    assert report.output.mode.value == mode
    assert max(report.output.rho3, report.output.rho4) == pytest.approx(rho, abs=1e-9)


def test_forward_and_turn_at_an_obstacle_becomes_a_turn_in_place() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=0.4), sigma_x=0.06, sigma_y=0.1)
    assert report.output.mode.value == "turn_right"  # the forward part went, the turn stayed


def test_the_ledge_guard_stops_the_forward_crawl_short_of_the_edge() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ledge_m=0.45), sigma_y=0.1)
    assert report.output.mode.value == "rest"
    status = rig.state()
    assert (status.action, status.cause, status.ledge_m) == ("stop", "ledge", pytest.approx(0.45))


def test_the_operator_overrides_the_ledge_guard_on_purpose_and_only_while_held() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ledge_m=0.45), sigma_y=0.1, ledge_override=True)
    assert report.output.mode.value == "forward" and report.output.rho3 == pytest.approx(0.1 - DZ)
    assert rig.state().action == "override"
    # released: the guard stops the crawl again
    assert rig.drive(SETTLE, see=floor(ledge_m=0.45), sigma_y=0.1).output.mode.value == "rest"


def test_the_ledge_override_does_not_override_the_speed_guard() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=0.4, ledge_m=0.6), sigma_y=0.1, ledge_override=True)
    assert report.output.mode.value == "rest"
    assert rig.state().cause == "obstacle"


def test_ledge_guard_off_by_configuration() -> None:
    rig = Rig(ledge_guard=False)
    assert rig.drive(SETTLE, see=floor(ledge_m=0.3), sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)


def test_an_obstacle_that_vanishes_too_near_to_see_is_held_until_the_robot_backs_away() -> None:
    rig = Rig()
    rig.drive(50, see=floor(ahead_m=0.5), sigma_y=0.1)
    report = rig.drive(SETTLE, see=floor(), sigma_y=0.1)  # gone below the camera's near range: taken as at stop
    assert report.output.mode.value == "rest"
    status = rig.state()
    assert status.obstacle_m == pytest.approx(0.5) and status.reason is not None and "held" in status.reason
    rig.drive(round(1.0 / PERIOD), see=floor(), sigma_y=-0.1)  # backing for 1 s: not enough (release_s 2)
    assert rig.drive(SETTLE, see=floor(), sigma_y=0.1).output.mode.value == "rest"
    rig.drive(round(1.0 / PERIOD), see=floor(), sigma_x=0.1)  # and turning 1 s more: 2 s in all
    assert rig.drive(SETTLE, see=floor(), sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)


def test_an_obstacle_that_vanishes_far_away_is_forgotten() -> None:
    rig = Rig()
    rig.drive(50, see=floor(ahead_m=1.0), sigma_y=0.1)
    assert rig.drive(SETTLE, see=floor(), sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)


@pytest.mark.parametrize(
    ("case", "cause"),
    [
        ("none", "no_vision"),
        ("stale", "stale_vision"),
        ("uncalibrated", "uncalibrated"),
        ("no_floor", "no_floor_model"),
    ],
)
def test_blind_guards_limit_the_forward_part_and_say_why(case: str, cause: str) -> None:
    rig = Rig(blind_scale=0.25)
    if case == "stale":
        rig.see(floor(), age=1.0)
    see: Any = {"none": "keep", "stale": "keep", "uncalibrated": floor(ahead_m=0.4), "no_floor": None}[case]
    report = rig.drive(SETTLE, see=see, calibrated=case != "uncalibrated", sigma_y=0.1)
    assert report.output.rho3 == pytest.approx((0.1 - DZ) * 0.25, abs=1e-9)
    status = rig.state()
    assert (status.action, status.cause, status.scale) == ("limit", cause, 0.25)
    # backing and turning stay free while blind
    assert rig.drive(SETTLE, see=see, calibrated=case != "uncalibrated", sigma_y=-0.1).output.rho3 == pytest.approx(
        0.1 - DZ
    )


def test_blind_guards_stand_aside_by_configuration() -> None:
    rig = Rig(when_blind="aside")
    rig.see(floor(ahead_m=0.3), age=1.0)  # stale: not believed
    assert rig.drive(SETTLE, sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)
    status = rig.state()
    assert (status.action, status.cause) == ("aside", "stale_vision")


def test_vision_going_stale_while_driving_limits_the_speed() -> None:
    rig = Rig(blind_scale=0.0)
    assert rig.drive(SETTLE, see=floor(), sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)
    report = rig.drive(SETTLE, sigma_y=0.1)  # no new map for 3 s (timeout 0.5 s)
    assert report.output.mode.value == "rest"
    assert rig.state().cause == "stale_vision"


def test_uncalibrated_camera_is_believed_when_calibration_is_not_required() -> None:
    rig = Rig(require_calibration=False)
    assert rig.drive(SETTLE, see=floor(ahead_m=0.4), calibrated=False, sigma_y=0.1).output.mode.value == "rest"
    assert rig.state().cause == "obstacle"


def test_the_operator_switches_the_guards_off_and_on_in_the_intents() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=0.4), sigma_y=0.1, assist=False)
    assert report.output.rho3 == pytest.approx(0.1 - DZ)
    assert (rig.state().engaged, rig.state().action) == (False, "off")
    assert rig.drive(SETTLE, see=floor(ahead_m=0.4), sigma_y=0.1, assist=True).output.mode.value == "rest"


def test_guards_off_by_default_follow_the_intent_that_switches_them_on() -> None:
    rig = Rig(engaged=False)
    assert rig.drive(SETTLE, see=floor(ahead_m=0.4), sigma_y=0.1).output.rho3 == pytest.approx(0.1 - DZ)
    assert rig.drive(SETTLE, see=floor(ahead_m=0.4), sigma_y=0.1, assist=True).output.mode.value == "rest"


def test_manoeuvres_pass_through() -> None:
    rig = Rig()
    report = rig.drive(SETTLE, see=floor(ahead_m=0.3), manoeuvre="lift")
    assert report.output.mode.value == "lift"


def test_estop_still_wins_with_the_guards_on() -> None:
    rig = Rig()
    rig.drive(SETTLE, see=floor(), sigma_y=0.1)
    report = rig.drive(1, see=floor(), sigma_y=0.1, estop=True)
    assert report.safety == "estop"


def test_without_assist_configured_the_state_has_no_assist_field() -> None:
    _config, _driver, _inbox, loop = fake_clock_loop(NullDriver)
    payload = encode_state(loop.snapshot(0.0, None))
    assert "assist" not in msgpack.unpackb(payload)
    assert decode_state(payload).assist is None


# -- configuration and wire ------------------------------------------------------------------------------


def test_assist_table_is_typed_with_ranges_and_unknown_keys_named() -> None:
    config = EdgeConfig.from_mapping(
        {"regulator": {"driver": "lag"}, "assist": {"enabled": True, "stop_distance_m": 0.5}}
    )
    assert config.assist.enabled and config.assist.stop_distance_m == 0.5
    assert EdgeConfig.from_mapping({"regulator": {"driver": "lag"}}).assist.enabled is False
    with pytest.raises(ConfigError, match=r"assist\.stop_distanse_m.*did you mean 'stop_distance_m'"):
        EdgeConfig.from_mapping({"regulator": {"driver": "lag"}, "assist": {"stop_distanse_m": 0.5}})
    with pytest.raises(ConfigError, match=r"assist\.stop_distance_m.*below"):
        AssistConfig(stop_distance_m=1.0, slow_distance_m=0.9)
    with pytest.raises(ConfigError, match=r"assist\.blind_scale"):
        AssistConfig(blind_scale=1.5)
    with pytest.raises(ConfigError, match=r"assist\.when_blind"):
        EdgeConfig.from_mapping({"regulator": {"driver": "lag"}, "assist": {"when_blind": "ignore"}})


def test_intents_without_the_assist_fields_are_byte_for_byte_as_before() -> None:
    intent = Intent(seq=1, sent=2.0, console_id="op1", epoch=3, sigma_y=0.1)
    keys = set(msgpack.unpackb(encode_intent(intent)))
    assert "assist" not in keys and "ledge_override" not in keys  # an edge that predates them accepts these
    both = Intent(seq=1, sent=2.0, console_id="op1", epoch=3, assist=False, ledge_override=True)
    assert decode_intent(encode_intent(both)) == both
    assert decode_intent(encode_intent(intent)).assist is None


@pytest.mark.parametrize(
    ("field", "value"), [("assist", 1), ("assist", "on"), ("ledge_override", None), ("ledge_override", 0)]
)
def test_assist_fields_of_the_wrong_type_are_rejected(field: str, value: object) -> None:
    from common.protocol import ProtocolError, intent_to_dict

    data = intent_to_dict(Intent(seq=1, sent=2.0, console_id="op1", epoch=3))
    data[field] = value
    with pytest.raises(ProtocolError, match=field):
        decode_intent(msgpack.packb(data))


def test_the_notice_says_once_when_a_guard_starts_to_stop_the_crawl() -> None:
    rig = Rig()
    rig.drive(10, see=floor(ahead_m=0.4), sigma_y=0.1)
    notice = rig.loop.notice
    assert notice is not None and notice.startswith("assist: obstacle 0.40 m ahead") and "stopped" in notice
    rig.loop.notice = None
    rig.drive(10, see=floor(ahead_m=0.4), sigma_y=0.1)
    assert rig.loop.notice is None  # once per change


def test_protocol_document_names_every_assist_field() -> None:
    from pathlib import Path

    from common.protocol import _assist_to_dict

    text = (Path(__file__).resolve().parents[1] / "docs" / "protocol.md").read_text(encoding="utf-8")
    names = ["`assist`", "`ledge_override`", *(f"`assist.{k}`" for k in _assist_to_dict(AssistStatus()))]
    missing = [n for n in names if n not in text]
    assert not missing, missing
