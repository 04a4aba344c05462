"""``tetra demo --headless``: the edge with the simulated robot in its own process, driven over Zenoh."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest

from tetra.demo import Summary


@pytest.mark.slow
def test_headless_demo_drives_the_simulated_robot() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "tetra", "demo", "--headless", "--duration", "12"],
        capture_output=True, text=True, timeout=240, env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert "robot online        yes; control held: yes" in out
    states = int(out.split("states / maps")[1].split("/")[0])
    assert states > 50  # 20 Hz state for 12 s, minus start-up


def test_summary_measures_path_heading_and_topples() -> None:
    summary = Summary(duration=10.0, robot_online=True, control_held=True, states=10)
    # a quarter circle of radius 1 m, heading turning with it, one topple at the end
    for i in range(11):
        a = math.pi / 2 * i / 10
        summary.poses.append((float(i), math.sin(a), 1 - math.cos(a), a, 1 if i < 10 else 3))
    path, net = summary.distance()
    assert path == pytest.approx(math.pi / 2, rel=1e-2)
    assert net == pytest.approx(math.sqrt(2), rel=1e-9)
    assert summary.heading_change() == pytest.approx(math.pi / 2)
    assert summary.topples() == 1
    # sway: 10 Hz back-and-forth of 1 cm on top of the quarter circle is not travel
    swaying = Summary(poses=[(t / 10, math.sin(math.pi / 20 * t / 10) + 0.01 * (t % 2), 0.0, 0.0, 1)
                             for t in range(101)])
    assert swaying.distance()[0] == pytest.approx(math.sin(math.pi / 2), rel=0.02)
    assert summary.complete()
    summary.round_trips = [0.010] * 99 + [0.050]
    assert "p50 10.0 ms, p99 50.0 ms" in summary.report()


def test_heading_change_unwraps_across_pi() -> None:
    summary = Summary()
    summary.poses = [(0.0, 0, 0, math.radians(170), 1), (1.0, 0, 0, math.radians(-170), 1)]
    assert math.degrees(summary.heading_change()) == pytest.approx(20.0)
