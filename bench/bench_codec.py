"""Disparity-map codec candidates on realistic maps: size, ratio to raw 16-bit, encode and decode time.

Maps: the paper's StereoBM (block 21) and the SGBM mode at the camera's 320x240 per eye, on (a) the real
chessboard pairs in ../shared/data/stereo-chessboard, rectified with their own calibration and resized to
320x240 (112 disparities: these close-ups reach about 100 px), and (b) synthetic textured scenes with
obstacles and a ground plane (robot_edge.vision.synthetic; 64 disparities).
Candidates: 16-bit PNG (OpenCV, levels 1 and 3) and every common.mapcodec codec at disparity scales 16 (exact
OpenCV fixed point), 4 (quarter pixel) and 1 (integer pixel). Times are medians over repeats, one thread.

    .venv/bin/python bench/bench_codec.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.mapcodec import Codec, decode_map, disparity_codes, encode_map  # noqa: E402
from robot_edge.vision.config import VisionConfig  # noqa: E402
from robot_edge.vision.stereo import DisparityMatcher, Rectifier  # noqa: E402
from robot_edge.vision.synthetic import obstacle_scene  # noqa: E402

DATA = ROOT / ".." / "shared" / "data" / "stereo-chessboard"
RAW_BYTES = 320 * 240 * 2


def real_pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    """The chessboard pairs rectified with their own calibration at 320x240 per eye (empty if absent)."""
    if not (DATA / "left01.jpg").is_file():
        print(f"note: {DATA} not found: real maps left out", file=sys.stderr)
        return []
    from robot_edge.vision.calibrate import calibrate_folder

    cal = calibrate_folder(DATA, (9, 6), 0.025).calibration.scaled(320, 240)
    rect = Rectifier(cal)
    pairs = []
    for i in range(1, 10):
        left, right = (cv2.resize(cv2.imread(str(DATA / f"{side}0{i}.jpg"), cv2.IMREAD_GRAYSCALE), (320, 240),
                                  interpolation=cv2.INTER_AREA) for side in ("left", "right"))  # fmt: skip
        pairs.append(rect.rectify(left, right))
    return pairs


def synthetic_pairs(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = []
    for seed in range(n):
        rng = np.random.default_rng(seed)
        boxes = tuple((int(rng.integers(80, 220)), int(rng.integers(20, 140)), int(rng.integers(30, 90)),
                       int(rng.integers(30, 90)), float(rng.uniform(12, 50))) for _ in range(2))  # fmt: skip
        s = obstacle_scene(seed=seed, boxes=boxes, plain_box=bool(seed % 3 == 0))
        pairs.append((s.left, s.right))
    return pairs


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def candidates() -> list[tuple[str, object]]:
    out: list[tuple[str, object]] = [("png16 level 1", ("png", 1)), ("png16 level 3", ("png", 3))]
    for scale in (16, 4, 1):
        for codec in Codec:
            if codec is Codec.U8_ZSTD and scale > 2:
                continue
            out.append((f"{codec.name.lower()} scale {scale}", (codec, scale)))
    return out


def measure(maps: list[np.ndarray], spec: object, repeats: int, num_disparities: int) -> tuple[float, float, float]:
    """(mean bytes, median encode ms, median decode ms) over ``maps``."""
    sizes, enc, dec = [], [], []
    for d in maps:
        if isinstance(spec, tuple) and spec[0] == "png":
            codes = disparity_codes(d, 0, num_disparities)
            params = [cv2.IMWRITE_PNG_COMPRESSION, spec[1]]
            blob = cv2.imencode(".png", codes, params)[1]
            sizes.append(blob.size + 80)  # plus a header like ours
            enc.append(median_ms(lambda c=codes, p=params: cv2.imencode(".png", c, p), repeats))
            dec.append(median_ms(lambda b=blob: cv2.imdecode(b, cv2.IMREAD_UNCHANGED), repeats))
            continue
        codec, scale = spec  # type: ignore[misc]
        kw = dict(sequence=1, capture_time=0.0, focal_px=178.0, baseline_m=0.06, min_disparity=0,
                  num_disparities=num_disparities, codec=codec, scale=scale)  # fmt: skip
        message = encode_map(d, **kw)
        sizes.append(len(message))
        enc.append(median_ms(lambda d=d, kw=kw: encode_map(d, **kw), repeats))
        dec.append(median_ms(lambda m=message: decode_map(m), repeats))
    return float(np.mean(sizes)), float(np.median(enc)), float(np.median(dec))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--synthetic", type=int, default=9, help="number of synthetic scenes")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    sets: dict[str, tuple[list[np.ndarray], int]] = {}
    real = real_pairs()
    synth = synthetic_pairs(args.synthetic)
    for matcher in ("bm", "sgbm"):
        if real:  # close-ups: disparities up to about 100 px at 320 px, so search 112
            m = DisparityMatcher(VisionConfig(matcher=matcher, num_disparities=112))
            sets[f"real chessboard, {matcher}, 112 disparities"] = ([m.compute(a, b) for a, b in real], 112)
        m = DisparityMatcher(VisionConfig(matcher=matcher))
        sets[f"synthetic, {matcher}, 64 disparities"] = ([m.compute(a, b) for a, b in synth], 64)
    print(f"# map codec candidates ({platform.processor() or platform.machine()}, numpy {np.__version__}, "
          f"OpenCV {cv2.__version__}, 1 thread; maps 320x240, raw 16-bit = {RAW_BYTES} B)")  # fmt: skip
    for name, (maps, num) in sets.items():
        valid = np.mean([np.mean(d >= 0) for d in maps])
        print(f"\n## {name}: {len(maps)} maps, {valid * 100:.0f}% valid pixels\n")
        print("| candidate | mean bytes | ratio to raw | encode ms | decode ms |")
        print("| --- | ---: | ---: | ---: | ---: |")
        for label, spec in candidates():
            if isinstance(spec, tuple) and spec[0] is Codec.U8_ZSTD and num * spec[1] > 254:
                continue
            size, enc, dec = measure(maps, spec, args.repeats, num)
            print(f"| {label} | {size:,.0f} | {RAW_BYTES / size:.1f}x | {enc:.3f} | {dec:.3f} |")
    print("\nreproduce: .venv/bin/python bench/bench_codec.py --repeats", args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
