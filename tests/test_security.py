"""Security of the shipped Zenoh configurations (deploy/zenoh/), on loopback only.

Each test starts a router from the very file a lab would deploy, with the access control generated from
the shipped policy (deploy/zenoh/access.example.toml) and only its listen address and file paths
redirected to a temporary folder, and checks who can connect and what gets through. The attacks on the
rules themselves (per identity, per robot) are in tests/test_security_attacks.py.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest
import zenoh

from robot_edge.acl import AccessPolicy, apply
from tests.support import free_port, wait_for

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy" / "zenoh"
PASSWORDS = {
    "tetra1": "robot-example-password",
    "op1": "operator-example-password",
    "viewer1": "viewer-example-password",
}
POLICY = AccessPolicy.load(DEPLOY / "access.example.toml")
CMD_KEY = "tetra/tetra1/cmd/intent/op1"
VIEWER_CMD_KEY = "tetra/tetra1/cmd/intent/viewer1"
STATE_KEY = "tetra/tetra1/state"


def _loopback_only(config: Any) -> None:
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")


def router_config(name: str, endpoint: str, *, policy: AccessPolicy | None = POLICY, **paths: str) -> Any:
    """The deployed router config ``name`` listening on ``endpoint``, with file paths replaced and the
    access control generated from ``policy`` (as ``tetra router --policy`` does)."""
    config = zenoh.Config.from_file(str(DEPLOY / name))
    if policy is not None:
        apply(config, policy)
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    _loopback_only(config)
    for key, value in paths.items():
        config.insert_json5(key.replace(".", "/"), json.dumps(value))
    return config


def client_config(
    endpoint: str, *, user: str | None = None, password: str | None = None, tls: dict[str, Any] | None = None
) -> Any:
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    _loopback_only(config)
    if user is not None:
        config.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    if tls is not None:
        config.insert_json5("transport/link/tls", json.dumps(tls))
    return config


class Inbox:
    """Collects payloads from a subscriber callback (which must only store and return)."""

    def __init__(self) -> None:
        self.items: list[bytes] = []
        self.lock = threading.Lock()

    def __call__(self, sample: Any) -> None:
        with self.lock:
            self.items.append(sample.payload.to_bytes())

    def count(self, prefix: bytes) -> int:
        with self.lock:
            return sum(1 for item in self.items if item.startswith(prefix))


wait_for = functools.partial(wait_for, timeout=10.0)


def assert_commands_filtered(robot: Any, operator: Any, viewer: Any) -> None:
    """The operator's commands reach the robot; the viewer's, sent interleaved with them, never do."""
    inbox = Inbox()
    robot.declare_subscriber(CMD_KEY, inbox)
    # Wait until the route exists (the subscription has reached the router) before judging anything.
    assert wait_for(lambda: (operator.put(CMD_KEY, b"op-warmup"), inbox.count(b"op-warmup") > 0)[1])
    for i in range(20):
        viewer.put(CMD_KEY, f"viewer-{i}".encode())  # as the operator
        viewer.put(VIEWER_CMD_KEY, f"viewer-{i}".encode())  # as itself
        operator.put(CMD_KEY, f"op-{i}".encode())
        time.sleep(0.01)
    assert wait_for(lambda: inbox.count(b"op-") >= 20)
    time.sleep(0.2)  # anything from the viewer would have arrived with the operator's
    assert inbox.count(b"viewer-") == 0


def assert_viewer_can_watch(robot: Any, viewer: Any) -> None:
    inbox = Inbox()
    viewer.declare_subscriber(STATE_KEY, inbox)
    assert wait_for(lambda: (robot.put(STATE_KEY, b"state"), inbox.count(b"state") > 0)[1])


@contextmanager
def usrpwd_router(tmp_path: Path) -> Iterator[str]:
    shutil.copy(DEPLOY / "passwords.example.txt", tmp_path / "passwords.txt")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = router_config(
        "router-secure.json5", endpoint, **{"transport.auth.usrpwd.dictionary_file": str(tmp_path / "passwords.txt")}
    )
    with zenoh.open(config):
        yield endpoint


def test_all_deployed_configs_parse() -> None:
    for path in sorted(DEPLOY.glob("*.json5")):
        zenoh.Config.from_file(str(path))  # raises on a syntax or schema error


@pytest.mark.parametrize(
    ("user", "password"), [(None, None), ("op1", "wrong-password"), ("intruder", "operator-example-password")]
)
def test_client_without_valid_credentials_cannot_connect(
    tmp_path: Path, user: str | None, password: str | None
) -> None:
    with usrpwd_router(tmp_path) as endpoint, pytest.raises(zenoh.ZError):
        zenoh.open(client_config(endpoint, user=user, password=password)).close()


def test_access_control_lets_operator_command_and_denies_viewer(tmp_path: Path) -> None:
    with usrpwd_router(tmp_path) as endpoint, ExitStack() as stack:
        robot, operator, viewer = (
            stack.enter_context(zenoh.open(client_config(endpoint, user=name, password=PASSWORDS[name])))
            for name in ("tetra1", "op1", "viewer1")
        )
        assert_commands_filtered(robot, operator, viewer)
        assert_viewer_can_watch(robot, viewer)


@pytest.fixture(scope="module")
def dev_certs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    if shutil.which("openssl") is None:
        if os.environ.get("CI") == "true":  # .ci/run installs it: a skip there would count a test never run
            pytest.fail("openssl is not installed: cannot make development certificates", pytrace=False)
        pytest.skip("openssl is not installed: cannot make development certificates")
    script = ROOT / "deploy" / "tls" / "make-dev-certs.sh"
    good = tmp_path_factory.mktemp("ca-good")
    other = tmp_path_factory.mktemp("ca-other")
    subprocess.run(
        ["bash", str(script), str(good), "router", "tetra1", "op1", "viewer1"], check=True, capture_output=True
    )
    subprocess.run(["bash", str(script), str(other), "op1"], check=True, capture_output=True)
    return good, other


@contextmanager
def tls_router(certs: Path) -> Iterator[str]:
    endpoint = f"tls/localhost:{free_port()}"
    config = router_config(
        "router-tls.json5",
        endpoint,
        policy=dataclasses.replace(POLICY, match="cert_common_names"),
        **{
            "transport.link.tls.root_ca_certificate": str(certs / "ca.pem"),
            "transport.link.tls.listen_private_key": str(certs / "router.key"),
            "transport.link.tls.listen_certificate": str(certs / "router.pem"),
        },
    )
    with zenoh.open(config):
        yield endpoint


def tls_client(endpoint: str, ca: Path, identity_dir: Path, name: str) -> Any:
    return client_config(
        endpoint,
        tls={
            "root_ca_certificate": str(ca / "ca.pem"),
            "connect_private_key": str(identity_dir / f"{name}.key"),
            "connect_certificate": str(identity_dir / f"{name}.pem"),
            "enable_mtls": True,
        },
    )


def test_tls_connects_with_development_certificates_and_filters_by_common_name(
    dev_certs: tuple[Path, Path],
) -> None:
    good, _ = dev_certs
    with tls_router(good) as endpoint, ExitStack() as stack:
        robot, operator, viewer = (
            stack.enter_context(zenoh.open(tls_client(endpoint, good, good, name)))
            for name in ("tetra1", "op1", "viewer1")
        )
        assert_commands_filtered(robot, operator, viewer)


def test_tls_refuses_a_client_certificate_from_another_ca(dev_certs: tuple[Path, Path]) -> None:
    good, other = dev_certs
    with tls_router(good) as endpoint, pytest.raises(zenoh.ZError):
        zenoh.open(tls_client(endpoint, good, other, "op1")).close()
