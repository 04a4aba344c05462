"""`tetra edge` as a process: config check, start-up rest, SIGTERM/SIGINT while driving, fatal start-up error."""

from __future__ import annotations

import csv
import functools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from common import keys
from common.protocol import Intent, encode_intent
from robot_edge.service import main
from tests.support import free_port, wait_until, write_loopback_edge_config

ROOT = Path(__file__).resolve().parents[1]
REST = [0.5] * 12


def write_config(tmp_path: Path, port: int, robot_id: str = "svc1") -> Path:
    return write_loopback_edge_config(
        tmp_path / "robot.toml",
        robot_id,
        port,
        edge={"watchdog": 0.2, "lease_timeout": 0.5},
        regulator={"driver": "dry-run", "path": "commands.csv", "flush_every": 1},
    )


def rows(path: Path) -> list[list[float]]:
    if not path.exists():
        return []
    with path.open() as fh:
        lines = [r for r in csv.reader(fh) if r and r[0] != "time"]
    out = []
    for r in lines:
        try:
            out.append([float(v) for v in r[1:]])
        except ValueError:  # a row being written right now
            continue
    return [r for r in out if len(r) == 12]


wait_until = functools.partial(wait_until, timeout=60.0)


def test_check_validates_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = write_config(tmp_path, 7447)
    assert main(["--config", str(good), "--check"]) == 0
    bad = tmp_path / "bad.toml"
    bad.write_text("[edge]\nwatchdog = 99.0\n")
    assert main(["--config", str(bad)]) == 2
    assert "edge.watchdog = 99.0: allowed range is [0.01, 10.0]" in capsys.readouterr().err


def test_fatal_start_up_error_leaves_rest_pressures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        config = write_config(tmp_path, taken.getsockname()[1])  # Zenoh cannot listen there
        status = main(["--config", str(config), "--log-level", "ERROR"])
    assert status == 1
    written = rows(tmp_path / "commands.csv")
    assert written and written[-1] == REST  # rest was written before Zenoh was even tried


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_while_driving_writes_rest_and_exits_cleanly(tmp_path: Path, signum: int) -> None:
    port = free_port()
    config = write_config(tmp_path, port)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tetra", "edge", "--config", str(config), "--log-level", "WARNING"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    csv_path = tmp_path / "commands.csv"
    robot_gone = threading.Event()
    try:
        wait_until(lambda: len(rows(csv_path)) > 0 or proc.poll() is not None)
        assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
        assert rows(csv_path)[0] == REST  # start-up: rest first
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        with zenoh.open(conf) as session:
            session.liveliness().declare_subscriber(
                keys.robot_liveliness("svc1"),
                lambda s: robot_gone.set() if s.kind == zenoh.SampleKind.DELETE else None,
                history=True,
            )
            token = session.liveliness().declare_token(keys.console_liveliness("svc1", "op1"))
            pub = session.declare_publisher(keys.intent("svc1", "op1"))
            seq = 0

            def driving() -> bool:
                nonlocal seq
                pub.put(
                    encode_intent(
                        Intent(seq=seq, sent=time.monotonic(), console_id="op1", epoch=1, sigma_y=0.12, control="take")
                    )
                )
                seq += 1
                written = rows(csv_path)
                return bool(written) and max(written[-1]) > 1.0  # the limbs are really pressurised

            wait_until(driving)
            proc.send_signal(signum)
            # Keep driving while it shuts down: the edge must still end at rest.
            deadline = time.monotonic() + 30
            while proc.poll() is None and time.monotonic() < deadline:
                driving()
                time.sleep(0.02)
            assert proc.wait(timeout=30) == 0
            wait_until(robot_gone.is_set, timeout=30)  # its Zenoh session was closed (token gone)
            token.undeclare()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    final = rows(csv_path)
    assert final[-1] == REST
    assert max(max(r) for r in final) > 1.0
    assert np.all(np.isfinite(np.array(final)))


def test_pose_from_a_drivers_orientation_source_and_device_status_flattening() -> None:
    from common.kinematics.robot import rot_x
    from common.remap import ORIENTATIONS, detect_top_limb
    from robot_edge.config import EdgeConfig
    from robot_edge.pose import OrientationPose
    from robot_edge.service import EdgeService, _scalars

    service = EdgeService(EdgeConfig.from_mapping({"regulator": {"driver": "lag"}}))
    assert service._pose().top_limb is None  # nothing provides a pose
    tilted = rot_x(2.0)  # toppled well over
    pose = OrientationPose(lambda: tilted).pose(None)
    assert pose.top_limb == detect_top_limb(tilted) != 1
    assert pose.suggested_orientation is not None and ORIENTATIONS[pose.suggested_orientation].top_limb == pose.top_limb
    assert OrientationPose(lambda: None).pose(None).suggested_orientation is None
    assert OrientationPose(lambda: 1 / 0).pose(None).top_limb is None  # a failing source is no pose, never a raise
    flat = _scalars({"fps": 30.0, "stage_ms": {"match": 2.5}, "bad": float("nan"), "obj": object(), 3: "x"})
    assert flat["fps"] == 30.0 and flat["stage_ms.match"] == 2.5 and flat["bad"] is None
    assert isinstance(flat["obj"], str) and 3 not in flat


def test_process_priority_must_stay_below_the_control_thread() -> None:
    from common.config import ConfigError
    from robot_edge.config import EdgeConfig

    EdgeConfig.from_mapping({"edge": {"realtime_priority": 40, "process_priority": 30}})
    with pytest.raises(ConfigError, match=r"edge.process_priority = 40: allowed range is \[0, 39\]"):
        EdgeConfig.from_mapping({"edge": {"realtime_priority": 40, "process_priority": 40}})
