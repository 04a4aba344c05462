"""Benchmark: one control tick of the gait core (stick values in, 12 pressures out).

Goal (issue 2): median <= 20 us per tick, and >= 50x faster than a naive baseline that solves eq. (5b)
with scipy.optimize on every tick, measured in the same run.

Cases, each timed per tick with ``time.perf_counter_ns`` (a GaitCommand is built from the two stick
floats on every tick, as the edge does for every intent):

- ``core, steady stick``: forward crawl turning right, the same stick on every tick (the common case:
  the operator holds the stick, the control loop ticks faster than the intents change).
- ``core, stick changes every tick``: a random walk of the stick through every region of the map
  (forward, backward, turns, rest), so radii slew, modes cross-fade and the joystick-map and phi memos
  miss: the expensive tick.
- ``core, in-place turn``: three limbs bent.
- ``naive baseline``: the paper's pipeline transcribed directly (eq. 10, eq. 9 for every limb, eq. 5
  with eq. 5b solved by ``scipy.optimize.minimize_scalar`` on the squared residual, the paper's
  "optimization process", for each of the four limbs, then eq. 1 and the pressure map with NumPy).
  It has no slew, cross-fade, CoG shift or remapping, so it does less than the core; its pressures are
  checked against the core's at the same phase.
- ``core + scipy brentq``: the core itself with eq. (5b) solved by scipy's bracketing root finder on
  every bent limb (no memo): the strongest scipy-based variant, for context.

Run: ``.venv/bin/python bench/bench_gait_tick.py`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import random
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import brentq, minimize_scalar

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.config import DEFAULT_CONFIG, RobotConfig
from common.gait import GaitCommand, GaitCore, GaitMode
from common.joystick import decide
from common.kinematics.module import PHI_MAX, pma_lengths, pressures_from_lengths

COMMAND = "python bench/bench_gait_tick.py"
STEADY_STICK = (0.03, 0.08)  # forward, turning right: rho3 = 0.0754 m, rho4 = 0.0554 m
DT = 0.01  # s: a 100 Hz control loop


def percentiles(samples_ns: list[int]) -> tuple[float, float, float]:
    """Median, 90th and 99th percentile in microseconds."""
    ordered = sorted(samples_ns)
    n = len(ordered)
    return (
        statistics.median(ordered) / 1e3,
        ordered[min(n - 1, int(0.90 * n))] / 1e3,
        ordered[min(n - 1, int(0.99 * n))] / 1e3,
    )


def time_core(core: GaitCore, sticks: list[tuple[float, float]], warmup: int = 200) -> list[int]:
    """Per-tick times (ns) of GaitCommand construction + GaitCore.step over ``sticks``."""
    state = core.initial_state()
    for sx, sy in sticks[:warmup]:
        state, _ = core.step(state, GaitCommand(sx, sy), DT)
    clock = time.perf_counter_ns
    samples = []
    for sx, sy in sticks:
        start = clock()
        state, _ = core.step(state, GaitCommand(sx, sy), DT)
        samples.append(clock() - start)
    return samples


def random_walk_sticks(n: int, seed: int = 7) -> list[tuple[float, float]]:
    """A stick wandering through the whole map, changing on every tick."""
    rng = random.Random(seed)
    sx = sy = 0.0
    sticks = []
    for _ in range(n):
        sx = min(0.12, max(-0.12, sx + rng.gauss(0.0, 0.01)))
        sy = min(0.12, max(-0.12, sy + rng.gauss(0.0, 0.01)))
        sticks.append((sx, sy))
    return sticks


# ---------------------------------------------------------------------------------------------------
# the naive baseline: the paper's pipeline, transcribed


def _phi_by_optimisation(s: float) -> float:
    """Eq. (5b) by minimising the squared residual over [0, PHI_MAX] (the paper's optimisation)."""

    def residual(phi: float) -> float:
        g = (1.0 - np.cos(phi)) / phi if phi > 0.0 else 0.0
        return float((g - s) ** 2)

    return float(minimize_scalar(residual, bounds=(0.0, PHI_MAX), method="bounded", options={"xatol": 1e-10}).x)


def naive_tick(sx: float, sy: float, phase: float, config: RobotConfig) -> np.ndarray:
    """12 pressures (bar) for a forward/backward crawl at ``phase``: eq. (10), (9), (5), (1), pressure map."""
    gait = config.gait
    decision = decide(sx, sy, config.joystick, gait.rho_max)
    sign = 1.0 if decision.mode is GaitMode.FORWARD else -1.0
    targets = np.zeros((4, 2))
    for limb, rho, sense, offset in (
        (2, decision.rho3, gait.limb3_sense, gait.limb3_phase),
        (3, decision.rho4, gait.limb4_sense, gait.limb4_phase),
    ):
        theta = sign * sense * 2.0 * np.pi * phase + offset
        targets[limb] = (rho * np.cos(theta), rho * np.sin(theta))  # eq. (9)
    pressures = np.empty(12)
    for limb in range(4):
        x, y = targets[limb]
        theta = np.arctan2(y, x)  # eq. (5a)
        phi = _phi_by_optimisation(float(np.hypot(x, y)) / config.module.length)  # eq. (5b)
        lengths = pma_lengths(theta, phi, config.module.radius)  # eq. (1)
        p = config.pressure
        pressures[3 * limb : 3 * limb + 3] = pressures_from_lengths(lengths, p.gain, p.offset, p.p_min, p.p_max)
    return pressures


def time_naive(config: RobotConfig, ticks: int) -> tuple[list[int], float]:
    """Per-tick times (ns) of the naive baseline, and its largest pressure difference (bar) from the core
    at the same phases (steady stick, radii settled)."""
    core = GaitCore(config)
    state = core.initial_state()
    for _ in range(300):
        state, _ = core.step(state, GaitCommand(*STEADY_STICK), DT)
    clock = time.perf_counter_ns
    samples, worst = [], 0.0
    for _ in range(ticks):
        state, out = core.step(state, GaitCommand(*STEADY_STICK), DT)
        start = clock()
        pressures = naive_tick(*STEADY_STICK, out.phase, config)
        samples.append(clock() - start)
        worst = max(worst, float(np.max(np.abs(pressures - np.array(out.pressures)))))
    return samples, worst


def _phi_by_brentq(s: float) -> float:
    return float(brentq(lambda p: (1.0 - math.cos(p)) / p - s, 1e-300, PHI_MAX, xtol=1e-14))


# ---------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--ticks", type=int, default=20_000, help="timed ticks per core case (default 20000)")
    parser.add_argument("--naive-ticks", type=int, default=1_000, help="timed ticks of the naive baseline")
    parser.add_argument("--quick", action="store_true", help="a short smoke run (2000 / 100 ticks)")
    args = parser.parse_args(argv)
    ticks, naive_ticks = (2_000, 100) if args.quick else (args.ticks, args.naive_ticks)
    config = DEFAULT_CONFIG

    results: dict[str, tuple[float, float, float]] = {}
    cases: list[tuple[str, Callable[[], list[int]]]] = [
        ("core, steady stick", lambda: time_core(GaitCore(config), [STEADY_STICK] * ticks)),
        ("core, stick changes every tick", lambda: time_core(GaitCore(config), random_walk_sticks(ticks))),
        ("core, in-place turn", lambda: time_core(GaitCore(config), [(-0.05, 0.0)] * ticks)),
        (
            "core + scipy brentq (no memo)",
            lambda: time_core(GaitCore(config, phi_solver=_phi_by_brentq), [STEADY_STICK] * max(ticks // 10, 200)),
        ),
    ]
    for name, run in cases:
        results[name] = percentiles(run())
    naive_samples, naive_error = time_naive(config, naive_ticks)
    results["naive baseline (minimize_scalar)"] = percentiles(naive_samples)

    print(
        f"gait-core tick, {platform.python_implementation()} {platform.python_version()}, "
        f"{platform.machine()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f} (the machine is shared: figures vary with it)"
    )
    print(f"{'case':<36} {'median us':>10} {'p90 us':>9} {'p99 us':>9}")
    for name, (median, p90, p99) in results.items():
        print(f"{name:<36} {median:>10.2f} {p90:>9.2f} {p99:>9.2f}")
    naive = results["naive baseline (minimize_scalar)"][0]
    steady = results["core, steady stick"][0]
    changing = results["core, stick changes every tick"][0]
    brent = results["core + scipy brentq (no memo)"][0]
    print(f"ratio naive / core (steady stick): {naive / steady:.0f}x")
    print(f"ratio naive / core (stick changes every tick): {naive / changing:.0f}x")
    print(f"ratio core+brentq / core (steady stick): {brent / steady:.1f}x")
    print(f"naive baseline vs core, largest pressure difference: {naive_error:.2e} bar")
    goal_ok = max(steady, changing) <= 20.0 and naive / max(steady, changing) >= 50.0
    print(f"goal (median <= 20 us and >= 50x the naive baseline): {'met' if goal_ok else 'NOT met'}")
    print(f"reproduce: {COMMAND}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
