"""Every Zenoh payload is put with its encoding (docs/protocol.md): each publisher, each query reply and each
``session.put`` in the code names one, and a replayed recording that kept none gets the documented one."""

from __future__ import annotations

import ast
import threading
from pathlib import Path
from typing import Any

import pytest

from common import keys
from tests.sessions import ROBOT, record_timed, session_messages
from tests.support import free_port, wait_for
from tests.support import loopback_peer_config as loopback_config

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "kit", "recording", "robot_edge", "console", "viewer", "tetra")


def puts_without_encoding(path: Path) -> list[str]:
    """``file:line call`` for every ``declare_publisher(...)``, ``.reply(...)`` and ``<session>.put(...)`` call in
    ``path`` that passes no ``encoding=`` (a publisher's encoding covers its own ``put``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)):
            continue
        name, owner = node.func.attr, node.func.value
        owner_name = owner.attr if isinstance(owner, ast.Attribute) else owner.id if isinstance(owner, ast.Name) else ""
        is_put = name in ("declare_publisher", "reply") or (name == "put" and "session" in owner_name.lower())
        if is_put and not any(k.arg == "encoding" for k in node.keywords):
            where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
            found.append(f"{where}:{node.lineno} {owner_name}.{name}(...)")
    return found


def test_every_publisher_reply_and_put_names_its_encoding() -> None:
    files = [f for package in PACKAGES for f in sorted((ROOT / package).rglob("*.py"))]
    assert len(files) > 50
    bad = [line for f in files for line in puts_without_encoding(f)]
    assert not bad, "\n".join(bad)


def test_the_check_finds_a_put_without_an_encoding(tmp_path: Path) -> None:
    """The oracle: the console's image-feedback publisher once had no encoding; so does this snippet's."""
    module = tmp_path / "probe.py"
    module.write_text(
        "def f(session, q, pub):\n"
        "    session.declare_publisher('k', congestion_control=1)\n"
        "    self_session = session\n    self_session.put('k', b'x')\n"
        "    q.reply('k', b'x')\n    pub.put(b'x')\n"
        "    session.declare_publisher('k', encoding='application/msgpack')\n"
    )
    assert [line.split(" ", 1)[1] for line in puts_without_encoding(module)] == [
        "session.declare_publisher(...)",
        "self_session.put(...)",
        "q.reply(...)",
    ]


@pytest.mark.parametrize(
    ("key", "encoding"),
    [
        (keys.state(ROBOT), "application/msgpack"),
        (keys.intent(ROBOT, "op"), "application/msgpack"),
        (keys.estop(ROBOT, "op"), "application/msgpack"),
        (keys.sim_pose(ROBOT), "application/msgpack"),
        (keys.image_feedback(ROBOT), "application/msgpack"),
        (keys.disparity(ROBOT), "application/x-tetra-mapcodec"),
        (keys.image(ROBOT), "application/x-tetra-image"),
    ],
)
def test_the_documented_encoding_of_each_key(key: str, encoding: str) -> None:
    assert keys.encoding_of(key) == encoding
    assert encoding in (ROOT / "docs" / "protocol.md").read_text()


def test_a_replayed_recording_without_encodings_is_put_with_the_documented_ones(tmp_path: Path) -> None:
    import zenoh

    from recording.replay import Replayer

    path = tmp_path / "run.mcap"
    messages = session_messages(seconds=0.3)
    record_timed(path, messages)  # Recorder.offer without encoding: the recording keeps none
    seen: dict[str, set[str]] = {}
    lock = threading.Lock()

    def collect(sample: Any) -> None:
        with lock:
            seen.setdefault(str(sample.key_expr), set()).add(str(sample.encoding))

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(loopback_config(listen=endpoint)) as a, zenoh.open(loopback_config(connect=endpoint)) as b:
        b.declare_subscriber(f"{keys.robot_prefix(ROBOT)}/**", collect)
        probe = keys.state(ROBOT)
        assert wait_for(lambda: (a.put(probe, b"p", encoding="application/msgpack"), probe in seen)[1])
        Replayer(path, a, speed=None, include_commands=True, check_live=False).run()
        expected = {k for _, k, _ in messages}
        assert wait_for(lambda: expected <= set(seen))
    with lock:
        assert {k: seen[k] for k in expected} == {k: {keys.encoding_of(k)} for k in expected}
