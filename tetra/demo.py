"""``tetra demo``: the whole system on this machine — the edge with the simulated robot, and a console.

Interactive (``make demo``): the edge runs as its own process (as on a robot PC) with the MuJoCo robot
in the obstacle-course world; the console TUI runs in the foreground and reaches it over Zenoh on
loopback. The operator drives with the keyboard at once.

Headless (``tetra demo --headless --duration 30``): the same edge, driven by a scripted stick track
(console/tracks/course.csv by default) through a console link without the TUI; at the end it prints a
summary: distance driven (cycle-averaged path and net, console/trail.py) and heading change (from the
simulation's ground-truth pose), topples, map
rate, command round trip p50/p99 and rejected commands. Exit status 0 when the run was complete (robot
online, control held, states and maps received), 1 otherwise.
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from robot_edge.sim.config import WORLD_NAMES

EDGE_CONFIG = """\
# Written by tetra demo: the simulated robot on loopback (see deploy/robot.sim.toml for the keys).
robot_id = "{robot_id}"

[edge]
control_rate = 100.0
state_rate = 20.0
watchdog = 0.3
lease_timeout = 1.0
slew_rate = 20.0

[zenoh]
mode = "peer"
listen = ["{endpoint}"]
multicast_scouting = false
gossip_scouting = false
link_lease = 1.0

[regulator]
driver = "sim"

[sim]
world = "{world}"

{camera}
"""

CAMERA_SECTION = """\
[camera]
driver = "sim"
calibration_file = "{calibration}"   # the simulated camera writes its exact calibration here

[vision]
matcher = "bm"
block_size = 21
calibration = "{calibration}"
"""

WORLDS = ("obstacle_course", *(w for w in WORLD_NAMES if w != "obstacle_course"))
"""The simulated worlds the demo offers, the obstacle course (its default) first."""
STARTUP_TIMEOUT = 90.0
"""s. The edge builds the MuJoCo model and its renderer before it comes online; on a loaded 2-core
machine that can take tens of seconds."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def write_edge_config(folder: Path, robot_id: str, endpoint: str, world: str, camera: bool) -> Path:
    """The demo's robot TOML in ``folder``."""
    path = folder / "robot.toml"
    section = CAMERA_SECTION.format(calibration=folder / "sim-calibration.yaml") if camera else ""
    path.write_text(EDGE_CONFIG.format(robot_id=robot_id, endpoint=endpoint, world=world, camera=section))
    return path


def start_edge(config: Path, log_path: Path | None) -> subprocess.Popen[bytes]:
    """``tetra edge --config config`` as a child process (its output to ``log_path``, else inherited)."""
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    out = open(log_path, "wb") if log_path is not None else None  # noqa: SIM115 - closed with the process
    try:
        return subprocess.Popen(
            [sys.executable, "-m", "tetra", "edge", "--config", str(config)],
            stdout=out,
            stderr=subprocess.STDOUT if out else None,
            env=env,
        )
    finally:
        if out is not None:
            out.close()  # the child holds its own descriptor


def stop_edge(edge: subprocess.Popen[bytes], timeout: float = 10.0) -> int:
    """SIGINT (the edge writes rest pressures, closes Zenoh, exits), SIGKILL if it does not go in time."""
    if edge.poll() is None:
        edge.send_signal(signal.SIGINT)
        try:
            edge.wait(timeout)
        except subprocess.TimeoutExpired:
            edge.kill()
            edge.wait()
    return edge.returncode


def default_track() -> Path:
    """The scripted stick track that ships with the console."""
    return Path(str(resources.files("console") / "tracks" / "course.csv"))


