"""``tetra demo`` in a real pseudo-terminal: the edge with the simulated robot and the console TUI, keys
pressed as a terminal sends them, and the screen read through a VT emulator (tests/pty_terminal.py)."""

from __future__ import annotations

import sys
import time

import pytest

from tests.pty_terminal import PtyTerminal

pytestmark = pytest.mark.slow

START = 150.0
"""s. Bounds only a failing run: the edge builds the MuJoCo model and its renderer first."""


def test_the_demo_in_a_terminal_shows_the_robot_and_its_safety_state_and_says_when_it_is_too_small() -> None:
    argv = [sys.executable, "-m", "tetra", "demo", "--no-camera"]
    with PtyTerminal(argv, 120, 40, env={"MUJOCO_GL": "egl"}) as term:
        term.wait_for("ONLINE", "e-stop off", "control this console", "connected", "q quit", timeout=START)
        # the emulator may hold a frame half painted (the bottom row still blank): give the frame time to complete
        end = time.monotonic() + 30
        while "q quit" not in term.text().split("\n")[-1] and time.monotonic() < end:
            term.pump(0.1)
        text = term.text()
        assert "gait " in text and "top limb" in text  # the robot panel grew to its whole height
        assert "q quit" in text.split("\n")[-1], text  # the key hints on the bottom row, not pushed off
        term.send("e")
        text = term.wait_for("E-STOP LATCHED by", "watchdog", timeout=60)
        term.send("r")
        term.wait_for("e-stop off", timeout=60)
        # hold the up arrow (the terminal repeats it) until the stick shows forward; the label goes when the key is
        # let go, so it is looked for while held: a starved demo may need more than one hold to ramp the stick
        seen, end = False, time.monotonic() + 60
        while not seen and time.monotonic() < end:
            for _ in range(40):
                term.send("\x1b[A")
                term.pump(0.03)
                seen = seen or "→ forward" in term.text()
        assert seen, term.text()
        term.resize(90, 25)
        term.wait_for("terminal too small: needs 100x30, have 90x25", "e-stop off", timeout=60)
        term.resize(100, 30)
        text = term.wait_for("robot · link", "control this console", timeout=60)
        assert "too small" not in text
        term.send("q")
        assert term.close(timeout=30) == 0
