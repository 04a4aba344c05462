"""The operator's levels -> intents (console/controls.py) and the console's settings file (console/config.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.protocol import (
    GaitStatus,
    Intent,
    RobotState,
    SafetyStatus,
    decode_intent,
    encode_intent,
    intent_to_dict,
)
from console.config import ConsoleConfig, ConsoleConfigError
from console.controls import RESET_INTENTS, OperatorControls
from console.input.base import StickSample

ME = "op1"


def state(*, holder: str | None = ME, orientation: int = 0, estop: bool = False) -> RobotState:
    return RobotState(
        robot_id="r1", seq=1, time=1.0, pressures=(0.5,) * 12,
        gait=GaitStatus(orientation=orientation),
        safety=SafetyStatus(state="running", watchdog_tripped=False, estop_latched=estop, lease_holder=holder),
    )  # fmt: skip


PUSHED = StickSample(0.05, 0.1)


def build(c: OperatorControls, stick: StickSample = PUSHED, s: RobotState | None = None, seq: int = 0) -> Intent:
    return c.build(seq=seq, sent=float(seq), console_id=ME, epoch=7, stick=stick, state=s if s is not None else state())


def test_nothing_is_sent_before_the_robot_state_is_known() -> None:
    c = OperatorControls()
    assert not c.ready(None)
    assert c.ready(state())


def test_stick_passes_through_and_every_intent_is_valid_on_the_wire() -> None:
    c = OperatorControls()
    intent = build(c)
    assert (intent.sigma_x, intent.sigma_y) == (0.05, 0.1)
    assert decode_intent(encode_intent(intent), sigma_max=0.12) == intent


def test_estop_is_latched_zeroes_the_stick_and_cancels_a_manoeuvre() -> None:
    c = OperatorControls()
    c.set_manoeuvre("correct_right")
    c.engage_estop()
    for seq in range(5):
        intent = build(c, seq=seq)
        assert intent.estop and (intent.sigma_x, intent.sigma_y) == (0.0, 0.0) and intent.manoeuvre is None
    c.set_manoeuvre("lift")  # ignored while the e-stop is engaged
    assert build(c).manoeuvre is None


def test_reset_sends_a_rising_edge_with_the_stick_centred_then_drives_again() -> None:
    c = OperatorControls()
    c.engage_estop()
    build(c)
    c.reset()
    resets = [build(c, seq=k) for k in range(RESET_INTENTS + 3)]
    assert all(i.reset and not i.estop and i.sigma_y == 0.0 for i in resets[:RESET_INTENTS])
    assert not any(i.reset for i in resets[RESET_INTENTS:])
    assert resets[-1].sigma_y == 0.1


def test_deadman_released_or_lost_stick_sends_a_stop() -> None:
    c = OperatorControls()
    c.set_manoeuvre("correct_left")
    released = build(c, StickSample(0.1, 0.1, enabled=False))
    assert (released.sigma_x, released.sigma_y, released.manoeuvre) == (0.0, 0.0, None)
    lost = build(c, StickSample(0.1, 0.1, ok=False, status="gone"))
    assert (lost.sigma_x, lost.sigma_y) == (0.0, 0.0)
    assert build(c).manoeuvre == "correct_left"  # the manoeuvre level survives a deadman release


def test_control_is_asked_for_until_granted_and_released_until_gone() -> None:
    c = OperatorControls(want_control=True)
    assert build(c, s=state(holder=None)).control == "take"
    assert build(c, s=state(holder="other")).control == "take"
    assert build(c, s=state(holder=ME)).control == "keep"
    c.set_want_control(False)
    assert build(c, s=state(holder=ME)).control == "release"
    assert build(c, s=state(holder=None)).control == "keep"
    watcher = OperatorControls(want_control=False)
    assert build(watcher, s=state(holder=None)).control == "keep"


def test_orientation_follows_the_robot_until_this_console_holds_control() -> None:
    c = OperatorControls()
    # a console that starts adopts the robot's orientation, never sends 0 over it
    assert build(c, s=state(holder="other", orientation=5)).orientation == 5
    c.set_orientation(9)
    assert build(c, s=state(holder="other", orientation=5)).orientation == 5  # not ours to change
    assert build(c, s=state(holder=ME, orientation=5)).orientation == 5  # just got control: still adopted
    c.set_orientation(9)
    assert build(c, s=state(holder=ME, orientation=5)).orientation == 9  # the holder's choice wins
    assert build(c, s=state(holder=ME, orientation=9)).orientation == 9


def test_an_automatic_remap_by_the_edge_is_adopted_so_the_old_orientation_can_be_chosen_again() -> None:
    c = OperatorControls()
    assert build(c, s=state(holder=ME, orientation=0)).orientation == 0
    # the robot toppled and the edge remapped it to 4 while this console held control
    assert build(c, s=state(holder=ME, orientation=4)).orientation == 4
    assert build(c, s=state(holder=ME, orientation=4)).orientation == 4
    # the operator disagrees and goes back to as-built: that is a change the edge sees, and it sticks
    c.set_orientation(0)
    assert build(c, s=state(holder=ME, orientation=4)).orientation == 0
    assert build(c, s=state(holder=ME, orientation=0)).orientation == 0


def test_a_restarted_edge_gets_the_holders_orientation_back() -> None:
    c = OperatorControls()
    build(c, s=state(holder=ME, orientation=0))
    c.set_orientation(7)
    assert build(c, s=state(holder=ME, orientation=7)).orientation == 7
    # the edge restarts: as built, lease free. The robot has not moved: keep 7 and take control with it
    restarted = build(c, s=state(holder=None, orientation=0))
    assert (restarted.orientation, restarted.control) == (7, "take")
    # another console got the lease meanwhile and remapped: follow it
    assert build(c, s=state(holder="other", orientation=3)).orientation == 3
    assert build(c, s=state(holder=None, orientation=3)).orientation == 3


def test_sigma_is_limited_to_the_robot_range() -> None:
    c = OperatorControls()
    c.sigma_limit = 0.05
    intent = build(c, StickSample(0.12, -0.12))
    assert (intent.sigma_x, intent.sigma_y) == (0.05, -0.05)


def test_cog_shift_cycles_and_bad_values_are_refused() -> None:
    c = OperatorControls()
    assert [c.cycle_cog_shift() for _ in range(3)] == ["on", "off", "auto"]
    c.set_cog_shift("on")
    assert build(c).cog_shift == "on"
    with pytest.raises(ValueError, match="cog shift"):
        c.set_cog_shift("sometimes")
    with pytest.raises(ValueError, match="orientation"):
        c.set_orientation(12)
    with pytest.raises(ValueError, match="manoeuvre"):
        c.set_manoeuvre("backflip")


def test_the_closed_loop_switch_cycles_and_is_left_out_of_the_intent_until_used() -> None:
    c = OperatorControls()
    assert build(c).controllers is None and "controllers" not in intent_to_dict(build(c))
    seen = []
    for _ in range(4):
        label = c.cycle_closed_loop()
        seen.append((label, build(c).controllers, c.view().closed_loop))
    assert seen == [
        ("off", (), "off"),
        ("yaw_rate", ("yaw_rate",), "yaw_rate"),
        ("roll", ("roll",), "roll"),
        ("auto", None, "auto"),
    ]
    c.cycle_closed_loop()
    assert decode_intent(encode_intent(build(c))).controllers == ()  # what the edge reads: nothing runs


@settings(max_examples=200, deadline=None)
@given(
    actions=st.lists(st.sampled_from(["estop", "reset", "cog", "remap", "man", "noman", "take", "release", "stop"]),
                     max_size=30),
    sx=st.floats(-1, 1), sy=st.floats(-1, 1), enabled=st.booleans(),
    holder=st.sampled_from([None, ME, "other"]), orientation=st.integers(0, 11),
)  # fmt: skip
def test_any_sequence_of_actions_gives_intents_the_edge_accepts(
    actions: list[str], sx: float, sy: float, enabled: bool, holder: str | None, orientation: int
) -> None:
    c = OperatorControls()
    do = {
        "estop": c.engage_estop, "reset": c.reset, "cog": c.cycle_cog_shift, "remap": lambda: c.set_orientation(3),
        "man": lambda: c.set_manoeuvre("lift"), "noman": lambda: c.set_manoeuvre(None),
        "take": lambda: c.set_want_control(True), "release": lambda: c.set_want_control(False), "stop": c.stop,
    }  # fmt: skip
    for seq, action in enumerate(actions):
        do[action]()
        intent = build(c, StickSample(sx, sy, enabled=enabled), state(holder=holder, orientation=orientation), seq)
        assert decode_intent(encode_intent(intent), sigma_max=0.12) == intent
        if intent.estop or intent.reset or not enabled:
            assert (intent.sigma_x, intent.sigma_y) == (0.0, 0.0)


# -- the settings file --------------------------------------------------------------------------------
def test_config_defaults_and_a_full_file(tmp_path: Path) -> None:
    assert ConsoleConfig().console.rate_hz == 50.0
    path = tmp_path / "console.toml"
    path.write_text(
        '[console]\nrobot = "bot-2"\nrate_hz = 40\ncolormap = "turbo"\n'
        '[zenoh]\nmode = "client"\nconnect = ["tcp/10.0.0.2:7447"]\nconfig_file = "zenoh/client.json5"\n'
        '[input]\nkind = "gamepad"\n[input.gamepad]\ndeadman = "BTN_TR"\ninvert_y = false\n'
    )
    config = ConsoleConfig.load(path)
    assert config.console.robot == "bot-2" and config.console.rate_hz == 40
    assert config.zenoh.connect == ("tcp/10.0.0.2:7447",)
    assert config.zenoh.config_file == str(tmp_path / "zenoh/client.json5")
    assert config.input.kind == "gamepad" and config.input.gamepad.deadman == "BTN_TR"
    assert config.input.keyboard.ramp_time == 0.5  # untouched table keeps its defaults


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[console]\nrate_hz = 0\n", "console.rate_hz"),
        ('[console]\nrobot = "a/b"\n', "robot id"),
        ("[console]\nspeed = 1\n", "unknown key 'console.speed'"),
        ('[zenoh]\nmode = "router"\n', "zenoh.mode"),
        ('[zenoh]\nconnect = ["localhost"]\n', "zenoh.connect"),
        ('[input]\nkind = "mouse"\n', "input.kind"),
        ('[input.gamepad]\naxis_x = "X"\n', "ABS_"),
        ("[input.keyboard]\nramp_time = -1\n", "ramp_time"),
        ('[input.daq]\nterminal = "SINGLE"\n', "terminal"),
        ("[console\n", "not valid TOML"),
        # a typo in any table names the key, its table and the key meant (one reader for every TOML, issue 20)
        ("[console]\nrate = 50\n", r"unknown key 'console\.rate' in \[console\] \(did you mean 'rate_hz'\?\)"),
        ("[zenoh]\nconect = []\n", r"unknown key 'zenoh\.conect' in \[zenoh\] \(did you mean 'connect'\?\)"),
        ('[input]\nknid = "gamepad"\n', r"unknown key 'input\.knid' in \[input\] \(did you mean 'kind'\?\)"),
        (
            '[input.gamepad]\ndevcie = "pad"\n',
            r"unknown key 'input\.gamepad\.devcie' in \[input\.gamepad\] "
            r"\(did you mean 'device'\?\)",
        ),
        (
            "[input.keyboard]\nramp = 1\n",
            r"unknown key 'input\.keyboard\.ramp' in \[input\.keyboard\] "
            r"\(did you mean 'ramp_time'\?\)",
        ),
        ("[input.joystick]\nx = 1\n", r"unknown key 'input\.joystick' in \[input\]"),
    ],
)
def test_config_errors_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ConsoleConfigError, match=message):
        ConsoleConfig.load(path)


def test_config_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConsoleConfigError, match="cannot read"):
        ConsoleConfig.load(tmp_path / "nope.toml")
