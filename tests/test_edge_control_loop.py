"""The control loop tick by tick on a fake clock: gait following, watchdog, liveliness, e-stop, lease,
driver faults and fuzzed intents (docs/safety.md names the test of each behaviour)."""

from __future__ import annotations

import itertools
import threading
import time
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.config import RobotConfig
from common.gait import GaitCommand, GaitCore, rest_pressures
from common.protocol import Intent, decode_state, encode_intent, encode_state, intent_to_dict
from tests.rigs import PERIOD, Rig

REST = np.array(rest_pressures(RobotConfig()))


def test_stick_forward_pressures_follow_the_gait_core() -> None:
    rig = Rig(slew_rate=1e4)  # no slew limit in the way: the oracle is the gait core itself
    oracle = GaitCore(RobotConfig())
    state = oracle.initial_state()
    rig.send(control="take", sigma_y=0.1)
    for k in range(300):
        report = rig.tick()
        state, out = oracle.step(state, GaitCommand(sigma_y=0.1), PERIOD)
        assert np.allclose(report.commanded, out.pressures, atol=1e-12), k
        rig.send(sigma_y=0.1)
    assert report.safety == "running" and report.output.mode.value == "forward"
    assert np.ptp(np.array(rig.driver.writes[-200:]), axis=0).max() > 0.5  # the limbs really move


def test_slew_limit_holds_on_every_write() -> None:
    rig = Rig(slew_rate=2.0)
    rig.drive(200, control="take", sigma_y=0.12)
    steps = np.abs(np.diff(np.array(rig.driver.writes), axis=0))
    assert steps.max() <= 2.0 * PERIOD + 1e-12
    assert steps.max() == pytest.approx(2.0 * PERIOD)  # and the limit was actually reached


def test_watchdog_trips_on_the_first_tick_past_the_timeout_then_rest() -> None:
    rig = Rig(watchdog=0.1)
    rig.drive(150, control="take", sigma_y=0.1)
    last_intent = rig.loop.active_received  # edge receive time of the last intent
    assert last_intent is not None
    reports = [rig.tick() for _ in range(200)]
    tripped = [r.now - last_intent > 0.1 for r in reports]  # the rule: age (edge clock) > watchdog
    assert [r.watchdog_tripped for r in reports] == tripped  # exactly the ticks past the watchdog
    first = tripped.index(True)
    assert reports[first].now - last_intent <= 0.1 + PERIOD + 1e-9  # within watchdog + one tick
    assert reports[first].safety == "stopping"
    assert all(r.output.mode.value == "rest" for r in reports[first + 1 :])  # the gait ramps to a stop
    assert np.allclose(reports[-1].commanded, REST) and reports[-1].safety == "rest"


def test_liveliness_loss_of_the_holder_stops_at_once() -> None:
    rig = Rig(watchdog=10.0, lease_timeout=20.0)  # a watchdog far away: only the token can stop it
    rig.drive(50, control="take", sigma_y=0.1)
    rig.inbox.liveliness("op1", False, rig.t)
    report = rig.tick()
    assert report.watchdog_tripped and rig.loop.lease.holder is None
    assert "liveliness" in (rig.loop.notice or "")
    # Later intents of that console (still arriving, e.g. from a second session) do not drive without take.
    for _ in range(100):
        rig.send(sigma_y=0.1)
        report = rig.tick()
    assert report.watchdog_tripped and np.allclose(report.commanded, REST)
    assert rig.inbox.counters.snapshot()["not_holder"] == 100


