"""``tetra report run.mcap -o report/``: figures of a recorded session, for a paper or a review.

Draws, with matplotlib (Agg backend, PNG at 200 dpi, 7 in wide: a two-column figure):

- ``pressures.png``   the 12 commanded pressures (bar) over time, one panel per physical limb;
- ``gait.png``        stick input (sigma_x, sigma_y), gait mode, rho3 and rho4 over time: the paper's
                      Fig. 5 gait-joystick map unrolled in time;
- ``path.png``        the robot's path and heading seen from above, where a pose is recorded (the
                      simulation's ground truth on ``sim/pose``), with topples (top limb changes) marked;
- ``timing.png``      control-loop jitter (the edge's windowed p50 / p99 / max) and command latency
                      histograms, and the edge-side age of the intent each state was built from;
- ``maps.png``        disparity-map rate, size and the nearest obstacle over time;
- ``index.md``        one page: the run's summary figures and the figures above.

Every figure is written even when the recording holds nothing for it (it then says so), so a script that
collects reports never trips over a missing file. Reading shows a progress bar on long files. The file is
read with recording/reader.py's crash-tolerant reader (a recording cut off by a crash still reports
up to its last complete chunk); that module imports nothing heavy at start-up.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

FIGURES: Final = ("pressures.png", "gait.png", "path.png", "timing.png", "maps.png")
"""Every figure file the report writes, in the order of the index."""
DPI: Final = 200
WIDTH: Final = 7.0
"""in. Width of a two-column figure."""
LIMB_COLOURS: Final = ("#0072B2", "#D55E00", "#009E73")
"""PMA 1, 2, 3 (Okabe-Ito: distinguishable in colour-blind vision and in greyscale by line style)."""
LINE_STYLES: Final = ("-", "--", ":")


# ---------------------------------------------------------------------------------------------------
# extraction


@dataclass
class RunData:
    """The time series a report needs, in seconds from the start of the recording."""

    robot_id: str = "?"
    zero_ns: int = 0
    end_s: float = 0.0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: Counter[str] = field(default_factory=Counter)
    """Messages per topic (raw channels as ``<key>#raw``)."""
    complete: bool = True
    unreadable: int = 0
    """States whose content could not be read (bad values inside a well-shaped message)."""
    truncated_at: int | None = None
    read_error: str | None = None
    # states
    st_t: list[float] = field(default_factory=list)
    pressures: list[list[float]] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)
    rho3: list[float] = field(default_factory=list)
    rho4: list[float] = field(default_factory=list)
    orientation: list[int] = field(default_factory=list)
    st_top: list[int | None] = field(default_factory=list)
    safety: list[str] = field(default_factory=list)
    watchdog: list[bool] = field(default_factory=list)
    estop: list[bool] = field(default_factory=list)
    jitter: list[tuple[float, float, float]] = field(default_factory=list)
    """s. (p50, p99, max) of the edge's loop window, per state."""
    overruns: list[int] = field(default_factory=list)
    intent_age: list[float] = field(default_factory=list)
    rejected: dict[str, int] = field(default_factory=dict)
    echo_latency: list[float] = field(default_factory=list)
    """s. From the recorder's receipt of an intent to its receipt of the first state echoing it."""
    # intents
    in_t: list[float] = field(default_factory=list)
    sigma_x: list[float] = field(default_factory=list)
    sigma_y: list[float] = field(default_factory=list)
    # maps
    map_t: list[float] = field(default_factory=list)
    map_bytes: list[int] = field(default_factory=list)
    nearest: list[float] = field(default_factory=list)
    """m, NaN where no obstacle was found or the header was unreadable."""
    valid: list[float] = field(default_factory=list)
    # pose
    pose_t: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    pose_top: list[int | None] = field(default_factory=list)


def _yaw_from(obj: dict[str, Any]) -> float | None:
    """rad. Heading of {O_R}'s X axis on the floor, from whichever orientation field the pose carries."""
    for name in ("heading", "yaw"):
        if isinstance(obj.get(name), int | float):
            return float(obj[name])
    rot = obj.get("rotation", obj.get("R"))
    if isinstance(rot, list):
        flat = [v for row in rot for v in row] if rot and isinstance(rot[0], list) else rot
        if len(flat) == 9 and all(isinstance(v, int | float) for v in flat):
            return math.atan2(float(flat[3]), float(flat[0]))
    quat = obj.get("quaternion", obj.get("quat"))
    if isinstance(quat, list) and len(quat) == 4 and all(isinstance(v, int | float) for v in quat):
        w, qx, qy, qz = (float(v) for v in quat)  # w, x, y, z as MuJoCo and the simulation's IMU
        return math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return None


