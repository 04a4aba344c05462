"""Fixed-rate loop pacing on the monotonic clock with absolute deadlines, and its statistics.

Deadlines are ``t0 + k T``: a tick that starts late does not shift the ones after it, so the loop never
drifts (sleeping "one period" after each tick would add the work time and the wake-up latency every
time). To wake precisely, the pacer sleeps until ``spin_margin`` before the deadline and spins the rest
(Linux wakes a sleeping thread some tens of microseconds late; see :func:`reduce_timer_slack`).

An *overrun* is a deadline that did not get its tick on time: the work of the tick before ran past it,
or the loop was stuck (descheduled, a GIL holder) until after it. Deadlines that passed entirely are
skipped, each counted once, never made up for in a burst: a burst of ticks would only replay stale
commands faster.

Statistics over a window of recent ticks: the measured period, the period error ``|period - T|``
(jitter) at p50/p99/max, and the work time per tick.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from common.protocol import LoopStats

_PR_SET_TIMERSLACK = 29  # linux/prctl.h


def reduce_timer_slack(nanoseconds: int = 1000) -> bool:
    """Ask Linux to wake this thread's sleeps within ``nanoseconds`` (default slack: 50 us). True if set."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(_PR_SET_TIMERSLACK, nanoseconds, 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def set_realtime(priority: int, cpus: tuple[int, ...] = ()) -> list[str]:
    """Give the calling thread SCHED_FIFO ``priority`` (0: leave it) and pin it to ``cpus``.

    Returns what could not be done, in words (an unprivileged process without RLIMIT_RTPRIO may not use
    SCHED_FIFO; systemd's LimitRTPRIO= grants it); never raises.
    """
    problems: list[str] = []
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            problems.append(f"SCHED_FIFO priority {priority} refused ({exc}); running with the normal scheduler")
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
        except (OSError, AttributeError, ValueError) as exc:
            problems.append(f"CPU affinity {list(cpus)} refused ({exc})")
    return problems


def set_process_realtime(priority: int, exclude: set[int]) -> list[str]:
    """Put every thread of this process except ``exclude`` (native ids) under SCHED_FIFO ``priority``.

    Why: the control thread needs the GIL after each sleep. If the thread holding it (vision, a Zenoh
    callback, the state publisher) is a normal-priority thread that the OS has preempted for another
    process, the control thread waits for that process's time slice: priority inversion through the GIL.
    With every edge thread real-time (below the control thread), a GIL holder is never preempted by an
    ordinary process and hands the GIL over within ``sys.getswitchinterval()``. Linux's RT throttling
    (sched_rt_runtime_us, 95 % by default) still leaves the rest of the system some CPU. Returns problems in
    words; never raises.
    """
    problems: list[str] = []
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError as exc:
        return [f"cannot list the process's threads ({exc})"]
    for tid in tids:
        if tid in exclude:
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            problems.append(f"SCHED_FIFO {priority} for the edge's other threads refused ({exc})")
            break
    return problems


@dataclass(frozen=True, slots=True)
class TickTiming:
    """What :meth:`Pacer.wait` reports about the tick that starts now."""

    now: float
    """s, monotonic. When the tick really started."""
    deadline: float
    """s, monotonic. When it should have started."""
    dt: float
    """s. Time since the previous tick started (the nominal period on the first tick)."""
    missed: int
    """Deadlines skipped before this one because the loop was stuck."""


class Pacer:
    """Wakes the caller at ``t0 + k period``; keeps statistics. Used from one thread only (plus readers).

    ``clock`` and ``sleep`` are injectable so tests can drive the pacer with a fake clock.
    """

    def __init__(
        self,
        period: float,
        *,
        spin_margin: float = 0.0002,
        window: int = 2000,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"period = {period!r}: expected a positive number of seconds")
        self.period = period
        self.spin_margin = max(0.0, spin_margin)
        self._clock = clock
        self._sleep = sleep
        self._window = int(window)
        self._periods = np.zeros(self._window)
        self._work = np.zeros(self._window)
        self._count = 0  # samples written to the ring buffers
        self.ticks = 0
        self.overruns = 0
        self._next: float | None = None
        self._last_start: float | None = None
        self._late_counted = False
        self._lock = threading.Lock()

    def start(self, now: float | None = None) -> None:
        """Set the first deadline to ``now`` (the first :meth:`wait` returns at once)."""
        self._next = self._clock() if now is None else now
        self._last_start = None

    def wait(self, stop: threading.Event | None = None) -> TickTiming:
        """Block until the next deadline (or until ``stop`` is set) and start a tick.

        Call :meth:`done` when the tick's work is finished.
        """
        if self._next is None:
            self.start()
        assert self._next is not None
        deadline = self._next
        now = self._clock()
        remaining = deadline - now
        if remaining > self.spin_margin:
            if stop is not None:
                stop.wait(remaining - self.spin_margin)
            else:
                self._sleep(remaining - self.spin_margin)
        now = self._clock()
        while now < deadline and (stop is None or not stop.is_set()):
            now = self._clock()
        # Skip whole periods that passed while we were stuck: schedule stays t0 + k T.
        missed = 0
        if now - deadline >= self.period:
            missed = int((now - deadline) // self.period)
            deadline += missed * self.period
        dt = self.period if self._last_start is None else now - self._last_start
        with self._lock:
            if self._last_start is not None:
                self._periods[self._count % self._window] = dt
            # A deadline already counted by done() (the work ran past it) is not counted again here.
            self.overruns += max(0, missed - (1 if self._late_counted else 0))
            self._late_counted = False
            self.ticks += 1
        self._last_start = now
        self._next = deadline + self.period
        return TickTiming(now=now, deadline=deadline, dt=dt, missed=missed)

    def next_deadline(self) -> float | None:
        """The deadline of the next tick on the pacer's clock (None before :meth:`start`). Safe to read from
        another thread: the recorder's writer uses it to keep off the GIL when a tick is due."""
        return self._next

    def done(self, started: float) -> float:
        """End the tick that started at ``started``; returns its work time (s). Counts an overrun if late."""
        end = self._clock()
        work = end - started
        with self._lock:
            if self.ticks > 1:
                self._work[self._count % self._window] = work
                self._count += 1
            if self._next is not None and end > self._next:
                self.overruns += 1
                self._late_counted = True
        return work

    def stats(self, rate: float | None = None) -> LoopStats:
        """Statistics over the window (thread-safe; copies the buffers)."""
        with self._lock:
            n = min(self._count, self._window)
            periods = self._periods[:n].copy() if self._count <= self._window else self._periods.copy()
            work = self._work[:n].copy() if self._count <= self._window else self._work.copy()
            ticks, overruns = self.ticks, self.overruns
        if n == 0:
            return LoopStats(rate=rate or 1.0 / self.period, ticks=ticks, overruns=overruns)
        error = np.abs(periods - self.period)
        p50, p99 = np.percentile(error, [50.0, 99.0])
        return LoopStats(
            rate=rate or 1.0 / self.period,
            ticks=ticks,
            window=n,
            period_mean=float(periods.mean()),
            jitter_p50=float(p50),
            jitter_p99=float(p99),
            jitter_max=float(error.max()),
            work_p99=float(np.percentile(work, 99.0)),
            overruns=overruns,
        )
