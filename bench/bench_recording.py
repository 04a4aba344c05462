"""Cost of recording to the edge: CPU and control-loop timing with and without a Recorder, in one run.

A real EdgeService (lag regulators, 100 Hz control, state at 100 Hz) runs in this process, a console in
a subprocess drives it forward at 50 Hz, and a thread publishes 60 disparity maps per second through the
edge's own transport (the vision worker's path, without the image work). Phases alternate, one round
being one phase of each mode:

- ``off``: no recording;
- ``tap``: the ``tetra edge --record`` path: a Recorder opened with ``recording.open_recording`` and
  handed to the edge's transport (``EdgeTransport.recorder``), which offers it every state and map it
  puts and every intent it receives, in-process;
- ``tap_plain``: the same without the writer stepping aside for the control ticks
  (``Recorder.step_aside_for``, which ``tetra edge --record`` sets to the control loop's pacer);
- ``subscriber``: a Recorder subscribed to ``tetra/<id>/**`` on the edge's session
  (``Recorder.start(session)``, how ``tetra record`` and ``tetra console --record`` record, and how the
  edge's ``--record`` did before): Zenoh delivers every sample a second time inside the edge.

For each phase: the process's CPU share, the recorder writer thread's CPU share (from
/proc/self/task), the control loop's period error and its lateness against the ideal tick grid
(p50/p99/max) and overruns. The goal (issue 8): recording costs <= 5 % of one core and never delays a
control tick (the on/off ratios of the timing figures stay near 1).

It also measures the alternative map format (a foxglove.CompressedImage PNG per map) on the same maps.

    .venv/bin/python bench/bench_recording.py            # 6 x (off, tap, subscriber), 4 s each
    .venv/bin/python bench/bench_recording.py --phase 10 --rounds 10 --modes off,tap
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import mapcodec
from recording import Recorder, RecordingSummary, open_recording, read_recording
from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService

ROBOT = "benchrec"

CONSOLE = r"""
import json, random, sys, time, zenoh
sys.path.insert(0, {root!r})
from common import keys, protocol
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([{endpoint!r}]))
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("scouting/gossip/enabled", "false")
with zenoh.open(conf) as s:
    token = s.liveliness().declare_token(keys.console_liveliness({robot!r}, "bench"))
    pub = s.declare_publisher(keys.intent({robot!r}, "bench"), express=True)
    epoch, seq, t0 = random.randrange(2**32), 0, time.monotonic()
    while time.monotonic() - t0 < {duration}:
        pub.put(protocol.encode_intent(protocol.Intent(seq=seq, sent=time.time(), console_id="bench",
                epoch=epoch, sigma_x=0.02, sigma_y=0.09, control="take")))
        seq += 1
        time.sleep(max(0.0, t0 + seq / 50 - time.monotonic()))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def realistic_maps(count: int = 8) -> list[bytes]:
    """Real StereoBM maps (block 21, 64 disparities: the paper's matcher) of the vision engineer's synthetic
    obstacle scene at 320x240, encoded with the map codec's default settings."""
    import cv2

    from robot_edge.vision.synthetic import obstacle_scene

    bm = cv2.StereoBM_create(numDisparities=64, blockSize=21)
    out = []
    for k in range(count):
        scene = obstacle_scene(seed=k, boxes=((100 + 6 * k, 70, 90, 100, 32.0), (40, 150, 40, 40, 45.5)))
        disparity = bm.compute(scene.left, scene.right)
        out.append(
            mapcodec.encode_map(
                disparity,
                sequence=k,
                capture_time=0.0,
                focal_px=230.0,
                baseline_m=0.06,
                min_disparity=0,
                num_disparities=64,
            )
        )
    return out


