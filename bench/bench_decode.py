"""Decode cost of the duplicate-key check (protocol 2): decode_intent and decode_state with and without it.

The same process, the same payloads, one after the other: the ratio holds on a loaded machine.
"Without" replaces msgpack.unpackb in common.protocol by one that drops the object_pairs_hook, and the
intent path's header count is timed as part of "with" (it is a few byte comparisons).

Run:  .venv/bin/python bench/bench_decode.py
"""

from __future__ import annotations

import sys
import timeit
from pathlib import Path
from typing import Any

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from common import protocol
from common.protocol import Intent, IntentEcho, RobotState, encode_intent, encode_state

INTENT = encode_intent(Intent(seq=5, sent=1.0, console_id="op1", epoch=3, sigma_y=0.1))
STATE = encode_state(
    RobotState(robot_id="r1", seq=1, time=1.0, pressures=(0.5,) * 12, intent=IntentEcho(1, 1, 1.0, "op1"))
)


def timed() -> tuple[float, float]:
    intent = min(timeit.repeat(lambda: protocol.decode_intent(INTENT, sigma_max=0.12), number=20000, repeat=5))
    state = min(timeit.repeat(lambda: protocol.decode_state(STATE), number=2000, repeat=5))
    return intent / 20000 * 1e6, state / 2000 * 1e6


def main() -> int:
    with_check = timed()
    original = msgpack.unpackb

    def without_hook(payload: Any, **kw: Any) -> Any:
        kw.pop("object_pairs_hook", None)
        return original(payload, **kw)

    protocol.msgpack.unpackb = without_hook  # type: ignore[attr-defined]
    try:
        without = timed()
    finally:
        protocol.msgpack.unpackb = original  # type: ignore[attr-defined]
    print(
        f"decode_intent {with_check[0]:.2f} us with the check, {without[0]:.2f} us without: "
        f"ratio {with_check[0] / without[0]:.2f}"
    )
    print(
        f"decode_state  {with_check[1]:.2f} us with the check, {without[1]:.2f} us without: "
        f"ratio {with_check[1] / without[1]:.2f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