def _top_from(obj: dict[str, Any]) -> int | None:
    top = obj.get("top_limb")
    if isinstance(top, int) and 1 <= top <= 4:
        return top
    rot = obj.get("rotation", obj.get("R"))
    if isinstance(rot, list):
        try:
            from common.remap import detect_top_limb

            return detect_top_limb(np.asarray(rot, dtype=float).reshape(3, 3))
        except (ValueError, TypeError):
            return None
    return None


def _position_from(obj: dict[str, Any]) -> tuple[float, float] | None:
    for name in ("position", "pos", "p", "xyz"):
        value = obj.get(name)
        if isinstance(value, list) and len(value) >= 2 and all(isinstance(v, int | float) for v in value[:2]):
            return float(value[0]), float(value[1])
    if isinstance(obj.get("x"), int | float) and isinstance(obj.get("y"), int | float):
        return float(obj["x"]), float(obj["y"])
    return None


def load_run(path: str | Path, *, progress: Any = None) -> RunData:
    """Read a recording into :class:`RunData` (recording/reader.py: tolerant of cut-off files)."""
    from common import keys
    from recording import KIND_RAW, RecordingSummary, not_a_recording, read_recording

    summary = RecordingSummary()
    run = RunData()
    first_ns: int | None = None
    pending: dict[tuple[str, int, int], float] = {}
    """(console, epoch, seq) -> receipt time of intents not yet echoed."""
    seen_echo: set[tuple[str, int, int]] = set()
    robot: str | None = None
    messages = read_recording(path, summary=summary, progress=progress)
    for message in messages:
        if first_ns is None:
            meta = summary.metadata.get("tetra.recording", {})
            started = meta.get("started_ns", "")
            first_ns = min(message.log_time, int(started)) if started.isdigit() else message.log_time
            robot = meta.get("robot_id") or keys.robot_id_from_key(message.key)
        t = (message.log_time - first_ns) / 1e9
        run.end_s = max(run.end_s, t)
        if message.on_wire:
            run.counts[message.key + ("#raw" if message.kind == KIND_RAW else "")] += 1
        if message.kind in (KIND_RAW, "liveliness", "map", "image", "depth_image", "compressed_image"):  # binary
            continue
        obj = message.json()
        suffix = message.key.split("/", 2)[2] if message.key.count("/") >= 2 else message.key
        if message.kind == "state":
            try:
                _add_state(run, t, obj, pending, seen_echo)
            except (KeyError, TypeError, ValueError, AttributeError):
                # States are recorded after a shape check only (docs/recording.md): a bad value deep
                # inside is counted, never fatal. _add_state appends nothing before it has read everything.
                run.unreadable += 1
        elif message.kind == "intent":
            run.in_t.append(t)
            run.sigma_x.append(float(obj["sigma_x"]))
            run.sigma_y.append(float(obj["sigma_y"]))
            pending[(obj["console"], int(obj["epoch"]), int(obj["seq"]))] = t
            if len(pending) > 10000:  # intents never echoed (edge gone): keep memory bounded
                for k in list(pending)[:5000]:
                    del pending[k]
        elif message.kind == "map_header":
            header = obj.get("header") or {}
            run.map_t.append(t)
            run.map_bytes.append(int(obj.get("size", 0)))
            near = header.get("nearest_m")
            run.nearest.append(float(near) if isinstance(near, int | float) else math.nan)
            vf = header.get("valid_fraction")
            run.valid.append(float(vf) if isinstance(vf, int | float) else math.nan)
        elif suffix == "sim/pose" and isinstance(obj, dict):
            pos = _position_from(obj)
            if pos is not None:
                run.pose_t.append(t)
                run.x.append(pos[0])
                run.y.append(pos[1])
                yaw = _yaw_from(obj)
                run.yaw.append(math.nan if yaw is None else yaw)
                run.pose_top.append(_top_from(obj))
    if first_ns is None:  # nothing at all: still take what the metadata says
        meta = summary.metadata.get("tetra.recording", {})
        robot = meta.get("robot_id")
        started = meta.get("started_ns", "")
        first_ns = int(started) if started.isdigit() else 0
    if robot is None:  # nothing to report on: refused, as tetra replay refuses it
        raise not_a_recording(path, summary)
    run.robot_id = robot
    run.zero_ns = first_ns
    run.metadata = summary.metadata
    run.complete = summary.complete
    run.truncated_at = summary.truncated_at
    run.read_error = summary.error
    return run


