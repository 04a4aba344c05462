"""Command latency on loopback, console put -> the regulator write that applies it; and the edge's peak RSS.

Latency: the edge service runs in this process (lag regulator model, the control loop at ``--rate``); a
console in a child process puts intents at 50 Hz over Zenoh (tcp/127.0.0.1) and reports the monotonic
time of each put (CLOCK_MONOTONIC is one clock for every process on the machine). A hook after each
tick's regulator write records which intent the tick applied; an intent's latency is the time from its
put to the end of the first write that used it. Goal (issue 3): p99 <= one control period + 2 ms.

Peak RSS: ``tetra edge`` as its own process (lag regulators, no camera) driven by the console for
``--seconds``; VmHWM from /proc/<pid>/status before SIGTERM.

Run:  .venv/bin/python bench/bench_command_latency.py [--seconds 10] [--rate 100] [--realtime 0]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_control_loop import console_process, edge_config, free_port

from robot_edge.control_loop import TickReport
from robot_edge.service import EdgeService

ROOT = Path(__file__).resolve().parents[1]


def latency(rate: float, seconds: float, realtime: int, process_priority: int) -> dict[str, Any]:
    port = free_port()
    service = EdgeService(
        edge_config(port, rate, seconds, realtime_priority=realtime, process_priority=process_priority)
    )
    service.start()
    loop = service.loop
    assert loop is not None
    applied: list[tuple[float, int]] = []
    lock = threading.Lock()

    def hook(_: TickReport) -> None:
        done = time.monotonic()  # the tick's regulator write has returned
        if loop.active is not None and not loop.watchdog_tripped:
            with lock:
                applied.append((done, loop.active.seq))

    loop.tick_hook = hook
    console = console_process(port, seconds)
    out, _ = console.communicate(timeout=seconds + 60)
    service.stop()
    puts = {int(k): v for k, v in json.loads(out).items()}
    first_applied: dict[int, float] = {}
    for t, seq in applied:
        first_applied.setdefault(seq, t)
    lat = np.array([first_applied[s] - puts[s] for s in first_applied if s in puts])
    lat = lat[len(lat) // 10 :]  # drop the first tenth: connection set-up
    return {
        "rate": rate,
        "n": len(lat),
        "sent": len(puts),
        "p50_ms": float(np.percentile(lat, 50)) * 1e3,
        "p99_ms": float(np.percentile(lat, 99)) * 1e3,
        "max_ms": float(lat.max()) * 1e3,
        "goal_ms": (1.0 / rate + 0.002) * 1e3,
    }


def peak_rss(seconds: float) -> float:
    """MB: VmHWM of a `tetra edge` process driven for ``seconds``."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "robot.toml"
        config.write_text(
            'robot_id = "bench1"\n'
            f'[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\nmulticast_scouting = false\ngossip_scouting = false\n'
            '[regulator]\ndriver = "lag"\n'
        )
        edge = subprocess.Popen(
            [sys.executable, "-m", "tetra", "edge", "--config", str(config), "--log-level", "WARNING"], cwd=ROOT
        )
        try:
            time.sleep(2.0)
            console = console_process(port, seconds)
            console.communicate(timeout=seconds + 60)
            status = Path(f"/proc/{edge.pid}/status").read_text()
            hwm = next(line for line in status.splitlines() if line.startswith("VmHWM"))
            edge.send_signal(signal.SIGTERM)
            edge.wait(timeout=30)
        finally:
            if edge.poll() is None:
                edge.kill()
        return int(hwm.split()[1]) / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, nargs="+", default=[100.0, 500.0])
    parser.add_argument("--realtime", type=int, default=0, help="SCHED_FIFO priority of the control thread")
    parser.add_argument(
        "--process-priority", type=int, default=0, help="SCHED_FIFO priority of the edge's other threads (0: off)"
    )
    args = parser.parse_args()
    print(
        f"# command latency, console put -> regulator write, 50 Hz intents, SCHED_FIFO control "
        f"{args.realtime or 'off'}, other threads {args.process_priority or 'off'}"
    )
    print("| control rate (Hz) | intents | p50 (ms) | p99 (ms) | max (ms) | goal p99 (ms) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for rate in args.rate:
        r = latency(rate, args.seconds, args.realtime, args.process_priority)
        print(
            f"| {rate:.0f} | {r['n']} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['max_ms']:.2f} | "
            f"{r['goal_ms']:.1f} |"
        )
    print(
        f"\npeak RSS of `tetra edge` (lag regulators, no camera, driven {args.seconds:g} s): "
        f"{peak_rss(args.seconds):.0f} MB"
    )
    print("reproduce: .venv/bin/python bench/bench_command_latency.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
