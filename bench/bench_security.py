"""Several robots behind one router with the per-robot rules, and the cost of authentication and TLS.

Everything runs on loopback as separate processes: one ``tetra router`` (access control generated per
identity and robot from a policy, robot_edge/acl.py), ``--robots`` ``tetra edge`` processes (lag
regulators, 100 Hz control, states at 100 Hz) and, in this process, one console session per robot, each
authenticated as its own operator, putting intents at 50 Hz with ``sent`` = CLOCK_MONOTONIC (one clock for
every process on the machine). The command round trip of an intent is the time from its put to the first
state that echoes it (console -> router -> edge -> applied by a tick -> state -> router -> console): it
includes up to one control period and one state period of waiting (10 ms each), the same in every phase.

Phases, all in one run so that their ratios hold on a loaded machine:
  1. one robot and its console, usrpwd + ACL;
  2. ``--robots`` robots and consoles at once, same router config (p50/p99 over all robots);
  3. auth cost, one robot each: a router without authentication (loopback only), usrpwd + ACL, and mutual
     TLS + ACL (development CA from deploy/tls/make-dev-certs.sh).
The router's CPU is its utime+stime over each phase (from /proc/<pid>/stat) divided by the phase's length.

Run:  nice -n 10 .venv/bin/python bench/bench_security.py [--robots 10] [--seconds 8]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from common import keys  # noqa: E402
from common.protocol import Intent, ProtocolError, decode_state, encode_intent  # noqa: E402

TETRA = [sys.executable, "-m", "tetra"]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Setup:
    """Files for one router flavour: ``open``, ``usrpwd`` or ``tls``; identities r<i> and op<i>."""

    def __init__(self, tmp: Path, auth: str, robots: int) -> None:
        self.tmp, self.auth, self.n = tmp, auth, robots
        self.robots = [f"r{i}" for i in range(robots)]
        self.ops = [f"op{i}" for i in range(robots)]
        self.passwords = {name: f"{name}-bench" for name in self.robots + self.ops}
        scheme = "tls" if auth == "tls" else "tcp"
        host = "localhost" if auth == "tls" else "127.0.0.1"
        self.endpoint = f"{scheme}/{host}:{free_port()}"
        self.certs = tmp / "certs"
        if auth == "tls" and not (self.certs / "ca.pem").exists():
            subprocess.run(
                [
                    "bash",
                    str(ROOT / "deploy/tls/make-dev-certs.sh"),
                    str(self.certs),
                    "router",
                    *self.robots,
                    *self.ops,
                ],
                check=True,
                capture_output=True,
            )
        policy = [
            'match = "cert_common_names"' if auth == "tls" else 'match = "usernames"',
            "[robots]",
            *(f'{r} = "{r}"' for r in self.robots),
            "[operators]",
            *(f'{o} = ["{r}"]' for o, r in zip(self.ops, self.robots, strict=True)),
        ]
        self.policy = tmp / f"access-{auth}.toml"
        self.policy.write_text("\n".join(policy) + "\n")
        (tmp / "passwords.txt").write_text("".join(f"{u}:{p}\n" for u, p in self.passwords.items()))

    def router_args(self) -> list[str]:
        args = [
            *TETRA,
            "router",
            "--listen",
            self.endpoint,
            "--set",
            "scouting/gossip/enabled=false",
            "--set",
            "scouting/multicast/enabled=false",
        ]
        if self.auth == "usrpwd":
            args += [
                "--config",
                str(ROOT / "deploy/zenoh/router-secure.json5"),
                "--policy",
                str(self.policy),
                "--set",
                f"transport/auth/usrpwd/dictionary_file={json.dumps(str(self.tmp / 'passwords.txt'))}",
            ]
        elif self.auth == "tls":
            c = self.certs
            args += [
                "--config",
                str(ROOT / "deploy/zenoh/router-tls.json5"),
                "--policy",
                str(self.policy),
                "--set",
                f"transport/link/tls/root_ca_certificate={json.dumps(str(c / 'ca.pem'))}",
                "--set",
                f"transport/link/tls/listen_private_key={json.dumps(str(c / 'router.key'))}",
                "--set",
                f"transport/link/tls/listen_certificate={json.dumps(str(c / 'router.pem'))}",
            ]
        return args

    def client_json(self, identity: str) -> dict[str, Any]:
        transport: dict[str, Any] = {"link": {"tx": {"lease": 1000}}}
        if self.auth == "usrpwd":
            transport["auth"] = {"usrpwd": {"user": identity, "password": self.passwords[identity]}}
        elif self.auth == "tls":
            c = self.certs
            transport["link"]["tls"] = {
                "root_ca_certificate": str(c / "ca.pem"),
                "enable_mtls": True,
                "connect_private_key": str(c / f"{identity}.key"),
                "connect_certificate": str(c / f"{identity}.pem"),
            }
        return {
            "mode": "client",
            "connect": {"endpoints": [self.endpoint]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": transport,
        }

    def edge_toml(self, robot: str) -> Path:
        zconf = self.tmp / f"{self.auth}-{robot}.json5"
        zconf.write_text(json.dumps(self.client_json(robot)))
        path = self.tmp / f"{self.auth}-{robot}.toml"
        path.write_text(
            f'robot_id = "{robot}"\n[edge]\ncontrol_rate = 100.0\nstate_rate = 100.0\nmax_intent_delay = 0.0\n'
            f'[zenoh]\nmode = "client"\nconfig_file = "{zconf}"\nconnect = ["{self.endpoint}"]\n'
            f'multicast_scouting = false\ngossip_scouting = false\n[regulator]\ndriver = "lag"\n'
        )
        return path

    def session_config(self, identity: str) -> Any:
        config = zenoh.Config.from_json5(json.dumps(self.client_json(identity)))
        config.insert_json5("connect/exit_on_failure", "false")
        config.insert_json5("connect/timeout_ms", "-1")
        return config


class Console:
    """One operator driving one robot at 50 Hz; round trips from the state's echo of each intent."""

    def __init__(self, setup: Setup, index: int, stack: ExitStack) -> None:
        self.robot, self.id = setup.robots[index], setup.ops[index]
        self.session = stack.enter_context(zenoh.open(setup.session_config(self.id)))
        self.epoch = random.randrange(2**32)
        self.put_times: dict[int, float] = {}
        self.rtts: list[tuple[float, float]] = []  # (receive time, round trip)
        self._seen: set[int] = set()
        self._lock = threading.Lock()
        self.session.declare_subscriber(keys.state(self.robot), self._on_state)
        self.token = self.session.liveliness().declare_token(keys.console_liveliness(self.robot, self.id))
        self.pub = self.session.declare_publisher(
            keys.intent(self.robot, self.id),
            encoding="application/msgpack",
            express=True,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
        )
        self.seq = 0
        self.holding = False

    def _on_state(self, sample: Any) -> None:
        now = time.monotonic()
        try:
            state = decode_state(sample.payload.to_bytes())
        except ProtocolError:
            return
        echo = state.intent
        with self._lock:
            self.holding = state.safety.lease_holder == self.id
            if (
                echo is not None
                and echo.console_id == self.id
                and echo.epoch == self.epoch
                and echo.seq not in self._seen
            ):
                self._seen.add(echo.seq)
                self.rtts.append((now, now - echo.sent))

    def send(self) -> None:
        now = time.monotonic()
        intent = Intent(seq=self.seq, sent=now, console_id=self.id, epoch=self.epoch, sigma_y=0.08, control="take")
        self.pub.put(encode_intent(intent))
        self.seq += 1