def test_estop_latches_from_any_console_and_resets_only_by_the_holder() -> None:
    rig = Rig()
    rig.drive(50, control="take", sigma_y=0.1)
    rig.send("watcher", estop=True)
    rig.send(sigma_y=0.1)
    report = rig.tick()
    assert report.safety == "estop" and np.allclose(report.commanded, REST)  # straight to rest
    assert rig.loop.estop.source == "watcher"
    rig.drive(10, sigma_y=0.1)  # the holder keeps pushing: still latched
    assert rig.loop.safety_state == "estop"
    rig.send("watcher", reset=True)
    rig.tick()
    assert rig.loop.estop.latched  # a watcher cannot reset
    rig.drive(1, sigma_y=0.1, reset=True)
    assert rig.loop.estop.latched and "centre the stick" in (rig.loop.notice or "")
    rig.drive(1, reset=False)
    rig.drive(1, reset=True, estop=True)
    assert rig.loop.estop.latched
    rig.drive(1, reset=False)
    rig.drive(1, reset=True)
    assert not rig.loop.estop.latched and "reset by console op1" in (rig.loop.notice or "")
    # A reset held down across a new e-stop does not clear it (a rising edge is needed).
    rig.drive(1, reset=True, estop=True)
    rig.drive(5, reset=True)
    assert rig.loop.estop.latched
    rig.drive(1, reset=False)
    rig.drive(1, reset=True)
    assert not rig.loop.estop.latched
    reports = rig.drive(100, sigma_y=0.1)
    assert reports[-1].safety == "running" and not np.allclose(reports[-1].commanded, REST)


def test_second_console_cannot_drive_while_the_first_holds_the_lease() -> None:
    rig = Rig(slew_rate=1e4)
    rig.drive(5, control="take")
    for _ in range(100):
        rig.send("op2", control="take", sigma_y=0.12)  # op2 pushes forward, op1 holds still
        rig.send("op1")
        report = rig.tick()
    assert rig.loop.lease.holder == "op1" and report.output.mode.value == "rest"
    assert np.allclose(report.commanded, REST)
    assert rig.inbox.counters.snapshot()["not_holder"] == 100
    rig.send("op1", control="release")
    rig.tick()
    rig.drive(100, "op2", control="take", sigma_y=0.12)
    assert rig.loop.lease.holder == "op2" and rig.loop.last_output.mode.value == "forward"


def test_silent_holder_loses_the_lease_after_the_lease_timeout() -> None:
    rig = Rig(watchdog=0.1, lease_timeout=0.5)
    rig.drive(5, control="take")
    silent_since = rig.loop.lease.last_seen  # receive time of op1's last intent
    assert silent_since is not None
    while rig.loop.lease.holder == "op1":
        rig.send("op2", control="take")
        rig.tick()
    assert rig.loop.lease.holder == "op2"
    assert 0.5 < rig.t - silent_since <= 0.5 + PERIOD + 1e-9  # on the first tick past the lease timeout


def test_a_holder_silent_past_the_lease_timeout_must_take_control_again() -> None:
    """Its later intents without ``take`` do not drive: the lease really was dropped."""
    rig = Rig(watchdog=0.1, lease_timeout=0.5)
    rig.drive(5, control="take")
    for _ in range(100):  # 1 s: twice the lease timeout
        rig.tick()
    assert rig.loop.lease.holder is None
    reports = rig.drive(30, sigma_y=0.12)
    assert rig.loop.lease.holder is None and all(r.watchdog_tripped for r in reports)
    assert rig.inbox.counters.snapshot()["not_holder"] == 30
    rig.drive(5, control="take", sigma_y=0.12)
    assert rig.loop.lease.holder == "op1" and not rig.loop.watchdog_tripped


def test_failed_driver_write_is_a_fault_until_it_recovers_and_is_reset() -> None:
    rig = Rig()
    rig.drive(50, control="take", sigma_y=0.1)
    rig.driver.fail = True
    report = rig.drive(1, sigma_y=0.1)[0]
    assert report.safety == "fault" or rig.loop.estop.fault
    rig.drive(5)
    assert rig.loop.safety_state == "fault"
    state = decode_state(encode_state(rig.loop.snapshot(rig.t, 0.0)))
    assert state.safety.state == "fault" and state.safety.estop_source == "edge"
    assert any("cable pulled" in e for e in state.errors)
    rig.drive(1, reset=True)
    assert rig.loop.estop.latched and "driver is failing" in (rig.loop.notice or "")
    rig.driver.fail = False
    rig.drive(1, reset=False)  # a successful rest write
    assert np.allclose(rig.driver.writes[-1], REST)
    rig.drive(1, reset=True)
    assert not rig.loop.estop.latched


