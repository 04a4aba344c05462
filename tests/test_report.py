"""tetra report: every figure written as a valid PNG from a recording, an empty one and a cut-off one;
the numbers behind them checked against independent computations."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from scipy.integrate import quad

from common import keys, protocol
from console.report import FIGURES, _top_from, _yaw_from, load_run, main, summary_figures
from recording import Recorder
from tests.sessions import ROBOT, record_timed, session_messages

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, after checking the signature, IHDR and the IEND trailer."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    assert data[-8:-4] == b"IEND", f"{path.name} has no IEND chunk (truncated)"
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def check_figures(out: Path, *, min_bytes: int) -> None:
    import matplotlib.image

    for name in FIGURES:
        path = out / name
        assert path.is_file(), name
        width, height = png_size(path)
        assert 800 <= width <= 3000 and 400 <= height <= 3000, (name, width, height)
        assert min_bytes <= path.stat().st_size <= 5_000_000, (name, path.stat().st_size)
        pixels = matplotlib.image.imread(path)  # decodes completely
        assert pixels.shape[:2] == (height, width)
        assert float(np.std(pixels)) > 0.01, f"{name} is blank"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("report") / "run.mcap"
    record_timed(path, session_messages(seconds=3.0))
    return path


@pytest.mark.slow
def test_report_writes_every_figure_and_an_index(recording: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    assert main([str(recording), "-o", str(out), "-q"]) == 0
    check_figures(out, min_bytes=20_000)
    index = (out / "index.md").read_text()
    for name in FIGURES:
        assert f"]({name})" in index
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robot"] == ROBOT and summary["file"] == "complete"
    assert summary["topples"].startswith("1;") and "limb 1 -> 4" in summary["topples"]


@pytest.mark.slow
def test_report_of_an_empty_recording_still_writes_every_figure(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    Recorder(path, ROBOT).open().close()
    out = tmp_path / "report"
    assert main([str(path), "-o", str(out), "-q"]) == 0
    check_figures(out, min_bytes=2_000)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["messages"] == "0" and summary["duration"] == "0.0 s"


@pytest.mark.slow
def test_report_of_a_cut_off_recording_says_so(recording: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    blob = recording.read_bytes()
    cut.write_bytes(blob[: len(blob) // 2])
    out = tmp_path / "report"
    assert main([str(cut), "-o", str(out), "-q"]) == 0
    check_figures(out, min_bytes=2_000)
    assert "cut off: read to byte" in (out / "index.md").read_text()


def test_extracted_series_match_what_was_recorded(recording: Path) -> None:
    run = load_run(recording)
    messages = session_messages(seconds=3.0)
    states = [protocol.decode_state(p) for _, k, p in messages if k == keys.state(ROBOT)]
    assert np.array_equal(np.asarray(run.pressures), np.asarray([s.pressures for s in states]))
    assert run.mode == [s.gait.mode for s in states]
    assert run.rho3 == [s.gait.rho3 for s in states]
    assert run.st_t == pytest.approx([t for t, k, _ in messages if k == keys.state(ROBOT)], abs=1e-9)
    intents = [protocol.decode_intent(p) for _, k, p in messages if k == keys.intent(ROBOT, "op")]
    assert run.sigma_x == [i.sigma_x for i in intents]
    assert len(run.map_t) == sum(1 for _, k, _ in messages if k == keys.disparity(ROBOT))
    assert np.all(np.isfinite(run.nearest)) and np.all((np.asarray(run.valid) > 0.7) & (np.asarray(run.valid) < 0.9))


def test_path_summary_against_the_analytic_path(recording: Path) -> None:
    run = load_run(recording)
    rows = dict(summary_figures(run))
    # session_messages moves the robot along x = 0.02 t, y = 0.005 t^2 (m), poses every 20 ms from 1 ms
    t0, t1 = run.pose_t[0], run.pose_t[-1]
    length, _ = quad(lambda t: math.hypot(0.02, 0.01 * t), t0, t1)
    reported = float(rows["path"].split(" mm travelled")[0])
    assert reported == pytest.approx(length * 1e3, abs=0.5)  # chords of a gentle curve: sub-mm shorter
    yaw_end = -0.3 * (t1 - 1.5)
    assert float(rows["heading change"].split(" deg")[0]) == pytest.approx(math.degrees(yaw_end), abs=1.0)


def test_command_latency_pairs_each_intent_with_its_first_echo(tmp_path: Path) -> None:
    path = tmp_path / "echo.mcap"
    base = protocol.RobotState(robot_id=ROBOT, seq=0, time=0.0, pressures=(0.5,) * 12)

    def state(seq: int, echo: int | None) -> bytes:
        import dataclasses

        e = None if echo is None else protocol.IntentEcho(seq=echo, epoch=1, sent=0.0, console_id="op")
        return protocol.encode_state(dataclasses.replace(base, seq=seq, intent=e))

    def intent(seq: int) -> bytes:
        return protocol.encode_intent(protocol.Intent(seq=seq, sent=0.0, console_id="op", epoch=1))

    timeline = [
        (0.000, keys.intent(ROBOT, "op"), intent(0)),
        (0.010, keys.state(ROBOT), state(0, None)),
        (0.025, keys.state(ROBOT), state(1, 0)),
        (0.030, keys.intent(ROBOT, "op"), intent(1)),
        (0.045, keys.state(ROBOT), state(2, 0)),
        (0.070, keys.state(ROBOT), state(3, 1)),
    ]
    record_timed(path, timeline)
    run = load_run(path)
    assert run.echo_latency == pytest.approx([0.025, 0.040], abs=1e-9)


def test_pose_fields_in_every_form_give_the_same_heading_and_top_limb() -> None:
    yaw = 0.7
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    flat = [v for row in rotation for v in row]
    for obj in ({"rotation": rotation}, {"rotation": flat}, {"quaternion": quat}, {"heading": yaw}):
        assert _yaw_from(obj) == pytest.approx(yaw, abs=1e-12)
    assert _top_from({"rotation": rotation}) == 1  # as built: Limb1 up
    flipped = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]  # upside down: Limb1 points down
    assert _top_from({"rotation": flipped}) != 1
    assert _top_from({"top_limb": 3, "rotation": rotation}) == 3
    assert _yaw_from({"position": [0, 0, 0]}) is None


def test_malformed_messages_are_counted_not_fatal(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    timeline = [
        (0.0, keys.state(ROBOT), b"\xc1garbage"),
        (0.1, keys.sim_pose(ROBOT), msgpack.packb({"x": "?"})),
        (0.2, keys.intent(ROBOT, "op"), msgpack.packb({"schema": 1})),
    ]
    record_timed(path, timeline)
    run = load_run(path)
    rows = dict(summary_figures(run))
    assert rows["malformed messages"] == "2" and run.x == []


def test_a_well_shaped_state_with_bad_values_is_counted_not_fatal(tmp_path: Path) -> None:
    good = next(p for _, k, p in session_messages(seconds=0.05) if k == keys.state(ROBOT))
    obj = msgpack.unpackb(good)
    obj["gait"] = {"mode": "forward"}  # shape is right (a map), content is not
    path = tmp_path / "bad_state.mcap"
    record_timed(
        path,
        [
            (0.0, keys.state(ROBOT), good),
            (0.01, keys.state(ROBOT), msgpack.packb(obj)),
            (0.02, keys.state(ROBOT), good),
        ],
    )
    run = load_run(path)
    assert len(run.st_t) == len(run.pressures) == len(run.mode) == 2 and run.unreadable == 1
    assert dict(summary_figures(run))["malformed messages"] == "1"


def test_cli_refuses_a_missing_file(tmp_path: Path) -> None:
    assert main([str(tmp_path / "missing.mcap"), "-o", str(tmp_path / "r"), "-q"]) == 2


# --- issue 17: what a user tried and found ----------------------------------------------------------------


@pytest.mark.parametrize("content", [b"", b"this is not an MCAP file\n" * 20], ids=["empty", "not-mcap"])
def test_report_refuses_a_file_that_is_not_a_recording(
    tmp_path: Path, content: bytes, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(content)
    out = tmp_path / "report"
    assert main([str(path), "-o", str(out), "-q"]) == 2  # as tetra replay refuses it
    err = capsys.readouterr().err
    assert "not a tetra recording" in err
    assert ("empty" in err) if not content else ("not an MCAP file" in err)
    assert not out.exists()  # no empty figures


def test_a_file_missing_its_last_byte_says_what_happened(recording: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    blob = recording.read_bytes()
    cut.write_bytes(blob[:-1])
    run = load_run(cut)
    assert len(run.st_t) == len(load_run(recording).st_t)  # every message is still there
    text = dict(summary_figures(run))["file"]
    assert "cut off" in text and "incomplete record" in text and "unpack" not in text


def drive(
    t_end: float,
    *,
    intents: tuple[float, float] | None = None,
    rest_until: float = 0.0,
    watchdog: list[tuple[float, bool]] | None = None,
    pose: Any = None,
) -> list[tuple[float, str, bytes]]:
    """States at 20 Hz over [0, t_end) (mode rest before ``rest_until``, forward after; the watchdog flag from
    the (time, tripped) steps), intents at 50 Hz over ``intents``, sim poses at 20 Hz from ``pose(t) -> (x, y)``."""
    out: list[tuple[float, str, bytes]] = []
    steps = watchdog or [(0.0, False)]
    for i in range(int(t_end * 20)):
        t = i / 20
        tripped = [w for s, w in steps if s <= t][-1]
        state = protocol.RobotState(
            robot_id=ROBOT,
            seq=i,
            time=t,
            pressures=(0.5,) * 12,
            gait=protocol.GaitStatus(mode="rest" if t < rest_until else "forward"),
            safety=protocol.SafetyStatus(state="running", watchdog_tripped=tripped),
        )
        out.append((t, keys.state(ROBOT), protocol.encode_state(state)))
        if pose is not None:
            x, y = pose(t)
            out.append(
                (
                    t + 0.001,
                    keys.sim_pose(ROBOT),
                    msgpack.packb(
                        {
                            "schema": 1,
                            "time": t,
                            "position": [x, y, 0.1],
                            "rotation": np.eye(3).tolist(),
                            "quaternion": [1.0, 0.0, 0.0, 0.0],
                            "heading": 0.0,
                            "top_limb": 1,
                        }
                    ),
                )
            )
    if intents is not None:
        t0, t1 = intents
        for i in range(int((t1 - t0) * 50)):
            out.append(
                (
                    t0 + i / 50 + 0.0005,
                    keys.intent(ROBOT, "op"),
                    protocol.encode_intent(protocol.Intent(seq=i, sent=0.0, console_id="op", epoch=1)),
                )
            )
    return sorted(out, key=lambda item: item[0])


def test_stream_rates_are_over_each_streams_own_span(tmp_path: Path) -> None:
    path = tmp_path / "rates.mcap"
    record_timed(path, drive(10.0, intents=(2.0, 6.0)))  # 50 Hz intents during 4 s of a 10 s recording
    rows = dict(summary_figures(load_run(path)))
    assert rows["intent rate"] == "50.0 Hz" and rows["state rate"] == "20.0 Hz"


def test_watchdog_trips_do_not_count_the_start_up_state(tmp_path: Path) -> None:
    path = tmp_path / "watchdog.mcap"
    # tripped from the edge's start until a console takes control at 1 s, then one real trip at 3-3.5 s
    record_timed(path, drive(5.0, watchdog=[(0.0, True), (1.0, False), (3.0, True), (3.5, False)]))
    assert dict(summary_figures(load_run(path)))["watchdog trips"] == "1"


def test_mean_speed_leaves_out_the_sway_and_the_idle_time(tmp_path: Path) -> None:
    path = tmp_path / "speed.mcap"
    v, sway, period, idle = 0.010, 0.015, 2.0, 4.0  # 10 mm/s forward, +-15 mm sideways each 2 s gait period

    def pose(t: float) -> tuple[float, float]:
        moving = max(0.0, t - idle)
        return v * moving, sway * math.sin(2 * math.pi * moving / period)

    record_timed(path, drive(16.0, rest_until=idle, pose=pose))
    rows = dict(summary_figures(load_run(path)))
    speed = float(rows["path"].split("mean speed ")[1].split(" mm/s")[0])
    assert speed == pytest.approx(v * 1e3, rel=0.05)  # the raw path over the whole span: 24 mm/s


def test_the_path_figure_has_the_documented_width(recording: Path, tmp_path: Path) -> None:
    from console.report import DPI, WIDTH

    out = tmp_path / "report"
    assert main([str(recording), "-o", str(out), "-q"]) == 0
    for name in FIGURES:
        assert png_size(out / name)[0] == pytest.approx(WIDTH * DPI, abs=2), name