@dataclass
class Summary:
    """What a headless run measured."""

    duration: float = 0.0
    robot_online: bool = False
    control_held: bool = False
    states: int = 0
    maps: int = 0
    poses: list[tuple[float, float, float, float, int]] = field(default_factory=list)
    """(time s, x m, y m, heading rad, top limb) from the simulation's ground truth."""
    round_trips: list[float] = field(default_factory=list)
    """s. Intent sent -> state echoing it received (includes up to one state period of waiting)."""
    rejected: dict[str, int] = field(default_factory=dict)
    last_error: str | None = None

    period: float = 2.0
    """s. The gait period, over which the hub's sway is averaged out of the path."""

    def distance(self) -> tuple[float, float]:
        """(cycle-averaged path length, net displacement) in m over the ground-truth poses.

        The hub sways back and forth within each gait cycle; summing that sway at the pose rate would count
        it as travel. The path runs through the mean position of each gait period instead, as the console's
        trail measures it (console.trail.driven_distance).
        """
        from console.trail import driven_distance

        return driven_distance([p[:3] for p in self.poses], self.period)

    def heading_change(self) -> float:
        """rad, unwrapped, last minus first."""
        total = 0.0
        for a, b in itertools.pairwise(self.poses):
            total += math.remainder(b[3] - a[3], math.tau)
        return total

    def topples(self) -> int:
        """Number of times the limb on top changed."""
        return sum(1 for a, b in itertools.pairwise(self.poses) if a[4] != b[4])

    def complete(self) -> bool:
        return self.robot_online and self.control_held and self.states > 0

    def report(self) -> str:
        path, net = self.distance()
        rts = sorted(self.round_trips)

        def pct(q: float) -> str:
            return f"{1000 * rts[min(len(rts) - 1, int(q * len(rts)))]:.1f} ms" if rts else "n/a"

        rejected = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items()) if v) or "none"
        lines = [
            f"tetra demo (headless): {self.duration:.1f} s",
            f"  robot online        {'yes' if self.robot_online else 'NO'}; control held: "
            f"{'yes' if self.control_held else 'NO'}",
            f"  distance driven     {100 * path:.1f} cm (cycle-averaged path), {100 * net:.1f} cm net"
            + ("" if self.poses else " (no ground-truth pose received)"),
            f"  heading change      {math.degrees(self.heading_change()):+.1f} deg",
            f"  topples             {self.topples()}",
            f"  states / maps       {self.states} / {self.maps} ({self.maps / max(self.duration, 1e-9):.1f} maps/s)",
            f"  command round trip  p50 {pct(0.5)}, p99 {pct(0.99)} ({len(rts)} samples; intent -> state echo)",
            f"  rejected commands   {rejected}",
        ]
        if self.last_error:
            lines.append(f"  last error          {self.last_error}")
        return "\n".join(lines)


class _Observer:
    """A second Zenoh session that watches the robot's state, maps and ground-truth pose (callbacks store only)."""

    def __init__(self, robot_id: str, console_id: str) -> None:
        self.robot_id = robot_id
        self.console_id = console_id
        self.lock = threading.Lock()
        self.states: list[tuple[bytes, float]] = []
        self.maps = 0
        self.poses: list[bytes] = []

    def on_state(self, sample: Any) -> None:
        with self.lock:
            self.states.append((sample.payload.to_bytes(), time.monotonic()))

    def on_map(self, _sample: Any) -> None:
        with self.lock:
            self.maps += 1

    def on_pose(self, sample: Any) -> None:
        with self.lock:
            self.poses.append(sample.payload.to_bytes())

    def fill(self, summary: Summary) -> None:
        """Decode what arrived into ``summary`` (after the run, off the callbacks)."""
        import msgpack

        from common.protocol import ProtocolError, decode_state

        with self.lock:
            states, summary.maps, poses = list(self.states), self.maps, list(self.poses)
        for payload, received in states:
            try:
                state = decode_state(payload)
            except ProtocolError:
                continue
            summary.states += 1
            summary.rejected = dict(state.rejected)
            if state.safety.lease_holder == self.console_id:
                summary.control_held = True
            echo = state.intent
            if echo is not None and echo.console_id == self.console_id:
                summary.round_trips.append(received - echo.sent)  # one host: one monotonic clock
        last_time = -math.inf
        for payload in poses:
            try:
                pose = msgpack.unpackb(payload, raw=False)
                t, (x, y, _z), heading, top = pose["time"], pose["position"], pose["heading"], pose["top_limb"]
                entry = (float(t), float(x), float(y), float(heading), int(top))
            except (ValueError, TypeError, KeyError, msgpack.ExtraData):
                continue
            if entry[0] > last_time and all(math.isfinite(v) for v in entry[:4]):
                summary.poses.append(entry)
                last_time = entry[0]