def test_state_snapshot_is_a_valid_message() -> None:
    rig = Rig()
    rig.drive(30, control="take", sigma_y=0.1)
    rig.inbox.offer(b"garbage", rig.t)
    state = decode_state(encode_state(rig.loop.snapshot(rig.t, 0.0)))
    assert state.safety.lease_holder == "op1" and state.intent is not None and state.intent.seq == 29
    assert state.rejected["undecodable"] == 1
    assert state.pressures == tuple(rig.loop.commanded)


def test_run_survives_a_failing_tick_and_leaves_rest_pressures() -> None:
    rig = Rig()
    loop = rig.loop
    calls = 0

    def broken_step(*_: Any) -> Any:
        nonlocal calls
        calls += 1
        raise ZeroDivisionError("bug in the gait")

    loop.gait.step = broken_step  # type: ignore[method-assign]
    after: list[str] = []
    loop.tick_hook = lambda report: after.append(report.safety)
    stop = threading.Event()
    thread = threading.Thread(target=loop.run, args=(stop,))
    thread.start()
    try:
        for _ in range(3000):  # generous: a loaded machine may be slow
            if len(after) >= 3:
                break
            stop.wait(0.01)
    finally:
        stop.set()
        thread.join(timeout=10)
    assert calls == 1 and after[:3] == ["fault"] * 3  # it kept ticking, latched as a fault
    assert not thread.is_alive()
    assert loop.estop.fault and any("bug in the gait" in e for e in loop.errors.items)
    assert np.allclose(rig.driver.writes[-1], REST) and loop.safety_state == "shutdown"


def test_run_writes_rest_on_the_way_out_after_driving() -> None:
    """The final rest write on stop (mutation: the ``finally`` write removed). The loop is driving when
    it stops, so the ticks' own writes are not rest and the last write can only be the shutdown one."""
    rig = Rig(watchdog=5.0, lease_timeout=10.0)
    loop = rig.loop
    seq = itertools.count()
    running: list[bool] = []

    def offer(now: float) -> None:
        intent = Intent(seq=next(seq), sent=0.0, console_id="op1", epoch=1, sigma_y=0.12, control="take")
        rig.inbox.offer(encode_intent(intent), now)

    def hook(report: Any) -> None:
        running.append(report.safety == "running" and not np.allclose(report.commanded, REST))
        offer(report.now)

    loop.tick_hook = hook
    offer(time.monotonic())
    stop = threading.Event()
    thread = threading.Thread(target=loop.run, args=(stop,))
    thread.start()
    try:
        for _ in range(3000):  # generous: a loaded machine may be slow
            if sum(running[-20:]) == 20:
                break
            stop.wait(0.01)
    finally:
        stop.set()
        thread.join(timeout=10)
    assert not thread.is_alive() and sum(running[-20:]) == 20  # it was driving when told to stop
    writes = rig.driver.writes
    assert not np.allclose(writes[-2], REST) and np.allclose(writes[-1], REST)
    assert loop.safety_state == "shutdown"


# ---------------------------------------------------------------------------------------------------
# fuzzing through the inbox: nothing reaches the regulators but finite, clamped, slew-limited pressures


scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
base_map = intent_to_dict(Intent(seq=0, sent=0.0, console_id="op1", epoch=1))
fuzz_payloads = st.one_of(
    st.binary(max_size=64),
    st.dictionaries(st.sampled_from([*base_map, "x"]), scalars, max_size=14).map(
        lambda d: msgpack.packb({**base_map, **d})
    ),
    st.builds(
        lambda seq, sx, sy, estop, reset, control, console: encode_intent(
            Intent(
                seq=seq,
                sent=0.0,
                console_id=console,
                epoch=1,
                sigma_x=sx,
                sigma_y=sy,
                estop=estop,
                reset=reset,
                control=control,
            )
        ),
        st.integers(0, 50),
        st.floats(-0.12, 0.12),
        st.floats(-0.12, 0.12),
        st.booleans(),
        st.booleans(),
        st.sampled_from(["keep", "take", "release"]),
        st.sampled_from(["op1", "op2"]),
    ),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(st.floats(-0.12, 0.12), st.floats(-0.12, 0.12), st.lists(fuzz_payloads, max_size=6)),
        min_size=30,
        max_size=60,
    ),
)
def test_fuzzed_payloads_never_crash_or_escape_the_safety_filter(
    batches: list[tuple[float, float, list[bytes]]],
) -> None:
    """Garbage and hostile intents around a console that really drives: whatever arrives, every write is
    finite, clamped and slew-limited. The slew limit (1 bar/s, 0.01 bar a tick) is below what the crawl
    asks for (up to 0.034 bar a tick), so a loop without it fails here."""
    rig = Rig(slew_rate=1.0)
    previous = rig.loop.commanded.copy()
    offered = 0
    driver_seq = 1000  # ahead of the fuzzed op1 sequence numbers (0..50), so the driver stays in order
    for sigma_x, sigma_y, batch in batches:
        intent = Intent(
            seq=driver_seq, sent=0.0, console_id="op1", epoch=1, sigma_x=sigma_x, sigma_y=sigma_y, control="take"
        )
        driver_seq += 1
        rig.inbox.offer(encode_intent(intent), rig.t)
        offered += 1
        for payload in batch:
            rig.inbox.offer(payload, rig.t)
            offered += 1
        report = rig.tick()
        out = report.commanded
        assert np.all(np.isfinite(out)) and out.min() >= 0.0 and out.max() <= 3.0
        if rig.loop.safety_state not in ("estop", "fault"):
            assert np.abs(out - previous).max() <= 1.0 * PERIOD + 1e-9
        previous = out.copy()
    counts = rig.inbox.counters.snapshot()
    assert rig.inbox.accepted + sum(v for k, v in counts.items() if k != "not_holder") == offered


def test_a_gone_console_cannot_retake_control_with_intents_still_in_flight() -> None:
    rig = Rig(watchdog=10.0, lease_timeout=20.0)
    rig.drive(20, control="take", sigma_y=0.1)
    rig.inbox.liveliness("op1", False, rig.t)
    rig.send(control="take", sigma_y=0.1)  # delivered after the loss, processed in the same tick
    rig.tick()
    assert rig.loop.lease.holder is None
    rig.drive(20, control="take", sigma_y=0.1)
    assert rig.loop.lease.holder is None and rig.loop.watchdog_tripped
    rig.inbox.liveliness("op1", True, rig.t)  # the console is back
    rig.drive(2, control="take", sigma_y=0.1)
    assert rig.loop.lease.holder == "op1"


def test_stop_timeout_forces_rest_when_the_gait_does_not_get_there() -> None:
    rig = Rig(watchdog=0.1, stop_timeout=0.05, slew_rate=1e4)
    rig.drive(100, control="take", sigma_y=0.12)
    last = rig.loop.active_received
    assert last is not None
    reports = [rig.tick() for _ in range(30)]
    first = next(i for i, r in enumerate(reports) if r.watchdog_tripped)
    # The gait alone needs rho / rho_rate = 0.5 s to ramp down; the stop timeout cuts that to 0.05 s.
    forced = next(i for i, r in enumerate(reports) if np.allclose(r.commanded, REST))
    assert 0.05 < reports[forced].now - reports[first].now <= 0.05 + 2 * PERIOD + 1e-9
    assert all(np.allclose(r.commanded, REST) for r in reports[forced:])


# ---------------------------------------------------------------------------------------------------
# guards found by mutation testing (docs/mutation.md): each test fails under the mutation it names