def thread_cpu(native_id: int | None) -> float:
    """s of CPU (user + system) of one thread of this process, from /proc (0 if unknown).

    schedstat's run time in ns where the kernel has it (stat's clock ticks are 10 ms: 0.25 % of a 4 s phase)."""
    if native_id is None:
        return 0.0
    try:
        return int(Path(f"/proc/self/task/{native_id}/schedstat").read_text().split()[0]) / 1e9
    except (OSError, ValueError, IndexError):
        pass
    try:
        fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def percentiles(values: np.ndarray) -> tuple[float, float, float]:
    if values.size == 0:
        return (math.nan, math.nan, math.nan)
    return float(np.percentile(values, 50)), float(np.percentile(values, 99)), float(values.max())


def map_formats(maps: list[bytes], repeats: int = 300) -> list[tuple[str, float, float]]:
    """(format, ms of recorder work per map, bytes recorded per map before chunk compression) of the map
    formats considered: raw bytes + JSON header (the default), base64 inside one JSON message, and a
    foxglove.CompressedImage PNG of the disparity (decode, scale to 8 bits, PNG level 1, base64 in JSON)."""
    import base64
    import json

    import cv2

    from recording import convert, map_header_json

    results = []
    t0 = time.perf_counter()
    size = 0
    for i in range(repeats):
        size += sum(len(d) for _, d in convert("map", maps[i % len(maps)]))
    results.append(("raw bytes + JSON header (default)", (time.perf_counter() - t0) / repeats * 1e3, size / repeats))
    t0 = time.perf_counter()
    size = 0
    for i in range(repeats):
        m = maps[i % len(maps)]
        size += len(json.dumps({"header": map_header_json(m), "payload": base64.b64encode(m).decode()}).encode())
    results.append(("base64 inside JSON", (time.perf_counter() - t0) / repeats * 1e3, size / repeats))
    t0 = time.perf_counter()
    size = 0
    n = max(1, repeats // 5)
    for i in range(n):
        _, disparity = mapcodec.decode_map(maps[i % len(maps)])
        img = np.nan_to_num(disparity * (255.0 / 64.0), nan=0.0).clip(0, 255).astype(np.uint8)
        ok, png = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        assert ok
        msg = {
            "timestamp": {"sec": 0, "nsec": 0},
            "frame_id": "left",
            "format": "png",
            "data": base64.b64encode(png.tobytes()).decode(),
        }
        size += len(json.dumps(msg).encode())
    results.append(("foxglove.CompressedImage PNG", (time.perf_counter() - t0) / n * 1e3, size / n))
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phase", type=float, default=4.0, help="seconds per phase")
    parser.add_argument("--rounds", type=int, default=6, help="number of rounds (one phase of each mode)")
    parser.add_argument(
        "--modes",
        default="off,tap,subscriber",
        help="comma-separated phases of a round: off, tap (the edge's --record), tap_plain (without "
        "stepping aside for the ticks), subscriber",
    )
    parser.add_argument("--map-rate", type=float, default=60.0)
    parser.add_argument("--state-rate", type=float, default=100.0)
    args = parser.parse_args()
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not modes or any(m not in ("off", "tap", "tap_plain", "subscriber") for m in modes) or "off" not in modes:
        parser.error(f"--modes {args.modes!r}: expected off plus any of tap, tap_plain, subscriber")

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    config = EdgeConfig.from_mapping(
        {
            "robot_id": ROBOT,
            "edge": {"control_rate": 100.0, "state_rate": args.state_rate, "watchdog": 0.3},
            "zenoh": {"listen": [endpoint], "multicast_scouting": False, "gossip_scouting": False},
            "regulator": {"driver": "lag", "tau": 0.1},
        }
    )
    service = EdgeService(config)
    ticks: list[float] = []
    service.start()
    assert service.loop is not None and service.transport is not None
    service.loop.tick_hook = lambda report: ticks.append(report.now)
    lateness: list[float] = []
    pacer_wait = service.loop.pacer.wait

    def timed_wait(stop: threading.Event | None = None) -> Any:
        # The pacer's own deadline for each tick: lateness = tick start - deadline (after any skipped ones).
        timing = pacer_wait(stop)
        lateness.append(timing.now - timing.deadline)
        return timing

    service.loop.pacer.wait = timed_wait  # type: ignore[method-assign]
    total = len(modes) * args.rounds * args.phase + 3.0
    console = subprocess.Popen(
        [
            sys.executable,
            "-c",
            CONSOLE.format(
                root=str(Path(__file__).resolve().parents[1]), endpoint=endpoint, robot=ROBOT, duration=total + 5.0
            ),
        ]
    )

    maps = realistic_maps()
    stop = threading.Event()
    published = [0]

    def publish_maps() -> None:
        t0 = time.monotonic()
        k = 0
        while not stop.is_set():
            service.transport.publish_disparity(maps[k % len(maps)])  # type: ignore[union-attr]
            published[0] += 1
            k += 1
            stop.wait(max(0.0, t0 + k / args.map_rate - time.monotonic()))

    mapper = threading.Thread(target=publish_maps, name="bench-maps", daemon=True)
    mapper.start()
    time.sleep(2.0)  # the console takes the lease and the gait runs
    period = 1.0 / config.edge.control_rate
    rows: list[dict[str, Any]] = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_recording_"))
    try:
        for r in range(args.rounds):
            for mode in modes:
                recording = mode != "off"
                recorder: Recorder | None = None
                file = tmp / f"run{r}-{mode}.mcap"
                if mode in ("tap", "tap_plain"):  # what tetra edge --record does, minus the start-up replies
                    recorder = open_recording(file, ROBOT)
                    assert recorder is not None
                    if mode == "tap":
                        recorder.step_aside_for(service.loop.pacer.next_deadline)
                    service.transport.recorder = recorder
                elif mode == "subscriber":
                    recorder = Recorder(file, ROBOT).start(service.transport.session)
                overruns0 = service.loop.pacer.overruns
                n0, l0 = len(ticks), len(lateness)
                cpu0, wall0 = time.process_time(), time.monotonic()
                native = recorder._thread.native_id if recorder is not None and recorder._thread else None
                wcpu0 = thread_cpu(native)
                time.sleep(args.phase)
                wall = time.monotonic() - wall0
                cpu = time.process_time() - cpu0
                wcpu = thread_cpu(native) - wcpu0
                now = np.asarray(ticks[n0:])
                row: dict[str, Any] = {
                    "mode": mode,
                    "recording": recording,
                    "cpu": cpu / wall,
                    "writer_cpu": wcpu / wall,
                    "overruns": service.loop.pacer.overruns - overruns0,
                }
                err = np.abs(np.diff(now) - period)
                late = np.asarray(lateness[l0:])
                row["err_all"], row["late_all"] = err, np.clip(late, 0.0, None)
                row["err"] = percentiles(err)
                row["late"] = percentiles(row["late_all"])
                if recorder is not None:
                    service.transport.recorder = None
                    status = recorder.close()
                    summary = RecordingSummary()
                    count = sum(1 for _ in read_recording(file, summary=summary))
                    size = file.stat().st_size
                    row.update(
                        messages=count,
                        dropped=status["dropped"],
                        file_mb_s=size / wall / 1e6,
                        in_mb_s=status["bytes_in"] / wall / 1e6,
                        complete=summary.complete,
                    )
                rows.append(row)
                print(
                    f"round {r} {mode:10s} cpu {row['cpu'] * 100:5.1f} % "
                    f"writer {row['writer_cpu'] * 100:4.1f} % period error p50/p99/max "
                    f"{row['err'][0] * 1e3:.3f}/{row['err'][1] * 1e3:.3f}/{row['err'][2] * 1e3:.3f} ms "
                    f"overruns {row['overruns']}",
                    flush=True,
                )
    finally:
        stop.set()
        mapper.join(2.0)
        console.kill()
        console.wait()
        service.stop()

    def median(key: str, mode: str) -> float:
        """Median over the rounds (the machine is shared: one noisy phase should not decide)."""
        return float(np.median([row[key] for row in rows if row["mode"] == mode]))

    def spread(key: str, mode: str) -> str:
        vals = [row[key] * 100 for row in rows if row["mode"] == mode]
        return f"{min(vals):.1f}-{max(vals):.1f}"

    names = {
        "off": "off",
        "tap": "on: edge --record (in-process tap)",
        "tap_plain": "on: tap, writer not stepping aside",
        "subscriber": "on: subscriber on the edge's session",
    }
    off_cpu = median("cpu", "off")
    print()
    print(f"## Recording (bench/bench_recording.py, {args.rounds} x ({', '.join(modes)}), {args.phase:g} s each)")
    print()
    print(
        f"Edge at 100 Hz control, state at {args.state_rate:.0f} Hz, {args.map_rate:.0f} maps/s of "
        f"{np.mean([len(m) for m in maps]) / 1e3:.1f} kB (320x240, mapcodec default), a console at 50 Hz "
        "in a subprocess."
    )
    print()
    print(
        "CPU: medians over the phases (range). Timing: every tick of all phases of a mode pooled. Lateness: "
        "tick start minus the pacer's deadline for it (t0 + k T). Ratios in brackets: on/off."
    )
    print()
    print("| figure | " + " | ".join(names[m] for m in modes) + " |")
    print("| --- |" + " ---: |" * len(modes))
    cells = [
        f"{median('cpu', m) * 100:.1f} ({spread('cpu', m)})"
        + ("" if m == "off" else f", +{(median('cpu', m) - off_cpu) * 100:.1f} points")
        for m in modes
    ]
    print("| edge process CPU (% of one core) | " + " | ".join(cells) + " |")
    print(
        "| recorder writer thread CPU (% of one core) | "
        + " | ".join(
            "-" if m == "off" else f"{median('writer_cpu', m) * 100:.2f} ({spread('writer_cpu', m)})" for m in modes
        )
        + " |"
    )
    for label, key in (("period error", "err_all"), ("tick lateness after its deadline", "late_all")):
        pooled = {m: np.concatenate([row[key] for row in rows if row["mode"] == m]) for m in modes}
        for name, q in (("p50", 50.0), ("p99", 99.0), ("p99.9", 99.9)):
            values = {m: float(np.percentile(pooled[m], q)) * 1e3 for m in modes}
            print(
                f"| {label} {name} (ms) | "
                + " | ".join(
                    f"{values[m]:.3f}"
                    + ("" if m == "off" or values["off"] <= 0 else f" ({values[m] / values['off']:.2f})")
                    for m in modes
                )
                + " |"
            )
        print(
            f"| {label} > 1 ms (% of ticks) | "
            + " | ".join(f"{float(np.mean(pooled[m] > 1e-3)) * 100:.2f}" for m in modes)
            + " |"
        )
    print("| overruns per phase | " + " | ".join(f"{median('overruns', m):.1f}" for m in modes) + " |")
    print(
        "| messages recorded per phase | "
        + " | ".join(
            ""
            if m == "off"
            else (
                f"{np.mean([r['messages'] for r in rows if r['mode'] == m]):.0f} "
                f"(dropped {sum(r['dropped'] for r in rows if r['mode'] == m)})"
            )
            for m in modes
        )
        + " |"
    )
    print(
        "| file written / handed to the writer (MB/s) | "
        + " | ".join(
            ""
            if m == "off"
            else (
                f"{np.mean([r['file_mb_s'] for r in rows if r['mode'] == m]):.3f} / "
                f"{np.mean([r['in_mb_s'] for r in rows if r['mode'] == m]):.3f}"
            )
            for m in modes
        )
        + " |"
    )
    print()
    print(f"Map formats (recorder work per map on one core, {args.map_rate:.0f} maps/s):")
    print()
    print("| map format | ms per map | share of one core | kB per map before chunk compression |")
    print("| --- | ---: | ---: | ---: |")
    for name, ms, nbytes in map_formats(maps):
        print(f"| {name} | {ms:.3f} | {ms * args.map_rate / 10:.1f} % | {nbytes / 1e3:.1f} |")
    print()
    print(
        f"Reproduce: .venv/bin/python bench/bench_recording.py --phase {args.phase:g} --rounds {args.rounds} "
        f"--modes {','.join(modes)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