def run_headless(robot_id: str, endpoint: str, duration: float, track: Path) -> Summary:
    """Drive the robot at ``endpoint`` with the stick ``track`` for ``duration`` s; measure the run."""
    import zenoh

    from common import keys
    from common.config import DEFAULT_CONFIG
    from console.controls import OperatorControls
    from console.input.replay import ReplayStick, load_track
    from console.link import ZenohLink, zenoh_config
    from kit.zenoh import ConsoleZenohSettings

    console_id = f"demo-{os.getpid()}"
    settings = ConsoleZenohSettings(mode="peer", connect=(endpoint,))
    stick = ReplayStick(DEFAULT_CONFIG.joystick, load_track(track))
    link = ZenohLink(robot_id, console_id, settings, stick, controls=OperatorControls(want_control=True))
    observer = _Observer(robot_id, console_id)
    summary = Summary()
    robot_alive = threading.Event()

    def on_robot_token(sample: Any) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            robot_alive.set()

    with zenoh.open(zenoh_config(settings)) as session:
        session.declare_subscriber(keys.state(robot_id), observer.on_state)
        session.declare_subscriber(keys.disparity(robot_id), observer.on_map)
        session.declare_subscriber(keys.sim_pose(robot_id), observer.on_pose)
        session.liveliness().declare_subscriber(keys.robot_liveliness(robot_id), on_robot_token, history=True)
        # Wait for the robot before the stick track starts, so that the whole track is driven: its token
        # comes with its Zenoh session, its first state only once the simulation and camera run (on a
        # loaded machine tens of seconds later), so wait for both.
        deadline = time.monotonic() + STARTUP_TIMEOUT
        summary.robot_online = robot_alive.wait(STARTUP_TIMEOUT)
        while summary.robot_online and not observer.states and time.monotonic() < deadline:
            time.sleep(0.05)
        if not summary.robot_online or not observer.states:
            summary.robot_online = False
            summary.last_error = f"the robot did not come online within {STARTUP_TIMEOUT:.0f} s"
            return summary
        with observer.lock:
            observer.states.clear()
            observer.maps = 0
            observer.poses.clear()
        start = time.monotonic()
        link.start()
        try:
            while time.monotonic() - start < duration:
                time.sleep(0.1)
            status = link.status()
            summary.last_error = status.last_error
        finally:
            link.close()
        summary.duration = time.monotonic() - start
        time.sleep(0.3)  # the last states and poses in flight
    observer.fill(summary)
    return summary


def main(argv: list[str]) -> int:
    """Entry point of ``tetra demo``."""
    parser = argparse.ArgumentParser(
        prog="tetra demo",
        description="The whole system on this machine: the edge with the simulated robot (MuJoCo) in its own "
                    "process, and the console TUI talking to it over Zenoh on loopback.",
        epilog="Headless: 'tetra demo --headless --duration 30' drives the shipped stick track instead of the "
               "TUI and prints a summary (distance driven, heading change, topples, map rate, command round "
               "trip, rejected commands); exit status 0 when the run was complete. See docs/console.md.",
    )  # fmt: skip
    parser.add_argument("--world", choices=WORLDS, default="obstacle_course", help="simulated world")
    parser.add_argument("--headless", action="store_true", help="no TUI: scripted stick, summary at the end")
    parser.add_argument("--duration", type=float, default=30.0, help="s, headless run length (default 30)")
    parser.add_argument("--track", type=Path, help="stick track CSV for --headless (default: the course track)")
    parser.add_argument("--robot", default="sim1", help="robot id (default sim1)")
    parser.add_argument("--port", type=int, default=0, help="loopback port of the edge (default: a free one)")
    parser.add_argument("--no-camera", action="store_true", help="run without the simulated stereo camera")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration {args.duration}: expected a positive number of seconds")
    track = args.track or default_track()
    if args.headless and not track.is_file():
        parser.error(f"--track {track}: no such file")
    endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
    with tempfile.TemporaryDirectory(prefix="tetra-demo-") as tmp:
        folder = Path(tmp)
        config = write_edge_config(folder, args.robot, endpoint, args.world, camera=not args.no_camera)
        log_path = folder / "edge.log"
        edge = start_edge(config, log_path)
        try:
            if args.headless:
                summary = run_headless(args.robot, endpoint, args.duration, track)
                print(summary.report())
                status = 0 if summary.complete() else 1
            else:
                from console.app import main as console_main

                status = console_main(
                    ["--robot", args.robot, "--connect", endpoint, "--mode", "peer", "--robot-config", str(config)]
                )
        finally:
            code = stop_edge(edge)
            if code not in (0, None) or (args.headless and status != 0):
                print(f"tetra demo: edge exited with status {code}; its log:", file=sys.stderr)
                print(log_path.read_text(errors="replace")[-4000:], file=sys.stderr)
    return status
