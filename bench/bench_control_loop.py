"""Control-loop jitter of the edge service at 100, 500 and 1000 Hz under a comparable CPU load.

What runs, all in this one process, as on the robot PC:
- the edge service (EdgeService: Zenoh session, intent subscriber, state publisher, control thread) with
  the first-order lag regulator model;
- a console peer sending intents at 50 Hz, driving forward, in a *separate process* (as on the operator's
  laptop; in this process its thread would compete for the GIL, which no real console does);
- the load: the real vision pipeline (robot_edge.vision.pipeline.VisionWorker: rectify, StereoBM with
  block 21, depth, codec, publish on Zenoh with DROP) on synthetic 640x240 frames at 60 fps
  (``--load vision``), or a pure-Python busy thread that never releases the GIL voluntarily
  (``--load busy``, the worst case for a Python control loop), or nothing (``--load none``).

Figures: the period error |t_k - t_{k-1} - T| at p50/p99/max, the overrun rate (deadlines missed / ticks)
and the p99 work time of one tick. Goal (issue 3): 500 Hz with p99 <= 1 ms and overruns < 0.1 %.

Run:  .venv/bin/python bench/bench_control_loop.py [--seconds 10] [--rates 100 500 1000] [--load vision]
"""

from __future__ import annotations

import argparse
import json
import random
import resource
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from common import keys
from common.protocol import Intent, encode_intent
from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService

ROBOT = "bench1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def edge_config(port: int, rate: float, seconds: float, **edge: Any) -> EdgeConfig:
    return EdgeConfig.from_mapping(
        {
            "robot_id": ROBOT,
            "edge": {"control_rate": rate, "state_rate": 20.0, "stats_window": int(rate * seconds) + 10, **edge},
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
            "regulator": {"driver": "lag"},
        }
    )


class BenchConsole:
    """A console peer sending intents at ``rate`` Hz from its own thread; records each put's time by seq."""

    def __init__(self, port: int, console_id: str = "bench", rate: float = 50.0) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        self.session = zenoh.open(conf)
        self.token = self.session.liveliness().declare_token(keys.console_liveliness(ROBOT, console_id))
        self.pub = self.session.declare_publisher(
            keys.intent(ROBOT, console_id), express=True, priority=zenoh.Priority.INTERACTIVE_HIGH
        )
        self.id = console_id
        self.period = 1.0 / rate
        self.put_times: dict[int, float] = {}
        self.seq = 0
        self.epoch = random.randrange(2**32)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += self.period
            intent = Intent(
                seq=self.seq, sent=time.monotonic(), console_id=self.id, epoch=self.epoch, sigma_y=0.1, control="take"
            )
            payload = encode_intent(intent)
            self.put_times[self.seq] = time.monotonic()
            self.pub.put(payload)
            self.seq += 1
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.session.close()


class SyntheticCamera:
    """Frames of a synthetic obstacle scene at ``fps`` (a Camera for the vision worker)."""

    def __init__(self, fps: float = 60.0) -> None:
        from robot_edge.camera.base import Camera, Frame
        from robot_edge.vision.synthetic import obstacle_scene

        merged = obstacle_scene().merged(bgr=True)
        period = 1.0 / fps

        class _Cam(Camera):
            driver = "synthetic"

            def __init__(self) -> None:
                super().__init__()
                self.k = 0
                self.next_t = 0.0

            def _connect(self) -> None:
                self.next_t = time.monotonic()

            def _read(self, timeout: float) -> Frame | None:
                self.next_t += period
                delay = self.next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.k += 1
                return Frame(image=merged.copy(), capture_time=time.monotonic(), sequence=self.k, drops=0)

            def _close(self) -> None:
                pass

        self.camera = _Cam()


