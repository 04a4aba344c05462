"""The camera feed (issue 12): encode time and bytes per codec, capture -> console-decoded latency, the map's
latency with and without the feed in the same run, and the console's CPU drawing camera + depth.

Frames: the simulated robot's own camera (MuJoCo, obstacle-course world) rendered while it crawls forward, so
every frame differs (``sim_frames``; the merged 640x240 BGR frame the sim camera driver delivers), and the nine
real stereo pairs of ../shared/data/stereo-chessboard (grey, each eye shrunk to 320x240) as real camera content.

    MUJOCO_GL=egl .venv/bin/python bench/bench_image_feed.py codecs            # encode/decode ms, bytes
    MUJOCO_GL=egl .venv/bin/python bench/bench_image_feed.py pipeline          # latency, map with/without feed
    MUJOCO_GL=egl .venv/bin/python bench/bench_image_feed.py console           # console CPU
    MUJOCO_GL=egl .venv/bin/python bench/bench_image_feed.py adapt             # adaptation on a thin link
    MUJOCO_GL=egl .venv/bin/python bench/bench_image_feed.py all

``pipeline``: a ReplayCamera serves the rendered frames in real time at 60 fps (the paper's camera rate) to the
real VisionWorker with an ImageFeed at 15 Hz; maps and images go out on Zenoh (session A, DROP, the edge's
encodings and priorities) to session B over tcp/127.0.0.1 (scouting off), whose consumer thread decodes each map
(common.mapcodec) and each image (Pillow, as the console does). Latency is decoded - capture (one process, one
monotonic clock). The run alternates segments with the feed on and off (``--segments`` pairs of ``--segment``
seconds) so both conditions see the same machine load; figures are per condition over all its segments.

``console``: the real TetraConsole, headless (Textual's test driver: the compositor renders every frame, the
output is discarded), fed by an in-process link with a new map and a new image (decoded by the console's own
ImageReceiver) at 15 Hz each, side by side; CPU is ``time.process_time`` of this process over the window, against
a baseline in the same run drawing the depth map alone at 15 Hz.

``adapt``: the real ImageFeed and the console's real ImageReceiver, joined by a model of a thin link in simulated
time: a token bucket (``--capacity`` bytes/s for the image stream, what the maps leave; 0.25 s of burst) that drops
what does not fit, as Zenoh's DROP does on a full link. The camera gives 60 frames/s; the console reports once a
second and the edge adapts. The capacity falls to ``--squeeze`` for the middle third of the run, then recovers;
printed per 5 s: images delivered per second, bytes per second, the quality and rate sent, the loss reported.
"""

from __future__ import annotations

import argparse
import asyncio
import io
import statistics
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from common.mapcodec import decode_map, encode_map  # noqa: E402

CHESSBOARD = ROOT.parent / "shared" / "data" / "stereo-chessboard"


def sim_frames(n: int, seconds: float = 6.0) -> list[np.ndarray]:
    """``n`` merged BGR frames from the simulated robot's camera while it crawls forward for ``seconds``."""
    from common.config import RobotConfig
    from common.gait import GaitCommand, GaitCore
    from robot_edge.sim.camera import StereoRenderer
    from robot_edge.sim.config import SimConfig
    from robot_edge.sim.simulation import Simulation

    robot = RobotConfig()
    sim = Simulation(robot, SimConfig(world="obstacle_course"), threaded=False)
    renderer = StereoRenderer(sim)
    core = GaitCore(robot)
    state = core.initial_state()
    command = GaitCommand(sigma_x=0.03, sigma_y=0.1)
    dt = 0.02
    frames = []
    per_frame = max(1, round(seconds / n / dt))
    for _ in range(n):
        for _ in range(per_frame):
            state, out = core.step(state, command, dt)
            sim.set_pressures(out.pressures)
            sim.run_for(dt)
        frames.append(renderer.merged_bgr())
    renderer.close()
    return frames


def chessboard_frames() -> list[np.ndarray]:
    """The real pairs, each eye 320x240 grey, merged side by side (empty if ../shared is absent)."""
    out = []
    for left in sorted(CHESSBOARD.glob("left*.jpg")):
        right = left.with_name(left.name.replace("left", "right"))
        eyes = [cv2.resize(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), (320, 240), interpolation=cv2.INTER_AREA)
                for p in (left, right)]  # fmt: skip
        out.append(np.hstack(eyes))
    return out


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