def _add_state(
    run: RunData,
    t: float,
    obj: dict[str, Any],
    pending: dict[tuple[str, int, int], float],
    seen_echo: set[tuple[str, int, int]],
) -> None:
    gait, loop, safety = obj["gait"], obj["loop"], obj["safety"]
    # Read everything first, then append: a bad field leaves every series the same length.
    pressures = [float(p) for p in obj["pressures"]]
    if len(pressures) != 12:
        raise ValueError("expected 12 pressures")
    top = obj["pose"]["top_limb"]
    row = (
        pressures,
        str(gait["mode"]),
        float(gait["rho3"]),
        float(gait["rho4"]),
        int(gait["orientation"]),
        top if isinstance(top, int) else None,
        str(safety["state"]),
        bool(safety["watchdog_tripped"]),
        bool(safety["estop_latched"]),
        (float(loop["jitter_p50"]), float(loop["jitter_p99"]), float(loop["jitter_max"])),
        int(loop["overruns"]),
    )
    rejected = {str(k): int(v) for k, v in obj["rejected"].items()}
    (p, mode, rho3, rho4, orientation, top_limb, safety_state, watchdog, estop, jitter, overruns) = row
    run.st_t.append(t)
    run.pressures.append(p)
    run.mode.append(mode)
    run.rho3.append(rho3)
    run.rho4.append(rho4)
    run.orientation.append(orientation)
    run.st_top.append(top_limb)
    run.safety.append(safety_state)
    run.watchdog.append(watchdog)
    run.estop.append(estop)
    run.jitter.append(jitter)
    run.overruns.append(overruns)
    run.rejected = rejected
    age = safety.get("intent_age")
    if isinstance(age, int | float):
        run.intent_age.append(float(age))
    echo = obj.get("intent")
    if echo:
        ident = (echo["console"], int(echo["epoch"]), int(echo["seq"]))
        sent = pending.pop(ident, None)
        if sent is not None and ident not in seen_echo:
            seen_echo.add(ident)
            run.echo_latency.append(t - sent)
            if len(seen_echo) > 20000:
                seen_echo.clear()


# ---------------------------------------------------------------------------------------------------
# summary


def _edges(flags: list[bool], *, initial: bool = False) -> int:
    """Rising edges (false -> true) in a sequence of flags that was ``initial`` before its first value.

    The watchdog is tripped from the edge's start until a console takes control: passing the first state's
    flag as ``initial`` counts only trips after the recording started, not the start-up state.
    """
    return sum(1 for a, b in zip([initial, *flags[:-1]], flags, strict=True) if b and not a)


def _rate(times: list[float]) -> str:
    """A stream's rate over its own span (first to last message), not the whole recording's."""
    if len(times) < 2 or times[-1] <= times[0]:
        return f"{len(times)} message{'s' if len(times) != 1 else ''}"
    return f"{(len(times) - 1) / (times[-1] - times[0]):.1f} Hz"


DEFAULT_PERIOD: Final = 2.0
"""s. The gait period when the recording holds no robot configuration (common.config.GaitConfig.period)."""


def _gait_period(run: RunData) -> float:
    """s. The recorded robot's gait period (its q/config reply), else the default."""
    text = run.metadata.get("tetra.config", {}).get("json", "")
    try:
        period = float(json.loads(text)["robot"]["gait"]["period"]) if text else DEFAULT_PERIOD
    except (ValueError, KeyError, TypeError):
        period = DEFAULT_PERIOD
    return period if math.isfinite(period) and period > 0.0 else DEFAULT_PERIOD


