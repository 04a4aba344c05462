"""The vision pipeline over a sustained real-time replay: per-stage times, fps, CPU, bytes, end-to-end latency.

The replay camera driver delivers merged 640x240 frames (320x240 per eye) at 60 fps in real time (``realtime``:
frames a slow pipeline misses are dropped, as a live camera's would be), looping over a folder of synthetic
textured scenes of the robot's view (the floor seen by the pitched camera, boxes approaching; ``--flat-scenes``:
the older fronto-parallel layers) with moving obstacles (``preload``: decoded once, then served from memory, as
a USB camera's driver thread hands over decoded frames; the first pass's PNG decoding counts as grab). The
VisionWorker runs its own thread and publishes every map on Zenoh (a publisher with CongestionControl.DROP) from
one session; a second session in this process, connected to the first over tcp/127.0.0.1 (multicast scouting
off), subscribes, and a consumer thread decodes each map as the console would. Latency is capture time ->
decoded on the console side (one clock: same process).

Figures: per-stage medians and p95 (grab = time spent waiting in camera.read), pipeline (split..publish)
median and p95, sustained fps, camera drops, process CPU share (of one core; includes the Zenoh threads and
the console-side decoding), bytes per map, latency p50/p99.

    .venv/bin/python bench/bench_vision.py                      # 30 s, the configured defaults
    .venv/bin/python bench/bench_vision.py --seconds 10 --matcher sgbm --threads 2
    nice -n 10 .venv/bin/python bench/bench_vision.py --floor-ab --seconds 30   # floor removal's added cost
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import resource
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from common.mapcodec import decode_map  # noqa: E402
from robot_edge.camera.replay import ReplayCamera  # noqa: E402
from robot_edge.vision import pipeline  # noqa: E402
from robot_edge.vision.calibration import StereoCalibration  # noqa: E402
from robot_edge.vision.config import VisionConfig  # noqa: E402
from robot_edge.vision.synthetic import obstacle_scene  # noqa: E402


def floor_scenes(n: int) -> list[np.ndarray]:
    """``n`` merged BGR frames of the robot's view: the floor seen by the camera at rest (the pose the worker
    predicts without a limb-shape holder), a box approaching down the middle and a taller one to the side."""
    from common.config import RobotConfig
    from robot_edge.vision.floor import CameraMount, LimbShape, camera_pose
    from robot_edge.vision.synthetic import floor_scene

    pose = camera_pose(RobotConfig(), LimbShape(0.0, (0.0,) * 4, (0.0,) * 4), CameraMount())
    assert pose is not None
    out = []
    for i in range(n):
        t = i / n
        boxes = ((1.4 - 0.7 * t, -0.1, 0.1, 0.12), (1.1, 0.25 - 0.2 * t, 0.45 - 0.2 * t, 0.3))
        out.append(floor_scene(pose.normal, pose.height_m, 178.0, 0.06, boxes=boxes, seed=i % 7).merged(bgr=True))
    return out


def floor_ab(args: argparse.Namespace, section: dict[str, object], folder: Path) -> int:
    """The added cost of floor removal: the same real-time replay through a worker with and without it, in
    alternating segments of one run (so that the machine's load affects both alike)."""
    segments = max(2, args.segments) // 2 * 2
    times: dict[bool, list[float]] = {True: [], False: []}
    floor_ms: list[float] = []
    pipeline._HISTORY = 1_000_000
    load0 = os.getloadavg()[0]
    for k in range(segments):
        on = k % 2 == 0
        camera = ReplayCamera(str(folder), realtime=True, loop=True, fps=args.fps, preload=True)
        camera.connect()
        worker = pipeline.VisionWorker(camera, {**section, "floor_removal": on}, lambda _b: None)
        worker.start()
        time.sleep(args.seconds / segments)
        worker.stop()
        camera.close()
        if not worker._total_ms:
            print(f"segment {k}: no frame processed ({worker.status()['last_error']})", file=sys.stderr)
        with worker._lock:
            times[on].extend(list(worker._total_ms)[5:])  # the first frames build the maps and grids
            if on:
                floor_ms.extend(list(worker._stage_ms["floor"])[5:])
    load1 = os.getloadavg()[0]
    on, off = statistics.median(times[True]), statistics.median(times[False])
    print(
        f"# floor removal A/B, {args.seconds:.0f} s real-time replay at {args.fps:.0f} fps in {segments} "
        f"alternating segments, 320x240 per eye (floor scenes with boxes)"
    )
    print("| pipeline (split..publish) | with floor removal | without | added |")
    print("| --- | ---: | ---: | ---: |")
    print(f"| median ms | {on:.3f} | {off:.3f} | {on - off:+.3f} |")
    print(f"| p95 ms | {pct(times[True], 95):.3f} | {pct(times[False], 95):.3f} | |")
    print(f"| frames | {len(times[True])} | {len(times[False])} | |")
    print(f"\nfloor stage alone: median {statistics.median(floor_ms):.3f} ms, p95 {pct(floor_ms, 95):.3f} ms")
    print(f"machine: {os.cpu_count()} cores, 1-min load average {load0:.2f} at start, {load1:.2f} at end")
    print(
        f"\nreproduce: nice -n 10 .venv/bin/python bench/bench_vision.py --floor-ab --seconds {args.seconds:g} "
        f"--segments {segments}"
    )
    return 0


def floor_ab_cpu(args: argparse.Namespace, section: dict[str, object], frames: list[np.ndarray]) -> int:
    """The same comparison in CPU time of the calling thread (time.thread_time), frame by frame, one band:
    on a machine whose cores are taken by other processes the wall-clock figures mostly measure the waiting;
    CPU time measures the work."""
    from robot_edge.camera.base import Frame

    cfg = {**section, "match_bands": 1}
    workers = {on: pipeline.VisionWorker(ReplayCamera(os.devnull), {**cfg, "floor_removal": on}, lambda _b: None)
               for on in (True, False)}  # fmt: skip
    cpu: dict[bool, list[float]] = {True: [], False: []}
    load0 = os.getloadavg()[0]
    for rep in range(args.repeats):
        for on in (True, False) if rep % 2 == 0 else (False, True):
            for i, image in enumerate(frames):
                t0 = time.thread_time()
                workers[on].process(Frame(image, time.monotonic(), i, 0))
                cpu[on].append((time.thread_time() - t0) * 1e3)
    on, off = statistics.median(cpu[True]), statistics.median(cpu[False])
    floor = statistics.median(list(workers[True]._stage_ms["floor"]))
    print(
        f"# floor removal A/B in CPU time per frame ({args.repeats} alternating passes over {len(frames)} floor "
        f"scenes, one thread; 1-min load {load0:.1f} -> {os.getloadavg()[0]:.1f})"
    )
    print("| CPU ms per frame (split..publish) | with floor removal | without | added |")
    print("| --- | ---: | ---: | ---: |")
    print(f"| median | {on:.3f} | {off:.3f} | {on - off:+.3f} ({100 * (on - off) / off:+.0f} %) |")
    print(f"| p95 | {pct(cpu[True], 95):.3f} | {pct(cpu[False], 95):.3f} | |")
    print(f"\nfloor stage wall time (median, same run): {floor:.3f} ms")
    print(f"\nreproduce: nice -n 10 .venv/bin/python bench/bench_vision.py --floor-ab --cpu --repeats {args.repeats}")
    return 0


def scenes(n: int) -> list[np.ndarray]:
    """``n`` merged BGR frames: a box approaching and sliding, a second one crossing, a ground plane."""
    out = []
    for i in range(n):
        t = i / n
        near = 14 + 30 * t
        boxes = ((int(60 + 140 * t), 60, int(50 + 40 * t), int(60 + 50 * t), near),
                 (int(250 - 180 * t), 130, 40, 40, 22.0))  # fmt: skip
        out.append(obstacle_scene(seed=i % 7, boxes=boxes, plain_box=i % 5 == 0).merged(bgr=True))
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def zenoh_conf(listen: str | None = None, connect: str | None = None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps([connect]))
    return conf


def thread_cpu_s(native_id: int | None) -> float:
    """CPU seconds (user + system) one thread of this process has used, from /proc (0 where unavailable)."""
    if native_id is None:
        return 0.0
    try:
        fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--fps", type=float, default=60.0)
    parser.add_argument("--matcher", default=None, help="bm | sgbm (default: the configured one)")
    parser.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: vision.num_threads)")
    parser.add_argument("--codec", default=None)
    parser.add_argument("--scale", type=int, default=None, help="map disparity scale, codes per px")
    parser.add_argument("--scenes", type=int, default=60)
    parser.add_argument(
        "--flat-scenes",
        action="store_true",
        help="the older fronto-parallel scenes instead of the robot's view of the floor",
    )
    parser.add_argument(
        "--floor-ab",
        action="store_true",
        help="measure the added cost of floor removal (with/without, alternating segments)",
    )
    parser.add_argument("--segments", type=int, default=6, help="--floor-ab: alternating segments")
    parser.add_argument("--cpu", action="store_true", help="--floor-ab: in CPU time, frame by frame")
    parser.add_argument("--repeats", type=int, default=6, help="--floor-ab --cpu: alternating passes")
    parser.add_argument("--calibration", help="calibration file (default: ideal, with the remap still applied)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="another [vision] key, e.g. --set uniqueness_ratio=0 (value parsed as JSON)")  # fmt: skip
    args = parser.parse_args()

    section: dict[str, object] = {}
    for key, value in (("matcher", args.matcher), ("num_threads", args.threads), ("codec", args.codec),
                       ("map_scale", args.scale), ("calibration", args.calibration)):  # fmt: skip
        if value is not None:
            section[key] = value
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            section[key] = json.loads(value)
        except json.JSONDecodeError:
            section[key] = value
    config = VisionConfig.from_mapping(section)
    folder = tempfile.TemporaryDirectory(prefix="bench_vision_")
    if "calibration" not in section:
        # The scenes are already rectified, so their true calibration is ideal, and an ideal calibration skips
        # remapping altogether. A vanishing distortion term makes the pipeline build and apply its remap maps as
        # it does for a real camera (same cost), while leaving the images as they are.
        ideal = StereoCalibration.ideal(320, 240, 178.0, 0.06)
        d1 = ideal.D1.copy()
        d1[0, 0] = 1e-12
        cal_path = Path(folder.name) / "calibration.yaml"
        dataclasses.replace(ideal, D1=d1, source="bench").save(cal_path)
        section["calibration"] = str(cal_path)
    images = scenes(args.scenes) if args.flat_scenes else floor_scenes(args.scenes)
    if args.floor_ab and args.cpu:
        try:
            return floor_ab_cpu(args, section, images)
        finally:
            folder.cleanup()
    for i, image in enumerate(images):
        cv2.imwrite(str(Path(folder.name) / f"frame{i:04d}.png"), image)
    if args.floor_ab:
        try:
            return floor_ab(args, section, Path(folder.name))
        finally:
            folder.cleanup()
    pipeline._HISTORY = 1_000_000  # keep every frame's stage times for this run

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    received: collections.deque[bytes] = collections.deque()
    got = threading.Event()
    latencies: list[float] = []
    decode_ms: list[float] = []
    decoded = 0
    stop = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:  # never blocks: store and return
        received.append(sample.payload.to_bytes())
        got.set()

    def consumer() -> None:
        nonlocal decoded
        while not stop.is_set() or received:
            if not received:
                got.wait(0.1)
                got.clear()
                continue
            message = received.popleft()
            t0 = time.perf_counter()
            header, _ = decode_map(message)
            decode_ms.append((time.perf_counter() - t0) * 1e3)
            latencies.append((time.monotonic() - header.capture_time) * 1e3)
            decoded += 1

    with zenoh.open(zenoh_conf(listen=endpoint)) as edge, zenoh.open(zenoh_conf(connect=endpoint)) as console:
        sub = console.declare_subscriber("bench/disparity", on_sample)
        pub = edge.declare_publisher("bench/disparity", congestion_control=zenoh.CongestionControl.DROP)
        time.sleep(0.5)  # let the sessions connect and the subscription propagate
        worker_thread = threading.Thread(target=consumer, daemon=True)
        worker_thread.start()
        camera = ReplayCamera(folder.name, realtime=True, loop=True, fps=args.fps, preload=True)
        camera.connect()
        worker = pipeline.VisionWorker(camera, section, lambda b: pub.put(b))
        load0 = os.getloadavg()[0]
        ru0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
        worker.start()
        tid = worker._thread.native_id if worker._thread is not None else None
        time.sleep(args.seconds)
        worker_cpu = thread_cpu_s(tid)
        worker.stop()
        wall = time.monotonic() - t0
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
        time.sleep(0.3)
        stop.set()
        worker_thread.join(2.0)
        camera.close()
        sub.undeclare()
        pub.undeclare()

    w = worker
    with w._lock:
        stage = {s: list(v) for s, v in w._stage_ms.items()}
        total = list(w._total_ms)
        cpu_ms = list(w._cpu_ms)
        sizes = list(w._bytes)
    status = w.status()
    cpu = (ru1.ru_utime - ru0.ru_utime + ru1.ru_stime - ru0.ru_stime) / wall
    load1 = os.getloadavg()[0]
    published = status["published"]
    cam = camera.status()
    folder.cleanup()

    kind = "fronto-parallel" if args.flat_scenes else "floor"
    print(
        f"# vision pipeline, {args.seconds:.0f} s real-time replay at {args.fps:.0f} fps, 320x240 per eye, "
        f"{kind} scenes, floor removal {'on' if config.floor_removal else 'off'}"
    )
    block = config.sgbm_block_size if config.matcher == "sgbm" else config.block_size
    print(f"calibration: {status['calibration']} (rectifier remaps: {not w._rectifiers[(320, 240)][0].identity})")
    print(f"matcher {config.matcher} (block {block}, {config.num_disparities} disparities), codec "
          f"{config.codec} scale {config.map_scale}, cv2.setNumThreads({config.num_threads}) -> "
          f"cv2.getNumThreads() = {cv2.getNumThreads()}, OpenCV {cv2.__version__}")  # fmt: skip
    print()
    print("| stage | median ms | p95 ms |")
    print("| --- | ---: | ---: |")
    for s in pipeline.STAGES:
        print(f"| {s} | {statistics.median(stage[s]):.3f} | {pct(stage[s], 95):.3f} |")
    print(f"| pipeline (split..publish) | {statistics.median(total):.3f} | {pct(total, 95):.3f} |")
    print(f"| pipeline CPU time of the worker thread | {statistics.median(cpu_ms):.3f} | {pct(cpu_ms, 95):.3f} |")
    print()
    print(
        f"sustained: {published / wall:.1f} maps/s published over {wall:.1f} s ({published} maps); camera drops "
        f"{cam['drops']} of {cam['position']} frames ({100 * cam['drops'] / max(1, cam['position']):.2f} %)"
    )
    print(
        f"CPU: vision worker thread {100 * worker_cpu / wall:.1f} % of one core; whole process {100 * cpu:.1f} % "
        "(pipeline, camera, Zenoh both sides, console-side decode)"
    )
    print(
        f"machine: {os.cpu_count()} cores, 1-min load average {load0:.2f} at start, {load1:.2f} at end "
        "(other processes compete for the cores when it exceeds about 1)"
    )
    print(f"bytes per map: mean {np.mean(sizes):,.0f}, median {np.median(sizes):,.0f}, max {np.max(sizes):,.0f} "
          f"(raw 16-bit 153,600: {153600 / np.mean(sizes):.1f}x smaller)")  # fmt: skip
    print(f"console decode: median {statistics.median(decode_ms):.3f} ms, p99 {pct(decode_ms, 99):.3f} ms; "
          f"{decoded} of {published} maps received")  # fmt: skip
    print(f"latency capture -> console-decoded over loopback Zenoh: p50 {pct(latencies, 50):.2f} ms, "
          f"p99 {pct(latencies, 99):.2f} ms, max {max(latencies):.2f} ms")  # fmt: skip
    options = (("matcher", args.matcher), ("threads", args.threads), ("codec", args.codec), ("scale", args.scale))
    extra = " ".join([f"--{k} {v}" for k, v in options if v is not None] + [f"--set {item}" for item in args.set])
    print(f"\nreproduce: .venv/bin/python bench/bench_vision.py --seconds {args.seconds:g} {extra}".rstrip())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
