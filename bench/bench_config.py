"""Which library reads the configuration: msgspec, pydantic or stdlib dataclasses with hand-written checks.

Times one section of twelve range-checked floats (the shape of ``[gait]``) read from a parsed TOML table with each
candidate, the whole deploy/robot.sim.toml read by the project's own reader, and the import time of each library
in a fresh interpreter (what every ``tetra`` process pays at start). Candidates that are not installed are
reported as such (pydantic is not a dependency: ``pip install pydantic`` to compare).

Reproduce: .venv/bin/python bench/bench_config.py [--repeat N]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import math
import os
import subprocess
import sys
import timeit
import tomllib
from pathlib import Path
from typing import Annotated, Any

import msgspec

ROOT = Path(__file__).resolve().parents[1]
TABLE = {"period": 2.5, "rho_max": 0.1, "blend_time": 0.4, "rho_rate": 0.2, "correction_rho": 0.09}
NAMES = [
    "period",
    "rho_max",
    "blend_time",
    "rho_rate",
    "cog_shift_threshold",
    "cog_shift_ramp",
    "cog_shift_reach",
    "correction_rho",
    "limb3_phase",
    "limb4_phase",
    "dead_zone",
    "sigma_max",
]


class MsgspecSection(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    period: Annotated[float, msgspec.Meta(ge=0.05, le=60.0)] = 2.0
    rho_max: Annotated[float, msgspec.Meta(gt=0.0, le=0.5)] = 0.12
    blend_time: Annotated[float, msgspec.Meta(ge=0.0, le=10.0)] = 0.5
    rho_rate: Annotated[float, msgspec.Meta(gt=0.0, le=100.0)] = 0.24
    cog_shift_threshold: Annotated[float, msgspec.Meta(ge=0.0, le=0.5)] = 0.09
    cog_shift_ramp: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.02
    cog_shift_reach: Annotated[float, msgspec.Meta(ge=0.0, le=0.5)] = 0.06
    correction_rho: Annotated[float, msgspec.Meta(ge=0.0, le=0.5)] = 0.10
    limb3_phase: Annotated[float, msgspec.Meta(ge=-7.0, le=7.0)] = 0.0
    limb4_phase: Annotated[float, msgspec.Meta(ge=-7.0, le=7.0)] = math.pi
    dead_zone: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.01
    sigma_max: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.12


BOUNDS = {
    f.name: (f.type.ge if f.type.ge is not None else f.type.gt, f.type.le)  # type: ignore[union-attr]
    for f in msgspec.inspect.type_info(MsgspecSection).fields
}  # type: ignore[union-attr]


@dataclasses.dataclass(frozen=True)
class DataclassSection:
    """The project's configuration before msgspec: a frozen dataclass checked by hand in __post_init__."""

    period: float = 2.0
    rho_max: float = 0.12
    blend_time: float = 0.5
    rho_rate: float = 0.24
    cog_shift_threshold: float = 0.09
    cog_shift_ramp: float = 0.02
    cog_shift_reach: float = 0.06
    correction_rho: float = 0.10
    limb3_phase: float = 0.0
    limb4_phase: float = math.pi
    dead_zone: float = 0.01
    sigma_max: float = 0.12

    def __post_init__(self) -> None:
        for name, (lo, hi) in BOUNDS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name} = {value!r}: expected a finite number")
            if not lo <= value <= hi:
                raise ValueError(f"{name} = {value!r}: allowed range is [{lo}, {hi}]")


def read_dataclass(table: dict[str, Any]) -> DataclassSection:
    known = {f.name for f in dataclasses.fields(DataclassSection)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ValueError(f"unknown key {unknown[0]}")
    return DataclassSection(**table)


def pydantic_reader() -> Any:
    from pydantic import ConfigDict, Field
    from pydantic.dataclasses import dataclass

    fields: dict[str, Any] = {}
    for name, (lo, hi) in BOUNDS.items():
        fields[name] = Annotated[float, Field(ge=lo, le=hi)]
    namespace = {"__annotations__": fields, **{n: getattr(DataclassSection(), n) for n in fields}}
    cls = dataclass(frozen=True, config=ConfigDict(extra="forbid"))(type("PydanticSection", (), namespace))
    return lambda table: cls(**table)


def import_ms(module: str, repeat: int) -> float:
    """Shortest wall time of ``import module`` in a fresh interpreter over ``repeat`` runs, in ms."""

    def run(code: str) -> float:
        times = []
        for _ in range(repeat):
            out = subprocess.run(
                [sys.executable, "-c", f"import time; t = time.perf_counter(); {code}; print(time.perf_counter() - t)"],
                capture_output=True,
                text=True,
                check=True,
            )
            times.append(float(out.stdout))
        return min(times) * 1e3

    return run(f"import {module}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="import-time runs per library (default 5)")
    parser.add_argument("--number", type=int, default=20_000, help="reads per timing (default 20000)")
    args = parser.parse_args(argv)
    readers: dict[str, Any] = {
        "msgspec (chosen)": lambda t: msgspec.convert(t, MsgspecSection, strict=True),
        "stdlib dataclass + hand checks": read_dataclass,
    }
    if importlib.util.find_spec("pydantic") is not None:
        readers["pydantic"] = pydantic_reader()
    load = os.getloadavg()[0]
    print(f"# configuration readers, CPython {sys.version.split()[0]}, load average {load:.1f} (shared machine)")
    print("| reader | one 12-key section (us) | import (ms) |")
    print("| --- | ---: | ---: |")
    modules = {"msgspec (chosen)": "msgspec", "stdlib dataclass + hand checks": "dataclasses", "pydantic": "pydantic"}
    for name, read in readers.items():
        assert read(TABLE).period == 2.5
        per = min(timeit.repeat(lambda read=read: read(TABLE), number=args.number, repeat=3)) / args.number
        print(f"| {name} | {per * 1e6:.1f} | {import_ms(modules[name], args.repeat):.0f} |")
    if "pydantic" not in readers:
        print("| pydantic | not installed | |")
    from robot_edge.config import EdgeConfig

    data = tomllib.loads((ROOT / "deploy" / "robot.sim.toml").read_text())
    n = max(1, args.number // 20)
    whole = min(timeit.repeat(lambda: EdgeConfig.from_mapping(data), number=n, repeat=3)) / n
    print(f"\nwhole deploy/robot.sim.toml through EdgeConfig.from_mapping: {whole * 1e6:.0f} us")
    print("reproduce: .venv/bin/python bench/bench_config.py")
    return 0


if __name__ == "__main__":
    sys.exit(main())
