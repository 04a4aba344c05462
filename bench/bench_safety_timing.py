"""The safety timings of docs/safety.md, measured on loopback: e-stop latency, watchdog trip and rest after the
console goes silent, rest after a partition (the console process frozen: SIGSTOP), resume after it returns.

The edge service runs in this process (lag regulators, 100 Hz, watchdog 0.3 s, lease 1 s, Zenoh link
lease 1 s); a tick hook logs every tick (edge monotonic clock) after its regulator write. The console is a
child process (a Zenoh peer, its own token) that drives at 50 Hz and prints the CLOCK_MONOTONIC time of
each event (one clock for every process on the machine):

- e-stop: a put on ``cmd/estop/<console>`` (and ``estop`` in the intents); latency = put -> the end of the
  first regulator write at rest pressures with the e-stop latched; then released and reset, repeated;
- silent: the console stops sending (its session stays): last put -> first tick with the watchdog
  tripped, and -> the first tick in state ``rest`` (the gait ramped down);
- partition: this process SIGSTOPs the console (a frozen peer, like a cut link): -> watchdog trip, -> rest,
  -> the lease released when the link lease expires and the console's token goes; then SIGCONT: -> the first
  tick ``running`` again (Zenoh reconnects, the console's token and intents come back, it takes control).

Run:  nice -n 10 .venv/bin/python bench/bench_safety_timing.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from common import keys  # noqa: E402
from common.protocol import EStopRequest, Intent, encode_estop, encode_intent  # noqa: E402

ROBOT = "safety1"


def console_main(port: int, repeat: int) -> int:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", "1000")
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "-1")
    with zenoh.open(conf) as session:
        token = session.liveliness().declare_token(keys.console_liveliness(ROBOT, "op1"))  # kept: GC undeclares
        pub = session.declare_publisher(
            keys.intent(ROBOT, "op1"),
            encoding="application/msgpack",
            express=True,
            priority=zenoh.Priority.REAL_TIME,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        epoch, seq = random.randrange(2**32), 0

        def send(seconds: float, **fields: Any) -> float:
            nonlocal seq
            end = time.monotonic() + seconds
            last = time.monotonic()
            while time.monotonic() < end:
                last = time.monotonic()
                pub.put(
                    encode_intent(Intent(seq=seq, sent=last, console_id="op1", epoch=epoch, control="take", **fields))
                )
                seq += 1
                time.sleep(0.02)
            return last

        def event(name: str, t: float) -> None:
            print(json.dumps({"event": name, "t": t}), flush=True)

        send(2.0, sigma_y=0.1)
        for _ in range(repeat):
            send(1.0 + random.random() * 0.2, sigma_y=0.1)
            t = time.monotonic()
            session.put(keys.estop(ROBOT, "op1"), encode_estop(EStopRequest("op1", t)), encoding="application/msgpack")
            event("estop", t)
            send(0.3, estop=True)
            send(0.2)
            send(0.1, reset=True)
        send(2.0, sigma_y=0.1)
        event("silent", send(0.02, sigma_y=0.1))
        time.sleep(2.0)
        event("speak", time.monotonic())
        send(2.0, sigma_y=0.1)
        event("ready_for_partition", time.monotonic())
        send(8.0, sigma_y=0.1)  # the parent freezes us somewhere in here, and thaws us
        event("done", time.monotonic())
        token.undeclare()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--console", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.console is not None:
        return console_main(args.console, args.repeat)

    from robot_edge.config import EdgeConfig
    from robot_edge.control_loop import TickReport
    from robot_edge.service import EdgeService
    from tests.support import free_port

    port = free_port()
    config = EdgeConfig.from_mapping(
        {
            "robot_id": ROBOT,
            "regulator": {"driver": "lag"},
            "edge": {"control_rate": 100.0, "watchdog": 0.3, "lease_timeout": 1.0, "max_intent_delay": 0.0},
            "zenoh": {
                "listen": [f"tcp/127.0.0.1:{port}"],
                "multicast_scouting": False,
                "gossip_scouting": False,
                "link_lease": 1.0,
            },
        }
    )
    service = EdgeService(config)
    service.start()
    loop = service.loop
    assert loop is not None
    rest = loop.rest
    ticks: list[tuple[float, str, bool, bool, str | None, bool]] = []
    lock = threading.Lock()

    def hook(report: TickReport) -> None:
        at_rest = bool(np.allclose(report.commanded, rest))
        with lock:
            ticks.append(
                (
                    time.monotonic(),
                    report.safety,
                    report.watchdog_tripped,
                    loop.estop.latched,
                    loop.lease.holder,
                    at_rest,
                )
            )

    loop.tick_hook = hook
    console = subprocess.Popen(
        [sys.executable, __file__, "--console", str(port), "--repeat", str(args.repeat)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    events: dict[str, list[float]] = {}
    frozen = thawed = 0.0
    assert console.stdout is not None
    for line in console.stdout:
        item = json.loads(line)
        events.setdefault(item["event"], []).append(item["t"])
        if item["event"] == "ready_for_partition":
            time.sleep(1.0)
            frozen = time.monotonic()
            os.kill(console.pid, signal.SIGSTOP)
            time.sleep(3.0)
            thawed = time.monotonic()
            os.kill(console.pid, signal.SIGCONT)
    console.wait(timeout=30)
    service.stop()
    log = list(ticks)

    def first(after: float, check: Any) -> float:
        found = next((t for t, *rest_ in log if t >= after and check(*rest_)), None)
        if found is None:
            states = sorted({s for t, s, *_ in log if t >= after})
            raise RuntimeError(f"no tick after {after:.3f} matched; states seen: {states}; notice {loop.notice!r}")
        return found - after

    estop = [first(t, lambda s, w, e, h, r: e and r) for t in events["estop"]]
    silent = events["silent"][0]
    rows = [
        ("e-stop: put -> latched, rest written (ms)", estop),
        ("silent console: last put -> watchdog tripped (ms)", [first(silent, lambda s, w, e, h, r: w)]),
        ("silent console: last put -> state rest (ms)", [first(silent, lambda s, w, e, h, r: s == "rest")]),
        ("partition: frozen -> watchdog tripped (ms)", [first(frozen, lambda s, w, e, h, r: w)]),
        ("partition: frozen -> state rest (ms)", [first(frozen, lambda s, w, e, h, r: s == "rest")]),
        ("partition: frozen -> lease released (token gone) (ms)", [first(frozen, lambda s, w, e, h, r: h is None)]),
        ("link back: thawed -> running again (ms)", [first(thawed, lambda s, w, e, h, r: s == "running")]),
    ]
    print(f"load average {os.getloadavg()[0]:.2f} (2 cores); watchdog 0.3 s, link lease 1 s, 100 Hz")
    for name, values in rows:
        ms = np.array(values) * 1e3
        print(f"{name:<58} median {np.median(ms):8.1f}  max {ms.max():8.1f}  (n={ms.size})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
