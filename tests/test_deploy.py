"""deploy/install.sh renders complete units and installs the rules and configuration (staged, no root)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dest = tmp_path_factory.mktemp("stage")
    subprocess.run(
        ["bash", str(ROOT / "deploy" / "install.sh"), "--destdir", str(dest), "--no-venv",
         "--prefix", "/opt/tetra-test", "--user", "tetratest", "--robot-id", "bench1"],
        check=True, capture_output=True, text=True,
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


def test_rules_and_configuration_are_installed(staged: Path) -> None:
    rules = sorted(p.name for p in (staged / "etc/udev/rules.d").iterdir())
    assert rules == ["70-tetra-stereo-camera.rules", "71-tetra-gamepad.rules"]
    assert (staged / "etc/tetra-teleop/robot.toml").read_text() == (ROOT / "deploy/robot.example.toml").read_text()
    assert (staged / "etc/tetra-teleop/router.json5").is_file()


def test_unknown_option_is_refused(tmp_path: Path) -> None:
    result = subprocess.run(["bash", str(ROOT / "deploy" / "install.sh"), "--destdir", str(tmp_path), "--bogus"],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert "unknown option --bogus" in result.stderr


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_units_pass_systemd_analyze(staged: Path) -> None:
    for name in ("tetra-edge.service", "tetra-router.service"):
        result = subprocess.run(["systemd-analyze", "verify", "--man=no", str(staged / "etc/systemd/system" / name)],
                                capture_output=True, text=True)
        # verify complains about the missing ExecStart binary on this machine; anything else is a unit error
        errors = [line for line in result.stderr.splitlines() if line and "/opt/tetra-test" not in line]
        assert not errors, errors
