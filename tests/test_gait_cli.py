"""``tetra kinematics`` (common/gait_cli.py): CSV of the gait core's pressures for a fixed stick."""

from __future__ import annotations

import csv
import io

import pytest

from common.config import DEFAULT_CONFIG
from common.gait import GaitCommand, GaitCore
from common.gait_cli import HEADER, main, parse_request, rows
from common.remap import ORIENTATIONS
from tetra.cli import main as tetra_main


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[dict[str, str]], str]:
    """Run ``main``; return the exit code, the parsed CSV rows and stderr."""
    code = main(list(argv))
    captured = capsys.readouterr()
    table = list(csv.DictReader(io.StringIO(captured.out))) if captured.out else []
    return code, table, captured.err


def pressures(row: dict[str, str]) -> list[float]:
    return [float(row[name]) for name in HEADER[5:]]


def test_csv_shape_header_and_time(capsys: pytest.CaptureFixture[str]) -> None:
    code, table, err = run(capsys, "--sx", "0.03", "--sy", "0.08", "--duration", "2", "--rate", "50")
    assert code == 0 and err == ""
    assert tuple(table[0].keys()) == HEADER
    assert len(table) == 2 * 50 + 1  # t = 0 and one row per tick
    times = [float(r["time"]) for r in table]
    assert times == pytest.approx([k / 50 for k in range(101)], abs=1e-6)
    assert pressures(table[0]) == [0.5] * 12  # from rest
    assert {r["mode"] for r in table} == {"forward"}
    last = table[-1]
    assert float(last["rho3"]) > float(last["rho4"])  # right stick: turn right while moving
    assert float(last["phase"]) == pytest.approx(0.0, abs=1e-6)  # 2 s is one period
    assert all(0.0 <= p <= 3.0 for r in table for p in pressures(r))


def test_rows_are_the_gait_core(capsys: pytest.CaptureFixture[str]) -> None:
    """The CSV is the core stepped at 1/rate from rest, remapped as asked, printed to --digits."""
    code, table, _ = run(
        capsys,
        "--sx",
        "-0.05",
        "--sy",
        "0.1",
        "--duration",
        "1",
        "--rate",
        "40",
        "--orientation",
        "7",
        "--cog",
        "on",
        "--digits",
        "9",
    )
    assert code == 0
    core = GaitCore(DEFAULT_CONFIG)
    command = GaitCommand(-0.05, 0.1, "on", None, 7)
    state = core.initial_state(orientation=7)
    state, out = core.step(state, command, 0.0)
    expected = [out]
    for _ in range(40):
        state, out = core.step(state, command, 1 / 40)
        expected.append(out)
    assert len(table) == len(expected)
    for row, out in zip(table, expected, strict=True):
        assert pressures(row) == pytest.approx(out.pressures, abs=1e-9)
        assert (float(row["rho3"]), float(row["rho4"])) == pytest.approx((out.rho3, out.rho4), abs=1e-9)
    assert out.roles == ORIENTATIONS[7].roles


def test_volts_equal_stick_values(capsys: pytest.CaptureFixture[str]) -> None:
    """3 V is the centre and 5 V full forward (Sec. V-A): --volts-x 3 --volts-y 5 = --sx 0 --sy 0.12."""
    _, by_volts, _ = run(capsys, "--volts-x", "3", "--volts-y", "5", "--duration", "0.5")
    _, by_sigma, _ = run(capsys, "--sx", "0", "--sy", "0.12", "--duration", "0.5")
    assert by_volts == by_sigma


def test_mixed_axes_and_clamped_volts_warn(capsys: pytest.CaptureFixture[str]) -> None:
    code, table, err = run(capsys, "--sx", "0.02", "--volts-y", "5.1", "--duration", "0.2")
    assert code == 0
    assert "y axis: 5.1 V is clamped" in err
    assert table[-1]["mode"] == "forward"


def test_broken_wire_reads_rest(capsys: pytest.CaptureFixture[str]) -> None:
    """0 V on a trimpot is a wiring fault: the whole stick reads centred and the run says so."""
    code, table, err = run(capsys, "--volts-x", "5", "--volts-y", "0", "--duration", "1")
    assert code == 0
    assert "y axis: 0.0 V is fault" in err and "centred" in err
    assert all(r["mode"] == "rest" and pressures(r) == [0.5] * 12 for r in table)


def test_manoeuvre_and_cog(capsys: pytest.CaptureFixture[str]) -> None:
    _, table, _ = run(capsys, "--manoeuvre", "correct_right", "--duration", "1")
    assert {r["mode"] for r in table} == {"correct_right"}
    limb3 = [p for r in table for p in pressures(r)[6:9]]
    assert max(abs(p - 0.5) for p in limb3) > 0.1
    assert all(pressures(r)[:6] == [0.5] * 6 and pressures(r)[9:] == [0.5] * 3 for r in table)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--rate", "0"], "--rate"),
        (["--rate", "nan"], "--rate"),
        (["--duration", "-1"], "--duration"),
        (["--duration", "inf"], "--duration"),
        (["--duration", "86400", "--rate", "1e5"], "rows"),
        (["--orientation", "12"], "orientation"),
        (["--sx", "nan"], "--sx"),
        (["--volts-y", "inf"], "--volts-y"),
        (["--digits", "40"], "--digits"),
    ],
)
def test_bad_requests_exit_2_with_a_message(capsys: pytest.CaptureFixture[str], argv: list[str], message: str) -> None:
    code, table, err = run(capsys, *argv)
    assert code == 2 and table == []
    assert err.startswith("tetra kinematics: ") and message in err


def test_malformed_arguments_are_argparse_errors(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["--sx", "0.1", "--volts-x", "3"], ["--sx", "fast"], ["--cog", "maybe"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    capsys.readouterr()


def test_help_lists_the_columns(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "  " + ",".join(HEADER) in capsys.readouterr().out.splitlines()


def test_tetra_dispatches_kinematics(capsys: pytest.CaptureFixture[str]) -> None:
    assert tetra_main(["kinematics", "--sy", "0.05", "--duration", "0.1", "--rate", "20"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == ",".join(HEADER) and len(lines) == 1 + 3


def test_tick_count_is_exact_for_round_products() -> None:
    """4 s at 50 Hz is 200 ticks (not 199 from 4 * 50 rounding below 200), 0.3 s at 10 Hz is 3."""
    for duration, rate, ticks in ((4.0, 50.0, 200), (0.3, 10.0, 3), (1.0, 3.0, 3), (0.05, 7.0, 0)):
        request = parse_request(["--duration", str(duration), "--rate", str(rate)])
        assert sum(1 for _ in rows(request)) == ticks + 1
