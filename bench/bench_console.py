"""Console benchmark: map updates drawn per second and the console's CPU share at 60 maps/s.

Goal (issue 6): >= 30 drawn map updates per second using <= 50 % of one core while receiving 60 maps per
second; the newest map always wins (no backlog: the age of each drawn map stays within a frame or two).

A publisher *process* (this file with ``--publisher``) plays the robot: it holds the robot's liveliness
token and publishes 320x240 disparity maps at 60 Hz (``common.mapcodec``, the edge's default codec; a
block-matching-like map: ground plane, two obstacles, speckle holes and noise, different every frame) and
a robot state at 20 Hz. This process runs the real console, ``TetraConsole`` with a ``ZenohLink`` over
loopback, headless (Textual's test driver: the compositor renders every frame, the output is discarded),
and measures with ``time.process_time`` (CPU of this whole process: UI thread, link sender at 50 Hz, Zenoh
threads) over the window. The map age is draw time minus capture time (one host, one monotonic clock).

Through a browser (``--web``): the same publisher, ``tetra console --web`` as a server process (textual-serve)
and Debian's chromium (headless, Playwright) on its page, sized to about 120x40 cells. What is measured is
the server side: the CPU of the web server process and of the console process it starts for the page (user +
system time from /proc, over the window); the maps drawn per second are the console's own figure ("drawn
N/s" on its link line), read from the page's screen (the bytes its WebSocket delivered, through pyte).

With ``--cost``: no publisher and no Zenoh; the app against a scripted link in this process, and the CPU time of
the UI thread (``time.thread_time``: what a busy machine takes away from the wall clock, it does not add here) for
one map drawn, one status refresh and both in one frame, each averaged over 200 steps. A figure that moves little
with the machine's load, for comparing two versions of the console.

Run:  .venv/bin/python bench/bench_console.py [--seconds 10] [--rate 60] [--size 120x40] [--web | --cost]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

ROBOT = "benchbot"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def maps(count: int, seed: int = 0) -> list[np.ndarray]:
    """``count`` different 240x320 fixed-point disparity maps (int16, 1/16 px) like StereoBM output."""
    rng = np.random.default_rng(seed)
    rows = np.arange(240, dtype=np.float32)[:, None]
    out = []
    for k in range(count):
        d = np.broadcast_to(6.0 + 34.0 * np.clip((rows - 90) / 150, 0, 1), (240, 320)).copy()
        x0 = 60 + (k * 3) % 120
        d[70:170, x0 : x0 + 70] = 30.0 + 4.0 * np.sin(k / 10)
        d[100:200, 230:300] = 18.0
        d += rng.normal(0.0, 0.4, d.shape).astype(np.float32)
        d16 = np.round(d * 16).astype(np.int16)
        d16[:40] = -16  # sky / no texture
        d16[rng.random(d.shape) < 0.12] = -16  # speckle holes
        out.append(d16)
    return out


def publisher(port: int, rate: float, seconds: float) -> int:
    import zenoh

    from common import keys
    from common.mapcodec import FLAG_CALIBRATED, Nearest, encode_map
    from common.protocol import GaitStatus, RobotState, SafetyStatus, encode_state

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    frames = maps(64)
    with zenoh.open(conf) as session:
        token = session.liveliness().declare_token(keys.robot_liveliness(ROBOT))
        map_pub = session.declare_publisher(keys.disparity(ROBOT), congestion_control=zenoh.CongestionControl.DROP)
        state_pub = session.declare_publisher(keys.state(ROBOT))
        start = time.monotonic()
        period = 1.0 / rate
        k = 0
        while time.monotonic() - start < seconds:
            now = time.monotonic()
            map_pub.put(
                encode_map(
                    frames[k % len(frames)],
                    sequence=k,
                    capture_time=now,
                    focal_px=300.0,
                    baseline_m=0.06,
                    min_disparity=0,
                    num_disparities=64,
                    nearest=Nearest(0.4 + 0.3 * np.sin(k / 50), 160.0, 120.0),
                    flags=FLAG_CALIBRATED,
                )
            )
            if k % max(1, round(rate / 20)) == 0:
                state_pub.put(encode_state(RobotState(
                    robot_id=ROBOT, seq=k, time=now, pressures=tuple(0.5 + 0.1 * i for i in range(12)),
                    gait=GaitStatus(mode="forward", rho3=0.08, rho4=0.06, phase=(k / rate / 2.0) % 1.0),
                    safety=SafetyStatus(state="running", watchdog_tripped=False, lease_holder=None),
                )))  # fmt: skip
            k += 1
            delay = start + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        del token
    return 0


async def console(port: int, seconds: float, size: tuple[int, int]) -> dict[str, float]:
    from common.config import JoystickConfig
    from console.app import TetraConsole
    from console.controls import OperatorControls
    from console.input.keyboard import KeyboardStick
    from console.link import ZenohLink
    from kit.zenoh import ConsoleZenohSettings

    settings = ConsoleZenohSettings(connect=(f"tcp/127.0.0.1:{port}",))
    link = ZenohLink(
        ROBOT, "bench", settings, KeyboardStick(JoystickConfig()), controls=OperatorControls(want_control=False)
    )
    ages: list[float] = []
    take = link.take_map

    def timed_take():  # type: ignore[no-untyped-def]
        frame = take()
        if frame is not None:
            ages.append(time.monotonic() - frame.header.capture_time)
        return frame

    link.take_map = timed_take  # type: ignore[method-assign]
    app = TetraConsole(link, robot_id=ROBOT)
    async with app.run_test(size=size):
        deadline = time.monotonic() + 15.0
        while app.maps_drawn < 10 and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        if app.maps_drawn < 10:
            raise SystemExit("no maps arrived: is the publisher running?")
        await asyncio.sleep(1.0)  # settle
        ages.clear()
        received0, drawn0, laid0 = link.status().counters["maps"], app.maps_drawn, app.depth.image.frames_drawn
        wall0, cpu0, ui0 = time.monotonic(), time.process_time(), time.thread_time()
        await asyncio.sleep(seconds)
        wall, cpu, ui = time.monotonic() - wall0, time.process_time() - cpu0, time.thread_time() - ui0
        received, drawn = link.status().counters["maps"] - received0, app.maps_drawn - drawn0
        laid = app.depth.image.frames_drawn - laid0
        malformed = link.status().counters["map_malformed"]
    ages_ms = sorted(a * 1000 for a in ages)
    return {
        "received_per_s": received / wall, "drawn_per_s": drawn / wall, "laid_out_per_s": laid / wall,
        "cpu_share": cpu / wall, "ui_share": ui / wall, "cpu_ms_per_drawn": 1000 * cpu / max(drawn, 1),
        "age_p50_ms": statistics.median(ages_ms),
        "age_p99_ms": ages_ms[min(len(ages_ms) - 1, int(0.99 * len(ages_ms)))], "age_max_ms": ages_ms[-1],
        "malformed": float(malformed), "seconds": wall,
    }  # fmt: skip


async def cost(size: tuple[int, int], count: int = 200) -> dict[str, float]:
    """UI-thread CPU of one map drawn and one status refresh, in process (see ``--cost``)."""
    from common.mapcodec import FLAG_CALIBRATED, Nearest, decode_map, encode_map
    from console.link import MapFrame, depth_m
    from tests.test_console_app import ScriptedLink, frozen_app, scripted_state

    frames = []
    for k, d in enumerate(maps(16)):
        header, disparity = decode_map(encode_map(
            d, sequence=k, capture_time=0.0, focal_px=300.0, baseline_m=0.06, min_disparity=0, num_disparities=64,
            nearest=Nearest(0.4 + 0.3 * np.sin(k / 5), 160.0, 120.0), flags=FLAG_CALIBRATED))  # fmt: skip
        frames.append(MapFrame(header, depth_m(header, disparity), 0.0))
    link = ScriptedLink(scripted_state())
    app = frozen_app(link)
    out: dict[str, float] = {}
    async with app.run_test(size=size):
        await asyncio.sleep(1.0)
        for timer in list(app._timers):  # the app's own polls: this loop drives it
            timer.stop()
        await asyncio.sleep(0.2)

        def draw(i: int) -> None:
            link._map = frames[i % len(frames)]
            app.poll_map()

        cases = {"map": draw, "status": lambda i: app.poll_status(),
                 "map_and_status": lambda i: (draw(i), app.poll_status())}  # fmt: skip
        for name, step in cases.items():
            t0 = time.thread_time()
            for i in range(count):
                step(i)
                await asyncio.sleep(1 / 30)  # the screen's refresh runs in between, as it does live
            out[name] = 1000 * (time.thread_time() - t0) / count
    return out


def tree_cpu(pid: int) -> float:
    """s of CPU (user + system) used so far by ``pid`` and every live descendant (Linux /proc)."""
    return tree(pid)[0]


def tree(pid: int) -> tuple[float, int]:
    """(s of CPU used so far, number of live processes) of ``pid`` and its descendants (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    alive = 0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
            alive += fields[0] != "Z"
            for task in Path(f"/proc/{p}/task").iterdir():
                todo.extend(int(c) for c in (task / "children").read_text().split())
        except (OSError, IndexError, ValueError):
            continue
    return total, alive


def web(port: int, seconds: float, size: tuple[int, int], screenshot: str | None = None) -> dict[str, float]:
    """The console through a browser; server-side CPU (see the module docstring)."""
    import re
    import shutil

    from playwright.sync_api import sync_playwright

    from tests.web_page import CAPTURE, PageScreen

    token = "bench-token-0123456789abcdef"
    web_port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "tetra", "console", "--web", "--web-port", str(web_port), "--robot", ROBOT,
         "--connect", f"tcp/127.0.0.1:{port}", "--watch", "--console-id", "bench"],
        env={**os.environ, "TETRA_WEB_TOKEN": token}, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert server.stdout is not None
        for line in server.stdout:
            if "open http" in line:
                break
        log: list[str] = []  # the server's log from here on, read so that a full pipe never stops it
        threading.Thread(target=lambda: log.extend(server.stdout or ()), daemon=True).start()
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1200, "height": 800})
            page.add_init_script(CAPTURE)
            page.goto(f"http://127.0.0.1:{web_port}/?token={token}")
            view = PageScreen(page)
            screen = view.screen

            def drawn() -> float | None:
                m = re.search(r"drawn ([0-9.]+)/s", view.text())
                return float(m.group(1)) if m else None

            deadline = time.monotonic() + 150
            while time.monotonic() < deadline and (drawn() or 0.0) < 5:
                page.wait_for_timeout(200)
            cols, rows = screen.columns, screen.lines
            width, height = round(1200 * size[0] / cols) + 4, round(800 * size[1] / rows) + 4
            page.set_viewport_size({"width": width, "height": height})
            while time.monotonic() < deadline + 30 and (screen.columns, screen.lines) == (cols, rows):
                page.wait_for_timeout(200)  # until the page's terminal has taken the new size
                view.text()
            page.wait_for_timeout(2000)
            view.text()
            cpu0, wall0 = tree_cpu(server.pid), time.monotonic()
            samples = []
            while time.monotonic() - wall0 < seconds:
                page.wait_for_timeout(1000)
                if (d := drawn()) is not None:
                    samples.append(d)
            (cpu, processes), wall = tree(server.pid), time.monotonic() - wall0
            cpu -= cpu0
            if server.poll() is not None or processes < 2:  # the server and the page's console (and its shell)
                raise SystemExit(
                    f"the web server or the page's console exited during the run ({processes} "
                    f"processes left):\n{''.join(log[-40:])}"
                )
            if cpu <= 0:
                raise SystemExit(f"no CPU time counted for the server's processes ({processes}): not measured")
            cols, rows = screen.columns, screen.lines
            if screenshot:
                page.screenshot(path=screenshot)
            browser.close()
    finally:
        server.terminate()
        server.wait(20)
    return {
        "cpu_share": cpu / wall,
        "drawn_per_s": statistics.median(samples) if samples else 0.0,
        "cols": float(cols),
        "rows": float(rows),
        "seconds": wall,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=60.0, help="maps per second published")
    parser.add_argument("--size", default="120x40", help="terminal size COLSxROWS")
    parser.add_argument("--web", action="store_true", help="through tetra console --web and headless chromium")
    parser.add_argument("--screenshot", metavar="PNG", help="with --web: save the page at the end (docs/img/)")
    parser.add_argument(
        "--cost",
        action="store_true",
        help="no publisher: the UI thread's CPU per map drawn and per status refresh, in process",
    )
    parser.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publisher:
        return publisher(args.port, args.rate, args.seconds)
    cols, rows = (int(v) for v in args.size.split("x"))
    if args.cost:
        c = asyncio.run(cost((cols, rows)))
        both = c["map_and_status"] - c["map"]  # a status refresh in the same frame as a map
        share = (30 * c["map"] + 10 * both) / 1000
        print(f"console at {cols}x{rows}, UI thread CPU per step (in process, scripted link, 200 steps each):")
        print(f"  one map drawn            {c['map']:6.2f} ms   (poll, decode-free layout, the screen's refresh)")
        print(f"  one status refresh       {c['status']:6.2f} ms   alone, {both:.2f} ms in a frame with a map")
        print(
            f"  30 maps/s + 10 Hz status {100 * share:6.1f} % of one core, UI thread only (link thread and Zenoh "
            "not included)"
        )
        print(f"reproduce: .venv/bin/python bench/bench_console.py --cost --size {args.size}")
        return 0
    port = free_port()
    root = str(Path(__file__).resolve().parent.parent)
    # the web console's process starts only once the page connects: keep publishing through its start-up
    extra = 200 if args.web else 20
    command = [
        sys.executable,
        __file__,
        "--publisher",
        "--port",
        str(port),
        "--rate",
        str(args.rate),
        "--seconds",
        str(args.seconds + extra),
    ]
    proc = subprocess.Popen(command, env={**os.environ, "PYTHONPATH": root})
    try:
        time.sleep(1.0)
        if args.web:
            w = web(port, args.seconds, (cols, rows), args.screenshot)
        else:
            r = asyncio.run(console(port, args.seconds, (cols, rows)))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    if args.web:
        print(
            f"console through a browser at {w['cols']:.0f}x{w['rows']:.0f}, {args.rate:.0f} maps/s published, "
            f"{w['seconds']:.1f} s window"
        )
        print(f"  maps drawn         {w['drawn_per_s']:6.1f} /s   (median of the console's own 2 s figure; goal >= 30)")
        print(
            f"  server-side CPU    {100 * w['cpu_share']:6.1f} % of one core   (web server + the page's console "
            "process; goal <= 50 %)"
        )
        print(
            f"reproduce: .venv/bin/python bench/bench_console.py --web --seconds {args.seconds:g} "
            f"--rate {args.rate:g} --size {args.size}"
        )
        return 0
    print(f"console at {cols}x{rows}, {args.rate:.0f} maps/s published (320x240), {r['seconds']:.1f} s window")
    print(f"  maps received      {r['received_per_s']:6.1f} /s")
    print(f"  maps drawn         {r['drawn_per_s']:6.1f} /s   (goal >= 30)")
    print(
        f"  console CPU        {100 * r['cpu_share']:6.1f} % of one core   (goal <= 50 %); UI thread "
        f"{100 * r['ui_share']:.1f} %; {r['cpu_ms_per_drawn']:.1f} ms of CPU per drawn map"
    )
    print(
        f"  drawn map age      p50 {r['age_p50_ms']:.1f} ms, p99 {r['age_p99_ms']:.1f} ms, "
        f"max {r['age_max_ms']:.1f} ms   (capture -> drawn; no backlog: stays within a frame or two)"
    )
    print(f"  malformed maps     {r['malformed']:.0f}")
    print(
        f"reproduce: .venv/bin/python bench/bench_console.py --seconds {args.seconds:g} --rate {args.rate:g} "
        f"--size {args.size}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
