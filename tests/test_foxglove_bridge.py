"""The Foxglove bridge (viewer/bridge.py) against a real in-process edge, watched by a WebSocket client that
speaks Foxglove's protocol (tests/foxglove_client.py) and decodes every channel with its advertised schema.

Everything on 127.0.0.1, free ports, scouting off; every Zenoh session in a ``with`` block. The edge runs the
``lag`` regulators (no camera, no simulation), so a second session stands in for its vision worker and its
simulation's ground truth: it puts maps and poses on the robot's own keys exactly as the edge would.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgpack
import numpy as np
import pytest
import zenoh

from common import keys
from common.config import RobotConfig
from common.imagemsg import CODEC_JPEG, LAYOUT_LEFT_RECTIFIED, ImageHeader, pack_image
from common.kinematics.module import configuration_from_lengths, lengths_from_pressures, project_to_backbone
from common.kinematics.robot import tip_positions
from common.mapcodec import Nearest, depth_image_mm, encode_map
from common.protocol import Intent, encode_intent
from kit.zenoh import ConsoleZenohSettings
from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService
from tests.foxglove_client import FoxgloveClient
from tests.support import free_port, loopback_peer_config, wait_until
from viewer import bridge as bridge_module
from viewer.bridge import FoxgloveBridge

ROBOT = "fox1"
WAIT = 60.0  # s; bounds a failing test on a loaded 2-core machine, never a measurement
FOCAL, BASELINE = 300.0, 0.06
DISPARITY_PX = 20.0  # the stand-in map: a wall at f B / d = 0.9 m, the nearest obstacle at (200, 60) px


@contextmanager
def edge_on(port: int) -> Iterator[EdgeService]:
    config = EdgeConfig.from_mapping(
        {
            "robot_id": ROBOT,
            "edge": {
                "control_rate": 100.0,
                "state_rate": 20.0,
                "watchdog": 0.3,
                "lease_timeout": 0.5,
                "slew_rate": 1e4,
                "max_intent_delay": 0.0,
            },
            "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
            "regulator": {"driver": "lag", "tau": 0.0},
        }
    )
    service = EdgeService(config)
    service.start()
    try:
        yield service
    finally:
        service.stop()


def bridge_on(*ports: int, **kw: Any) -> FoxgloveBridge:
    """A bridge on a free WebSocket port, connecting to these Zenoh peers (peers do not relay each other's
    samples with gossip off, so it connects to the stand-in's session as well as to the edge)."""
    settings = ConsoleZenohSettings(connect=tuple(f"tcp/127.0.0.1:{p}" for p in ports), link_lease=1.0)
    return FoxgloveBridge(ROBOT, settings, port=0, **kw)


class Console:
    """A driving console: its token and 50 Hz intents (take control, stick forward)."""

    def __init__(self, session: Any, console_id: str = "op1", sigma_y: float = 0.1) -> None:
        self.session, self.id, self.sigma_y = session, console_id, sigma_y
        self.token = session.liveliness().declare_token(keys.console_liveliness(ROBOT, console_id))
        self.pub = session.declare_publisher(keys.intent(ROBOT, console_id))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        seq = 0
        while not self._stop.wait(0.02):
            self.pub.put(
                encode_intent(
                    Intent(
                        seq=seq,
                        sent=time.monotonic(),
                        console_id=self.id,
                        epoch=7,
                        sigma_y=self.sigma_y,
                        control="take",
                    )
                )
            )
            seq += 1

    def __enter__(self) -> Console:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


class StandIn:
    """Maps and poses on the robot's keys at ~15 and ~20 Hz, as the edge's vision worker and simulation put them."""

    def __init__(self, session: Any, image_key: str | None = None) -> None:
        self.session = session
        self.map_pub = session.declare_publisher(keys.disparity(ROBOT))
        self.pose_pub = session.declare_publisher(keys.sim_pose(ROBOT))
        self.image_pub = session.declare_publisher(image_key) if image_key else None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        disparity = np.full((24, 32), int(16 * DISPARITY_PX), np.int16)
        disparity[:4, :4] = -16  # no match: code 0
        self.map = encode_map(
            disparity,
            sequence=1,
            capture_time=0.0,
            focal_px=FOCAL,
            baseline_m=BASELINE,
            min_disparity=0,
            num_disparities=64,
            nearest=Nearest(FOCAL * BASELINE / DISPARITY_PX, 20.0, 6.0),
        )
        self.position = [0.1, -0.2, 0.15]
        yaw = 0.3
        self.rotation = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        self.pose = msgpack.packb(
            {
                "schema": 1,
                "time": 1.0,
                "position": self.position,
                "rotation": self.rotation,
                "quaternion": [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
                "heading": yaw,
                "top_limb": 1,
            }
        )
        self.jpeg = b"\xff\xd8\xff\xe0 not really a jpeg, forwarded as it is \xff\xd9"
        self.image = pack_image(
            ImageHeader(
                codec=CODEC_JPEG,
                quality=80,
                layout=LAYOUT_LEFT_RECTIFIED,
                channels=3,
                width=32,
                height=24,
                rate=15.0,
                sequence=1,
                capture_time=0.0,
                index=0,
            ),
            self.jpeg,
        )  # the edge's camera-image message (common/imagemsg.py)

    def _run(self) -> None:
        while not self._stop.wait(0.06):
            self.map_pub.put(self.map, encoding="application/x-tetra-mapcodec")
            self.pose_pub.put(self.pose, encoding="application/msgpack")
            if self.image_pub is not None:
                self.image_pub.put(self.image, encoding="application/x-tetra-image")

    def __enter__(self) -> StandIn:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def wait_topics(client: FoxgloveClient, topics: set[str], what: str = "") -> None:
    def check() -> bool:
        if client.state.error is not None:
            raise client.state.error
        return all(client.messages(t) for t in topics)

    wait_until(
        check,
        what=what or f"messages on {sorted(topics)}; missing {sorted(t for t in topics if not client.messages(t))}",
        timeout=WAIT,
    )


def test_every_channel_decodes_with_its_advertised_schema() -> None:
    port, stand_in_port = free_port(), free_port()
    with (
        edge_on(port),
        zenoh.open(loopback_peer_config(listen=stand_in_port, connect=port)) as session,
        Console(session) as op,
        StandIn(session, keys.image(ROBOT)) as stand_in,
        bridge_on(port, stand_in_port) as bridge,
        FoxgloveClient(bridge.port) as client,
    ):
        topics = {
            "/tetra/scene",
            "/tf",
            "/tetra/depth",
            "/tetra/depth/calibration",
            "/tetra/nearest",
            "/tetra/path",
            "/tetra/state",
            "/tetra/stick",
            "/tetra/sim_pose",
            "/tetra/depth/info",
            "/tetra/bridge",
            "/tetra/image",
        }
        wait_topics(client, topics)
        # the robot moves: wait for a forward gait with bent limbs in the plots
        wait_until(
            lambda: any(
                s["gait"]["mode"] == "forward" and max(s["limbs"][f"L{j}"]["phi"] for j in (3, 4)) > 0.1
                for s in client.decoded("/tetra/state")
            ),
            "a forward gait in /tetra/state",
            timeout=WAIT,
        )
        channels = client.channels()
        decoded = {t: client.decoded(t) for t in topics}
        stats = bridge.stats()

    assert client.state.subprotocol == "foxglove.sdk.v1"
    assert client.state.error is None
    assert {channels[t].schema_name for t in ("/tetra/scene", "/tetra/nearest", "/tetra/path")} == {
        "foxglove.SceneUpdate"
    }
    assert channels["/tf"].schema_name == "foxglove.FrameTransforms"
    assert channels["/tetra/depth"].schema_name == "foxglove.RawImage"
    assert channels["/tetra/image"].schema_name == "foxglove.CompressedImage"
    assert channels["/tetra/state"].encoding == "json" and channels["/tetra/state"].schema_name == "tetra.State"
    assert stats.errors == 0, stats.last_error
    config = RobotConfig()

    # the state plots: every numeric field, validated by the JSON Schema in decoded(); pressures by limb/PMA
    states = decoded["/tetra/state"]
    moving = next(s for s in reversed(states) if s["gait"]["mode"] == "forward")
    pressures = np.array([moving["pressures"][f"L{j}"][f"P{i}"] for j in range(1, 5) for i in range(1, 4)])
    theta, phi = configuration_from_lengths(
        project_to_backbone(
            lengths_from_pressures(pressures.reshape(4, 3), config.pressure.gain, config.pressure.offset)
        ),
        config.module.radius,
    )
    assert [moving["limbs"][f"L{j + 1}"]["phi"] for j in range(4)] == pytest.approx(phi.tolist(), abs=1e-12)
    assert moving["safety"]["lease_holder"] == op.id and moving["safety"]["state"] == "running"
    assert moving["gait"]["mode_index"] == bridge_module_modes().index("forward")

    # the scene of that same state (same log time): the limb tips are eq. (6)'s tips of those pressures
    scene_by_time = {m.log_time: m for m in client.messages("/tetra/scene")}
    state_times = [m.log_time for m in client.messages("/tetra/state")]
    t_moving = state_times[states.index(moving)]
    update = channels["/tetra/scene"].decoder()(scene_by_time[t_moving].payload)
    entities = {e.id: e for e in update.entities}
    assert set(entities) == {"limbs", "body", "support", "cog"}
    assert all(e.frame_id == "robot" for e in entities.values())
    tips = np.array([[line.points[-1].x, line.points[-1].y, line.points[-1].z] for line in entities["limbs"].lines])
    assert tips == pytest.approx(tip_positions(config, theta, phi), abs=1e-9)
    # the support entity: a dot per contact of the rigid picture, the polygon through them when there are 3
    contacts = moving["stability"]["contacts"]
    assert contacts >= 1 and len(entities["support"].spheres) == contacts
    assert [len(line.points) for line in entities["support"].lines] == ([contacts] if contacts >= 2 else [])

    # transforms: the true pose from sim/pose, the commanded Limb1 tip, the camera on it
    pairs = {(t.parent_frame_id, t.child_frame_id) for m in decoded["/tf"] for t in m.transforms}
    assert {("world", "robot"), ("robot", "limb1_tip"), ("limb1_tip", "camera")} <= pairs
    world = [t for m in decoded["/tf"] for t in m.transforms if t.child_frame_id == "robot"][-1]
    assert [world.translation.x, world.translation.y, world.translation.z] == pytest.approx(stand_in.position)
    assert (world.rotation.z, world.rotation.w) == pytest.approx((math.sin(0.15), math.cos(0.15)))

    # the depth map as a 16UC1 image in mm, 0 where there was no match
    image = decoded["/tetra/depth"][-1]
    assert (image.encoding, image.width, image.height, image.step, image.frame_id) == ("16UC1", 32, 24, 64, "camera")
    depth = np.frombuffer(image.data, "<u2").reshape(24, 32)
    assert depth[0, 0] == 0 and np.all(depth[5:, 5:] == round(1000 * FOCAL * BASELINE / DISPARITY_PX))
    calibration = decoded["/tetra/depth/calibration"][-1]
    assert list(calibration.K) == [FOCAL, 0.0, 15.5, 0.0, FOCAL, 11.5, 0.0, 0.0, 1.0]
    # the nearest obstacle in the camera frame: x = (u - cx) Z / f
    nearest = decoded["/tetra/nearest"][-1].entities[0]
    z = FOCAL * BASELINE / DISPARITY_PX
    p = nearest.spheres[0].pose.position
    assert (nearest.frame_id, p.x, p.y, p.z) == pytest.approx(
        ("camera", (20 - 15.5) * z / FOCAL, (6 - 11.5) * z / FOCAL, z)
    )

    # sticks, pose, map info, the camera image's picture forwarded as it came (its message's header stripped)
    assert {(s["console"], s["sigma_y"]) for s in decoded["/tetra/stick"]} == {(op.id, 0.1)}
    assert decoded["/tetra/sim_pose"][-1]["position"] == pytest.approx(stand_in.position)
    assert decoded["/tetra/depth/info"][-1]["bytes"] == len(stand_in.map)
    frame = decoded["/tetra/image"][-1]
    assert (frame.format, frame.data, frame.frame_id) == ("jpeg", stand_in.jpeg, "camera")
    assert decoded["/tetra/bridge"][-1]["config"] == "robot"  # the kinematics use the robot's own configuration
    check_layout(channels, decoded)


def layout_references(layout: Any) -> set[str]:
    """Every message path ("/topic" or "/topic.field.field") and topic that the layout's panels name."""
    found: set[str] = set()
    if isinstance(layout, dict):
        for key, value in layout.items():
            if key in {"value", "topicPath", "imageTopic", "calibrationTopic"} and isinstance(value, str):
                found.add(value)
            elif key == "topics" and isinstance(value, dict):
                found.update(value)
            else:
                found |= layout_references(value)
    elif isinstance(layout, list):
        for item in layout:
            found |= layout_references(item)
    return found


def check_layout(channels: dict[str, Any], decoded: dict[str, list[Any]]) -> None:
    """The shipped layout names only advertised topics, and each of its plot paths exists in a real message."""
    from pathlib import Path

    layout = json.loads((Path(__file__).resolve().parents[1] / "deploy" / "foxglove" / "tetra.json").read_text())
    refs = layout_references(layout["configById"])
    assert refs, "the layout names no topic"
    for ref in sorted(refs):
        topic, _, path = ref.partition(".")
        assert topic in channels, f"layout names {topic!r}, which the bridge does not advertise"
        if path:
            obj = decoded[topic][-1]
            for part in path.split("."):
                assert isinstance(obj, dict) and part in obj, f"layout path {ref!r} is not in the {topic} messages"
                obj = obj[part]
    panels = {key.split("!")[0] for key in layout["configById"]}
    assert {"3D", "Image", "Plot", "StateTransitions"} <= panels


def bridge_module_modes() -> tuple[str, ...]:
    from viewer.foxglove_messages import GAIT_MODES

    return GAIT_MODES


def test_depth_image_is_f_b_over_d_in_millimetres() -> None:
    from common.mapcodec import decode_codes

    disparity = np.array([[16 * 20, 16 * 40, -16], [16 * 1, 16 * 63, 16 * 20 + 8]], np.int16)
    header, codes = decode_codes(
        encode_map(
            disparity,
            sequence=0,
            capture_time=0.0,
            focal_px=FOCAL,
            baseline_m=BASELINE,
            min_disparity=0,
            num_disparities=64,
        )
    )
    mm = depth_image_mm(header, codes)
    expected = [[900, 450, 0], [18000, round(18000 / 63), round(18000 / 20.5)]]
    assert mm.dtype == np.uint16 and mm.tolist() == expected


@pytest.mark.slow
def test_robot_coming_and_going_and_two_bridges_that_never_command() -> None:
    """The bridge starts before the robot, follows it through a restart, and neither of two bridges ever puts
    anything or declares a token: a watcher they both connect to sees nothing from them, and the console keeps
    the lease."""
    port, watch_port = free_port(), free_port()
    seen: list[str] = []
    with (
        zenoh.open(loopback_peer_config(listen=watch_port)) as watcher,
        bridge_on(port, watch_port) as first,
        bridge_on(port, watch_port) as second,
        FoxgloveClient(first.port) as c1,
        FoxgloveClient(second.port) as c2,
    ):
        watcher.declare_subscriber(f"tetra/{ROBOT}/**", lambda s: seen.append(str(s.key_expr)))
        watcher.liveliness().declare_subscriber(
            f"tetra/{ROBOT}/alive/**", lambda s: seen.append(str(s.key_expr)), history=True
        )
        wait_until(lambda: len(list(watcher.info.peers_zid())) >= 2, "both bridges connected to the watcher")
        wait_topics(c1, {"/tetra/bridge"}, "the bridge's status before any robot")
        assert json.loads(c1.messages("/tetra/bridge")[-1].payload)["robot_alive"] == 0
        for round_ in range(2):
            with edge_on(port), zenoh.open(loopback_peer_config(connect=port)) as session, Console(session):
                for client in (c1, c2):
                    before = len(client.messages("/tetra/state"))
                    wait_until(
                        lambda c=client, b=before: any(
                            s["safety"]["lease_holder"] == "op1" for s in c.decoded("/tetra/state")[b:]
                        ),
                        f"states with op1 in control (round {round_})",
                        timeout=WAIT,
                    )
                wait_until(
                    lambda r=round_: sum("online" in s["message"] for s in c1.status()) > r,
                    "an 'online' status",
                    timeout=WAIT,
                )
            # the robot left: the bridges say so and clear the scene
            wait_until(
                lambda r=round_: sum("offline" in s["message"] for s in c1.status()) > r,
                "an 'offline' status",
                timeout=WAIT,
            )
            wait_until(
                lambda: any(not u.entities and u.deletions for u in c1.decoded("/tetra/scene")),
                "a cleared scene",
                timeout=WAIT,
            )
        states = c1.decoded("/tetra/state") + c2.decoded("/tetra/state")
        assert first.stats().errors == 0 and second.stats().errors == 0
    assert seen == []
    # once op1 holds the lease no one else ever does (the console's own start-up races, such as an intent
    # before its token, may be rejected by the edge and are not the bridges': they put nothing, above)
    holders = [s["safety"]["lease_holder"] for s in states]
    assert "op1" in holders and set(holders[holders.index("op1") :]) <= {"op1", None}


@pytest.mark.slow
def test_tetra_foxglove_command_serves_and_stops_on_sigint() -> None:
    """``tetra foxglove`` as a process: prints where to connect, serves the protocol, exits 0 on SIGINT."""
    import signal
    import subprocess
    import sys

    ws_port, zenoh_port = free_port(), free_port()
    cmd = [
        sys.executable,
        "-m",
        "tetra.cli",
        "foxglove",
        "--robot",
        ROBOT,
        "--port",
        str(ws_port),
        "--connect",
        f"tcp/127.0.0.1:{zenoh_port}",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert proc.stdout is not None
        lines: list[str] = []
        while not any("ws://" in x for x in lines) and len(lines) < 20:  # log lines may come first
            lines.append(proc.stdout.readline())
        assert any(f"ws://127.0.0.1:{ws_port}" in line for line in lines), lines
        with FoxgloveClient(ws_port) as client:
            wait_until(lambda: "/tetra/scene" in client.channels(), "the bridge's channels advertised", timeout=WAIT)
            assert client.state.server_info["name"] == f"tetra {ROBOT}"
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert "stopped" in out


def test_bad_arguments_are_refused_clearly(capsys: pytest.CaptureFixture[str]) -> None:
    assert bridge_module.main(["--robot", "no/slashes"]) == 2
    assert "robot id" in capsys.readouterr().err
    assert bridge_module.main(["--robot", ROBOT, "--port", "70000"]) == 2
    assert "--port" in capsys.readouterr().err
