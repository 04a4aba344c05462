"""The robot TOML: the example files load; bad values name their key, value and range."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.config import ConfigError, RobotConfig
from robot_edge.camera.config import OpenCVCameraConfig
from robot_edge.config import EdgeConfig
from robot_edge.regulators.config import NidaqmxConfig

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def test_example_files_load_and_mean_what_they_say() -> None:
    rig = EdgeConfig.load(DEPLOY / "robot.example.toml")
    assert rig.regulator_driver == "nidaqmx"
    assert isinstance(rig.regulator, NidaqmxConfig) and len(rig.regulator.channels) == 12
    assert rig.regulator.full_scale == 9.0  # ITV3050: 0.9 MPa
    assert isinstance(rig.camera, OpenCVCameraConfig) and rig.camera_driver == "opencv"
    assert rig.robot == RobotConfig()  # the file repeats the paper's values
    assert rig.resolve(rig.zenoh.config_file or "").is_file()  # the Zenoh file it names exists
    sim = EdgeConfig.load(DEPLOY / "robot.sim.toml")
    assert sim.regulator_driver == "sim" and sim.robot_id == "sim1"
    assert sim.zenoh.multicast_scouting is False


def test_defaults_without_tables() -> None:
    cfg = EdgeConfig.from_mapping({})
    assert cfg.edge.control_rate == 100.0 and cfg.edge.watchdog == 0.3
    assert cfg.regulator_driver == "sim" and cfg.camera is None


def test_robot_tables_top_level_or_wrapped_but_not_both() -> None:
    a = EdgeConfig.from_mapping({"gait": {"period": 3.0}})
    b = EdgeConfig.from_mapping({"robot": {"gait": {"period": 3.0}}})
    assert a.robot == b.robot and a.robot.gait.period == 3.0
    with pytest.raises(ConfigError, match="given twice"):
        EdgeConfig.from_mapping({"robot": {}, "gait": {"period": 3.0}})


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"edge": {"control_rate": 5000.0}}, r"edge.control_rate = 5000.0: allowed range is \[1.0, 1000.0\]"),
        ({"edge": {"watchdog": -1}}, r"edge.watchdog = -1: allowed range"),
        ({"edge": {"watchdog": 0.5, "lease_timeout": 0.2}}, r"edge.lease_timeout = 0.2: allowed range is \[0.5"),
        ({"edge": {"slew_rate": "fast"}}, r"edge.slew_rate = 'fast': expected a number"),
        ({"edge": {"realtime_priority": 1.5}}, r"edge.realtime_priority = 1.5: expected an integer"),
        ({"edge": {"watchdgo": 0.3}}, r"unknown key 'edge.watchdgo'"),
        ({"zenoh": {"mode": "server"}}, r"zenoh.mode = 'server': allowed values"),
        ({"zenoh": {"listen": ["7447"]}}, r"zenoh.listen\[0\] = '7447'"),
        ({"regulator": {"driver": "pwm"}}, r"regulator.driver = 'pwm': allowed values"),
        ({"robot_id": "my robot"}, r"robot_id = 'my robot'"),
        ({"gait": {"period": 0.0}}, r"gait.period = 0.0: allowed range"),
        ({"colour": "red"}, r"unknown key 'colour'"),
        ({"edge": []}, r"edge: expected a table, got \[\]"),
    ],
)
def test_bad_values_are_named(data: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        EdgeConfig.from_mapping(data)


def test_load_reports_file_and_syntax(tmp_path: Path) -> None:
    bad = tmp_path / "robot.toml"
    bad.write_text("[edge]\ncontrol_rate = = 3\n")
    with pytest.raises(ConfigError, match=r"robot.toml: not valid TOML"):
        EdgeConfig.load(bad)
    bad.write_text("[edge]\ncontrol_rate = 0.5\n")
    with pytest.raises(ConfigError, match=r"robot.toml: edge.control_rate = 0.5"):
        EdgeConfig.load(bad)
    with pytest.raises(ConfigError, match="no such configuration file"):
        EdgeConfig.load(tmp_path / "missing.toml")


def test_camera_none_means_no_camera() -> None:
    assert EdgeConfig.from_mapping({"camera": {"driver": "none"}}).camera is None


def test_zenoh_settings_become_a_session_configuration() -> None:
    import json

    from robot_edge.transport import zenoh_config

    rig = EdgeConfig.load(DEPLOY / "robot.example.toml")  # a JSON5 file from deploy/zenoh/ plus overrides
    conf = zenoh_config(rig)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]  # the router on the robot PC
    assert json.loads(conf.get_json("mode")) == "client"
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == "tetra1"  # authenticated by default
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 1000
    sim = zenoh_config(EdgeConfig.load(DEPLOY / "robot.sim.toml"))
    assert json.loads(sim.get_json("scouting/multicast/enabled")) is False
    assert json.loads(sim.get_json("mode")) == "peer"
    missing = EdgeConfig.from_mapping({"zenoh": {"config_file": "nowhere.json5"}})
    with pytest.raises(ConfigError, match=r"zenoh\.config_file = 'nowhere.json5': no such file"):
        zenoh_config(missing)


# `tetra edge --check` reads every table the edge will use: a typo anywhere is refused, naming the key, its table
# and the key that was meant (issue 20: these four typos were all called valid, and the vision one quietly
# disabled the camera at run time).
TYPOS = [  # (the TOML, the unknown key, the key it names as the one meant)
    ('[regulator]\ndriver = "lag"\ntaui = 0.2\n', "regulator.taui", "tau"),
    ('[camera]\ndriver = "opencv"\ndevcie = 0\n', "camera.devcie", "device"),
    ('[camera]\ndriver = "sim"\nfsp = 10\n', "camera.fsp", "fps"),
    ('[camera]\ndriver = "replay"\npath = "x.mp4"\nlop = true\n', "camera.lop", "loop"),
    ("[vision]\nnum_disparites = 64\n", "vision.num_disparites", "num_disparities"),
    ('[sim]\nwrold = "ledge"\n', "sim.wrold", "world"),
    ("[edge]\nwatchdgo = 0.3\n", "edge.watchdgo", "watchdog"),
    ("[zenoh]\nlisten_endpoints = []\n", "zenoh.listen_endpoints", "listen"),
    ("[gait]\nperiod_s = 2.0\n", "gait.period_s", "period"),
    ("[robot.module]\nlenght = 0.24\n", "robot.module.lenght", "length"),
    ('[regulator]\ndriver = "nidaqmx"\nchanels = []\n', "regulator.chanels", "channels"),
    ('[regulator]\ndriver = "dry-run"\nflush = 5\n', "regulator.flush", "flush_every"),
    ('[regulator]\ndriver = "sim"\ntau = 0.1\n', "regulator.tau", None),  # the sim's lag is [sim] regulator_tau
    ('[camera]\ndriver = "none"\ndevice = 0\n', "camera.device", None),
    ('robot_di = "x"\n', "robot_di", "robot_id"),
]


@pytest.mark.parametrize(("text", "key", "meant"), TYPOS, ids=[key for _, key, _ in TYPOS])
def test_check_refuses_a_typo_in_every_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, key: str, meant: str | None
) -> None:
    from robot_edge.service import main

    path = tmp_path / "robot.toml"
    path.write_text(text)
    assert main(["--config", str(path), "--check"]) == 2
    err = capsys.readouterr().err
    table = key.rpartition(".")[0]
    message = f"unknown key '{key}'" + (f" in [{table}]" if table else "")
    message += f" (did you mean '{meant}'?)" if meant else ";"
    assert message in err, err


def test_check_accepts_the_deploy_files(capsys: pytest.CaptureFixture[str]) -> None:
    from robot_edge.service import main

    for name in ("robot.example.toml", "robot.sim.toml"):
        assert main(["--config", str(DEPLOY / name), "--check"]) == 0
        assert "is valid" in capsys.readouterr().out