def _mean_speed(run: RunData) -> float | None:
    """m/s. Mean crawling speed while the robot was driven, without the gait's sway.

    The crawl moves the hub sideways and back within each gait cycle (Sec. IV), so the raw path is longer
    than the ground covered. The path is averaged over one gait period (a centred moving mean of the poses,
    which cancels any motion periodic in the gait) and its length is counted only between poses taken while
    the gait was not at rest (``gait.mode`` of the latest state; without states, all of it), divided by that
    driven time. None when the robot was never driven.
    """
    t = np.asarray(run.pose_t)
    if len(t) < 2:
        return None
    xy = np.column_stack([run.x, run.y])
    period = _gait_period(run)
    half = period / 2.0
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    csum = np.vstack([np.zeros((1, 2)), np.cumsum(xy, axis=0)])
    smooth = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    inside = (t - t[0] >= half) & (t[-1] - t >= half)  # a full period around the pose
    if run.st_t:
        k = np.searchsorted(np.asarray(run.st_t), t, side="right") - 1
        driven = (k >= 0) & (np.asarray(run.mode, dtype=object)[np.clip(k, 0, None)] != "rest")
    else:
        driven = np.ones(len(t), dtype=bool)
    use = inside & driven
    step = use[1:] & use[:-1]
    time_driven = float(np.sum(np.diff(t)[step]))
    if time_driven <= 0.0:
        return None
    return float(np.sum(np.hypot(*np.diff(smooth, axis=0)[step].T))) / time_driven


def _topples(run: RunData) -> list[tuple[float, int, int]]:
    """(time s, old top limb, new top limb) of every change of the detected top limb."""
    from_pose = any(v is not None for v in run.pose_top)  # ground truth beats the edge's own estimate
    source_t, source = (run.pose_t, run.pose_top) if from_pose else (run.st_t, run.st_top)
    out: list[tuple[float, int, int]] = []
    last: int | None = None
    for t, top in zip(source_t, source, strict=True):
        if top is None:
            continue
        if last is not None and top != last:
            out.append((t, last, top))
        last = top
    return out


def summary_figures(run: RunData) -> list[tuple[str, str]]:
    """(label, value) rows of the run's summary, with units."""
    rows: list[tuple[str, str]] = [("robot", run.robot_id)]
    started = run.metadata.get("tetra.recording", {}).get("started_utc")
    if started:
        rows.append(("started (UTC)", started))
    rows.append(("duration", f"{run.end_s:.1f} s"))
    rows.append(
        ("file", "complete" if run.complete else f"cut off: read to byte {run.truncated_at} ({run.read_error})")
    )
    end = run.metadata.get("tetra.recording.end", {})
    if end:
        rows.append(("recorder drops", f"{end.get('dropped', '?')} of {end.get('received', '?')} messages"))
    rows.append(("messages", f"{sum(run.counts.values())}"))
    if run.st_t:
        rows.append(("state rate", _rate(run.st_t)))
    if run.in_t:
        rows.append(("intent rate", _rate(run.in_t)))
    if run.map_t:
        rows.append(("map rate", f"{_rate(run.map_t)}, mean {np.mean(run.map_bytes) / 1e3:.1f} kB"))
    if run.mode:
        share = Counter(run.mode)
        rows.append(("gait modes", ", ".join(f"{m} {100 * n / len(run.mode):.0f} %" for m, n in share.most_common())))
    if run.x:
        xy = np.column_stack([run.x, run.y])
        length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
        net = float(np.hypot(*(xy[-1] - xy[0])))
        speed = _mean_speed(run)
        rows.append(
            (
                "path",
                f"{length * 1e3:.0f} mm travelled, {net * 1e3:.0f} mm net, "
                + (
                    f"mean speed {speed * 1e3:.1f} mm/s (over one-period means, while driven)"
                    if speed is not None
                    else "mean speed - (never driven)"
                ),
            )
        )
        yaw = np.unwrap(np.asarray([v for v in run.yaw if math.isfinite(v)]))
        if len(yaw) > 1:
            rows.append(("heading change", f"{math.degrees(float(yaw[-1] - yaw[0])):+.0f} deg"))
    topples = _topples(run)
    rows.append(("topples", f"{len(topples)}" + "".join(f"; {t:.1f} s: limb {a} -> {b}" for t, a, b in topples)))
    if run.jitter:
        p99 = np.array([j[1] for j in run.jitter]) * 1e3
        mx = np.array([j[2] for j in run.jitter]) * 1e3
        rows.append(
            (
                "loop jitter",
                f"p99 median {np.median(p99):.2f} ms, worst max {mx.max():.2f} ms, overruns {run.overruns[-1]}",
            )
        )
    if run.echo_latency:
        lat = np.array(run.echo_latency) * 1e3
        rows.append(("command echo latency", f"median {np.median(lat):.1f} ms, p99 {np.percentile(lat, 99):.1f} ms"))
    if run.st_t:
        rows.append(("e-stops", str(_edges(run.estop))))
        rows.append(("watchdog trips", str(_edges(run.watchdog, initial=run.watchdog[0]))))
    if run.rejected:
        rows.append(("rejected intents", ", ".join(f"{k} {v}" for k, v in sorted(run.rejected.items()))))
    raw = sum(n for k, n in run.counts.items() if k.endswith("#raw")) + run.unreadable
    if raw:
        rows.append(("malformed messages", str(raw)))
    return rows


