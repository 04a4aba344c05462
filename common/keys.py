"""Zenoh key expressions: the one place that spells them.

Every robot lives under its own namespace ``tetra/<robot_id>/``, so several robots share one Zenoh
network without seeing each other's commands. Robot ids are restricted to characters that cannot
change the meaning of a key expression (no ``/``, ``*``, ``$``, ``?``, ``#``).
"""

from __future__ import annotations

import re
from typing import Final

ROOT: Final = "tetra"
_ROBOT_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_robot_id(robot_id: str) -> str:
    """Return ``robot_id`` if it is a valid id (1-64 of ``A-Z a-z 0-9 _ -``), else raise ValueError."""
    if not isinstance(robot_id, str) or not _ROBOT_ID.match(robot_id):
        raise ValueError(f"robot id {robot_id!r}: use 1-64 characters from A-Z, a-z, 0-9, '_' and '-'")
    return robot_id


def robot_prefix(robot_id: str) -> str:
    """``tetra/<robot_id>``."""
    return f"{ROOT}/{check_robot_id(robot_id)}"


def intent(robot_id: str) -> str:
    """Operator gait intents, console -> edge."""
    return f"{robot_prefix(robot_id)}/cmd/intent"


def state(robot_id: str) -> str:
    """Robot state, edge -> consoles."""
    return f"{robot_prefix(robot_id)}/state"


def disparity(robot_id: str) -> str:
    """Compressed disparity maps, edge -> consoles."""
    return f"{robot_prefix(robot_id)}/disparity"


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


def all_robots_liveliness() -> str:
    """Selector for the liveliness tokens of every robot on the network."""
    return f"{ROOT}/*/alive/robot"


def robot_id_from_key(key: str) -> str | None:
    """The robot id in a key under ``tetra/<id>/...``, or None if the key is not one of ours."""
    parts = str(key).split("/")
    if len(parts) >= 2 and parts[0] == ROOT and _ROBOT_ID.match(parts[1]):
        return parts[1]
    return None
