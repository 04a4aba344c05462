"""Zenoh key expressions, and the encodings of their payloads: the one place that spells them.

Every robot lives under its own namespace ``tetra/<robot_id>/``, so several robots share one Zenoh
network without seeing each other's commands. Robot ids are restricted to characters that cannot
change the meaning of a key expression (no ``/``, ``*``, ``$``, ``?``, ``#``).
"""

from __future__ import annotations

import re
from typing import Final

ROOT: Final = "tetra"

MSGPACK_ENCODING: Final = "application/msgpack"
"""Zenoh encoding of every msgpack message: intents, e-stops, state, sim pose, image feedback, query replies."""
MAP_ENCODING: Final = "application/x-tetra-mapcodec"
"""Zenoh encoding of the disparity maps: the binary format of common/mapcodec.py, not msgpack."""
IMAGE_ENCODING: Final = "application/x-tetra-image"
"""Zenoh encoding of the camera images: common/imagemsg.py's header, then a JPEG, WebP or PNG file."""
_ROBOT_ID = re.compile(r"[A-Za-z0-9_-]{1,64}\Z")  # \Z, not $: "$" would let a trailing newline in


def check_robot_id(robot_id: str) -> str:
    """Return ``robot_id`` if it is a valid id (1-64 of ``A-Z a-z 0-9 _ -``), else raise ValueError."""
    if not isinstance(robot_id, str) or not _ROBOT_ID.match(robot_id):
        raise ValueError(f"robot id {robot_id!r}: use 1-64 characters from A-Z, a-z, 0-9, '_' and '-'")
    return robot_id


def robot_prefix(robot_id: str) -> str:
    """``tetra/<robot_id>``."""
    return f"{ROOT}/{check_robot_id(robot_id)}"


def intent(robot_id: str, console_id: str) -> str:
    """Operator gait intents of one console, console -> edge (protocol 2).

    The console id is part of the key so that the router's access control can let an identity put only
    on its own key, and the edge takes the sender's id from the key, never from the message alone.
    """
    return f"{robot_prefix(robot_id)}/cmd/intent/{check_robot_id(console_id)}"


def intent_all(robot_id: str) -> str:
    """Selector for every console's intents on this robot (the edge subscribes to it)."""
    return f"{robot_prefix(robot_id)}/cmd/intent/*"


def legacy_intent(robot_id: str) -> str:
    """Protocol 1's shared intent key. The edge listens only to tell an old client to update."""
    return f"{robot_prefix(robot_id)}/cmd/intent"


def estop(robot_id: str, console_id: str) -> str:
    """A console's e-stop requests, console -> edge: any put latches the e-stop (docs/safety.md)."""
    return f"{robot_prefix(robot_id)}/cmd/estop/{check_robot_id(console_id)}"


def estop_all(robot_id: str) -> str:
    """Selector for every console's e-stop key on this robot."""
    return f"{robot_prefix(robot_id)}/cmd/estop/*"


def console_of_key(key: str, robot_id: str, kind: str) -> str | None:
    """The console id of ``tetra/<robot_id>/cmd/<kind>/<console>`` (kind "intent" or "estop"), else None."""
    head = f"{robot_prefix(robot_id)}/cmd/{kind}/"
    key = str(key)
    if not key.startswith(head):
        return None
    console = key[len(head) :]
    return console if _ROBOT_ID.match(console) else None


def state(robot_id: str) -> str:
    """Robot state, edge -> consoles."""
    return f"{robot_prefix(robot_id)}/state"


def disparity(robot_id: str) -> str:
    """Compressed disparity maps, edge -> consoles."""
    return f"{robot_prefix(robot_id)}/disparity"


def image(robot_id: str) -> str:
    """Camera images (the left eye, JPEG by default; common/imagemsg.py), edge -> consoles."""
    return f"{robot_prefix(robot_id)}/image"


def image_feedback(robot_id: str) -> str:
    """What a console received of the camera images (drives the edge's image adaptation), console -> edge."""
    return f"{robot_prefix(robot_id)}/image/feedback"


def sim_pose(robot_id: str) -> str:
    """Ground-truth pose of a simulated robot (only the simulation publishes it)."""
    return f"{robot_prefix(robot_id)}/sim/pose"


def config_query(robot_id: str) -> str:
    """Queryable: the robot's configuration."""
    return f"{robot_prefix(robot_id)}/q/config"


def info_query(robot_id: str) -> str:
    """Queryable: robot info (id, software version, drivers, schema version)."""
    return f"{robot_prefix(robot_id)}/q/info"


def robot_liveliness(robot_id: str) -> str:
    """Liveliness token the edge holds while it runs."""
    return f"{robot_prefix(robot_id)}/alive/robot"


def console_liveliness(robot_id: str, console_id: str) -> str:
    """Liveliness token a console holds while it is connected to this robot."""
    return f"{robot_prefix(robot_id)}/alive/console/{check_robot_id(console_id)}"


def console_liveliness_all(robot_id: str) -> str:
    """Selector for every console's token on this robot."""
    return f"{robot_prefix(robot_id)}/alive/console/*"


def all_info_queries() -> str:
    """Selector that asks every robot on the network for its info (discovery by query)."""
    return f"{ROOT}/*/q/info"


def all_robots_liveliness() -> str:
    """Selector for the liveliness tokens of every robot on the network."""
    return f"{ROOT}/*/alive/robot"


def robot_id_from_key(key: str) -> str | None:
    """The robot id in a key under ``tetra/<id>/...``, or None if the key is not one of ours."""
    parts = str(key).split("/")
    if len(parts) >= 2 and parts[0] == ROOT and _ROBOT_ID.match(parts[1]):
        return parts[1]
    return None


def encoding_of(key: str) -> str:
    """The documented Zenoh encoding of a payload on a robot's ``key`` (docs/protocol.md): maps and camera images
    have their own formats, every other message is msgpack."""
    robot_id = robot_id_from_key(key)
    if robot_id is not None and key == disparity(robot_id):
        return MAP_ENCODING
    if robot_id is not None and key == image(robot_id):
        return IMAGE_ENCODING
    return MSGPACK_ENCODING
