"""The stick-response map (issue 14): forward speed and yaw rate over the whole stick square.

For every stick (sigma_x, sigma_y) of an N x N grid over [-sigma_max, sigma_max]^2, every start phase of the gait
and every configuration of the spread (gait period, friction, limb stiffness), it drives the simulated robot from
rest through the gait core (robot_edge.sim.locomotion.run_gait) and measures, averaged over whole gait cycles after
a warm-up of one cycle (Trial.cycle), the forward speed along the robot's own heading and the yaw rate. It draws
both as heat maps, one row per configuration (median over the start phases), and marks every cell where the yaw
rate has the wrong sign in any start phase:

- crawling forward (sigma_y > D) the stick right (sigma_x > D) must turn the robot clockwise (yaw < 0);
- crawling backward (sigma_y < -D) the robot reverses like a car: stick right turns it anti-clockwise;
- in place (|sigma_y| <= D) stick right turns clockwise.

A cell also says "s" where forward speed does not rise with |sigma_y| (against the next smaller |sigma_y| of the
same column, by more than 0.5 mm/s in the phase median).

    nice -n 10 MUJOCO_GL=egl .venv/bin/python bench/stick_response.py --quick   # 5 x 5, 2 phases, nominal point
    nice -n 10 MUJOCO_GL=egl .venv/bin/python bench/stick_response.py           # 9 x 9, 4 phases, 3 configurations

Runs go to at most two worker processes (``--workers``, capped at 2: the machine is shared), each niced by 10 more,
and stop being submitted after ``--budget`` wall seconds (cells not run are drawn hatched and reported). The
figure goes to docs/img/stick_response.png (``--quick``: stick_response_quick.png; ``--out``); a markdown summary
goes to stdout; ``--json`` keeps every run's figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import multiprocessing
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.config import JoystickConfig, RobotConfig  # noqa: E402

# (period s, friction scale, stiffness scale): the corners and centre of the locomotion spread (tests/
# test_sim_locomotion.py SPREAD), floor and taped tips scaled together.
SPREAD = ((2.0, 1.0, 1.0), (1.5, 0.75, 1.25), (3.0, 1.25, 0.75))
NOMINAL = SPREAD[:1]
SIGN_TOLERANCE = math.radians(0.05)
"""rad/s. A yaw rate smaller than this (0.05 deg/s, 1 degree in 20 s) counts as no turn, i.e. as a sign error
where the stick asks for one."""
SPEED_TOLERANCE = 0.5e-3
"""m/s. Forward speed must rise with |sigma_y| by more than minus this between neighbouring cells."""


@dataclasses.dataclass(frozen=True)
class Run:
    period: float
    friction: float
    stiffness: float
    phase: float
    sigma_x: float
    sigma_y: float


def expected_yaw_sign(sigma_x: float, sigma_y: float, dead_zone: float) -> int:
    """+1 (anti-clockwise), -1 (clockwise) or 0 (no turn asked) for a stick, by the rules in the docstring."""
    if abs(sigma_x) <= dead_zone or math.hypot(sigma_x, sigma_y) <= dead_zone:
        return 0
    right = 1 if sigma_x > 0 else -1
    return right if sigma_y < -dead_zone else -right


def _worker_init() -> None:
    """Run niced by 10 (not more when the script was started under ``nice -n 10`` already)."""
    current = os.nice(0)
    if current < 10:
        os.nice(10 - current)


def _run(run: Run) -> dict[str, Any]:
    from common.gait import GaitCommand, GaitCore
    from robot_edge.sim.config import SimConfig
    from robot_edge.sim.locomotion import run_gait
    from robot_edge.sim.simulation import Simulation

    robot = ROBOT.replace(gait=ROBOT.gait.replace(period=run.period))
    base = SimConfig()
    sim_cfg = base.replace(
        ground_friction=base.ground_friction * run.friction,
        tip_friction=base.tip_friction * run.friction,
        limb_stiffness=run.stiffness,
    )
    core = GaitCore(robot)
    command = GaitCommand(sigma_x=run.sigma_x, sigma_y=run.sigma_y)
    seconds = SECONDS_CYCLES * run.period
    t = run_gait(
        Simulation(robot, sim_cfg, threaded=False),
        command,
        seconds,
        core=core,
        state=core.initial_state(phase=run.phase),
    )
    c = t.cycle
    return {
        **dataclasses.asdict(run),
        "forward_speed": c.forward_speed,
        "lateral_speed": c.lateral_speed,
        "yaw_rate": c.yaw_rate,
        "max_roll": t.max_roll,
        "tipping_events": t.tipping_events,
    }


ROBOT = RobotConfig()
SECONDS_CYCLES = 5
"""Gait cycles per run: one of warm-up, then the whole cycles the last sample has passed (three of the four left)."""


def mirrored(r: dict[str, Any]) -> dict[str, Any]:
    """The mirror image of a run across the robot's XZ plane: stick x negated, start phase half a cycle on."""
    return {
        **r,
        "sigma_x": -r["sigma_x"],
        "phase": (r["phase"] + 0.5) % 1.0,
        "yaw_rate": -r["yaw_rate"],
        "lateral_speed": -r["lateral_speed"],
        "mirrored": True,
    }


