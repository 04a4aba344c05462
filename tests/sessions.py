"""A synthetic, protocol-valid session (intents, states, maps, simulated poses) and recording helpers, for the
recording, replay, report and export tests."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from common import keys, mapcodec, protocol
from recording import Recorder

ROBOT = "rec1"


def sim_pose_payload(t: float, x: float, y: float, yaw: float, top_limb: int) -> bytes:
    """A ground-truth pose message (msgpack map) as the simulation puts it (docs/protocol.md SimPose)."""
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    heading = math.atan2(s, c)
    return bytes(
        msgpack.packb(
            {
                "schema": 1,
                "time": t,
                "position": [x, y, 0.1],
                "rotation": rotation,
                "quaternion": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
                "heading": heading,
                "top_limb": top_limb,
            },
            use_bin_type=True,
        )
    )


def map_payload(seq: int, t: float, rng: np.random.Generator) -> bytes:
    """A real codec message: a textured disparity map of 80x60 with some invalid pixels."""
    disparity = (rng.integers(16 * 4, 16 * 40, size=(60, 80))).astype(np.int16)
    disparity[rng.random((60, 80)) < 0.2] = -16
    return mapcodec.encode_map(
        disparity,
        sequence=seq,
        capture_time=t,
        focal_px=200.0,
        baseline_m=0.06,
        min_disparity=0,
        num_disparities=64,
        nearest=mapcodec.Nearest(0.5 + 0.1 * math.sin(t), 40.0, 30.0),
    )


def session_messages(
    robot: str = ROBOT,
    seconds: float = 2.0,
    *,
    seed: int = 7,
    topple_at: float | None = 1.2,
) -> list[tuple[float, str, bytes]]:
    """A protocol-valid drive: (time s, key, payload) sorted by time.

    Intents at 50 Hz (stick forward then turning), states at 100 Hz (gait radii following the stick,
    pressures by limb, loop statistics, intent echo), maps at 30 Hz, simulated pose at 50 Hz moving
    forward and turning, with a topple (top limb 1 -> 4) at ``topple_at``.
    """
    rng = np.random.default_rng(seed)
    out: list[tuple[float, str, bytes]] = []
    n_int = int(seconds * 50)
    for i in range(n_int):
        t = i / 50
        sx = 0.0 if t < seconds / 2 else 0.06
        intent = protocol.Intent(
            seq=i, sent=1000.0 + t, console_id="op", epoch=3, sigma_x=sx, sigma_y=0.1, estop=False, cog_shift="auto"
        )
        out.append((t, keys.intent(robot, "op"), protocol.encode_intent(intent)))
    for i in range(int(seconds * 100)):
        t = i / 100 + 0.003
        rho = min(0.12, 0.05 * t)
        phase = (t / 2.0) % 1.0
        pressures = tuple(float(np.clip(0.5 + 0.8 * math.sin(2 * math.pi * phase + k), 0.0, 3.0)) for k in range(12))
        topple = topple_at is not None and t >= topple_at
        echo_seq = max(0, int(t * 50) - 1)
        state = protocol.RobotState(
            robot_id=robot, seq=i, time=50.0 + t, pressures=pressures,
            gait=protocol.GaitStatus(mode="forward" if t < seconds / 2 else "turn_right", rho3=rho, rho4=rho * 0.8,
                                     phase=phase, orientation=5 if topple else 0,
                                     roles=(4, 2, 1, 3) if topple else (1, 2, 3, 4)),
            pose=protocol.PoseStatus(top_limb=4 if topple else 1, suggested_orientation=5 if topple else 0),
            safety=protocol.SafetyStatus(state="running", watchdog_tripped=False, intent_age=0.004,
                                         lease_holder="op"),
            intent=protocol.IntentEcho(seq=echo_seq, epoch=3, sent=1000.0 + echo_seq / 50, console_id="op"),
            loop=protocol.LoopStats(rate=100.0, ticks=i, window=100, period_mean=0.01,
                                    jitter_p50=float(abs(rng.normal(0, 1e-4))),
                                    jitter_p99=float(abs(rng.normal(4e-4, 1e-4))),
                                    jitter_max=float(abs(rng.normal(8e-4, 2e-4))), work_p99=2e-4, overruns=i // 150),
            devices=protocol.DeviceStatus(regulator="sim", camera={"fps": 60.0}, vision={"fps": 30.0}),
        )  # fmt: skip
        out.append((t, keys.state(robot), protocol.encode_state(state)))
    for i in range(int(seconds * 30)):
        t = i / 30 + 0.007
        out.append((t, keys.disparity(robot), map_payload(i, 50.0 + t, rng)))
    for i in range(int(seconds * 50)):
        t = i / 50 + 0.001
        yaw = 0.0 if t < seconds / 2 else -0.3 * (t - seconds / 2)
        top = 4 if topple_at is not None and t >= topple_at else 1
        out.append((t, keys.sim_pose(robot), sim_pose_payload(t, 0.02 * t, 0.005 * t * t, yaw, top)))
    out.sort(key=lambda m: m[0])
    return out


T0_NS = 1_797_000_000_000_000_000


def record_timed(path: Path, messages: list[tuple[float, str, bytes]], **options: Any) -> None:
    """Record with the messages' own times as log times (T0 + t), so pacing can be checked."""
    recorder = Recorder(path, ROBOT, **options).open()
    for t, key, payload in messages:
        assert recorder.offer(key, payload, log_time=T0_NS + int(t * 1e9))
    assert recorder.close()["error"] is None


class Collector:
    """A subscriber callback that keeps (key, payload, arrival time) and nothing else."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes, float]] = []
        self.lock = threading.Lock()

    def __call__(self, sample: Any) -> None:
        with self.lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    def without(self, key: str) -> list[tuple[str, bytes]]:
        with self.lock:
            return [(k, p) for k, p, _ in self.items if k != key]