# ---------------------------------------------------------------------------------------------------
# figures


def _style() -> dict[str, Any]:
    return {
        "font.size": 8,
        "axes.titlesize": 9,
        "axes.labelsize": 8,
        "legend.fontsize": 7,
        "xtick.labelsize": 7,
        "ytick.labelsize": 7,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "axes.spines.top": False,
        "axes.spines.right": False,
        "savefig.dpi": DPI,
        "figure.dpi": DPI,
        "lines.linewidth": 0.9,
    }


def _no_data(ax: Any, text: str, *, shared_x: bool = False) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_yticks([])
    if not shared_x:  # a shared x axis keeps its ticks: the panels with data use the same ones
        ax.set_xticks([])


def _mark_topples(axes: Any, run: RunData) -> None:
    for t, _, _ in _topples(run):
        for ax in axes:
            ax.axvline(t, color="#CC79A7", lw=0.8, ls="--", zorder=0)


def fig_pressures(run: RunData, plt: Any) -> Any:
    fig, axes = plt.subplots(4, 1, figsize=(WIDTH, 6.0), sharex=True)
    if not run.st_t:
        for ax in axes:
            _no_data(ax, "no state recorded", shared_x=True)
    else:
        t = np.asarray(run.st_t)
        p = np.asarray(run.pressures)
        for limb, ax in enumerate(axes):
            for pma in range(3):
                ax.plot(t, p[:, 3 * limb + pma], color=LIMB_COLOURS[pma], ls=LINE_STYLES[pma], label=f"PMA {pma + 1}")
            ax.set_ylabel(f"Limb {limb + 1}\n$P$ (bar)")
            ax.set_ylim(-0.1, max(3.1, float(p.max()) + 0.1))
        axes[0].legend(ncol=3, loc="upper right", frameon=False)
        axes[-1].set_xlabel("time (s)")
        _mark_topples(axes, run)
    fig.suptitle("Commanded PMA pressures by physical limb")
    fig.align_ylabels(axes)
    return fig


