"""A recording turned into the live bridge's Foxglove channels: ``tetra report run.mcap --foxglove scene.mcap``
(:func:`export_foxglove`; :func:`export_messages` for messages from anywhere).

The recording keeps the robot's messages as they were on the wire (compact maps, msgpack turned JSON); this
writes a second MCAP file, with the foxglove-sdk's MCAP writer, holding exactly what ``tetra foxglove`` would
have shown live (viewer/publisher.py, fed from the recording instead of Zenoh): the 3D scene, transforms,
depth images (16UC1 mm), camera calibration, nearest obstacle, path and the plot channels, every one in a
well-known schema or JSON with a JSON Schema, stamped with the recording's log times. The same layout
(deploy/foxglove/tetra.json) opens both.
"""

from __future__ import annotations

import base64
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common import keys
from common.config import ConfigError, RobotConfig
from common.protocol import ProtocolError, decode_config
from viewer.publisher import BridgeStats, RobotPublisher, Sample


@dataclass
class ExportSummary:
    """What an export wrote."""

    path: Path
    robot_id: str
    messages_read: int = 0
    config_from_recording: bool = False
    stats: BridgeStats = field(default_factory=BridgeStats)


def robot_config_from_metadata(metadata: dict[str, dict[str, str]]) -> RobotConfig | None:
    """The robot's configuration from the recording's ``tetra.config`` record (its q/config reply), if usable."""
    record = metadata.get("tetra.config", {})
    payload = record.get("payload", "")
    if not payload:
        return None
    try:
        return RobotConfig.from_mapping(decode_config(base64.b64decode(payload)).robot)
    except (ProtocolError, ConfigError, TypeError, ValueError):
        return None


def export_messages(
    messages: Iterable[Any],
    metadata: Callable[[], dict[str, dict[str, str]]],
    out: str | Path,
    robot_id: str,
    *,
    overwrite: bool = False,
) -> ExportSummary:
    """Write the Foxglove channels of ``messages`` (RecordedMessage-like: key, kind, log_time, payload(),
    encoding, on_wire) to ``out``. ``metadata()`` is read once the first message is in (the reader fills it in
    as it goes)."""
    import foxglove

    path = Path(out)
    summary = ExportSummary(path=path, robot_id=robot_id)
    ctx = foxglove.Context()
    alive_key = keys.robot_liveliness(robot_id)
    with foxglove.open_mcap(path, allow_overwrite=overwrite, context=ctx) as writer:
        del writer  # the context's channels log into it
        pub = RobotPublisher(robot_id, ctx, live=False)
        # Routed by key, as the live bridge subscribes: intents only on protocol 2's per-console keys
        # (tetra/<id>/cmd/intent/<console>); protocol 1's shared key is not an intent any edge acts on.
        route: dict[str, Callable[[Sample], None]] = {
            keys.state(robot_id): pub.state,
            keys.disparity(robot_id): pub.map,
            keys.sim_pose(robot_id): pub.pose,
            keys.image(robot_id): pub.image,
        }
        configured = False
        for message in messages:
            summary.messages_read += 1
            if not configured:
                configured = True
                config = robot_config_from_metadata(metadata())
                if config is not None:
                    pub.set_config(config)
                    summary.config_from_recording = True
            key, t = message.key, int(message.log_time)
            if message.kind == "liveliness":
                if key == alive_key:
                    pub.robot_alive(message.json().get("alive", False) is True, t)
                continue
            if not message.on_wire or message.kind == "raw":
                continue  # headers and images derived by the recorder, malformed messages (no channel shows them)
            handle = route.get(key) or (pub.intent if keys.console_of_key(key, robot_id, "intent") else None)
            if handle is not None:
                handle(Sample(message.payload(), message.encoding, t, t))
    summary.stats = pub.stats()
    return summary


def export_foxglove(
    recording: str | Path, out: str | Path, *, overwrite: bool = False, progress: Any = None
) -> ExportSummary:
    """``tetra report --foxglove``: a recording's messages through :func:`export_messages` into ``out``.

    Refuses, with :class:`recording.RecordingError` and before writing anything, a file that is not a tetra
    recording (empty, not MCAP, no robot), as ``tetra report`` and ``tetra replay`` do; FileExistsError if
    ``out`` exists and not ``overwrite``; ImportError without foxglove-sdk.
    """
    from recording import RecordingSummary, read_recording, recorded_robot

    robot, _ = recorded_robot(recording)
    summary = RecordingSummary()
    messages = read_recording(recording, summary=summary, progress=progress)
    return export_messages(messages, lambda: summary.metadata, out, robot, overwrite=overwrite)
