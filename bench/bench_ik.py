"""Benchmark: vectorised limb inverse kinematics against a naive per-target scipy.optimize baseline.

One "limb IK" is the whole job the gait core does for one limb-tip target (x, y) in the limb's frame:
eq. (5a) theta, eq. (5b) phi, eq. (1) the three PMA length changes and the pressure map P = 80 l + 0.5
limited to 0..3 bar. The vectorised path does it for arrays of targets with common.kinematics.module;
the baseline solves eq. (5b) per target with scipy.optimize.brentq (what the paper's "optimization process"
becomes when written naively, and the fastest of scipy's scalar solvers for it) and computes the rest
with ``math``, on a random subsample. The scalar fast path used on the control tick is timed too.

Goal (issue 2): >= 1,000,000 limb IK per second on the vectorised path. Prints a Markdown section for
docs/benchmarks.md and the command that reproduces it.

    .venv/bin/python bench/bench_ik.py            # defaults: 1,000,000 targets, 7 repeats
    .venv/bin/python bench/bench_ik.py --targets 200000 --repeats 3 --baseline 500
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scipy.optimize import brentq

from common.config import DEFAULT_CONFIG
from common.kinematics.module import (
    G_MAX,
    PHI_MAX,
    g_inverse_scalar,
    pma_lengths,
    pma_lengths_scalar,
    pressures_from_lengths,
    tip_inverse,
)

MODULE = DEFAULT_CONFIG.module
PRESSURE = DEFAULT_CONFIG.pressure


def vectorised_ik(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """theta, phi (rad), lengths (m, (n, 3)) and pressures (bar, (n, 3)) for arrays of tip targets (m)."""
    theta, phi = tip_inverse(x, y, MODULE.length)
    lengths = pma_lengths(theta, phi, MODULE.radius)
    pressures = pressures_from_lengths(lengths, PRESSURE.gain, PRESSURE.offset, PRESSURE.p_min, PRESSURE.p_max)
    return theta, phi, lengths, pressures


def _g(phi: float) -> float:
    return 2.0 * math.sin(0.5 * phi) ** 2 / phi if phi else 0.0


def baseline_ik(x: float, y: float) -> tuple[float, float, list[float], list[float]]:
    """The naive per-target version: brentq on eq. (5b), then eqs. (5a), (1) and the pressure map."""
    theta = math.atan2(y, x)
    s = math.hypot(x, y) / MODULE.length
    phi = brentq(lambda p: _g(p) - s, 0.0, PHI_MAX, xtol=1e-13) if s > 0.0 else 0.0
    lengths = [-MODULE.radius * phi * math.cos(2.0 * math.pi * i / 3.0 - theta) for i in range(3)]
    pressures = [min(max(PRESSURE.gain * v + PRESSURE.offset, PRESSURE.p_min), PRESSURE.p_max) for v in lengths]
    return theta, phi, lengths, pressures


def scalar_ik(x: float, y: float) -> tuple[float, float, tuple[float, float, float]]:
    """The control-tick path for one limb: the scalar versions of the same mathematics."""
    theta = math.atan2(y, x)
    phi = g_inverse_scalar(math.hypot(x, y) / MODULE.length)
    return theta, phi, pma_lengths_scalar(theta, phi, MODULE.radius)


def _median_seconds(run: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()  # type: ignore[operator]
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=int, default=1_000_000, help="targets per vectorised call")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats (the median is reported)")
    parser.add_argument("--baseline", type=int, default=2000, help="targets in the scipy baseline subsample")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    # targets spread uniformly over the reachable disc (radius L * G_MAX), i.e. the whole workspace
    radius = MODULE.length * G_MAX * np.sqrt(rng.uniform(0.0, 1.0, args.targets))
    angle = rng.uniform(-math.pi, math.pi, args.targets)
    x, y = radius * np.cos(angle), radius * np.sin(angle)

    vectorised_ik(x[:1000], y[:1000])  # warm-up
    t_vec = _median_seconds(lambda: vectorised_ik(x, y), args.repeats)
    per_s_vec = args.targets / t_vec

    sub = rng.choice(args.targets, size=min(args.baseline, args.targets), replace=False)
    xs, ys = x[sub].tolist(), y[sub].tolist()
    t_base = _median_seconds(lambda: [baseline_ik(a, b) for a, b in zip(xs, ys, strict=True)], 3)
    per_s_base = len(xs) / t_base
    t_scalar = _median_seconds(lambda: [scalar_ik(a, b) for a, b in zip(xs, ys, strict=True)], 3)
    per_s_scalar = len(xs) / t_scalar

    # the three paths compute the same thing: largest disagreement on the subsample
    _, phi_v, _, p_v = vectorised_ik(x[sub], y[sub])
    base = [baseline_ik(a, b) for a, b in zip(xs, ys, strict=True)]
    phi_diff = max(abs(b[1] - v) for b, v in zip(base, phi_v.tolist(), strict=True))
    p_diff = float(np.max(np.abs(np.array([b[3] for b in base]) - p_v)))
    scalar_diff = max(abs(scalar_ik(a, b)[1] - v) for a, b, v in zip(xs, ys, phi_v.tolist(), strict=True))

    command = " ".join([".venv/bin/python bench/bench_ik.py", *(argv if argv is not None else sys.argv[1:])])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print("## Limb inverse kinematics (bench/bench_ik.py)")
    print()
    print("Eq. (5a), (5b), (1) and the pressure map for limb-tip targets spread uniformly over the workspace")
    print(f"({args.targets:,} targets per vectorised call; median of {args.repeats}; baseline on {len(xs):,} of them).")
    print(
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"NumPy {np.__version__}; {os.cpu_count()} cores, load average {load:.1f} during the run."
    )
    print()
    print("| path | limb IK per second | per target |")
    print("| --- | ---: | ---: |")
    print(
        f"| vectorised (NumPy, `tip_inverse` + `pma_lengths` + pressures) | {per_s_vec:,.0f} | "
        f"{1e9 / per_s_vec:.0f} ns |"
    )
    print(
        f"| scalar control-tick path (`g_inverse_scalar` + `pma_lengths_scalar`) | {per_s_scalar:,.0f} | "
        f"{1e6 / per_s_scalar:.2f} us |"
    )
    print(f"| naive baseline (scipy.optimize.brentq per target) | {per_s_base:,.0f} | {1e6 / per_s_base:.1f} us |")
    print()
    print(
        f"Vectorised / baseline: **{per_s_vec / per_s_base:,.0f}x**; goal >= 1,000,000 limb IK/s: "
        f"**{'met' if per_s_vec >= 1e6 else 'NOT met'}**."
    )
    print(
        f"Agreement on the subsample: phi within {phi_diff:.1e} rad of brentq (xtol 1e-13), pressures within "
        f"{p_diff:.1e} bar; scalar path within {scalar_diff:.1e} rad of the vectorised one."
    )
    print()
    print("Reproduce with:")
    print()
    print(f"    {command}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
