"""Safety pieces in isolation: sequence gate, e-stop latch, pressure filter, control lease, pacer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.protocol import Intent, Reason
from robot_edge.lease import ControlLease
from robot_edge.pacing import Pacer
from robot_edge.safety import MAX_CONSOLES, EStopLatch, PressureFilter, RejectCounters, SequenceGate


def intent(seq: int, *, epoch: int = 1, sent: float | None = None, console: str = "op1") -> Intent:
    return Intent(seq=seq, sent=float(seq) * 0.02 if sent is None else sent, console_id=console, epoch=epoch)


# ---------------------------------------------------------------------------------------------------
# sequence gate


def test_gate_rejects_duplicates_and_out_of_order() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.0)
    assert gate.admit(intent(1), 0.0) is None
    assert gate.admit(intent(1), 0.01) == Reason.DUPLICATE
    assert gate.admit(intent(0), 0.02) == Reason.OUT_OF_ORDER
    assert gate.admit(intent(5), 0.03) is None  # gaps are fine (lost intents)
    assert gate.admit(intent(4), 0.04) == Reason.OUT_OF_ORDER
    assert gate.admit(intent(0, console="op2"), 0.05) is None  # consoles are independent


def test_gate_new_epoch_only_after_grace_or_liveliness_loss() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.0)
    assert gate.admit(intent(100, epoch=1), 0.0) is None
    assert gate.admit(intent(0, epoch=2), 0.1) == Reason.OUT_OF_ORDER  # old epoch still talking
    assert gate.admit(intent(0, epoch=2), 0.31) is None  # silent for the grace time: a restart
    assert gate.admit(intent(101, epoch=1), 0.32) == Reason.OUT_OF_ORDER  # a late packet of the old run
    gate.forget("op1")  # its liveliness token went away
    assert gate.admit(intent(0, epoch=3), 0.33) is None


def test_gate_rejects_delayed_intents_as_stale_by_own_clock_differences() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.1)
    clock_offset = 5000.0  # the console's clock is unrelated to ours: only differences matter
    for k in range(10):
        assert gate.admit(intent(k, sent=clock_offset + 0.02 * k), 0.02 * k + 0.001) is None
    # Intent 10 sent at +0.2 s arrives 0.15 s late: waited in a queue.
    assert gate.admit(intent(10, sent=clock_offset + 0.2), 0.2 + 0.151) == Reason.STALE
    # Its successor arriving on time is accepted (the gate judges each on its own).
    assert gate.admit(intent(11, sent=clock_offset + 0.22), 0.221) is None
    # A console clock stepping forward (smaller offset) is simply a better minimum.
    assert gate.admit(intent(12, sent=clock_offset + 10.0), 0.241) is None


def test_gate_memory_is_bounded_and_the_holder_is_never_evicted() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.0)
    assert gate.admit(intent(10, console="holder"), 0.0) is None
    gate.protect("holder")
    for i in range(500):
        gate.admit(intent(0, console=f"c{i}"), 0.0)
    assert len(gate._tracks) <= 64
    assert gate.admit(intent(3, console="holder"), 0.0) == Reason.OUT_OF_ORDER  # a replay is still caught


def test_gate_remembers_max_consoles_consoles() -> None:
    """The bound is MAX_CONSOLES tracks: with that many consoles a replay of any of them is still caught."""
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.0)
    for i in range(MAX_CONSOLES):
        assert gate.admit(intent(5, console=f"c{i}"), 0.0) is None
    assert [gate.admit(intent(5, console=f"c{i}"), 0.0) for i in range(MAX_CONSOLES)] == [Reason.DUPLICATE] * 64


def test_gate_max_delay_zero_disables_the_stale_check() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.0)
    assert gate.admit(intent(0, sent=0.0), 0.0) is None
    assert gate.admit(intent(1, sent=0.02), 0.02) is None
    assert gate.admit(intent(2, sent=0.04), 5.0) is None  # 5 s late: not judged


def test_gate_boundaries_are_as_documented() -> None:
    """Binary-exact times, so each rule is pinned on its edge: a new epoch after exactly the grace time is a
    restart; stale means *more than* max_delay over the best delivery; an early stamp by exactly max_delay is
    no step; two stamps exactly max_delay apart are consistent; the window keeps an entry exactly
    DELAY_WINDOW old."""
    gate = SequenceGate(epoch_grace=0.25, max_delay=0.0)
    assert gate.admit(intent(5, epoch=1), 0.0) is None
    assert gate.admit(intent(0, epoch=2), 0.25) is None  # silent for exactly the grace time
    assert gate.admit(intent(0, epoch=3), 0.375) == Reason.OUT_OF_ORDER

    def reference(gate: SequenceGate) -> None:  # two consistent stamps at offset 0: the best delivery
        assert gate.admit(intent(0, sent=0.0), 0.0) is None
        assert gate.admit(intent(1, sent=0.5), 0.5) is None

    gate = SequenceGate(epoch_grace=0.25, max_delay=0.25)
    reference(gate)
    assert gate.admit(intent(2, sent=1.0), 1.25) is None  # exactly max_delay late: not stale
    assert gate.admit(intent(3, sent=1.5), 1.875) == Reason.STALE  # more than max_delay late

    gate = SequenceGate(epoch_grace=0.25, max_delay=0.25)
    reference(gate)
    assert gate.admit(intent(2, sent=1.25), 1.0) is None  # exactly max_delay early: a better minimum
    assert gate.admit(intent(3, sent=1.5), 1.625) == Reason.STALE  # 0.375 over that new minimum

    gate = SequenceGate(epoch_grace=0.25, max_delay=0.25)
    assert gate.admit(intent(0, sent=0.0), 0.0) is None
    assert gate.admit(intent(1, sent=0.5), 0.75) is None  # 0.25 from the first stamp: consistent, a reference
    assert gate.admit(intent(2, sent=1.0), 1.625) == Reason.STALE  # 0.375 over it

    gate = SequenceGate(epoch_grace=0.25, max_delay=0.25)
    reference(gate)  # the reference entry was received at 0.5
    assert gate.admit(intent(2, sent=10.125), 10.5) == Reason.STALE  # the entry of 0.5 is exactly 10 s old


def test_gate_a_new_track_takes_its_reference_from_its_first_two_stamps() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.1)
    assert gate.admit(intent(0, sent=100.0), 0.0) is None
    assert gate.admit(intent(1, sent=100.02), 0.02) is None  # consistent with the first: the reference
    assert gate.admit(intent(2, sent=100.04), 0.54) == Reason.STALE  # 0.5 s late


def test_gate_follows_a_console_clock_stepping_forward_once_two_stamps_confirm_it() -> None:
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.1)
    for k in range(5):
        assert gate.admit(intent(k, sent=0.02 * k), 0.02 * k) is None
    # the console's clock steps 10 s forward: its stamps look 10 s early
    assert gate.admit(intent(5, sent=10.1), 0.1) is None  # one stamp: admitted, not yet the reference
    assert gate.admit(intent(6, sent=10.12), 0.12) is None  # confirmed: the new reference
    assert gate.admit(intent(7, sent=10.14), 0.64) == Reason.STALE  # 0.5 s late by the new clock
    assert gate.admit(intent(8, sent=10.16), 0.16 + 0.05) is None
    assert gate.admit(intent(9, sent=0.18), 0.18) == Reason.STALE  # on the old clock: 10 s late now


def test_gate_a_stale_intent_does_not_drop_an_unconfirmed_early_stamp() -> None:
    gate = SequenceGate(epoch_grace=0.25, max_delay=0.25)
    assert gate.admit(intent(0, sent=0.0), 0.0) is None
    assert gate.admit(intent(1, sent=0.5), 0.5) is None  # reference: offset 0
    assert gate.admit(intent(2, sent=2.0), 1.0) is None  # 1 s early: a candidate for a clock step
    assert gate.admit(intent(3, sent=1.0), 1.5) == Reason.STALE  # 0.5 late on the old reference
    assert gate.admit(intent(4, sent=3.0), 2.0) is None  # confirms the step: the new reference is -1
    assert gate.admit(intent(5, sent=3.5), 3.0) == Reason.STALE  # 0.5 over the new reference


def test_gate_a_slowly_growing_delay_is_caught_against_the_best_of_the_window() -> None:
    """A queue that builds up a little more with every intent: each step is small, but once the delay
    exceeds the best delivery of the window by max_delay the intents are stale."""
    gate = SequenceGate(epoch_grace=0.3, max_delay=0.1)
    results = []
    for k in range(12):
        sent = 0.05 * k
        delay = max(0, k - 1) * 0.02  # 0, 0, 0.02, 0.04, ... 0.2
        results.append(gate.admit(intent(k, sent=sent), sent + delay))
    assert results[:7] == [None] * 7  # up to 0.1 s over the best
    assert results[7:] == [Reason.STALE] * 5  # 0.12 s and more


def test_a_token_lost_by_a_console_never_heard_from_still_reaches_the_loop() -> None:
    """A console may hold a token and vanish before its first intent: the gate has no track to forget, and the
    loss must still be queued for the loop (mutation: ``forget`` raising KeyError for an unknown id)."""
    from robot_edge.control_loop import Inbox, LivenessEvent

    gate = SequenceGate(epoch_grace=0.3, max_delay=0.0)
    inbox = Inbox(RejectCounters(), gate, 0.12)
    inbox.liveliness("ghost", False, 1.5)
    assert inbox.take() == ([], [LivenessEvent("ghost", False, 1.5)])
    assert gate.admit(intent(0, console="ghost"), 1.6) is None


def test_reject_counters_have_every_reason() -> None:
    counters = RejectCounters()
    counters.count(Reason.STALE, 3)
    snap = counters.snapshot()
    assert set(snap) == {r.value for r in Reason}
    assert snap["stale"] == 3 and counters.total() == 3


# ---------------------------------------------------------------------------------------------------
# e-stop latch


def test_estop_latches_and_resets_only_under_all_conditions() -> None:
    latch = EStopLatch()
    latch.engage("op2")
    assert latch.latched and latch.source == "op2"
    ok = dict(holder=True, estop_pressed=False, stick_centred=True, driver_ok=True)
    for bad in ("holder", "stick_centred", "driver_ok"):
        assert latch.try_reset(**{**ok, bad: False}) is not None and latch.latched
    assert latch.try_reset(**{**ok, "estop_pressed": True}) is not None and latch.latched
    assert latch.try_reset(**ok) is None and not latch.latched


def test_reset_needs_a_rising_edge() -> None:
    latch = EStopLatch()
    assert latch.observe_reset("op1", pressed=True, latest=True)
    assert not latch.observe_reset("op1", pressed=True, latest=True)  # held down: no new edge
    assert not latch.observe_reset("op1", pressed=False, latest=False)
    assert latch.observe_reset("op1", pressed=True, latest=False)  # pressed and released within one tick


def test_the_latch_remembers_the_held_resets_of_max_consoles_consoles() -> None:
    """The reset tracker is bounded, but up to MAX_CONSOLES consoles holding reset down are all remembered: none
    of them gets a new press out of a held button (mutation: the bound one smaller)."""
    latch = EStopLatch()
    consoles = [f"c{i}" for i in range(MAX_CONSOLES)]
    for c in consoles:
        assert latch.observe_reset(c, pressed=True, latest=True)
    for c in consoles:
        assert not latch.observe_reset(c, pressed=True, latest=True), c


def test_the_holders_held_reset_survives_a_flood_of_other_consoles_holding_theirs() -> None:
    """A flood of other ids must not push the protected console (the lease holder) out of the tracker: its held
    reset would become a press on its next intent and clear a new e-stop."""
    latch = EStopLatch()
    latch.protect("holder")
    assert latch.observe_reset("holder", pressed=True, latest=True)
    for i in range(5 * MAX_CONSOLES):
        latch.observe_reset(f"flood{i}", pressed=True, latest=True)
    assert not latch.observe_reset("holder", pressed=True, latest=True)
    assert len(latch._last_reset) <= MAX_CONSOLES
    # a released button is simply not remembered: it is the default
    assert not latch.observe_reset("holder", pressed=False, latest=False)
    assert latch.observe_reset("holder", pressed=True, latest=True)


def test_a_reset_clears_the_fault_flag_with_the_latch() -> None:
    """After a driver fault is reset, a later e-stop from a console is an e-stop, not a fault."""
    latch = EStopLatch()
    latch.engage("edge", fault=True)
    assert latch.try_reset(holder=True, estop_pressed=False, stick_centred=True, driver_ok=True) is None
    assert (latch.latched, latch.source, latch.fault) == (False, None, False)
    latch.engage("op1")
    assert latch.latched and latch.source == "op1" and not latch.fault


# ---------------------------------------------------------------------------------------------------
# pressure filter


@settings(max_examples=200)
@given(
    st.lists(
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=12, max_size=12), min_size=1, max_size=20
    ),
    st.floats(1e-4, 0.05),
    st.floats(0.1, 100.0),
)
def test_filter_clamps_and_limits_slew(targets: list[list[float]], dt: float, rate: float) -> None:
    f = PressureFilter(0.0, 3.0, np.full(12, 0.5))
    previous = f.last.copy()
    for target in targets:
        out = f.step(target, dt, rate)
        assert np.all(np.isfinite(out))
        assert np.all((out >= 0.0) & (out <= 3.0))
        assert np.all(np.abs(out - previous) <= rate * dt * (1 + 1e-12) + 1e-15)
        previous = out.copy()


def test_filter_reaches_target_in_the_expected_number_of_steps() -> None:
    f = PressureFilter(0.0, 3.0, np.zeros(12))
    steps = 0
    while not np.allclose(f.last, 2.0):
        f.step(np.full(12, 2.0), 0.01, 20.0)
        steps += 1
    assert steps == 10  # 2 bar at 20 bar/s = 0.1 s = 10 ticks of 10 ms
    assert np.array_equal(f.step(np.zeros(12), 0.01, 0.0), np.zeros(12))  # rate 0: no limit


def test_filter_at_compares_every_pressure_and_refuses_a_wrong_length() -> None:
    f = PressureFilter(0.0, 3.0, np.full(12, 0.5))
    assert f.at([0.5] * 12)
    assert not f.at([0.5] * 11 + [0.5 + 1e-6])  # a micro-bar off on one PMA: not there yet
    assert not f.at([0.4] * 12)
    with pytest.raises(ValueError):
        f.at([0.5] * 11)  # a programming error, never silently "at rest" on the first 11


def test_filter_step_takes_any_shape_of_twelve_and_refuses_another_count() -> None:
    f = PressureFilter(0.0, 3.0, np.zeros(12))
    out = f.step(np.full((4, 3), 1.0), 0.01, 0.0)  # per limb
    assert out.shape == (12,) and np.array_equal(out, np.ones(12))
    for wrong in (np.ones(11), [1.0] * 13):
        with pytest.raises(ValueError):
            f.step(wrong, 0.01, 0.0)  # never a silent truncation that leaves a PMA uncommanded
    assert np.array_equal(f.last, np.ones(12))


def test_filter_reset_to_takes_any_shape_clamps_and_updates_its_last_output() -> None:
    f = PressureFilter(0.0, 3.0, np.zeros(12))
    f.reset_to(np.array([[1.0, 5.0, -1.0]] * 4))  # (4, 3), per limb, out of range on two PMAs
    assert f.last.shape == (12,) and np.array_equal(f.last, np.tile([1.0, 3.0, 0.0], 4))
    assert f.at(np.tile([1.0, 3.0, 0.0], 4))
    assert np.array_equal(f.step(np.full(12, 2.0), 0.01, 10.0), np.tile([1.1, 2.9, 0.1], 4))  # from there


# ---------------------------------------------------------------------------------------------------
# lease


def test_lease_one_holder_until_release_or_silence() -> None:
    lease = ControlLease(timeout=1.0)
    assert lease.take("a", 0.0)
    assert not lease.take("b", 0.5)
    lease.touch("a", 0.9)
    assert not lease.take("b", 1.8)  # a was heard from at 0.9
    assert lease.expire(1.8) is None
    assert lease.expire(1.95) == "a" and lease.holder is None and lease.last_seen is None
    lease.touch("a", 1.96)  # a late intent of the old holder does not make it the holder again
    assert lease.holder is None
    assert lease.take("b", 2.0) and lease.holder == "b"
    assert not lease.release("a") and lease.release("b") and lease.holder is None


def test_lease_a_holder_taking_again_is_heard_from() -> None:
    """``take`` by the holder keeps the lease and counts as being heard from (the silence restarts)."""
    lease = ControlLease(timeout=1.0)
    assert lease.take("a", 0.0)
    assert lease.take("a", 0.75) and lease.holder == "a" and lease.since == 0.0
    assert lease.expire(1.5) is None and not lease.take("b", 1.5)
    assert lease.expire(1.875) == "a"


def test_lease_silence_of_exactly_the_timeout_is_not_yet_gone() -> None:
    """The rule is "silent for more than ``timeout``", the same in ``is_free``, ``take`` and ``expire``."""
    lease = ControlLease(timeout=0.5)
    assert lease.take("a", 1.0)
    assert not lease.is_free(1.5) and not lease.take("b", 1.5) and lease.expire(1.5) is None
    assert lease.is_free(1.5 + 1e-9) and lease.take("b", 1.5 + 1e-9)


def test_lease_counts_every_change_of_hands() -> None:
    lease = ControlLease(timeout=1.0)
    lease.take("a", 0.0)
    lease.take("a", 0.1)  # already theirs: no change
    assert not lease.take("b", 0.2)
    assert lease.changes == 1
    lease.release("a")
    lease.take("b", 0.3)
    lease.release("a")  # not the holder: no change
    assert lease.changes == 3


# ---------------------------------------------------------------------------------------------------
# pacer, with a fake clock


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.work = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(0.0, seconds)


def test_pacer_keeps_absolute_deadlines_and_skips_missed_ones() -> None:
    clock = FakeClock()
    pacer = Pacer(0.01, spin_margin=0.0, window=100, clock=clock, sleep=clock.sleep)
    pacer.start()
    starts = []
    for k in range(50):
        timing = pacer.wait()
        starts.append(timing.now)
        clock.t += 0.003 if k != 20 else 0.035  # tick 20 overruns by 2.5 periods
        pacer.done(timing.now)
    # Every start is on the grid t0 + k T (no drift), except the one right after the overrun, which starts
    # as soon as the late work ends (at 23.5 T): deadlines 21 and 22 are skipped, not made up in a burst.
    grid = (np.array(starts) - starts[0]) / 0.01
    assert grid[21] == pytest.approx(23.5)
    on_grid = np.delete(grid, 21)
    assert np.allclose(on_grid, np.round(on_grid), atol=1e-9)
    assert round(grid[-1]) == 49 + 2
    assert pacer.overruns == 2  # deadline 21 passed during the work, 22 skipped entirely
    stats = pacer.stats()
    assert stats.ticks == 50 and stats.window == 49
    assert stats.jitter_max == pytest.approx(0.025, abs=1e-9)  # the 35 ms period ending the overrun
    assert stats.jitter_p50 == pytest.approx(0.0, abs=1e-9)
    assert stats.work_p99 <= 0.035 + 1e-9


def test_pacer_rejects_bad_period() -> None:
    with pytest.raises(ValueError):
        Pacer(0.0)
    with pytest.raises(ValueError):
        Pacer(math.nan)