@pytest.mark.parametrize(("sigma_x", "sigma_y"), [(0.1, 0.0), (-0.1, 0.0), (0.0, 0.1), (0.0, -0.1)])
def test_estop_reset_is_refused_with_the_stick_off_centre_on_either_axis(sigma_x: float, sigma_y: float) -> None:
    """Mutation: the centred check drops one axis. A sideways stick starts a turn the moment the latch
    clears, so it must refuse the reset exactly as a forward stick does."""
    rig = Rig()
    rig.drive(20, control="take")
    rig.drive(1, estop=True)
    rig.drive(1)
    assert rig.loop.estop.latched
    rig.drive(1, sigma_x=sigma_x, sigma_y=sigma_y, reset=True)
    assert rig.loop.estop.latched and "centre the stick" in (rig.loop.notice or "")
    rig.drive(1)
    rig.drive(1, reset=True)  # centred: now it clears
    assert not rig.loop.estop.latched


def test_a_stalled_tick_advances_the_gait_and_the_pressures_by_a_bounded_step() -> None:
    """Mutation: the stall clamp (MAX_DT_PERIODS) removed. After a 0.5 s stall of the control thread the
    next tick may advance the gait by at most MAX_DT_PERIODS loop periods, so its pressure step is at most
    that many ordinary steps (a 0.5 s step of the full crawl moves a PMA by about 1.4 bar at once)."""
    from robot_edge.control_loop import MAX_DT_PERIODS

    rig = Rig()
    reports = rig.drive(400, control="take", sigma_x=0.04, sigma_y=0.12)  # full crawl, radii at their target
    steady = max(float(np.abs(b.commanded - a.commanded).max()) for a, b in itertools.pairwise(reports[-201:]))
    before = reports[-1]
    rig.t += 0.5  # the control thread was stalled for half a second; the console went on sending
    rig.send(sigma_x=0.04, sigma_y=0.12)
    rig.t -= PERIOD  # (Rig.tick adds one period)
    after = rig.tick()
    assert after.safety == "running" and not after.watchdog_tripped
    assert before.output is not None and after.output is not None
    advanced = (after.output.phase - before.output.phase) % 1.0
    assert advanced == pytest.approx((MAX_DT_PERIODS * PERIOD) / rig.config.robot.gait.period, abs=1e-9)
    jump = float(np.abs(after.commanded - before.commanded).max())
    # 1.2: the crawl's pressure rate varies a little over five ticks (it is smooth: no step in the gait)
    assert jump <= 1.2 * MAX_DT_PERIODS * steady


def test_each_tick_publishes_its_limb_shape_for_the_vision() -> None:
    """The seam of robot_edge/vision/floor.py: the camera's pose at a frame's capture time is the shape of the
    pressures the loop wrote, lagged as the limbs follow them, with the stick's direction of travel."""
    from common.kinematics.module import configuration_from_lengths, lengths_from_pressures, project_to_backbone
    from robot_edge.vision.floor import ShapeHolder

    rig = Rig(slew_rate=1e4)
    rig.loop.shapes = ShapeHolder(rig.config.robot, lag_s=0.0)  # no lag: the shape of what was written
    rig.send(control="take", sigma_x=0.05, sigma_y=0.1)
    reports = []
    first = len(rig.driver.writes)
    for _ in range(50):
        reports.append(rig.tick())
        rig.send(sigma_x=0.05, sigma_y=0.1)
    assert len(rig.driver.writes) == first + 50
    shape = rig.loop.shapes.at(reports[30].now)
    assert shape is not None and shape.time == reports[30].now
    p = rig.config.robot.pressure
    # at a tick's instant the limbs hold what was written before it (the new write acts from then on)
    written = rig.driver.writes[first + 29].reshape(4, 3)
    lengths = project_to_backbone(lengths_from_pressures(written, p.gain, p.offset))
    theta, phi = configuration_from_lengths(lengths, rig.config.robot.module.radius)
    assert np.allclose(shape.phi, phi) and np.allclose(shape.theta, theta)
    assert shape.roles == reports[30].output.roles and shape.travel == (0.1, -0.05)  # forward and to the right
    assert any(abs(v) > 0.01 for v in shape.phi)  # the limbs bend while walking


