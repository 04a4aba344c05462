"""Cost of the Foxglove bridge: its CPU at 20 Hz state + 15 fps camera image + 15 maps/s, and the latency it adds.

This process plays the robot on Zenoh (127.0.0.1, a free port): it holds the robot's liveliness token, serves
its config queryable, puts a state at 20 Hz (the real gait core walking forward, ``encode_state``) and a
320x240 disparity map at 15 Hz (the edge's default codec, ZSTD at scale 4; the block-matching-like maps of
bench_console.py) and a 320x240 camera-image message at 15 Hz (common/imagemsg.py around a grey JPEG 50, as the
edge's image feed puts it). ``tetra foxglove`` runs as a child process against it. Two phases:

- ``unwatched``: no Foxglove client connected (the bridge decodes nothing it does not have to send);
- ``watched``: a WebSocket client (tests/foxglove_client.py, in this process) subscribed to every channel.

CPU is the bridge process's utime + stime (/proc/<pid>/stat) over each phase, as % of one core (goal, issue
17: <= 25 %). Latency: the robot's put (wall clock, this process) to the client's receive of the state's plot
message (its ``seq``) or of the map's depth info (its ``sequence``): edge publish -> WebSocket send -> client
read, so an upper bound of "publish -> WebSocket send". The baseline is a plain Zenoh subscriber in this
process receiving the same puts; "added" is the bridge's p50/p99 minus the baseline's.

    nice -n 10 .venv/bin/python bench/bench_foxglove.py              # 2 x 15 s
    nice -n 10 .venv/bin/python bench/bench_foxglove.py --seconds 30
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_console import maps  # noqa: E402

from common import keys  # noqa: E402
from common.config import RobotConfig  # noqa: E402
from common.gait import GaitCommand, GaitCore  # noqa: E402
from common.mapcodec import FLAG_CALIBRATED, Codec, Nearest, encode_map  # noqa: E402
from common.protocol import (  # noqa: E402
    ConfigReply,
    GaitStatus,
    RobotState,
    SafetyStatus,
    encode_config,
    encode_state,
)
from tests.foxglove_client import FoxgloveClient  # noqa: E402
from tests.support import free_port, loopback_peer_config  # noqa: E402

ROBOT = "bench1"
STATE_RATE, MAP_RATE, IMAGE_RATE = 20.0, 15.0, 15.0


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


class Robot:
    """States at 20 Hz and maps at 15 Hz on the robot's keys; the wall time of every put, by sequence."""

    def __init__(self, session: Any) -> None:
        import zenoh

        self.state_pub = session.declare_publisher(
            keys.state(ROBOT), encoding=keys.MSGPACK_ENCODING, congestion_control=zenoh.CongestionControl.DROP
        )
        self.map_pub = session.declare_publisher(
            keys.disparity(ROBOT), encoding=keys.MAP_ENCODING, congestion_control=zenoh.CongestionControl.DROP
        )
        self.image_pub = session.declare_publisher(
            keys.image(ROBOT), encoding=keys.IMAGE_ENCODING, congestion_control=zenoh.CongestionControl.DROP
        )
        self.token = session.liveliness().declare_token(keys.robot_liveliness(ROBOT))
        config = RobotConfig()
        reply = encode_config(ConfigReply(robot_id=ROBOT, robot=config.to_mapping(), edge={}))
        self.queryable = session.declare_queryable(keys.config_query(ROBOT), lambda q: q.reply(q.key_expr, reply))
        self.core, self.gait = GaitCore(config), GaitCore(config).initial_state()
        self.frames = maps(32)
        self.state_put: dict[int, int] = {}
        self.map_put: dict[int, list[int]] = {}  # header sequence (mod 32) -> wall times of its puts
        self.images_put = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _state(self, seq: int, dt: float) -> bytes:
        self.gait, out = self.core.step(self.gait, GaitCommand(sigma_x=0.02, sigma_y=0.1), dt)
        return encode_state(
            RobotState(
                robot_id=ROBOT,
                seq=seq,
                time=time.monotonic(),
                pressures=tuple(out.pressures),
                gait=GaitStatus(
                    mode=out.mode.value,
                    rho3=out.rho3,
                    rho4=out.rho4,
                    phase=out.phase,
                    cog_shift=out.cog_shift,
                    orientation=0,
                    roles=tuple(out.roles),
                ),  # type: ignore[arg-type]
                safety=SafetyStatus(state="running", watchdog_tripped=False, intent_age=0.012, lease_holder="op1"),
            )
        )

    def _map(self, seq: int) -> bytes:
        return encode_map(
            self.frames[seq % len(self.frames)],
            sequence=seq,
            capture_time=time.monotonic(),
            focal_px=280.0,
            baseline_m=0.06,
            min_disparity=0,
            num_disparities=64,
            nearest=Nearest(0.55, 200.0, 120.0),
            codec=Codec.ZSTD,
            scale=4,
            flags=FLAG_CALIBRATED,
        )

    def _image(self, seq: int) -> bytes:
        import cv2

        from common.imagemsg import CODEC_JPEG, LAYOUT_LEFT_RECTIFIED, ImageHeader, pack_image

        frame = self.frames[seq % len(self.frames)]
        ok, jpeg = cv2.imencode(
            ".jpg", cv2.normalize(frame, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 50]
        )
        assert ok
        h, w = frame.shape
        return pack_image(
            ImageHeader(
                codec=CODEC_JPEG,
                quality=50,
                layout=LAYOUT_LEFT_RECTIFIED,
                channels=1,
                width=w,
                height=h,
                rate=IMAGE_RATE,
                sequence=seq,
                capture_time=0.0,
                index=seq,
            ),
            jpeg.tobytes(),
        )

    def _run(self) -> None:
        start = time.monotonic()
        next_state = next_map = next_image = start
        s_seq = m_seq = i_seq = 0
        maps_ready = [self._map(k) for k in range(len(self.frames))]  # encoded beforehand: measure the bridge
        images_ready = [self._image(k) for k in range(len(self.frames))]
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_state:
                payload = self._state(s_seq, 1.0 / STATE_RATE)
                self.state_put[s_seq] = time.time_ns()
                self.state_pub.put(payload)
                s_seq += 1
                next_state += 1.0 / STATE_RATE
            if now >= next_map:
                payload = maps_ready[m_seq % len(maps_ready)]  # its header sequence is m_seq mod 32
                self.map_put.setdefault(m_seq % len(maps_ready), []).append(time.time_ns())
                self.map_pub.put(payload)
                m_seq += 1
                next_map += 1.0 / MAP_RATE
            if now >= next_image:
                self.image_pub.put(images_ready[i_seq % len(images_ready)])
                self.images_put += 1
                i_seq += 1
                next_image += 1.0 / IMAGE_RATE
            self._stop.wait(max(0.0, min(next_state, next_map, next_image) - time.monotonic()))

    def __enter__(self) -> Robot:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def recording_cost(frames: list[np.ndarray]) -> None:
    """What ``tetra record``'s Foxglove images cost a recording, per message, next to the wire bytes it keeps
    anyway: a foxglove.RawImage 16UC1 depth image per map (decode the map, Z = f B / d in mm, protobuf encode:
    recording/wellknown.py ``depth_image_message``) and a foxglove.CompressedImage per camera image (check and
    strip the image message's header, protobuf: ``compressed_image_message``). CPU per message (process time,
    median of 5 rounds, against the recorder's own conversion of the same message, ``convert`` without them, in
    the same run) and bytes per message, raw and in zstd chunks of 64 messages (as the recorder's chunks are
    compressed; level 3 is the mcap library's zstd default)."""
    import cv2
    import zstandard

    from common.imagemsg import CODEC_JPEG, LAYOUT_LEFT_RECTIFIED, ImageHeader, pack_image
    from recording.format import KIND_IMAGE, KIND_MAP, convert
    from recording.wellknown import compressed_image_message, depth_image_message

    compact = [
        encode_map(
            f,
            sequence=k,
            capture_time=0.0,
            focal_px=280.0,
            baseline_m=0.06,
            min_disparity=0,
            num_disparities=64,
            codec=Codec.ZSTD,
            scale=4,
            flags=FLAG_CALIBRATED,
        )
        for k, f in enumerate(frames)
    ]
    h, w = frames[0].shape
    pictures = []
    for k, f in enumerate(frames):  # a grey 320x240 scene (the disparity frames, stretched), JPEG 50 as the edge
        grey = cv2.normalize(f, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        ok, jpeg = cv2.imencode(".jpg", grey, [cv2.IMWRITE_JPEG_QUALITY, 50])
        assert ok
        header = ImageHeader(
            codec=CODEC_JPEG,
            quality=50,
            layout=LAYOUT_LEFT_RECTIFIED,
            channels=1,
            width=w,
            height=h,
            rate=15.0,
            sequence=k,
            capture_time=0.0,
            index=k,
        )
        pictures.append(pack_image(header, jpeg.tobytes()))

    def per_message(fn: Any, messages: list[bytes]) -> tuple[float, list[Any]]:
        times, out = [], []
        for _ in range(5):
            t0 = time.process_time()
            out = [fn(m) for m in messages]
            times.append((time.process_time() - t0) / len(messages) * 1e3)
        return float(np.median(times)), out

    chunk = zstandard.ZstdCompressor(level=3)

    def sizes(blobs: list[bytes]) -> tuple[float, float]:
        return sum(map(len, blobs)) / len(blobs) / 1e3, len(chunk.compress(b"".join(blobs))) / len(blobs) / 1e3

    base_map, _ = per_message(lambda m: convert(KIND_MAP, m), compact)
    depth_ms, depth = per_message(lambda m: depth_image_message(m, 0), compact)
    base_img, _ = per_message(lambda m: convert(KIND_IMAGE, m), pictures)
    comp_ms, comp = per_message(lambda m: compressed_image_message(m, 0), pictures)
    assert all(d is not None for d in depth) and all(c is not None for c in comp)
    print(
        f"tetra record's Foxglove images ({w}x{h}, {len(compact)} maps and images; load average "
        f"{os.getloadavg()[0]:.1f}):"
    )
    print("| message | CPU per message | of a core at 15/s | bytes raw | in zstd-3 chunks |")
    print("| --- | --- | --- | --- | --- |")
    rows = [
        ("compact map (kept anyway): its conversion", base_map, compact),
        ("+ foxglove.RawImage 16UC1 mm per map", depth_ms, depth),
        ("camera image (kept anyway): its conversion", base_img, pictures),
        ("+ foxglove.CompressedImage per image", comp_ms, comp),
    ]
    for name, ms, blobs in rows:
        raw, zst = sizes(blobs)
        print(f"| {name} | {ms:.3f} ms | {ms * 15 / 10:.2f} % | {raw:.1f} kB | {zst:.1f} kB |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="length of each phase (s)")
    parser.add_argument(
        "--recording-cost-only", action="store_true", help="only what tetra record's Foxglove images cost a recording"
    )
    args = parser.parse_args()
    recording_cost(maps(64))
    if args.recording_cost_only:
        return 0
    import zenoh

    zport, wport = free_port(), free_port()
    with (
        zenoh.open(loopback_peer_config(listen=zport)) as session,
        Robot(session) as robot,
        zenoh.open(loopback_peer_config(connect=zport)) as baseline_session,
    ):
        baseline: dict[int, int] = {}
        from common.protocol import decode_state

        baseline_session.declare_subscriber(
            keys.state(ROBOT), lambda s: baseline.__setitem__(decode_state(s.payload.to_bytes()).seq, time.time_ns())
        )
        bridge = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tetra.cli",
                "foxglove",
                "--robot",
                ROBOT,
                "--port",
                str(wport),
                "--connect",
                f"tcp/127.0.0.1:{zport}",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        try:
            assert bridge.stdout is not None
            bridge.stdout.readline()  # "open ws://..." once it serves
            time.sleep(3.0)  # the session connected, the config fetched
            loads = [os.getloadavg()[0]]
            c0, t0 = cpu_seconds(bridge.pid), time.monotonic()
            time.sleep(args.seconds)
            idle = 100.0 * (cpu_seconds(bridge.pid) - c0) / (time.monotonic() - t0)
            with FoxgloveClient(wport, keep=100000) as client:
                time.sleep(2.0)  # subscribed
                topics = ("/tetra/state", "/tetra/depth/info", "/tetra/depth", "/tetra/scene", "/tetra/image")
                first = {t: len(client.messages(t)) for t in topics}
                put0 = robot.images_put
                loads.append(os.getloadavg()[0])
                c0, t0 = cpu_seconds(bridge.pid), time.monotonic()
                time.sleep(args.seconds)
                watched = 100.0 * (cpu_seconds(bridge.pid) - c0) / (time.monotonic() - t0)
                loads.append(os.getloadavg()[0])
                images_put = robot.images_put - put0
                states, infos, depth, scene, images = (client.messages(t)[first[t] :] for t in topics)
        finally:
            bridge.terminate()
            bridge.wait(30)
    state_lat, base_lat, map_lat = [], [], []
    for m in states:
        seq = json.loads(m.payload)["seq"]
        if seq in robot.state_put:
            state_lat.append((m.received_ns - robot.state_put[seq]) / 1e6)
            if seq in baseline:
                base_lat.append((baseline[seq] - robot.state_put[seq]) / 1e6)
    for m in infos:  # the latest put of that sequence before the receive (sequences repeat every 32 maps, 2.1 s)
        puts = [t for t in robot.map_put.get(json.loads(m.payload)["sequence"], ()) if t < m.received_ns]
        if puts:
            map_lat.append((m.received_ns - puts[-1]) / 1e6)
    span = args.seconds
    print(
        f"bridge CPU, {STATE_RATE:g} Hz state + {IMAGE_RATE:g} fps camera image (320x240 JPEG 50) + "
        f"{MAP_RATE:g} maps/s (320x240, ZSTD scale 4), % of one core:"
    )
    print(f"  unwatched (no client):           {idle:5.1f} %")
    print(f"  watched (client on every channel): {watched:5.1f} %   (goal <= 25 %)")
    print(
        f"  delivered in the watched phase: {len(states) / span:.1f} states/s, {len(depth) / span:.1f} depth images/s,"
        f" {len(scene) / span:.1f} scenes/s, {len(images) / span:.1f} camera images/s ({images_put / span:.1f} put)"
    )
    print("latency, robot put -> client receive (ms):      p50      p99      max    n")
    for name, values in (
        ("state via the bridge", state_lat),
        ("state, plain Zenoh subscriber", base_lat),
        ("map via the bridge (depth info)", map_lat),
    ):
        print(
            f"  {name:32s} {pct(values, 50):8.2f} {pct(values, 99):8.2f} {max(values, default=float('nan')):8.2f}"
            f" {len(values):5d}"
        )
    print(
        f"  added by the bridge (state): p50 {pct(state_lat, 50) - pct(base_lat, 50):.2f} ms,"
        f" p99 {pct(state_lat, 99) - pct(base_lat, 99):.2f} ms"
    )
    print(
        f"1-min load average at the start of the unwatched phase, the watched phase and its end: "
        f"{', '.join(f'{x:.1f}' for x in loads)} on {os.cpu_count()} cores"
    )
    print("reproduce: nice -n 10 .venv/bin/python bench/bench_foxglove.py --seconds", f"{args.seconds:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
