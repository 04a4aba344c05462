"""The installed deployment seen from the LAN: two network namespaces this test creates and removes.

Namespace R is the robot PC: the staged install's router (listening on every interface of R, as
installed) and edge. Namespace L is the lab network, joined to R by a veth pair with addresses of its own
(10.231.N.1 and .2/24; nothing leaves the pair). From L an attacker without credentials, scouting by
multicast and connecting to the robot's address, gets nothing and drives nothing (issue 15, item 4: the
old default's open peer let it read the state and take control); a console with the credentials the
install generated drives the robot. Needs root and iproute2; skipped, saying why, where namespaces cannot
be made (in CI, which runs as root, a missing ``ip`` fails instead).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support import free_port

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def lan() -> Iterator[tuple[str, str, str]]:
    """(robot namespace, lab namespace, the robot's address in the lab)."""
    if shutil.which("ip") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("iproute2 (ip) is missing: the namespace tests need it")
        pytest.skip("iproute2 (ip) is not installed")
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    tag = uuid.uuid4().hex[:6]
    robot, lab = f"tetra-r-{tag}", f"tetra-l-{tag}"
    subnet = int(tag[:2], 16) % 250 + 1
    try:
        _ip("netns", "add", robot)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"this machine cannot create network namespaces: {exc.stderr.strip()}")
    try:
        _ip("netns", "add", lab)
        _ip("link", "add", f"vr-{tag}", "type", "veth", "peer", "name", f"vl-{tag}")
        _ip("link", "set", f"vr-{tag}", "netns", robot)
        _ip("link", "set", f"vl-{tag}", "netns", lab)
        for ns, dev, host in ((robot, f"vr-{tag}", 1), (lab, f"vl-{tag}", 2)):
            _ip("-n", ns, "addr", "add", f"10.231.{subnet}.{host}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield robot, lab, f"10.231.{subnet}.1"
    finally:
        for ns in (robot, lab):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def in_ns(ns: str, *args: str, cwd: Path | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


ATTACKER = textwrap.dedent("""
    import json, sys, time, zenoh
    from common import keys
    from common.protocol import Intent, encode_intent
    endpoint, robot = sys.argv[1], sys.argv[2]
    result = {"opened": False, "states": 0}
    conf = zenoh.Config()  # a peer: multicast scouting on, as the old default's LAN peers
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    try:
        with zenoh.open(conf) as s:
            result["opened"] = True
            got = []
            s.declare_subscriber(keys.state(robot), lambda sample: got.append(1))
            s.liveliness().declare_token(keys.console_liveliness(robot, "intruder"))
            for seq in range(150):
                s.put(keys.intent(robot, "intruder"), encode_intent(Intent(
                    seq=seq, sent=time.monotonic(), console_id="intruder", epoch=1, sigma_y=0.1, control="take")))
                time.sleep(0.02)
            result["states"] = len(got)
    except Exception as exc:
        result["error"] = str(exc)
    print(json.dumps(result))
""")

OPERATOR = textwrap.dedent("""
    import json, sys, time, zenoh
    from common import keys
    from common.protocol import Intent, decode_state, encode_intent
    zconf, robot, me = sys.argv[1], sys.argv[2], sys.argv[3]
    states = []
    with zenoh.open(zenoh.Config.from_file(zconf)) as s:
        s.declare_subscriber(keys.state(robot), lambda sample: states.append(decode_state(sample.payload.to_bytes())))
        token = s.liveliness().declare_token(keys.console_liveliness(robot, me))
        for seq in range(1500):
            s.put(keys.intent(robot, me), encode_intent(Intent(seq=seq, sent=time.monotonic(), console_id=me,
                  epoch=7, sigma_y=0.1, control="take")), encoding="application/msgpack")
            if states and states[-1].safety.lease_holder == me and states[-1].safety.state == "running":
                break
            time.sleep(0.02)
    last = states[-1] if states else None
    print(json.dumps({"holder": last and last.safety.lease_holder, "state": last and last.safety.state}))
""")


def test_from_the_lab_network_only_the_generated_credentials_get_in(lan: tuple[str, str, str], tmp_path: Path) -> None:
    robot_ns, lab_ns, address = lan
    port = free_port()
    stage = tmp_path / "stage"
    subprocess.run(
        [
            "bash",
            str(ROOT / "deploy/install.sh"),
            "--destdir",
            str(stage),
            "--no-venv",
            "--robot-id",
            "lan1",
            "--router-host",
            address,
            "--port",
            str(port),
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    conf = stage / "etc/tetra-teleop"
    robot_toml = conf / "robot.toml"
    # no DAQ and no camera on this machine: the lag model instead, nothing else changed
    text = robot_toml.read_text()
    robot_toml.write_text(text[: text.index("[regulator]")] + '[regulator]\ndriver = "lag"\n')
    python = sys.executable
    procs = [
        in_ns(
            robot_ns,
            python,
            "-m",
            "tetra",
            "router",
            "--config",
            "zenoh/router.json5",
            "--policy",
            "access.toml",
            cwd=conf,
        )
    ]
    try:
        time.sleep(1.0)
        procs.append(in_ns(robot_ns, python, "-m", "tetra", "edge", "--config", str(robot_toml), cwd=ROOT))
        time.sleep(2.0)
        attacker = in_ns(lab_ns, python, "-c", ATTACKER, f"tcp/{address}:{port}", "lan1", cwd=ROOT)
        out, _ = attacker.communicate(timeout=60)
        result = json.loads(out.strip().splitlines()[-1])
        assert result["states"] == 0, result  # nothing published reached it
        operator = in_ns(
            lab_ns, python, "-c", OPERATOR, str(conf / "consoles/op1/zenoh.json5"), "lan1", "op1", cwd=ROOT
        )
        out, _ = operator.communicate(timeout=90)
        assert json.loads(out.strip().splitlines()[-1]) == {"holder": "op1", "state": "running"}, out
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
