"""``tetra demo --headless``: the edge with the simulated robot in its own process, driven over Zenoh."""

from __future__ import annotations

import itertools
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
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert "robot online        yes; control held: yes" in out
    states = int(out.split("states / maps")[1].split("/")[0])
    assert states > 50  # 20 Hz state for 12 s, minus start-up
    # The robot really moved (a simulation that never moves passed the lines above): the scripted track drives
    # forward for most of the run, and a 10 s run has covered 14 cm net; 2 cm leaves room for a slow machine.
    driven = out.split("distance driven")[1].split("\n")[0]
    net_cm = float(driven.split("cm net")[0].rsplit(",", 1)[1])
    assert net_cm > 2.0, driven


def test_summary_measures_path_heading_and_topples() -> None:
    summary = Summary(duration=10.0, robot_online=True, control_held=True, states=10)
    # a quarter circle of radius 1 m at 20 poses/s, heading turning with it, one topple at the end
    n = 200
    for i in range(n + 1):
        a = math.pi / 2 * i / n
        summary.poses.append((i / 20, math.sin(a), 1 - math.cos(a), a, 1 if i < n else 3))
    path, net = summary.distance()
    assert path == pytest.approx(math.pi / 2, rel=1e-2)  # the cycle means cut the arc's corners a little
    assert net == pytest.approx(math.sqrt(2), rel=1e-9)
    assert summary.heading_change() == pytest.approx(math.pi / 2)
    assert summary.topples() == 1
    assert summary.complete()
    summary.round_trips = [0.010] * 99 + [0.050]
    report = summary.report()
    assert "p50 10.0 ms, p99 50.0 ms" in report
    assert f"{100 * path:.1f} cm (cycle-averaged path), 141.4 cm net" in report


def test_the_sway_within_a_gait_cycle_is_not_counted_as_distance_driven() -> None:
    # 1 m straight ahead in 20 s, poses at 20 Hz, with a +-5 cm sway back and forth at the gait period (2 s)
    # and a +-5 cm roll sideways at half of it (the rear limbs alternate): the raw path is over twice the net
    # distance, the driven one is not
    poses = [
        (i / 20, i / 400 + 0.05 * math.sin(2 * math.pi * i / 40), 0.05 * math.sin(2 * math.pi * i / 20), 0.0, 1)
        for i in range(401)
    ]
    summary = Summary(poses=poses)
    raw = sum(math.dist(a[1:3], b[1:3]) for a, b in itertools.pairwise(poses))
    path, net = summary.distance()
    assert raw > 2 * net
    assert net == pytest.approx(1.0, abs=1e-6)
    assert path == pytest.approx(1.0, rel=0.06)


def test_demo_help_is_plain_text() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "tetra", "demo", "--help"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0
    assert "``" not in result.stdout and "[b]" not in result.stdout
    assert "--headless" in result.stdout and "--duration" in result.stdout


def test_heading_change_unwraps_across_pi() -> None:
    summary = Summary()
    summary.poses = [(0.0, 0, 0, math.radians(170), 1), (1.0, 0, 0, math.radians(-170), 1)]
    assert math.degrees(summary.heading_change()) == pytest.approx(20.0)