def test_the_imus_vertical_reaches_the_vision_only_while_fresh() -> None:
    """With an IMU the vision's floor takes its vertical (issue 13): the loop hands the IMU reader's newest
    attitude to the shape holder as the world's up in {O_R}; without a reader, or once the sample is older than
    IMU_UP_MAX_AGE_S, the limb shape alone sets the floor (up is None)."""
    import math

    from robot_edge.control_loop import IMU_UP_MAX_AGE_S
    from robot_edge.imu.base import make_sample
    from robot_edge.vision.floor import ShapeHolder

    class Reader:  # the ImuReader's interface the loop uses: the newest (arrival time, sample)
        def __init__(self) -> None:
            self.value: tuple[float, object] | None = None

        def latest(self) -> tuple[float, object] | None:
            return self.value

    rig = Rig(slew_rate=1e4)
    rig.loop.shapes = ShapeHolder(rig.config.robot, lag_s=0.0)
    report = rig.tick()
    assert rig.loop.shapes.at(report.now).up is None  # no IMU
    reader = Reader()
    rig.loop.imu_reader = reader  # type: ignore[assignment]
    roll = math.radians(20.0)  # the hub rolled 20 degrees about its +X: the world's up leans to the hub's +Y
    sample = make_sample(0.0, [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0], [0, 0, 0], [0, 0, 9.81])
    report = rig.tick()
    assert rig.loop.shapes.at(report.now).up is None  # a reader without a sample yet
    reader.value = (report.now, sample)
    report = rig.tick()
    up = rig.loop.shapes.at(report.now).up
    assert up is not None and np.allclose(up, (0.0, math.sin(roll), math.cos(roll)), atol=1e-9)
    arrived = reader.value[0]
    while report.now - arrived <= IMU_UP_MAX_AGE_S:
        assert rig.loop.shapes.at(report.now).up is not None
        report = rig.tick()
    assert rig.loop.shapes.at(report.now).up is None  # stale: no longer used


def test_rest_is_reported_only_once_the_written_pressures_are_at_rest() -> None:
    """Under a slow slew limit the gait core reaches rest before the regulators do: the state stays
    "stopping" until the pressures written are the rest pressures (mutation: PressureFilter.at's tolerance
    raised to a bar, which reported rest while the PMAs were still well away from it)."""
    rig = Rig(watchdog=0.1, slew_rate=0.5)
    rig.drive(300, control="take", sigma_y=0.12)
    assert float(np.abs(rig.loop.commanded - REST).max()) > 0.2  # well away from rest
    reports = [rig.tick() for _ in range(800)]
    gait_at_rest = [r.output.mode.value == "rest" and r.output.rho3 == 0.0 and r.output.rho4 == 0.0 for r in reports]
    written_at_rest = [bool(np.allclose(r.commanded, REST, rtol=0.0, atol=1e-9)) for r in reports]
    assert any(g and not w for g, w in zip(gait_at_rest, written_at_rest, strict=True))  # the slew lags
    # (a tick judges by what the previous tick wrote: the state says rest one tick after the write gets there)
    expected = [False] + [g and w for g, w in zip(gait_at_rest[1:], written_at_rest[:-1], strict=True)]
    assert [r.safety == "rest" for r in reports] == expected
    assert reports[-1].safety == "rest"


def test_a_driver_fault_once_reset_leaves_no_fault_behind() -> None:
    """After a reset of a driver fault, a console's later e-stop is reported as an e-stop, not a fault
    (mutation: the reset leaving the fault flag set)."""
    rig = Rig()
    rig.drive(20, control="take", sigma_y=0.1)
    rig.driver.fail = True
    rig.drive(2)
    rig.driver.fail = False
    rig.drive(2)
    rig.drive(1, reset=True)
    assert not rig.loop.estop.latched and rig.loop.safety_state == "running"
    rig.drive(1, estop=True)
    assert rig.loop.safety_state == "estop" and not rig.loop.estop.fault