def drive(consoles: list[Console], seconds: float) -> tuple[float, float]:
    """Send from every console at 50 Hz for ``seconds`` (absolute deadlines); returns (start, end)."""
    start = time.monotonic()
    deadline = start
    while deadline < start + seconds:
        for console in consoles:
            console.send()
        deadline += 0.02
        time.sleep(max(0.0, deadline - time.monotonic()))
    return start, time.monotonic()


def phase(
    setup: Setup,
    robots: int,
    seconds: float,
    router: subprocess.Popen[bytes],
    stack: ExitStack,
    edges: dict[str, subprocess.Popen[bytes]],
) -> dict[str, Any]:
    for robot in setup.robots[:robots]:
        if robot not in edges:
            edges[robot] = subprocess.Popen(
                [*TETRA, "edge", "--config", str(setup.edge_toml(robot))],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
    consoles = [Console(setup, i, stack) for i in range(robots)]
    deadline = time.monotonic() + 180  # edges start slowly on a loaded machine: wait for each robot's token
    for console in consoles:
        while not list(console.session.liveliness().get(keys.robot_liveliness(console.robot), timeout=1.0)):
            if time.monotonic() > deadline:
                raise RuntimeError(f"robot {console.robot} did not come up within 180 s")
    deadline = time.monotonic() + 60
    while not all(c.holding for c in consoles):  # warm-up: every console holds its robot
        if time.monotonic() > deadline:
            raise RuntimeError("not every console got control within 60 s")
        for console in consoles:
            console.send()
        time.sleep(0.02)
    cpu0, (start, end) = cpu_seconds(router.pid), drive(consoles, seconds)
    cpu1 = cpu_seconds(router.pid)
    time.sleep(0.2)
    rtts = np.array([rtt for c in consoles for (t, rtt) in c.rtts if start <= t <= end + 0.1]) * 1e3
    for console in consoles:
        console.token.undeclare()
    return {
        "robots": robots,
        "samples": int(rtts.size),
        "p50_ms": float(np.percentile(rtts, 50)),
        "p99_ms": float(np.percentile(rtts, 99)),
        "router_cpu_percent": 100.0 * (cpu1 - cpu0) / (end - start),
    }


def run(auth: str, robot_counts: list[int], seconds: float, tmp: Path, n: int) -> list[dict[str, Any]]:
    setup = Setup(tmp, auth, n)
    results = []
    with ExitStack() as stack:
        router = subprocess.Popen(setup.router_args(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        edges: dict[str, subprocess.Popen[bytes]] = {}

        def stop_all() -> None:
            for proc in [*edges.values(), router]:
                proc.terminate()
            for proc in [*edges.values(), router]:
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()

        stack.callback(stop_all)
        time.sleep(1.0)
        if router.poll() is not None:
            raise RuntimeError(f"router ({auth}) exited: {router.stderr.read().decode() if router.stderr else ''}")
        for count in robot_counts:
            with ExitStack() as sessions:
                results.append({"auth": auth, **phase(setup, count, seconds, router, sessions, edges)})
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=8.0)
    args = parser.parse_args()
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        results = run("usrpwd", [1, args.robots], args.seconds, tmp, args.robots)
        for auth in ("open", "usrpwd", "tls"):
            if auth == "tls" and shutil.which("openssl") is None:
                print("tls: openssl missing, skipped")
                continue
            results += run(auth, [1], args.seconds, tmp, 1)
    print(f"load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (2 cores)")
    print(f"{'router':<8} {'robots':>6} {'samples':>8} {'p50 ms':>8} {'p99 ms':>8} {'router CPU %':>13}")
    for r in results:
        print(
            f"{r['auth']:<8} {r['robots']:>6} {r['samples']:>8} {r['p50_ms']:>8.2f} {r['p99_ms']:>8.2f} "
            f"{r['router_cpu_percent']:>13.1f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