# -- codecs ----------------------------------------------------------------------------------------------------
def bench_codecs(frames: dict[str, list[np.ndarray]], repeats: int) -> None:
    from PIL import Image

    from robot_edge.vision.image_feed import encode_image

    cv2.setNumThreads(1)  # as the vision worker sets it
    settings = [("jpeg", q) for q in (40, 50, 60, 70, 80, 90)] + [("webp", q) for q in (40, 60, 80)] + \
        [("png", 1), ("png", 3)]  # fmt: skip
    # baseline on the same machine, same minute: the map codec's encode of a 320x240 map (docs: ~0.5 ms quiet)
    d16 = np.full((240, 320), 16 * 20, np.int16)
    d16[60:180, 100:220] = 16 * 40
    t = []
    for _ in range(repeats * 4):
        t0 = time.perf_counter()
        encode_map(d16, sequence=1, capture_time=0.0, focal_px=178.0, baseline_m=0.06, min_disparity=0,
                   num_disparities=64)  # fmt: skip
        t.append((time.perf_counter() - t0) * 1e3)
    print(f"baseline: map encode (zstd, 320x240) median {statistics.median(t):.3f} ms in this run")
    print(f"{'content':<12} {'codec':<6} {'q':>3} {'encode ms p50':>13} {'p95':>6} {'bytes p50':>9} {'min':>6} "
          f"{'max':>6} {'decode ms (Pillow)':>18}")  # fmt: skip
    for name, merged in frames.items():
        lefts = [np.ascontiguousarray(f[:, : f.shape[1] // 2]) for f in merged]
        for codec, quality in settings:
            enc, sizes, dec = [], [], []
            for _ in range(repeats):
                for left in lefts:
                    t0 = time.perf_counter()
                    data = encode_image(left, codec, quality)
                    enc.append((time.perf_counter() - t0) * 1e3)
                    sizes.append(len(data))
            for left in lefts:
                data = encode_image(left, codec, quality)
                t0 = time.perf_counter()
                with Image.open(io.BytesIO(data)) as im:
                    np.asarray(im.convert("RGB"))
                dec.append((time.perf_counter() - t0) * 1e3)
            print(
                f"{name:<12} {codec:<6} {quality:>3} {statistics.median(enc):>13.3f} {pct(enc, 95):>6.2f} "
                f"{statistics.median(sizes):>9.0f} {min(sizes):>6} {max(sizes):>6} {statistics.median(dec):>18.3f}"
            )


# -- pipeline: latency, map with and without the feed -----------------------------------------------------------
def bench_pipeline(frames: list[np.ndarray], segment: float, segments: int, rate: float, quality: int) -> None:
    import tempfile

    import zenoh

    from common import keys
    from console.image_link import decode_image
    from robot_edge.camera.replay import ReplayCamera
    from robot_edge.transport import IMAGE_MESSAGE, MAP_CODEC
    from robot_edge.vision.image_config import ImageFeedConfig
    from robot_edge.vision.image_feed import ImageFeed
    from robot_edge.vision.pipeline import VisionWorker
    from tests.support import free_port, loopback_peer_config

    robot = "benchcam"
    port = free_port()
    with tempfile.TemporaryDirectory() as folder:
        for i, f in enumerate(frames):
            cv2.imwrite(str(Path(folder) / f"f{i:03d}.png"), f)
        camera = ReplayCamera(folder, realtime=True, loop=True, fps=60.0, preload=True)
        with zenoh.open(loopback_peer_config(listen=port)) as edge, \
                zenoh.open(loopback_peer_config(connect=port)) as console:  # fmt: skip
            map_pub = edge.declare_publisher(keys.disparity(robot), encoding=MAP_CODEC,
                                             congestion_control=zenoh.CongestionControl.DROP,
                                             priority=zenoh.Priority.DATA_LOW)  # fmt: skip
            image_pub = edge.declare_publisher(keys.image(robot), encoding=IMAGE_MESSAGE,
                                               congestion_control=zenoh.CongestionControl.DROP,
                                               priority=zenoh.Priority.BACKGROUND)  # fmt: skip
            inbox: list[tuple[str, bytes]] = []
            cond = threading.Condition()

            def keep(kind: str):  # type: ignore[no-untyped-def]
                def callback(sample: Any) -> None:
                    with cond:
                        inbox.append((kind, sample.payload.to_bytes()))
                        cond.notify()

                return callback

            console.declare_subscriber(keys.disparity(robot), keep("map"))
            console.declare_subscriber(keys.image(robot), keep("image"))
            time.sleep(0.5)
            feed_on = threading.Event()
            feed = ImageFeed(ImageFeedConfig(rate=rate, quality=quality), image_pub.put)

            class Switch:
                """The feed, offered frames only while ``feed_on`` is set."""

                def offer(self, frame: Any, rectifier: Any = None) -> Any:
                    return feed.offer(frame, rectifier) if feed_on.is_set() else None

            results: dict[bool, dict[str, list[float]]] = {c: {"map": [], "image": [], "bytes": []} for c in (0, 1)}
            stop = threading.Event()

            def consume() -> None:
                while not stop.is_set():
                    with cond:
                        if not inbox:
                            cond.wait(0.1)
                        batch, inbox[:] = list(inbox), []
                    for kind, payload in batch:
                        on = feed_on.is_set()
                        if kind == "map":
                            header, _ = decode_map(payload)
                            results[on]["map"].append((time.monotonic() - header.capture_time) * 1e3)
                        else:
                            h, _rgb, _ms = decode_image(payload)
                            results[on]["image"].append((time.monotonic() - h.capture_time) * 1e3)
                            results[on]["bytes"].append(len(payload))

            consumer = threading.Thread(target=consume, daemon=True)
            with camera:
                worker = VisionWorker(camera, {}, map_pub.put, image_feed=Switch())  # type: ignore[arg-type]
                worker.start()
                consumer.start()
                time.sleep(1.0)  # warm up (first pass decodes the PNGs)
                cpu = {False: 0.0, True: 0.0}
                for _ in range(segments):
                    for on in (False, True):
                        feed_on.set() if on else feed_on.clear()
                        time.sleep(0.2)  # let the previous segment's messages drain
                        for key in ("map", "image", "bytes"):
                            results[on][key].append(float("nan"))  # segment marker, removed below
                        c0 = time.process_time()
                        time.sleep(segment)
                        cpu[on] += time.process_time() - c0
                worker.stop()
                stop.set()
                consumer.join(2.0)
                status = worker.status()
    feed_status = feed.status()
    print(f"pipeline: {len(frames)} rendered frames looped at 60 fps, {segments} x ({segment:g} s off, {segment:g} s "
          f"on), image {rate:g} Hz q{quality}")  # fmt: skip
    for on in (False, True):
        r = {k: [v for v in vals if v == v] for k, vals in results[on].items()}
        n_seconds = segments * segment
        line = (f"  feed {'ON ' if on else 'OFF'}: maps {len(r['map']) / n_seconds:5.1f}/s latency p50 "
                f"{pct(r['map'], 50):5.1f} ms p99 {pct(r['map'], 99):5.1f} ms; process CPU "
                f"{100 * cpu[on] / n_seconds:5.1f} % of a core")  # fmt: skip
        if on:
            line += (f"; images {len(r['image']) / n_seconds:4.1f}/s latency p50 {pct(r['image'], 50):5.1f} ms p99 "
                     f"{pct(r['image'], 99):5.1f} ms, {statistics.median(r['bytes']):.0f} B")  # fmt: skip
        print(line)
    print(f"  worker: pipeline median {status['pipeline_ms']:.2f} ms, camera drops {status['camera']['drops']}, "
          f"image encode median {feed_status['encode_ms']:.2f} ms")  # fmt: skip


# -- console CPU ------------------------------------------------------------------------------------------------
def bench_console(frames: list[np.ndarray], seconds: float, rate: float, size: tuple[int, int]) -> None:
    from common.config import JoystickConfig
    from common.mapcodec import depth_m
    from console.app import TetraConsole
    from console.controls import OperatorControls
    from console.image_link import ImageReceiver
    from console.input.keyboard import KeyboardStick
    from console.link import LinkStatus, MapFrame
    from robot_edge.camera.base import Frame
    from robot_edge.vision.image_config import ImageFeedConfig
    from robot_edge.vision.image_feed import ImageFeed
    from robot_edge.vision.pipeline import VisionWorker

    # the edge's own messages for these frames: maps from the real pipeline, images from the real feed
    maps: list[bytes] = []
    images: list[bytes] = []
    feed = ImageFeed(ImageFeedConfig(rate=120.0), images.append)
    worker = VisionWorker(_NoCamera(), {}, maps.append, image_feed=feed)  # type: ignore[arg-type]
    for i, f in enumerate(frames):
        worker.process(Frame(f, capture_time=i / 15, sequence=i, drops=0))

    class BenchLink:
        """Hands the app a new map and image every 1/rate s (decoded by the console's own code)."""

        def __init__(self, with_images: bool) -> None:
            self.controls = OperatorControls()
            self.stick = KeyboardStick(JoystickConfig())
            self.robot_config = None
            self.images = ImageReceiver("bench")
            self.with_images = with_images
            self.t0 = time.monotonic()
            self.served = -1

        def start(self) -> None: ...
        def close(self) -> None: ...

        def _due(self) -> int:
            return int((time.monotonic() - self.t0) * rate)

        def take_map(self) -> MapFrame | None:
            k = self._due()
            if k == self.served:
                return None
            self.served = k
            header, disparity = decode_map(maps[k % len(maps)])
            if self.with_images:
                self.images.offer(images[k % len(images)], time.monotonic())
            return MapFrame(header, depth_m(header, disparity), time.monotonic())

        def take_image(self) -> Any:
            return self.images.take() if self.with_images else None

        def status(self) -> LinkStatus:
            return LinkStatus(console_id="bench", session="open", robot_alive=True, robot_seen=True, state=None,
                              state_age=None, map_age=0.0, map_rate=rate, round_trip=None, map_latency=None,
                              stick=self.stick.read(time.monotonic()), controls=self.controls.view(),
                              intents_sent=0)  # fmt: skip

    async def run(with_images: bool) -> tuple[float, int, int]:
        link = BenchLink(with_images)
        app = TetraConsole(link, robot_id="bench", layout="side" if with_images else "depth")  # type: ignore[arg-type]
        async with app.run_test(size=size) as pilot:
            await pilot.pause(1.0)
            maps0, images0 = app.maps_drawn, app.camera.images_shown
            c0, w0 = time.process_time(), time.monotonic()
            await pilot.pause(seconds)
            cpu, wall = time.process_time() - c0, time.monotonic() - w0
            return 100 * cpu / wall, app.maps_drawn - maps0, app.camera.images_shown - images0

    print(f"console: {size[0]}x{size[1]} terminal, headless, {rate:g} maps/s and {rate:g} images/s, {seconds:g} s each")
    for with_images in (False, True, False, True):
        share, n_maps, n_images = asyncio.run(run(with_images))
        label = "camera + depth, side by side" if with_images else "depth only (baseline)      "
        # a console the machine starves draws fewer than offered: the CPU per drawn map (and its image) says
        # what the full rate would take (15 of each a second), which a busy machine moves less
        per = 10 * share * seconds / max(1, max(n_maps, n_images))  # ms of CPU per drawn map (+ image)
        print(f"  {label}: {share:5.1f} % of a core; drawn {n_maps / seconds:4.1f} maps/s, "
              f"{n_images / seconds:4.1f} images/s; {per:5.1f} ms per drawn frame -> {per * rate / 10:5.1f} % "
              f"at {rate:g}/s")  # fmt: skip


# -- adaptation on a modelled thin link -------------------------------------------------------------------------
BURST = 0.25
"""s of capacity the modelled link buffers (a 50 kB/s link holds one 12 kB image)."""


def bench_adapt(frames: list[np.ndarray], seconds: float, capacity: float, squeeze: float) -> None:
    from common.imagemsg import encode_feedback, unpack_image
    from console.image_link import ImageReceiver
    from robot_edge.camera.base import Frame
    from robot_edge.vision.image_config import ImageFeedConfig
    from robot_edge.vision.image_feed import ImageFeed

    now = [0.0]
    receiver = ImageReceiver("bench", clock=lambda: now[0])
    bucket = [capacity * BURST]
    delivered: list[tuple[float, int, int, float]] = []  # (time, bytes, quality, rate)
    reports: list[tuple[float, float]] = []

    def link_capacity(t: float) -> float:
        return squeeze if seconds / 3 <= t < 2 * seconds / 3 else capacity

    def put(message: bytes) -> None:
        if bucket[0] >= len(message):
            bucket[0] -= len(message)
            receiver.offer(message, now[0])
            h, _ = unpack_image(message)
            delivered.append((now[0], len(message), h.quality, h.rate))

    feed = ImageFeed(ImageFeedConfig(), put, clock=lambda: now[0])
    dt = 1 / 60
    for i in range(int(seconds * 60)):
        now[0] = t = i * dt
        cap = link_capacity(t)
        bucket[0] = min(cap * BURST, bucket[0] + cap * dt)
        feed.offer(Frame(frames[i % len(frames)], capture_time=t, sequence=i, drops=0))
        receiver.take()
        report = receiver.feedback(t)
        if report is not None:
            reports.append((t, report.loss))
            feed.on_feedback(encode_feedback(report))
    print(f"adapt: {seconds:g} s simulated, image capacity {capacity / 1e3:g} kB/s, {squeeze / 1e3:g} kB/s from "
          f"{seconds / 3:g} to {2 * seconds / 3:g} s; 60 fps camera, feed defaults (15 Hz, q50)")  # fmt: skip
    print(f"  {'window s':>9} {'capacity kB/s':>13} {'images/s':>8} {'kB/s':>6} {'quality':>7} {'rate Hz':>7} "
          f"{'loss reported':>13}")  # fmt: skip
    for w0 in np.arange(0.0, seconds, 5.0):
        inside = [d for d in delivered if w0 <= d[0] < w0 + 5]
        losses = [loss for t, loss in reports if w0 <= t < w0 + 5]
        if not inside:
            print(f"  {w0:4.0f}-{w0 + 5:<4.0f} nothing delivered")
            continue
        print(f"  {w0:4.0f}-{w0 + 5:<4.0f} {link_capacity(w0) / 1e3:>13.0f} {len(inside) / 5:>8.1f} "
              f"{sum(d[1] for d in inside) / 5e3:>6.1f} {inside[-1][2]:>7} {inside[-1][3]:>7.2f} "
              f"{max(losses) if losses else 0.0:>13.2f}")  # fmt: skip
    a = feed.adaptation
    print(f"  steps down {a.steps_down}, up {a.steps_up}, final level {a.level} {a.setting}")


class _NoCamera:
    driver = "bench"

    def status(self) -> dict[str, Any]:
        return {}

    def calibration(self) -> Any:
        from robot_edge.vision.calibration import StereoCalibration

        return StereoCalibration.ideal(320, 240, 178.0, 0.06)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("what", choices=("codecs", "pipeline", "console", "adapt", "all"))
    parser.add_argument("--frames", type=int, default=24, help="simulated frames to render")
    parser.add_argument("--cache", type=Path, help="keep the rendered frames in this .npz and reuse them")
    parser.add_argument("--repeats", type=int, default=5, help="codecs: encodes per frame and setting")
    parser.add_argument("--segment", type=float, default=5.0, help="pipeline: s per segment")
    parser.add_argument("--segments", type=int, default=3, help="pipeline: pairs of (off, on) segments")
    parser.add_argument("--rate", type=float, default=15.0, help="Hz: image rate (pipeline), map+image (console)")
    parser.add_argument("--quality", type=int, default=50, help="pipeline: JPEG quality")
    parser.add_argument("--seconds", type=float, default=8.0, help="console: s per measurement")
    parser.add_argument("--size", default="140x40", help="console: terminal size")
    parser.add_argument("--capacity", type=float, default=200e3, help="adapt: image bytes/s the link carries")
    parser.add_argument("--squeeze", type=float, default=50e3, help="adapt: bytes/s in the middle third")
    parser.add_argument("--adapt-seconds", type=float, default=60.0, help="adapt: simulated s")
    args = parser.parse_args()
    t0 = time.perf_counter()
    if args.cache is not None and args.cache.exists():
        frames = list(np.load(args.cache)["frames"])
    else:
        frames = sim_frames(args.frames)
        if args.cache is not None:
            np.savez_compressed(args.cache, frames=np.stack(frames))
    print(f"rendered {len(frames)} simulated frames in {time.perf_counter() - t0:.1f} s")
    if args.what in ("codecs", "all"):
        contents = {"sim colour": frames}
        real = chessboard_frames()
        if real:
            contents["real grey"] = real
        bench_codecs(contents, args.repeats)
    if args.what in ("pipeline", "all"):
        bench_pipeline(frames, args.segment, args.segments, args.rate, args.quality)
    if args.what in ("console", "all"):
        w, h = (int(v) for v in args.size.split("x"))
        bench_console(frames, args.seconds, args.rate, (w, h))
    if args.what in ("adapt", "all"):
        bench_adapt(frames, args.adapt_seconds, args.capacity, args.squeeze)
    print(f"reproduce: MUJOCO_GL=egl .venv/bin/python bench/bench_image_feed.py {' '.join(sys.argv[1:])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