def _cell_key(r: dict[str, Any]) -> tuple[float, float, float, float, float]:
    return (r["period"], r["friction"], r["stiffness"], round(r["sigma_x"], 9), round(r["sigma_y"], 9))


def analyse(
    results: list[dict[str, Any]],
    values: list[float],
    configs: tuple[tuple[float, float, float], ...],
    joystick: JoystickConfig,
) -> dict[str, Any]:
    """Per configuration and cell: phase medians, sign errors, speed monotonicity; and totals."""
    dz = joystick.dead_zone
    cells: dict[tuple[float, float, float, float, float], list[dict[str, Any]]] = {}
    for r in results:
        cells.setdefault(_cell_key(r), []).append(r)
    out: dict[str, Any] = {"configs": [], "sign_errors": 0, "sign_checked": 0, "speed_errors": 0, "missing": 0}
    for config in configs:
        n = len(values)
        fwd = [[math.nan] * n for _ in range(n)]
        yaw = [[math.nan] * n for _ in range(n)]
        wrong = [[0] * n for _ in range(n)]
        runs = [[0] * n for _ in range(n)]
        slow = [[False] * n for _ in range(n)]
        for (iy, sy), (ix, sx) in itertools.product(enumerate(values), enumerate(values)):
            rs = cells.get((*config, round(sx, 9), round(sy, 9)), [])
            if not rs:
                out["missing"] += math.hypot(sx, sy) > dz  # the centred stick is never run (the robot rests)
                continue
            fwd[iy][ix] = statistics.median(r["forward_speed"] for r in rs)
            yaw[iy][ix] = statistics.median(r["yaw_rate"] for r in rs)
            runs[iy][ix] = len(rs)
            sign = expected_yaw_sign(sx, sy, dz)
            if sign:
                bad = sum(not (sign * r["yaw_rate"] > SIGN_TOLERANCE) for r in rs)
                wrong[iy][ix] = bad
                out["sign_errors"] += bad
                out["sign_checked"] += len(rs)
        # forward speed rises with |sigma_y| beyond the dead zone, in each column, each way
        for ix in range(n):
            for iy, sy in enumerate(values):
                if abs(sy) <= dz:
                    continue
                inner = iy - 1 if sy > 0 else iy + 1
                if abs(values[inner]) <= dz:
                    continue
                a, b = fwd[inner][ix], fwd[iy][ix]
                if math.isnan(a) or math.isnan(b):
                    continue
                if (sy > 0 and b < a - SPEED_TOLERANCE) or (sy < 0 and b > a + SPEED_TOLERANCE):
                    slow[iy][ix] = True
                    out["speed_errors"] += 1
        out["configs"].append(
            {"config": config, "forward": fwd, "yaw": yaw, "wrong": wrong, "runs": runs, "slow": slow}
        )
    return out


