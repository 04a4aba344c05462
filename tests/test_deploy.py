"""deploy/install.sh renders complete units and installs the rules and a secure configuration (staged, no
root): generated credentials with the right modes, every file the installed configs name, and a staged
router, edge and console that start with those credentials and drive."""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from robot_edge.acl import AccessPolicy
from robot_edge.config import EdgeConfig
from robot_edge.transport import check_files, referenced_files
from tests.support import free_port, wait_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dest = tmp_path_factory.mktemp("stage")
    subprocess.run(
        [
            "bash",
            str(ROOT / "deploy" / "install.sh"),
            "--destdir",
            str(dest),
            "--no-venv",
            "--prefix",
            "/opt/tetra-test",
            "--user",
            "tetratest",
            "--router-user",
            "tetratest-router",
            "--robot-id",
            "bench1",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return dest


def test_units_are_rendered_without_placeholders(staged: Path) -> None:
    for name in ("tetra-edge.service", "tetra-router.service"):
        text = (staged / "etc/systemd/system" / name).read_text()
        assert not re.search(r"@[A-Z_]+@", text), name
        assert "User=tetratest" in text
        assert "ExecStart=/opt/tetra-test/venv/bin/tetra " in text
        assert "Restart=on-failure" in text
    edge = (staged / "etc/systemd/system/tetra-edge.service").read_text()
    assert "--config /etc/tetra-teleop/robot.toml" in edge
    assert "robot bench1" in edge


CONF = "etc/tetra-teleop"


def mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_rules_and_configuration_are_installed(staged: Path) -> None:
    rules = sorted(p.name for p in (staged / "etc/udev/rules.d").iterdir())
    assert rules == ["70-tetra-stereo-camera.rules", "71-tetra-gamepad.rules"]
    example = (ROOT / "deploy/robot.example.toml").read_text().replace('robot_id = "tetra1"', 'robot_id = "bench1"')
    assert (staged / CONF / "robot.toml").read_text() == example
    assert (staged / CONF / "zenoh/router.json5").is_file()


def test_credentials_are_generated_with_modes_for_their_service_users(staged: Path) -> None:
    conf = staged / CONF
    dictionary = dict(line.split(":", 1) for line in (conf / "zenoh/passwords.txt").read_text().split())
    assert set(dictionary) == {"bench1", "op1", "viewer1"}
    examples = (ROOT / "deploy/zenoh/passwords.example.txt").read_text()
    assert all(len(p) >= 24 and p not in examples for p in dictionary.values())  # random, not the examples'
    assert len(set(dictionary.values())) == 3
    edge = (conf / "zenoh/edge.json5").read_text()
    assert '"user": "bench1"' in edge and dictionary["bench1"] in edge
    assert mode(conf / "zenoh/passwords.txt") == 0o600 and mode(conf / "zenoh/edge.json5") == 0o600
    for name in ("op1", "viewer1"):
        assert dictionary[name] in (conf / f"consoles/{name}/zenoh.json5").read_text()
        assert mode(conf / f"consoles/{name}/zenoh.json5") == 0o600
        assert f'console_id = "{name}"' in (conf / f"consoles/{name}/console.toml").read_text()
    assert mode(conf / "consoles") == 0o700
    policy = AccessPolicy.load(conf / "access.toml")
    assert policy.robots == {"bench1": "bench1"} and policy.operators == {"op1": ("bench1",)}
    assert policy.viewers == {"viewer1": ("bench1",)}
    router_unit = (staged / "etc/systemd/system/tetra-router.service").read_text()
    assert "User=tetratest-router" in router_unit  # the router's own user owns the dictionary (0600)


def test_every_file_the_installed_configs_name_is_installed(staged: Path) -> None:
    conf = staged / CONF
    config = EdgeConfig.load(conf / "robot.toml")
    named = [path for _, path, required in referenced_files(config) if required]
    assert conf / "zenoh/edge.json5" in named
    errors, _ = check_files(config)
    assert errors == []
    for name in ("tetra-edge.service", "tetra-router.service"):
        unit = (staged / "etc/systemd/system" / name).read_text()
        for path in re.findall(r"/etc/tetra-teleop/\S+", unit):
            assert (staged / path.lstrip("/")).is_file(), (name, path)
    router = (conf / "zenoh/router.json5").read_text()
    dictionary = re.search(r'dictionary_file: "([^"]+)"', router)
    assert dictionary is not None and (conf / dictionary.group(1)).is_file()  # relative to WorkingDirectory


def test_check_fails_for_a_missing_or_unreadable_file() -> None:
    # a folder an unprivileged user can walk into (pytest's own tmp_path is private to its user)
    with tempfile.TemporaryDirectory() as tmp:
        os.chmod(tmp, 0o755)
        _check_fails_for_a_missing_or_unreadable_file(Path(tmp) / "stage")


def _check_fails_for_a_missing_or_unreadable_file(stage: Path) -> None:
    subprocess.run(
        ["bash", str(ROOT / "deploy/install.sh"), "--destdir", str(stage), "--no-venv"], check=True, capture_output=True
    )
    toml = stage / CONF / "robot.toml"
    os.chmod(toml, 0o644)  # installed root:tetra 0640; here the checking user must read the TOML itself
    check = [sys.executable, "-m", "tetra", "edge", "--config", str(toml), "--check"]
    ok = subprocess.run(check, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    (stage / CONF / "zenoh/edge.json5").unlink()
    missing = subprocess.run(check, capture_output=True, text=True)
    assert missing.returncode == 2 and "zenoh.config_file" in missing.stderr and "no such file" in missing.stderr
    shutil.copy(ROOT / "deploy/zenoh/edge.json5", stage / CONF / "zenoh/edge.json5")
    os.chmod(stage / CONF / "zenoh/edge.json5", 0o000)
    if os.geteuid() == 0:  # root reads anything: check as an unprivileged user, as the service would run
        unreadable = subprocess.run(
            ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", *check], capture_output=True, text=True
        )
    else:
        unreadable = subprocess.run(check, capture_output=True, text=True)
    assert unreadable.returncode == 2 and "not readable" in unreadable.stderr, unreadable.stderr


def test_an_open_lan_edge_must_be_asked_for_and_warns(tmp_path: Path) -> None:
    toml = tmp_path / "robot.toml"
    shutil.copy(ROOT / "deploy/zenoh/peer-lan.json5", tmp_path / "peer-lan.json5")
    base = 'robot_id = "open1"\n[zenoh]\nmode = "peer"\nconfig_file = "peer-lan.json5"\n[regulator]\ndriver = "lag"\n'
    toml.write_text(base)
    check = [sys.executable, "-m", "tetra", "edge", "--config", str(toml), "--check"]
    refused = subprocess.run(check, capture_output=True, text=True)
    assert refused.returncode == 2 and "allow_open" in refused.stderr
    toml.write_text(base.replace("[regulator]", "[edge]\nallow_open = true\n[regulator]"))
    allowed = subprocess.run(check, capture_output=True, text=True)
    assert allowed.returncode == 0 and "OPEN LAN MODE" in allowed.stderr


def test_open_mode_of_install_sh_is_explicit(tmp_path: Path) -> None:
    result = subprocess.run(
        ["bash", str(ROOT / "deploy/install.sh"), "--destdir", str(tmp_path), "--no-venv", "--open"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "OPEN LAN mode" in result.stderr
    config = EdgeConfig.load(tmp_path / CONF / "robot.toml")
    assert config.edge.allow_open and config.zenoh.config_file == "zenoh/peer-lan.json5"
    assert check_files(config)[0] == []  # (the stereo calibration, not written yet, is only a warning)
    assert not (tmp_path / CONF / "zenoh/passwords.txt").exists()


class Proc:
    """A child process whose output lines a thread collects."""

    def __init__(self, argv: list[str], cwd: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.popen = subprocess.Popen(
            argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip())

    def stop(self) -> None:
        self.popen.terminate()
        try:
            self.popen.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.popen.kill()


@pytest.fixture
def installed(tmp_path: Path) -> Iterator[tuple[Path, int]]:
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
            "inst1",
            "--router-host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        check=True,
        capture_output=True,
    )
    conf = stage / CONF
    toml = conf / "robot.toml"
    # this machine has no DAQ and no stereo camera: the lag model and no camera, nothing else changed
    text = toml.read_text()
    toml.write_text(text[: text.index("[regulator]")] + '[regulator]\ndriver = "lag"\n')
    yield conf, port


@pytest.mark.slow
def test_the_staged_install_starts_and_a_console_with_its_credentials_drives(
    installed: tuple[Path, int], tmp_path: Path
) -> None:
    conf, port = installed
    track = tmp_path / "forward.csv"
    track.write_text("t,sigma_x,sigma_y,deadman\n0.0,0.0,0.08,1\n36000.0,0.0,0.08,1\n")
    tetra = [sys.executable, "-m", "tetra"]
    procs = [
        Proc(
            [
                *tetra,
                "router",
                "--config",
                "zenoh/router.json5",
                "--policy",
                "access.toml",
                "--listen",
                f"tcp/127.0.0.1:{port}",
            ],
            cwd=conf,
        )
    ]  # the unit's command, on loopback only
    try:
        time.sleep(0.5)
        procs.append(Proc([*tetra, "edge", "--config", str(conf / "robot.toml")], cwd=tmp_path))
        console = Proc(
            [
                *tetra,
                "console",
                "--headless",
                "--config",
                str(conf / "consoles/op1/console.toml"),
                "--input",
                "replay",
                "--track",
                str(track),
            ],
            cwd=tmp_path,
        )
        procs.append(console)

        def drives() -> bool:
            line = console.lines[-1] if console.lines else ""
            return all(f in line for f in ("robot=online", "control=yes", "mode=forward"))

        assert wait_for(drives, 60.0), "\n".join(f"--- {p.popen.args[3]}:\n" + "\n".join(p.lines[-15:]) for p in procs)
        # the viewer's credentials connect too, but never get control
        viewer = Proc(
            [
                *tetra,
                "console",
                "--headless",
                "--config",
                str(conf / "consoles/viewer1/console.toml"),
                "--input",
                "replay",
                "--track",
                str(track),
            ],
            cwd=tmp_path,
        )
        procs.append(viewer)
        assert wait_for(lambda: any("robot=online" in line for line in viewer.lines), 60.0)
        time.sleep(1.0)
        assert all("control=yes" not in line for line in viewer.lines)
        assert drives()
    finally:
        for proc in reversed(procs):
            proc.stop()


def test_unknown_option_is_refused(tmp_path: Path) -> None:
    result = subprocess.run(
        ["bash", str(ROOT / "deploy" / "install.sh"), "--destdir", str(tmp_path), "--bogus"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "unknown option --bogus" in result.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_units_pass_systemd_analyze(staged: Path) -> None:
    for name in ("tetra-edge.service", "tetra-router.service"):
        result = subprocess.run(
            ["systemd-analyze", "verify", "--man=no", str(staged / "etc/systemd/system" / name)],
            capture_output=True,
            text=True,
        )
        # verify complains about the missing ExecStart binary on this machine; anything else is a unit error
        errors = [line for line in result.stderr.splitlines() if line and "/opt/tetra-test" not in line]
        assert not errors, errors
