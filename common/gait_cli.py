"""``tetra kinematics``: print a gait's 12 pressure trajectories as CSV for a fixed stick input.

Example (forward crawl, turning a little right, 4 s at 50 Hz)::

    tetra kinematics --sx 0.03 --sy 0.1 --duration 4 --rate 50

The stick is given either as stick values (``--sx``, ``--sy``, Sec. V-B) or as trimpot voltages
(``--volts-x``, ``--volts-y``, Sec. V-A), per axis. The gait starts from rest at t = 0 and runs the pure
gait core (common/gait.py) at ``--rate`` ticks per second, so the rows show the radii slewing in and the
mode fading in exactly as the edge would command them.

Columns: ``time`` (s), ``phase`` (cycles), ``mode``, ``rho3``, ``rho4`` (m), then ``L1P1 .. L4P3`` (bar,
physical-limb order). Only :func:`main` writes (the CSV to stdout, warnings to stderr); the rest builds
rows, so tests and other tools can use it without a subprocess.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from common.config import DEFAULT_CONFIG, RobotConfig
from common.gait import CogShift, GaitCommand, GaitCore, Manoeuvre
from common.joystick import AxisStatus, sigma_from_volts
from common.remap import ORIENTATIONS

HEADER: tuple[str, ...] = (
    "time",
    "phase",
    "mode",
    "rho3",
    "rho4",
    *(f"L{limb}P{pma}" for limb in range(1, 5) for pma in range(1, 4)),
)
"""The CSV header, in column order."""

MAX_ROWS = 10_000_000
"""Largest number of rows one run may print (duration x rate); beyond it the request is an error."""


@dataclass(frozen=True)
class KinematicsRequest:
    """A validated ``tetra kinematics`` run."""

    command: GaitCommand
    duration: float
    """s. Length of the run; the last row is at the last tick not after it."""
    rate: float
    """Hz. Gait-core ticks per second (one row each, plus the row at t = 0)."""
    digits: int
    """Decimal places of the printed floats."""
    warnings: tuple[str, ...] = ()
    """Problems with the input that the run works around (e.g. a trimpot reading out of range)."""


class RequestError(ValueError):
    """The command line asks for something impossible; the message says what."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (``tetra kinematics --help``)."""
    parser = argparse.ArgumentParser(
        prog="tetra kinematics",
        description="Print the gait core's 12 PMA pressures (bar) over time as CSV, for a fixed stick input.",
        epilog=(
            "columns (time s, phase cycles, mode, rho m, pressures bar in physical-limb order):\n  "
            + ",".join(HEADER)
            + "\n\nexample: tetra kinematics --sx 0.03 --sy 0.1 --duration 4 --rate 50"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    x_axis = parser.add_mutually_exclusive_group()
    x_axis.add_argument("--sx", type=float, help="stick X, right +, in [-0.12, 0.12] (default 0)")
    x_axis.add_argument("--volts-x", type=float, help="X trimpot voltage in [1, 5] V (3 V is the centre)")
    y_axis = parser.add_mutually_exclusive_group()
    y_axis.add_argument("--sy", type=float, help="stick Y, forward +, in [-0.12, 0.12] (default 0)")
    y_axis.add_argument("--volts-y", type=float, help="Y trimpot voltage in [1, 5] V (3 V is the centre)")
    parser.add_argument("--duration", type=float, default=4.0, help="seconds to run (default 4)")
    parser.add_argument("--rate", type=float, default=50.0, help="gait-core ticks per second (default 50)")
    parser.add_argument(
        "--orientation",
        type=int,
        default=0,
        help=f"limb remapping after a topple, 0..{len(ORIENTATIONS) - 1} (0: as built; see common/remap.py)",
    )
    parser.add_argument("--cog", choices=("auto", "on", "off"), default="auto", help="CoG shift, Sec. IV-D")
    parser.add_argument(
        "--manoeuvre", choices=("correct_left", "correct_right", "lift"), help="Sec. V-F manoeuvre instead of the stick"
    )
    parser.add_argument("--digits", type=int, default=6, help="decimal places of printed floats (default 6)")
    return parser


def _axis(value: float | None, volts: float | None, name: str, config: RobotConfig) -> tuple[float, str | None, bool]:
    """One axis from ``--s<axis>`` or ``--volts-<axis>``: (stick value, warning or None, wiring fault)."""
    joystick = config.joystick
    if volts is not None:
        try:
            reading = sigma_from_volts(volts, joystick)
        except ValueError as exc:
            raise RequestError(f"--volts-{name}: {exc}") from None
        if reading.status is AxisStatus.OK:
            return reading.sigma, None, False
        return reading.sigma, f"{name} axis: {volts} V is {reading.status.value}", reading.status is AxisStatus.FAULT
    sigma = 0.0 if value is None else value
    if not math.isfinite(sigma):
        raise RequestError(f"--s{name} = {sigma!r}: expected a finite number")
    if abs(sigma) > joystick.sigma_max:
        return sigma, f"--s{name} = {sigma} is outside [-{joystick.sigma_max}, {joystick.sigma_max}]: clamped", False
    return sigma, None, False


def parse_request(argv: Sequence[str], config: RobotConfig = DEFAULT_CONFIG) -> KinematicsRequest:
    """Parse and validate the command line; ``RequestError`` for impossible values (argparse exits on
    malformed ones, as usual for a command line)."""
    args = build_parser().parse_args(list(argv))
    sx, note_x, fault_x = _axis(args.sx, args.volts_x, "x", config)
    sy, note_y, fault_y = _axis(args.sy, args.volts_y, "y", config)
    warnings = [note for note in (note_x, note_y) if note is not None]
    if fault_x or fault_y:
        # the policy of common.joystick.stick_from_volts: one faulty axis centres the whole stick
        sx = sy = 0.0
        warnings.append("a trimpot axis reads a wiring fault: the whole stick reads centred (rest)")
    if not (math.isfinite(args.duration) and 0.0 < args.duration <= 86_400.0):
        raise RequestError(f"--duration = {args.duration!r}: expected seconds in (0, 86400]")
    if not (math.isfinite(args.rate) and 0.0 < args.rate <= 100_000.0):
        raise RequestError(f"--rate = {args.rate!r}: expected ticks per second in (0, 100000]")
    if args.duration * args.rate > MAX_ROWS:
        raise RequestError(f"--duration x --rate = {args.duration * args.rate:.0f} rows: at most {MAX_ROWS}")
    if not 0 <= args.digits <= 17:
        raise RequestError(f"--digits = {args.digits!r}: expected 0..17")
    cog: CogShift = args.cog
    manoeuvre: Manoeuvre | None = args.manoeuvre
    try:
        command = GaitCommand(sx, sy, cog, manoeuvre, args.orientation)
    except ValueError as exc:
        raise RequestError(str(exc)) from None
    return KinematicsRequest(command, args.duration, args.rate, args.digits, tuple(warnings))


def rows(request: KinematicsRequest, config: RobotConfig = DEFAULT_CONFIG) -> Iterator[tuple[object, ...]]:
    """The CSV rows (values, not text) of a run: t = 0 and then one per tick up to ``duration``.

    The first row is the core stepped by dt = 0 from rest, so it shows what the command decides before
    any time has passed (all PMAs at the rest pressure). The orientation applies from the start.
    """
    core = GaitCore(config)
    dt = 1.0 / request.rate
    ticks = math.floor(request.duration * request.rate + 1e-9)  # 1e-9: 4 s x 50 Hz is 200 ticks, not 199
    state = core.initial_state(orientation=request.command.orientation)
    state, out = core.step(state, request.command, 0.0)
    yield (0.0, out.phase, out.mode.value, out.rho3, out.rho4, *out.pressures)
    for k in range(1, ticks + 1):
        state, out = core.step(state, request.command, dt)
        yield (k * dt, out.phase, out.mode.value, out.rho3, out.rho4, *out.pressures)


def format_row(values: Sequence[object], digits: int) -> str:
    """One CSV line: floats with ``digits`` decimals, everything else as text."""
    return ",".join(f"{v:.{digits}f}" if isinstance(v, float) else str(v) for v in values)


def main(argv: list[str]) -> int:
    """``tetra kinematics [options]``: the CSV on stdout; 2 on a bad request (message on stderr)."""
    try:
        request = parse_request(argv)
    except RequestError as exc:
        print(f"tetra kinematics: {exc}", file=sys.stderr)
        return 2
    for warning in request.warnings:
        print(f"tetra kinematics: warning: {warning}", file=sys.stderr)
    out = sys.stdout
    out.write(",".join(HEADER) + "\n")
    try:
        for values in rows(request):
            out.write(format_row(values, request.digits) + "\n")
        out.flush()
    except BrokenPipeError:  # e.g. piped into `head`
        sys.stderr.close()
        return 0
    return 0
