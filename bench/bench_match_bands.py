"""One StereoBM call against parallel bands (``vision.match_bands``), frame by frame in the same run.

Two VisionWorkers with the same configuration except ``match_bands`` process the same 60 fps stream of
synthetic 640x240 frames (bench_vision.py's scenes, remap applied through a calibration with a vanishing
distortion term). Frames are paced at the camera rate, as the worker sees them, and the two workers take
turns frame by frame (the first one alternating), so both see the same machine: the ratio is the figure,
not the absolute times, on a shared 2-core VM. Publishing is a no-op here; bench_vision.py measures the
whole path with Zenoh. Prints medians and p95 of split..encode (wall and the worker thread's CPU), the
matched-in-parallel stage, and their ratios; also checks that both workers produced identical maps.

    .venv/bin/python bench/bench_match_bands.py                 # 1 vs 2 bands, 1200 frames each
    .venv/bin/python bench/bench_match_bands.py --bands 3 --frames 600
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_vision import scenes

from robot_edge.camera.base import Camera, Frame
from robot_edge.vision import pipeline
from robot_edge.vision.calibration import StereoCalibration
from robot_edge.vision.pipeline import VisionWorker


class _NoCamera(Camera):
    """The worker's camera is never read here: frames are handed to process() directly."""

    driver = "none"

    def _connect(self) -> None:
        pass

    def _read(self, timeout: float) -> Frame | None:
        return None

    def _close(self) -> None:
        pass


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bands", type=int, default=2, help="bands of the second worker (the first has 1)")
    parser.add_argument("--frames", type=int, default=1200, help="frames per worker")
    parser.add_argument("--fps", type=float, default=60.0)
    args = parser.parse_args()

    import cv2

    cv2.setNumThreads(1)  # vision.num_threads default: OpenCV's own threads stay out of the comparison
    pipeline._HISTORY = 1_000_000
    with tempfile.TemporaryDirectory(prefix="bench_bands_") as folder:
        ideal = StereoCalibration.ideal(320, 240, 178.0, 0.06)
        d1 = ideal.D1.copy()
        d1[0, 0] = 1e-12
        cal_path = Path(folder) / "calibration.yaml"
        dataclasses.replace(ideal, D1=d1, source="bench").save(cal_path)
        workers = {
            b: VisionWorker(_NoCamera(), {"calibration": str(cal_path), "match_bands": b}, lambda m: None)
            for b in (1, args.bands)
        }
        images = scenes(60)
        wall: dict[int, list[float]] = {b: [] for b in workers}
        cpu: dict[int, list[float]] = {b: [] for b in workers}
        mismatches = 0
        period = 1.0 / args.fps
        next_frame = time.monotonic()
        for i in range(args.frames):
            image = images[i % len(images)]
            order = list(workers) if i % 2 == 0 else list(workers)[::-1]
            out = {}
            for b in order:
                next_frame += period / 2  # two workers share the camera period: each sees a frame every 1/fps
                time.sleep(max(0.0, next_frame - time.monotonic()))
                frame = Frame(image=image, capture_time=1000.0 + i * period, sequence=i, drops=0)
                t0, c0 = time.perf_counter(), time.thread_time()
                out[b] = workers[b].process(frame)
                wall[b].append((time.perf_counter() - t0) * 1e3)
                cpu[b].append((time.thread_time() - c0) * 1e3)
            mismatches += int(out[1] != out[args.bands])
        stages = {b: {s: list(workers[b]._stage_ms[s]) for s in ("rectify", "match")} for b in workers}
        for w in workers.values():
            w._matcher.close()

    def med(values: list[float]) -> float:
        return float(np.median(values))

    def p95(values: list[float]) -> float:
        return float(np.percentile(values, 95))

    b = args.bands
    print(f"# StereoBM: 1 band against {b}, {args.frames} frames each at {args.fps:g} fps, interleaved")
    print(f"machine: {os.cpu_count()} cores, 1-min load average {os.getloadavg()[0]:.2f} at the end")
    print()
    print(f"| figure (ms) | 1 band | {b} bands | ratio {b}/1 |")
    print("| --- | ---: | ---: | ---: |")
    rows = [
        (
            "rectify + match, median",
            [x + y for x, y in zip(stages[1]["rectify"], stages[1]["match"], strict=True)],
            [x + y for x, y in zip(stages[b]["rectify"], stages[b]["match"], strict=True)],
        ),
        ("split..encode wall, median", wall[1], wall[b]),
        ("split..encode wall, p95", wall[1], wall[b]),
        ("worker thread CPU per frame, median", cpu[1], cpu[b]),
    ]
    for name, one, many in rows:
        f = p95 if "p95" in name else med
        print(f"| {name} | {f(one):.2f} | {f(many):.2f} | {f(many) / f(one):.2f} |")
    print()
    print(f"maps identical: {args.frames - mismatches} of {args.frames}")
    print(f"reproduce: .venv/bin/python bench/bench_match_bands.py --bands {b} --frames {args.frames}")
    return 0 if mismatches == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
