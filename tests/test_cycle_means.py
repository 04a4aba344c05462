"""Cycle-averaged motion of a trial (robot_edge.sim.locomotion.cycle_means), on synthetic swinging tracks.

The crawling body swings sideways and yaws back and forth every gait cycle; a pose read at one instant says mostly
where in the cycle a run ended. These tracks have a known steady motion plus a swing of one period, so the cycle
means must recover the steady part exactly whatever the swing's phase and wherever the run ends.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")  # robot_edge.sim imports the simulation

from robot_edge.sim.locomotion import cycle_means

PERIOD = 2.0
DT = 0.1  # divides the period: every cycle has the same number of samples


def _track(
    seconds: float, speed: float, yaw_rate: float, swing_phase: float, lateral_speed: float = 0.0, heading0: float = 0.3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A robot moving at ``speed`` along (and ``lateral_speed`` across) its heading, turning at ``yaw_rate``, with
    a +-13 degree yaw swing and a +-46 mm sideways swing of period PERIOD (the crawl's figures)."""
    t = np.arange(1, round(seconds / DT) + 1) * DT
    w = 2 * math.pi / PERIOD
    steady_heading = heading0 + yaw_rate * t
    heading = steady_heading + math.radians(13.0) * np.sin(w * t + swing_phase)
    # integrate the steady velocity in the world on a fine grid, then add the sideways swing
    fine = np.linspace(0.0, seconds, 200001)
    h = heading0 + yaw_rate * fine
    vx = speed * np.cos(h) - lateral_speed * np.sin(h)
    vy = speed * np.sin(h) + lateral_speed * np.cos(h)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * np.diff(fine))])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * np.diff(fine))])
    xs, ys = np.interp(t, fine, x), np.interp(t, fine, y)
    side = 0.046 * np.sin(w * t + swing_phase + 1.0)
    xs = xs - side * np.sin(steady_heading)
    ys = ys + side * np.cos(steady_heading)
    return t, np.column_stack([xs, ys]), heading


@pytest.mark.parametrize("swing_phase", [0.0, 1.3, math.pi])
@pytest.mark.parametrize("seconds", [20.0, 20.9])
def test_straight_crawl_has_no_heading_change_or_drift_whatever_the_swing(swing_phase: float, seconds: float) -> None:
    t, xy, heading = _track(seconds, 0.02, 0.0, swing_phase)
    c = cycle_means(t, xy, heading, PERIOD, PERIOD, np.zeros(2), 0.3)
    # the cycle means are exact up to the sampling (the instant at the end is off by up to the 13 degree swing)
    assert c.cycles == 9
    assert c.heading_change == pytest.approx(0.0, abs=1e-12)
    assert c.yaw_rate == pytest.approx(0.0, abs=1e-12)
    assert c.forward_speed == pytest.approx(0.02, rel=1e-6)
    assert c.lateral_speed == pytest.approx(0.0, abs=1e-9)
    assert c.lateral == pytest.approx(0.0, abs=1e-9)
    # the last whole cycle is [18, 20) s, sampled at 18.0, 18.1, ..., 19.9 s: its mean time is 18.95 s
    assert c.forward == pytest.approx(0.02 * 18.95, rel=1e-6)


@pytest.mark.parametrize("swing_phase", [0.0, 2.0])
def test_turning_crawl_speed_is_along_its_own_heading(swing_phase: float) -> None:
    yaw = math.radians(2.0)
    t, xy, heading = _track(20.0, 0.015, yaw, swing_phase, lateral_speed=0.004)
    c = cycle_means(t, xy, heading, PERIOD, PERIOD, np.zeros(2), 0.3)
    assert c.yaw_rate == pytest.approx(yaw, rel=1e-9)
    assert c.heading_change == pytest.approx(yaw * 18.95, rel=1e-9)
    # chords of an arc of 4 degrees per cycle are shorter than the arc by (1 - sinc) ~ 2e-4
    assert c.forward_speed == pytest.approx(0.015, rel=2e-3)
    assert c.lateral_speed == pytest.approx(0.004, rel=2e-2)


def test_short_runs_give_nan_rates_not_numbers() -> None:
    t, xy, heading = _track(3.5, 0.02, 0.0, 0.0)
    one = cycle_means(t, xy, heading, PERIOD, 1.0, np.zeros(2), 0.3)
    assert one.cycles == 1 and math.isnan(one.yaw_rate) and math.isnan(one.forward_speed)
    assert not math.isnan(one.forward)
    none = cycle_means(t, xy, heading, PERIOD, 3.0, np.zeros(2), 0.3)
    assert none.cycles == 0 and math.isnan(none.forward)
    empty = cycle_means(np.zeros(0), np.zeros((0, 2)), np.zeros(0), PERIOD, PERIOD, np.zeros(2), 0.0)
    assert empty.cycles == 0
