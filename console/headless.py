"""``tetra console --headless``: the console's link without the TUI.

For scripted runs and for watching a robot from a shell or a test harness: the same link, stick input,
intents, heartbeat, lease and reconnection as the TUI, and one status line a second on stdout::

    t=12.0 robot=online control=yes mode=forward rho3=0.080 rho4=0.080 estop=no watchdog=ok \
state_age=0.03 maps=14.8/s rt=0.021 rejected=0

It runs until SIGINT/SIGTERM or ``--duration`` seconds; the link is closed on the way out, so the
robot sees this console's liveliness token go and its watchdog brings the robot to rest.
"""

from __future__ import annotations

import signal
import threading
import time
from types import FrameType
from typing import TextIO

from console.link import Link, LinkStatus


def status_line(elapsed: float, status: LinkStatus) -> str:
    """One line that says what the link and the robot are doing (fields documented above)."""
    state = status.state
    online = "online" if status.robot_alive else "offline"
    control = "yes" if status.holds_control else "no"
    if state is None:
        robot = "mode=- rho3=- rho4=- estop=- watchdog=-"
    else:
        safety = state.safety
        robot = (
            f"mode={state.gait.mode} rho3={state.gait.rho3:.3f} rho4={state.gait.rho4:.3f} "
            f"estop={'latched' if safety.estop_latched else 'no'} "
            f"watchdog={'tripped' if safety.watchdog_tripped else 'ok'}"
        )
    age = "-" if status.state_age is None else f"{status.state_age:.2f}"
    rt = "-" if status.round_trip is None else f"{status.round_trip:.3f}"
    rejected = sum(state.rejected.values()) if state is not None else 0
    return (
        f"t={elapsed:.1f} robot={online} control={control} {robot} state_age={age} "
        f"maps={status.map_rate:.1f}/s rt={rt} rejected={rejected}"
    )


def run_headless(link: Link, out: TextIO, *, duration: float | None = None, interval: float = 1.0) -> int:
    """Run ``link`` and print a status line every ``interval`` s until a signal or ``duration``."""
    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    start = time.monotonic()
    link.start()
    try:
        while not stop.wait(interval):
            elapsed = time.monotonic() - start
            print(status_line(elapsed, link.status()), file=out, flush=True)
            if duration is not None and elapsed >= duration:
                break
    finally:
        link.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
