"""Console stick inputs: keyboard ramp, gamepad (fake evdev), DAQ trimpots (fake nidaqmx), replay."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import JoystickConfig
from console.config import DaqConfig, GamepadConfig, InputConfig, KeyboardConfig, ReplayConfig
from console.input import open_input
from console.input.daq import DaqStick
from console.input.gamepad import GamepadStick
from console.input.keyboard import KeyboardStick, advance
from console.input.replay import ReplayStick, TrackError, TrackPoint, load_track
from tests.fakes import fake_evdev, fake_nidaqmx

JOY = JoystickConfig()
S = JOY.sigma_max


# -- keyboard ---------------------------------------------------------------------------------------
def kb(**kw: float) -> KeyboardStick:
    return KeyboardStick(JOY, KeyboardConfig(**kw))


def test_keyboard_ramps_proportionally_while_held_and_returns_on_release() -> None:
    stick = kb(ramp_time=0.5, return_time=0.25, release_timeout=0.1, first_repeat_delay=0.5)
    stick.press("up", 0.0)
    # auto-repeat every 40 ms keeps the key held
    for k in range(1, 6):
        stick.press("up", 0.04 * k)
    at = stick.read(0.2)
    assert at.sigma_y == pytest.approx(S * 0.2 / 0.5)  # proportional: 40 % after 0.2 s of a 0.5 s ramp
    assert at.sigma_x == 0.0
    assert stick.read(0.2).sigma_y == pytest.approx(S * 0.4)
    # last repeat at 0.2 s, released at 0.3 s (0.1 s timeout): it reached 0.6 then returns at 4/s
    assert stick.read(0.3).sigma_y == pytest.approx(S * 0.6)
    assert stick.read(0.35).sigma_y == pytest.approx(S * (0.6 - 0.05 / 0.25))
    assert stick.read(1.0).sigma_y == 0.0


def test_keyboard_saturates_at_full_deflection() -> None:
    stick = kb(ramp_time=0.2)
    t = 0.0
    stick.press("d", t)
    while t < 1.0:
        t += 0.03
        stick.press("d", t)
    assert stick.read(t).sigma_x == pytest.approx(S)


def test_keyboard_single_tap_is_held_for_the_first_repeat_delay() -> None:
    stick = kb(ramp_time=1.0, return_time=1.0, release_timeout=0.1, first_repeat_delay=0.3)
    stick.press("left", 0.0)
    assert stick.read(0.3).sigma_x == pytest.approx(-0.3 * S)
    assert stick.read(0.4).sigma_x == pytest.approx(-0.2 * S)


def test_keyboard_space_centres_at_once_and_forgets_held_keys() -> None:
    stick = kb()
    for k in range(20):
        stick.press("w", 0.03 * k)
        stick.press("a", 0.03 * k)
    assert stick.read(0.6).sigma_y > 0 and stick.read(0.6).sigma_x < 0
    stick.stop(0.6)
    assert (stick.read(0.6).sigma_x, stick.read(0.6).sigma_y) == (0.0, 0.0)
    assert stick.read(0.7).sigma_y == 0.0
    assert stick.held_keys == (0, 0)


def test_keyboard_reversal_returns_through_centre_first() -> None:
    stick = kb(ramp_time=0.5, return_time=0.25, release_timeout=0.5, first_repeat_delay=0.5)
    stick.press("up", 0.0)
    assert stick.read(0.25).sigma_y == pytest.approx(0.5 * S)
    stick.press("down", 0.25)
    # back to centre at the return rate (0.5 / 4 = 0.125 s), then down at the ramp rate
    assert stick.read(0.375).sigma_y == pytest.approx(0.0, abs=1e-12)
    assert stick.read(0.475).sigma_y == pytest.approx(-0.2 * S)


def test_keyboard_ignores_other_keys() -> None:
    stick = kb()
    assert not stick.press("q", 0.0)
    assert stick.read(0.5).sigma_x == stick.read(0.5).sigma_y == 0.0


@settings(max_examples=200, deadline=None)
@given(
    value=st.floats(-1, 1), target=st.sampled_from([-1.0, 0.0, 1.0]), dt=st.floats(0, 2),
    ramp=st.floats(0.1, 10), back=st.floats(0.1, 10),
)  # fmt: skip
def test_advance_stays_in_range_and_never_overshoots(
    value: float, target: float, dt: float, ramp: float, back: float
) -> None:
    out = advance(value, target, dt, ramp, back)
    assert -1.0 <= out <= 1.0
    lo, hi = sorted((value, target))  # the path from value to target is monotone
    assert lo - 1e-12 <= out <= hi + 1e-12
    # the distance to the target never grows, and the path is bounded by the faster rate
    assert abs(target - out) <= abs(target - value) + 1e-12
    assert abs(out - value) <= max(ramp, back) * dt + 1e-9


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(["up", "down", "left", "right", "w", "a", "s", "d"]), st.floats(0.0, 0.3)),
        max_size=40,
    )
)
def test_keyboard_never_leaves_the_stick_range(presses: list[tuple[str, float]]) -> None:
    stick = kb()
    t = 0.0
    for key, gap in presses:
        t += gap
        stick.press(key, t)
        sample = stick.read(t)
        assert abs(sample.sigma_x) <= S and abs(sample.sigma_y) <= S
    assert stick.read(t + 10.0).sigma_x == stick.read(t + 10.0).sigma_y == 0.0  # always returns to centre


# -- gamepad (fake evdev) ---------------------------------------------------------------------------
@pytest.fixture
def bus(monkeypatch: pytest.MonkeyPatch) -> fake_evdev.Bus:
    monkeypatch.delitem(sys.modules, "evdev", raising=False)
    monkeypatch.delitem(sys.modules, "evdev.ecodes", raising=False)
    bus = fake_evdev.install()
    yield bus
    sys.modules.pop("evdev", None)
    sys.modules.pop("evdev.ecodes", None)


def plug_pad(bus: fake_evdev.Bus, path: str = "/dev/input/event7", flat: int = 0) -> None:
    info = fake_evdev.AbsInfo(value=0, min=-32768, max=32767, flat=flat)
    bus.plug(path, "Fake Pad", {"ABS_X": info, "ABS_Y": info, "ABS_RX": info}, ["BTN_TL", "BTN_SOUTH"])


def test_gamepad_maps_axes_with_inversion_scale_and_deadman(bus: fake_evdev.Bus) -> None:
    plug_pad(bus)
    pad = GamepadStick(JOY, GamepadConfig(invert_y=True, scale_x=0.5))
    pad.open()
    assert pad.has_deadman
    first = pad.read(0.0)
    assert first.ok and not first.enabled and first.active == (0.0, 0.0)
    bus.push("/dev/input/event7", "abs", "ABS_X", 32767)
    bus.push("/dev/input/event7", "abs", "ABS_Y", -16384)  # pushed up half way
    bus.push("/dev/input/event7", "key", "BTN_TL", 1)
    held = pad.read(0.02)
    assert held.enabled
    assert held.sigma_x == pytest.approx(0.5 * S, rel=1e-4)  # scale 0.5 of full right
    assert held.sigma_y == pytest.approx(0.5 * S, rel=1e-3)  # inverted: up is forward
    bus.push("/dev/input/event7", "key", "BTN_TL", 0)
    released = pad.read(0.04)
    assert not released.enabled and released.active == (0.0, 0.0)
    pad.close()


def test_gamepad_flat_band_reads_zero(bus: fake_evdev.Bus) -> None:
    plug_pad(bus, flat=1000)
    pad = GamepadStick(JOY, GamepadConfig(deadman=""))
    pad.open()
    bus.push("/dev/input/event7", "abs", "ABS_X", 900)
    assert pad.read(0.0).sigma_x == 0.0
    bus.push("/dev/input/event7", "abs", "ABS_X", 2000)
    assert pad.read(0.1).sigma_x > 0.0
    assert pad.read(0.1).enabled  # no deadman configured


def test_gamepad_unplugged_stops_and_is_found_again(bus: fake_evdev.Bus) -> None:
    plug_pad(bus)
    pad = GamepadStick(JOY, GamepadConfig(device="Fake"))
    pad.open()
    bus.push("/dev/input/event7", "key", "BTN_TL", 1)
    bus.push("/dev/input/event7", "abs", "ABS_Y", -32768)
    assert pad.read(0.0).active[1] == pytest.approx(S)
    bus.unplug("/dev/input/event7")
    lost = pad.read(0.1)
    assert not lost.ok and lost.active == (0.0, 0.0) and "lost" in lost.status
    assert not pad.read(0.5).ok  # retry interval not yet over
    plug_pad(bus, "/dev/input/event9")
    found = pad.read(1.2)
    assert found.ok and "event9" in found.status and found.active == (0.0, 0.0)


def test_gamepad_missing_device_and_bad_codes_are_reported_not_raised(bus: fake_evdev.Bus) -> None:
    pad = GamepadStick(JOY, GamepadConfig(device="/dev/input/event3"))
    pad.open()
    sample = pad.read(0.0)
    assert not sample.ok and "event3" in sample.status
    bad = GamepadStick(JOY, GamepadConfig(axis_x="ABS_NOPE"))
    bad.open()
    assert "ABS_NOPE" in bad.read(0.0).status


def test_gamepad_without_evdev_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "evdev", None)  # import evdev -> ImportError
    pad = GamepadStick(JOY, GamepadConfig())
    pad.open()
    assert "evdev" in pad.read(0.0).status


# -- DAQ trimpots (fake nidaqmx) ----------------------------------------------------------------------
@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> fake_nidaqmx.Rig:
    for name in ("nidaqmx", "nidaqmx.constants", "nidaqmx.errors", "nidaqmx.system"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    rig = fake_nidaqmx.install()
    yield rig
    fake_nidaqmx.uninstall()


def test_daq_maps_one_to_five_volts_through_the_joystick_map(rig: fake_nidaqmx.Rig) -> None:
    rig.volts.update({"Dev1/ai0": 3.0, "Dev1/ai1": 3.0})
    stick = DaqStick(JOY, DaqConfig())
    stick.open()
    assert {c["physical"] for c in rig.channels} == {"Dev1/ai0", "Dev1/ai1"}
    assert all(c["terminal"] is fake_nidaqmx.TerminalConfiguration.RSE for c in rig.channels)
    centre = stick.read(0.0)
    assert centre.ok and centre.active == (pytest.approx(0.0), pytest.approx(0.0))
    rig.volts.update({"Dev1/ai0": 5.0, "Dev1/ai1": 1.0})
    corner = stick.read(0.02)
    assert corner.sigma_x == pytest.approx(S) and corner.sigma_y == pytest.approx(-S)
    rig.volts.update({"Dev1/ai0": 4.0, "Dev1/ai1": 3.5})
    # independent oracle: linear 1..5 V -> -0.12..0.12
    mid = stick.read(0.04)
    assert mid.sigma_x == pytest.approx((4.0 - 3.0) / 2.0 * S)
    assert mid.sigma_y == pytest.approx((3.5 - 3.0) / 2.0 * S)
    assert stick.last_volts == (4.0, 3.5)
    stick.close()
    assert all(t.closed for t in rig.tasks)


def test_daq_open_wiper_is_a_fault_not_full_deflection(rig: fake_nidaqmx.Rig) -> None:
    rig.volts.update({"Dev1/ai0": 0.0, "Dev1/ai1": 5.0})  # x wiper open: 0 V
    stick = DaqStick(JOY, DaqConfig())
    stick.open()
    sample = stick.read(0.0)
    assert not sample.ok and sample.active == (0.0, 0.0) and "fault" in sample.status


def test_daq_switch_is_the_deadman_and_inversion_applies(rig: fake_nidaqmx.Rig) -> None:
    rig.volts.update({"Dev1/ai0": 5.0, "Dev1/ai1": 5.0})
    stick = DaqStick(JOY, DaqConfig(switch_line="Dev1/port0/line0", invert_x=True))
    stick.open()
    assert stick.has_deadman
    assert stick.read(0.0).active == (0.0, 0.0)
    rig.lines["Dev1/port0/line0"] = True
    sample = stick.read(0.02)
    assert sample.active == (pytest.approx(-S), pytest.approx(S))


def test_daq_read_failure_centres_and_recovers(rig: fake_nidaqmx.Rig) -> None:
    rig.volts.update({"Dev1/ai0": 5.0, "Dev1/ai1": 3.0})
    stick = DaqStick(JOY, DaqConfig())
    stick.open()
    rig.fail_next_reads = 1
    failed = stick.read(0.0)
    assert not failed.ok and failed.active == (0.0, 0.0) and "removed" in failed.status
    assert not stick.read(0.5).ok  # waiting for the retry
    recovered = stick.read(1.1)
    assert recovered.ok and recovered.sigma_x == pytest.approx(S)


def test_daq_missing_device_is_reported(rig: fake_nidaqmx.Rig) -> None:
    stick = DaqStick(JOY, DaqConfig(channel_x="Dev9/ai0", channel_y="Dev9/ai1"))
    stick.open()
    sample = stick.read(0.0)
    assert not sample.ok and "Dev9" in sample.status
    assert all(t.closed for t in rig.tasks)


# -- replay -------------------------------------------------------------------------------------------
def write_track(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "track.csv"
    path.write_text(text)
    return path


def test_replay_interpolates_and_centres_at_the_end(tmp_path: Path) -> None:
    path = write_track(tmp_path, "t,sigma_x,sigma_y,deadman\n0,0,0,1\n1,0,0.12,1\n2,0.06,0.12,0\n")
    stick = ReplayStick.from_file(JOY, ReplayConfig(path=str(path)))
    assert stick.read(10.0).active == (0.0, 0.0)  # first read starts the clock
    assert stick.read(10.5).sigma_y == pytest.approx(0.06)
    mid = stick.read(11.5)
    assert mid.sigma_x == pytest.approx(0.03) and mid.sigma_y == pytest.approx(0.12) and mid.enabled
    assert not stick.read(12.0).enabled  # the button holds its row's value
    end = stick.read(12.5)
    assert end.active == (0.0, 0.0) and "finished" in end.status


def test_replay_loops(tmp_path: Path) -> None:
    path = write_track(tmp_path, "t,sigma_x,sigma_y\n0,0,0\n1,0.12,0\n")
    stick = ReplayStick.from_file(JOY, ReplayConfig(path=str(path), loop=True))
    stick.read(0.0)
    assert stick.read(1.5).sigma_x == pytest.approx(0.06)


def test_replay_clips_to_the_stick_range() -> None:
    stick = ReplayStick(JOY, [TrackPoint(0.0, 1.0, -1.0), TrackPoint(1.0, 1.0, -1.0)])
    sample = stick.read(0.0)
    assert (sample.sigma_x, sample.sigma_y) == (pytest.approx(S), pytest.approx(-S))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty"),
        ("time,x,y\n0,0,0\n", "header"),
        ("t,sigma_x,sigma_y\n0,0\n", "columns"),
        ("t,sigma_x,sigma_y\n0,0,zero\n", "not a number"),
        ("t,sigma_x,sigma_y\n0,0,nan\n", "non-finite"),
        ("t,sigma_x,sigma_y\n1,0,0\n0.5,0,0\n", "does not increase"),
        ("t,sigma_x,sigma_y\n", "no rows"),
    ],
)
def test_replay_rejects_bad_tracks_with_the_line(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(TrackError, match=message):
        load_track(write_track(tmp_path, text))


def test_factory_builds_each_kind_lazily(tmp_path: Path, bus: fake_evdev.Bus) -> None:
    path = write_track(tmp_path, "t,sigma_x,sigma_y\n0,0,0\n")
    assert open_input(InputConfig(kind="keyboard"), JOY).name == "keyboard"
    assert open_input(InputConfig(kind="gamepad"), JOY).name == "gamepad"
    assert open_input(InputConfig(kind="daq"), JOY).name == "daq"
    assert open_input(InputConfig(kind="replay", replay=ReplayConfig(path=str(path))), JOY).name == "replay"
    with pytest.raises(TrackError, match="path"):
        open_input(InputConfig(kind="replay"), JOY)


def test_the_shipped_course_track_loads_and_stays_in_range() -> None:
    track = Path(__file__).resolve().parent.parent / "console" / "tracks" / "course.csv"
    points = load_track(track)
    assert points[0].t == 0.0 and points[-1].t >= 30.0
    assert all(abs(p.sigma_x) <= S and abs(p.sigma_y) <= S for p in points)
    assert points[-1].sigma_x == points[-1].sigma_y == 0.0  # ends at rest