def draw(analysis: dict[str, Any], values: list[float], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = analysis["configs"]
    fig, axes = plt.subplots(len(rows), 2, figsize=(10.5, 4.2 * len(rows)), squeeze=False)
    half = (values[1] - values[0]) / 2 if len(values) > 1 else 0.01
    extent = (values[0] - half, values[-1] + half, values[0] - half, values[-1] + half)
    fwd_all = np.array([row["forward"] for row in rows], dtype=float) * 1000
    yaw_all = np.degrees(np.array([row["yaw"] for row in rows], dtype=float))
    f_lim = float(np.nanmax(np.abs(fwd_all))) if np.isfinite(fwd_all).any() else 1.0
    y_lim = float(np.nanmax(np.abs(yaw_all))) if np.isfinite(yaw_all).any() else 1.0
    for row, ax_pair, fwd, yaw in zip(rows, axes, fwd_all, yaw_all, strict=True):
        period, friction, stiffness = row["config"]
        for ax, data, lim, label in (
            (ax_pair[0], fwd, f_lim, "forward speed mm/s"),
            (ax_pair[1], yaw, y_lim, "yaw rate deg/s (+ anti-clockwise)"),
        ):
            masked = np.ma.masked_invalid(data)
            im = ax.imshow(masked, origin="lower", extent=extent, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="equal")
            fig.colorbar(im, ax=ax, shrink=0.85, label=label)
            ax.set_xlabel("sigma_x (stick right +)")
            ax.set_ylabel("sigma_y (stick forward +)")
            ax.set_title(f"period {period:g} s, friction x{friction:g}, stiffness x{stiffness:g}", fontsize=9)
            for (iy, sy), (ix, sx) in itertools.product(enumerate(values), enumerate(values)):
                v = data[iy][ix]
                if math.isnan(v):
                    ax.add_patch(
                        matplotlib.patches.Rectangle(
                            (sx - half, sy - half), 2 * half, 2 * half, fill=False, hatch="///", color="0.5", lw=0
                        )
                    )
                    continue
                ax.text(
                    sx,
                    sy,
                    f"{v:.1f}" if abs(v) < 10 else f"{v:.0f}",
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    color="black",
                )
                if ax is ax_pair[1] and row["wrong"][iy][ix]:
                    ax.plot(sx, sy, marker="x", markersize=22, mew=2.5, color="black")
                    ax.text(
                        sx + 0.7 * half,
                        sy + 0.7 * half,
                        f"{row['wrong'][iy][ix]}/{row['runs'][iy][ix]}",
                        ha="right",
                        va="top",
                        fontsize=6,
                        color="black",
                        fontweight="bold",
                    )
                if ax is ax_pair[0] and row["slow"][iy][ix]:
                    ax.text(
                        sx - 0.7 * half,
                        sy + 0.7 * half,
                        "s",
                        ha="left",
                        va="top",
                        fontsize=8,
                        color="black",
                        fontweight="bold",
                    )
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    global SECONDS_CYCLES
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="5 x 5 sticks, start phases 0 and 0.5, nominal point")
    parser.add_argument("--grid", type=int, default=None, help="sticks per axis (default 9; --quick 5)")
    parser.add_argument("--phases", type=int, default=None, help="start phases, evenly spaced (default 4; quick 2)")
    parser.add_argument(
        "--spread",
        choices=("nominal", "corners", "corners-only", "slow-corner"),
        default=None,
        help="nominal point only, nominal and the two corners of the spread (default; quick: "
        "nominal), the two corners alone, or the slow corner (3 s) alone",
    )
    parser.add_argument("--cycles", type=int, default=SECONDS_CYCLES, help="gait cycles per run (one is warm-up)")
    parser.add_argument(
        "--half",
        action="store_true",
        help="run sigma_x >= 0 only and fill the left half by the robot's mirror symmetry: (sx, sy) "
        "from phase p is (-sx, sy) from p + 0.5 mirrored (yaw and lateral speed negated)",
    )
    parser.add_argument("--workers", type=int, default=2, help="worker processes (at most 2)")
    parser.add_argument("--budget", type=float, default=1500.0, help="wall seconds after which no run is started")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="figure (default docs/img/stick_response.png; --quick: stick_response_quick.png)",
    )
    parser.add_argument("--json", type=Path, default=None, help="write every run's figures here")
    parser.add_argument("--title", default="", help="first line of the figure's title")
    args = parser.parse_args(argv)
    n = args.grid or (5 if args.quick else 9)
    n_phases = args.phases or (2 if args.quick else 4)
    spread = args.spread or ("nominal" if args.quick else "corners")
    configs = {"nominal": NOMINAL, "corners": SPREAD, "corners-only": SPREAD[1:], "slow-corner": SPREAD[2:]}[spread]
    SECONDS_CYCLES = args.cycles
    if args.out is None:
        args.out = ROOT / "docs" / "img" / ("stick_response_quick.png" if args.quick else "stick_response.png")
    if n < 3 or n_phases < 1 or args.cycles < 3:
        parser.error("need --grid >= 3, --phases >= 1, --cycles >= 3")
    joystick = ROBOT.joystick
    sm = joystick.sigma_max
    values = [sm * (2 * i / (n - 1) - 1) for i in range(n)]
    phases = [k / n_phases for k in range(n_phases)]
    runs = [
        Run(p, f, s, ph, sx, sy)
        for (p, f, s) in configs
        for ph in phases
        for sy in values
        for sx in values
        if math.hypot(sx, sy) > joystick.dead_zone and not (args.half and sx < 0)
    ]
    workers = max(1, min(2, args.workers))
    half = "; sigma_x >= 0, the rest mirrored" if args.half else ""
    print(
        f"# {len(runs)} runs: {n} x {n} sticks (centre left out{half}) x {n_phases} start phases x "
        f"{len(configs)} configurations, {args.cycles} cycles each, {workers} workers (niced)",
        flush=True,
    )
    wall = time.perf_counter()
    results: list[dict[str, Any]] = []
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(workers, initializer=_worker_init) as pool:
        pending = pool.imap_unordered(_run, runs)
        for done in range(len(runs)):
            if time.perf_counter() - wall > args.budget:
                print(f"# budget of {args.budget:g} s spent after {done} runs: the rest is not run", flush=True)
                pool.terminate()
                break
            results.append(next(pending))
            if (done + 1) % 25 == 0:
                print(f"# {done + 1}/{len(runs)} runs, {time.perf_counter() - wall:.0f} s", flush=True)
    elapsed = time.perf_counter() - wall
    if args.half:
        results += [mirrored(r) for r in results if r["sigma_x"] > 0]
    analysis = analyse(results, values, configs, joystick)
    if args.json:
        args.json.write_text(json.dumps({"values": values, "phases": phases, "results": results}, indent=1))
    print(
        "\n| period s | friction x | stiffness x | sign errors (runs) | cells with one | forward speed not rising "
        "| forward mm/s min / max | yaw deg/s min / max |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for row in analysis["configs"]:
        fwd = [v for line in row["forward"] for v in line if not math.isnan(v)]
        yaw = [v for line in row["yaw"] for v in line if not math.isnan(v)]
        errors = sum(map(sum, row["wrong"]))
        cells = sum(1 for line in row["wrong"] for v in line if v)
        slow = sum(1 for line in row["slow"] for v in line if v)
        print(
            f"| {row['config'][0]:g} | {row['config'][1]:g} | {row['config'][2]:g} | {errors} | {cells} | {slow} | "
            f"{min(fwd) * 1000:+.1f} / {max(fwd) * 1000:+.1f} | "
            f"{math.degrees(min(yaw)):+.2f} / {math.degrees(max(yaw)):+.2f} |"
        )
    print(
        f"\nsign errors: {analysis['sign_errors']} of {analysis['sign_checked']} runs that must turn; forward speed "
        f"not rising with |sigma_y|: {analysis['speed_errors']} cells; cells not run: {analysis['missing']}"
    )
    title = (
        f"{args.title + ': ' if args.title else ''}stick response, phase medians over {n_phases} start phases; "
        f"x = yaw sign wrong in k of n phases, s = speed not rising with |sigma_y|"
    )
    draw(analysis, values, args.out, title)
    print(f"figure: {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out}")
    print(f"wall time {elapsed:.0f} s ({len(results)} runs; machine shared, niced)")
    flags = " ".join(a for a in (argv if argv is not None else sys.argv[1:]))
    print(f"reproduce: nice -n 10 MUJOCO_GL=egl .venv/bin/python bench/stick_response.py {flags}".rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