def fig_gait(run: RunData, plt: Any) -> Any:
    fig, axes = plt.subplots(3, 1, figsize=(WIDTH, 5.0), sharex=True, gridspec_kw={"height_ratios": [1.2, 1.0, 1.2]})
    ax_stick, ax_mode, ax_rho = axes
    if run.in_t:
        ax_stick.plot(run.in_t, run.sigma_x, color=LIMB_COLOURS[0], label=r"$\sigma_x$ (turn)")
        ax_stick.plot(run.in_t, run.sigma_y, color=LIMB_COLOURS[1], ls="--", label=r"$\sigma_y$ (forward)")
        ax_stick.legend(ncol=2, loc="upper right", frameon=False)
        ax_stick.set_ylabel("stick")
    else:
        _no_data(
            ax_stick,
            "no intents recorded (a separate recorder must reach the console: docs/recording.md)",
            shared_x=True,
        )
    if run.st_t:
        try:
            from common.joystick import GaitMode

            order = [m.value for m in GaitMode]
        except ImportError:  # an older checkout: the modes seen, in order of appearance
            order = []
        order += [m for m in dict.fromkeys(run.mode) if m not in order]
        used = [m for m in order if m in set(run.mode)]
        index = {m: i for i, m in enumerate(used)}
        ax_mode.step(run.st_t, [index[m] for m in run.mode], where="post", color="0.2")
        ax_mode.set_yticks(range(len(used)), used)
        ax_mode.set_ylim(-0.5, len(used) - 0.5)
        ax_mode.set_ylabel("mode")
        ax_rho.plot(run.st_t, run.rho3, color=LIMB_COLOURS[0], label=r"$\rho_3$")
        ax_rho.plot(run.st_t, run.rho4, color=LIMB_COLOURS[1], ls="--", label=r"$\rho_4$")
        ax_rho.set_ylabel(r"$\rho$ (m)")
        ax_rho.legend(ncol=2, loc="upper right", frameon=False)
        ax_rho.set_xlabel("time (s)")
        _mark_topples(axes, run)
    else:
        _no_data(ax_mode, "no state recorded", shared_x=True)
        _no_data(ax_rho, "no state recorded", shared_x=True)
    fig.suptitle("Stick input, gait mode and limb-tip radii (Fig. 5 in time)")
    fig.align_ylabels(axes)
    return fig