def console_process(port: int, seconds: float, rate: float = 50.0) -> subprocess.Popen[str]:
    """Start a BenchConsole in a child process for ``seconds``; it prints {seq: put time} as JSON at the end."""
    return subprocess.Popen(
        [sys.executable, __file__, "--console", str(port), "--seconds", str(seconds), "--intent-rate", str(rate)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )


def console_main(port: int, seconds: float, rate: float) -> int:
    console = BenchConsole(port, rate=rate)
    console.start()
    time.sleep(seconds)
    console.close()
    print(json.dumps(console.put_times))
    return 0


def start_load(kind: str, service: EdgeService, vision_bands: int = 1) -> tuple[Any, threading.Event]:
    stop = threading.Event()
    if kind == "vision":
        from robot_edge.vision.pipeline import VisionWorker

        camera = SyntheticCamera().camera
        camera.connect()
        assert service.transport is not None
        worker = VisionWorker(
            camera,
            {"matcher": "bm", "block_size": 21, "match_bands": vision_bands},
            service.transport.publish_disparity,
        )
        worker.start()
        return (worker, camera), stop
    if kind == "busy":

        def spin() -> None:
            x = 0
            while not stop.is_set():
                for i in range(1000):
                    x += i * i

        thread = threading.Thread(target=spin, daemon=True)
        thread.start()
        return thread, stop
    return None, stop


def stop_load(kind: str, handle: Any, stop: threading.Event) -> dict[str, Any]:
    stop.set()
    if kind == "vision":
        worker, camera = handle
        status = worker.status()
        worker.stop()
        camera.close()
        return {"vision_fps": status.get("fps")}
    if kind == "busy":
        handle.join()
    return {}


def run(rate: float, seconds: float, load: str, vision_bands: int = 1, **edge: Any) -> dict[str, Any]:
    port = free_port()
    service = EdgeService(edge_config(port, rate, seconds, **edge))
    service.start()
    assert service.loop is not None
    starts: list[float] = []
    service.loop.tick_hook = lambda report: starts.append(report.now)
    console = console_process(port, seconds + 3.0)
    handle, stop = start_load(load, service, vision_bands)
    deadline = time.monotonic() + 20
    while service.loop.safety_state != "running" and time.monotonic() < deadline:
        time.sleep(0.01)  # the console process starting and taking control
    time.sleep(1.0)  # warm-up: the gait ramping up
    service.loop.pacer.overruns = 0
    begin = len(starts)
    time.sleep(seconds)
    end = len(starts)
    overruns = service.loop.pacer.overruns
    extra = stop_load(load, handle, stop)
    stats = service.loop.pacer.stats()
    safety = service.loop.safety_state
    errors = list(service.loop.errors.items)
    console.communicate(timeout=60)
    service.stop()
    t = np.array(starts[begin:end])
    error = np.abs(np.diff(t) - 1.0 / rate)
    return {
        "rate": rate,
        "load": load,
        "ticks": len(t),
        "p50_us": float(np.percentile(error, 50)) * 1e6,
        "p99_us": float(np.percentile(error, 99)) * 1e6,
        "max_us": float(error.max()) * 1e6,
        "overrun_pct": 100.0 * overruns / max(1, len(t)),
        "work_p99_us": stats.work_p99 * 1e6,
        "safety": safety,
        "errors": errors,
        **extra,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 500.0, 1000.0])
    parser.add_argument("--load", choices=["vision", "busy", "none"], default="vision")
    parser.add_argument("--vision-bands", type=int, default=1, help="vision.match_bands of the vision load")
    parser.add_argument("--spin-margin", type=float, default=None, help="s; override edge.spin_margin")
    parser.add_argument(
        "--realtime",
        type=int,
        default=0,
        help="edge.realtime_priority: SCHED_FIFO priority of the control thread (0: normal)",
    )
    parser.add_argument("--console", type=int, default=None, help=argparse.SUPPRESS)  # child mode: the console
    parser.add_argument("--intent-rate", type=float, default=50.0, help=argparse.SUPPRESS)
    parser.add_argument(
        "--process-priority",
        type=int,
        default=0,
        help="edge.process_priority: SCHED_FIFO priority of the edge's other threads (0: off)",
    )
    args = parser.parse_args()
    if args.console is not None:
        return console_main(args.console, args.seconds, args.intent_rate)
    edge: dict[str, Any] = {"realtime_priority": args.realtime, "process_priority": args.process_priority}
    if args.spin_margin is not None:
        edge["spin_margin"] = args.spin_margin
    print(
        f"# control-loop jitter, load={args.load}, {args.seconds:g} s per rate, 50 Hz intents over Zenoh, "
        f"SCHED_FIFO control {args.realtime or 'off'}, other threads {args.process_priority or 'off'}"
        + (f", vision match_bands {args.vision_bands}" if args.load == "vision" else "")
    )
    print(
        "| rate (Hz) | ticks | period error p50 (us) | p99 (us) | max (us) | overruns (%) | tick work p99 (us) |"
        " vision fps |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for rate in args.rates:
        r = run(rate, args.seconds, args.load, args.vision_bands, **edge)
        fps = r.get("vision_fps")
        print(
            f"| {rate:.0f} | {r['ticks']} | {r['p50_us']:.0f} | {r['p99_us']:.0f} | {r['max_us']:.0f} | "
            f"{r['overrun_pct']:.3f} | {r['work_p99_us']:.0f} | {'' if fps is None else f'{fps:.1f}'} |"
        )
        assert r["safety"] == "running", r  # the console really drove the robot the whole time
        for error in r["errors"]:
            print(f"  note: {error}")
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of this process (edge + load): {rss_mb:.0f} MB")
    print("reproduce: .venv/bin/python bench/bench_control_loop.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