def fig_path(run: RunData, plt: Any) -> Any:
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(WIDTH, WIDTH * 0.55))
    if len(run.x) < 1:
        _no_data(ax, "no pose recorded (the simulation publishes one on sim/pose)")
        fig.suptitle("Path from above")
        return fig
    x, y, t = (np.asarray(v) * s for v, s in ((run.x, 1e3), (run.y, 1e3), (run.pose_t, 1.0)))
    if len(x) > 1:
        segments = np.stack([np.column_stack([x[:-1], y[:-1]]), np.column_stack([x[1:], y[1:]])], axis=1)
        lines = LineCollection(list(segments), cmap="viridis", linewidths=1.6)
        lines.set_array(t[:-1])
        ax.add_collection(lines)
        bar = fig.colorbar(lines, ax=ax, pad=0.02)
        bar.set_label("time (s)")
    span = max(float(np.ptp(x)), float(np.ptp(y)), 10.0)
    yaw = np.asarray(run.yaw)
    step = max(1, len(t) // 12)
    ok = np.isfinite(yaw)
    idx = np.arange(0, len(t), step)
    idx = idx[ok[idx]]
    if len(idx):
        ax.quiver(
            x[idx],
            y[idx],
            np.cos(yaw[idx]),
            np.sin(yaw[idx]),
            angles="xy",
            scale_units="xy",
            scale=1.0 / (0.08 * span),
            width=0.004,
            color="0.25",
            label="heading",
        )
    ax.plot(x[0], y[0], "o", color="#009E73", ms=6, label="start")
    ax.plot(x[-1], y[-1], "s", color="#0072B2", ms=6, label="end")
    for i, (tt, a, b) in enumerate(_topples(run)):
        k = int(np.searchsorted(t, tt).clip(0, len(t) - 1))
        ax.plot(x[k], y[k], "X", color="#CC79A7", ms=9, mec="k", mew=0.5, label="topple" if i == 0 else None)
        ax.annotate(f"{a}\u2192{b}", (x[k], y[k]), textcoords="offset points", xytext=(5, 5), fontsize=7)
    ax.plot(x, y, alpha=0.0)  # data limits for the LineCollection, which does not autoscale
    ax.margins(0.08)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("world $x$ (mm)")
    ax.set_ylabel("world $y$ (mm)")
    ax.legend(loc="best", frameon=False)
    fig.suptitle("Path and heading from above")
    return fig


def fig_timing(run: RunData, plt: Any) -> Any:
    fig, axes = plt.subplots(1, 3, figsize=(WIDTH, 2.6))
    ax_j, ax_l, ax_a = axes
    if run.jitter:
        j = np.asarray(run.jitter) * 1e3
        top = max(float(j.max()), 1e-3)
        bins = np.linspace(0.0, top * 1.05, 40)
        for k, (label, colour) in enumerate(
            (("p50", LIMB_COLOURS[2]), ("p99", LIMB_COLOURS[0]), ("max", LIMB_COLOURS[1]))
        ):
            ax_j.hist(j[:, k], bins=bins, histtype="step", color=colour, label=label, lw=1.0)
        ax_j.set_yscale("log")
        ax_j.set_xlabel("period error (ms)")
        ax_j.set_ylabel("state messages")
        ax_j.legend(frameon=False)
    else:
        _no_data(ax_j, "no loop statistics")
    ax_j.set_title("control-loop jitter (per window)")
    if run.echo_latency:
        lat = np.asarray(run.echo_latency) * 1e3
        ax_l.hist(lat, bins=40, color=LIMB_COLOURS[0], alpha=0.8)
        ax_l.axvline(float(np.median(lat)), color="k", lw=0.8, ls="--")
        ax_l.set_xlabel("intent -> echoing state (ms)")
        ax_l.set_ylabel("intents")
    else:
        _no_data(ax_l, "no echoed intents")
    ax_l.set_title("command latency")
    if run.intent_age:
        age = np.asarray(run.intent_age) * 1e3
        ax_a.hist(age, bins=40, color=LIMB_COLOURS[2], alpha=0.8)
        ax_a.set_xlabel("intent age at the edge (ms)")
    else:
        _no_data(ax_a, "no intent ages")
    ax_a.set_title("age of the applied intent")
    return fig


def fig_maps(run: RunData, plt: Any) -> Any:
    fig, axes = plt.subplots(3, 1, figsize=(WIDTH, 4.6), sharex=True)
    ax_rate, ax_size, ax_near = axes
    if run.map_t:
        t = np.asarray(run.map_t)
        edges = np.arange(0.0, max(float(t.max()), 1.0) + 1.0, 1.0)
        counts, _ = np.histogram(t, bins=edges)
        ax_rate.step(edges[:-1], counts, where="post", color=LIMB_COLOURS[0])
        ax_rate.set_ylabel("maps/s")
        ax_size.plot(t, np.asarray(run.map_bytes) / 1e3, ".", ms=1.5, color=LIMB_COLOURS[1])
        ax_size.set_ylabel("size (kB)")
        near = np.asarray(run.nearest)
        if np.isfinite(near).any():
            ax_near.plot(t, near, ".", ms=1.5, color=LIMB_COLOURS[2])
            ax_near.set_ylabel("nearest (m)")
        else:
            _no_data(ax_near, "no obstacle distances in the map headers", shared_x=True)
        ax_near.set_xlabel("time (s)")
    else:
        for ax in axes:
            _no_data(ax, "no disparity maps recorded", shared_x=True)
    fig.suptitle("Disparity maps: rate, size, nearest obstacle")
    fig.align_ylabels(axes)
    return fig


_DRAW: Final = {
    "pressures.png": fig_pressures,
    "gait.png": fig_gait,
    "path.png": fig_path,
    "timing.png": fig_timing,
    "maps.png": fig_maps,
}


def write_report(recording: str | Path, out_dir: str | Path, *, progress: Any = None) -> list[Path]:
    """Read ``recording`` and write every figure and ``index.md`` into ``out_dir``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = load_run(recording, progress=progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    style: Any = _style()
    with plt.rc_context(style):
        for name in FIGURES:
            fig = _DRAW[name](run, plt)
            try:
                fig.tight_layout()
                path = out / name
                fig.savefig(path, dpi=DPI)
                written.append(path)
            finally:
                plt.close(fig)
    index = out / "index.md"
    index.write_text(_index(run, Path(recording).name))
    (out / "summary.json").write_text(json.dumps(dict(summary_figures(run)), indent=1) + "\n")
    return [*written, index, out / "summary.json"]


def _index(run: RunData, name: str) -> str:
    captions = {
        "pressures.png": "The 12 commanded pressures, one panel per physical limb (dashed verticals: topples).",
        "gait.png": "Stick input, gait mode and the limb-tip radii rho3, rho4 over time.",
        "path.png": "Path and heading seen from above, coloured by time; X marks a topple (old -> new top limb).",
        "timing.png": "Control-loop jitter of the edge (windowed p50/p99/max per state), command latency "
        "(recorder receipt of an intent to the first state echoing it: includes up to one state "
        "period) and the edge-side age of the intent in use.",
        "maps.png": "Disparity maps per second, their size and the nearest obstacle from their headers.",
    }
    lines = [f"# Session report: {name}", "", "| | |", "| --- | --- |"]
    lines += [f"| {label} | {value} |" for label, value in summary_figures(run)]
    lines += [""]
    topics = sorted(run.counts.items())
    if topics:
        lines += ["| topic | messages |", "| --- | ---: |"] + [f"| `{k}` | {n} |" for k, n in topics] + [""]
    for fig in FIGURES:
        lines += [f"## {fig[:-4]}", "", f"![{fig[:-4]}]({fig})", "", captions[fig], ""]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Entry point of ``tetra report run.mcap -o report/``."""
    parser = argparse.ArgumentParser(prog="tetra report", description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="MCAP file written by tetra record / --record")
    parser.add_argument("-o", "--output", type=Path, help="directory for the figures and index.md")
    parser.add_argument(
        "--foxglove",
        type=Path,
        metavar="OUT.mcap",
        help="instead of figures: write the live bridge's Foxglove channels (3D scene, depth images, "
        "plots) computed from the recording to a new MCAP file (docs/foxglove.md)",
    )
    parser.add_argument("--overwrite", action="store_true", help="with --foxglove: replace an existing file")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--contact-sheet",
        type=Path,
        metavar="FILE.png",
        help="also write a contact sheet: recorded camera frames beside the depth map of each frame",
    )
    args = parser.parse_args(argv)
    if (args.output is None) == (args.foxglove is None):
        parser.error("give -o DIR for the figures or --foxglove OUT.mcap")
    try:
        from recording import Progress, RecordingError
    except ImportError as exc:
        print(f"tetra report: {exc}", file=sys.stderr)
        return 2
    if not args.recording.is_file():
        print(f"tetra report: {args.recording}: no such recording", file=sys.stderr)
        return 2
    progress = Progress(f"reading {args.recording.name}", enabled=not args.quiet)
    if args.foxglove is not None:
        return _export_main(args, progress)
    try:
        paths = write_report(args.recording, args.output, progress=progress)
    except RecordingError as exc:  # not a recording: refused, as tetra replay refuses it
        progress.close()
        print(f"tetra report: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        progress.close()
        print(f"tetra report: {exc}", file=sys.stderr)
        return 1
    except ImportError as exc:
        progress.close()
        print(f"tetra report: needs matplotlib and mcap (pip install 'tetra-teleop[record]'): {exc}", file=sys.stderr)
        return 2
    progress.close()
    if args.contact_sheet is not None:
        from console.contact_sheet import write_contact_sheet

        try:
            paths.append(write_contact_sheet(args.recording, args.contact_sheet))
        except (RecordingError, OSError, ValueError) as exc:
            print(f"tetra report: no contact sheet: {exc}", file=sys.stderr)
            return 1
    print(
        f"tetra report: wrote {len(paths)} files to {args.output}/ (open {args.output / 'index.md'})", file=sys.stderr
    )
    return 0


def _export_main(args: Any, progress: Any) -> int:
    """``tetra report run.mcap --foxglove OUT.mcap`` (viewer/export.py)."""
    from recording import RecordingError

    try:
        from viewer.export import export_foxglove

        result = export_foxglove(args.recording, args.foxglove, overwrite=args.overwrite, progress=progress)
    except RecordingError as exc:  # not a recording: refused, as tetra replay refuses it
        progress.close()
        print(f"tetra report: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the output exists (without --overwrite), or cannot be written
        progress.close()
        print(f"tetra report: {args.foxglove}: {exc}", file=sys.stderr)
        return 1
    except ImportError as exc:
        progress.close()
        print(
            f"tetra report: --foxglove needs foxglove-sdk (pip install 'tetra-teleop[foxglove]'): {exc}",
            file=sys.stderr,
        )
        return 2
    progress.close()
    s = result.stats
    print(
        f"tetra report: wrote {args.foxglove} ({s.states} states, {s.maps} maps, {s.images} images, {s.poses} "
        f"poses, {s.intents} intents; {s.errors} unusable) - open it in Foxglove with deploy/foxglove/tetra.json",
        file=sys.stderr,
    )
    return 0
