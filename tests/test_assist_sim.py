"""The speed guard on the whole edge: the simulated robot and camera, the real vision pipeline, loopback Zenoh.

A console holds the stick fully forward towards the obstacle course's ``obstacle2`` (a 0.24 m crate); with
``[assist] enabled`` the edge stops the crawl before it: the robot comes to rest, the state says the speed guard
stopped it for an obstacle, and no part of the robot touches the crate (MuJoCo's contacts, the ground truth). The
same run without the guard is the benchmark's baseline (bench/assist_guard.py): the robot walks into the crate.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pytest

from robot_edge.config import EdgeConfig
from robot_edge.service import EdgeService
from tests.support import free_port, wait_until
from tests.test_edge_sim_integration import ROBOT_ID, Console

pytest.importorskip("mujoco")

wait_until = functools.partial(wait_until, timeout=120.0)  # real-time physics and rendering on a loaded machine

CRATE_FACE_X = 1.40 - 0.12
"""m. The near face of obstacle2 (robot_edge/sim/worlds.py)."""


def contacts_with(sim: Any, geom_name: str) -> int:
    """Contacts of any robot geom with the named world geom, now."""
    import mujoco

    target = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, geom_name)
    with sim.lock:
        return sum(1 for c in sim.data.contact[: sim.data.ncon] if target in (int(c.geom1), int(c.geom2)))


@pytest.mark.slow
@pytest.mark.sim
def test_the_speed_guard_stops_the_simulated_robot_before_an_obstacle() -> None:
    port = free_port()
    config = EdgeConfig.from_mapping({
        "robot_id": ROBOT_ID,
        "edge": {"control_rate": 100.0, "state_rate": 20.0, "watchdog": 0.3, "lease_timeout": 1.0},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"], "multicast_scouting": False, "gossip_scouting": False},
        "regulator": {"driver": "sim"},
        "camera": {"driver": "sim", "fps": 5.0},
        "sim": {"world": "obstacle_course"},
        "image": {"enabled": False},
        "assist": {"enabled": True, "vision_timeout_s": 1.0},
    })  # fmt: skip
    service = EdgeService(config)
    service.start()
    console = None
    try:
        sim: Any = service.driver.simulation  # type: ignore[union-attr]
        sim.place(0.72, -0.45, 0.0)  # facing the crate, its face 0.56 m ahead of the hub
        console = Console(port)
        console.drive(sigma_y=0.12)

        def stopped() -> bool:
            state = console.latest_state()  # type: ignore[union-attr]
            return bool(state is not None and state.assist is not None and state.assist.action == "stop"
                        and state.gait.mode == "rest" and state.gait.rho3 == 0.0)  # fmt: skip

        wait_until(lambda: float(sim.pose().position[0]) > 0.73, "the robot to crawl towards the crate")
        wait_until(stopped, "the speed guard to stop the crawl")
        state = console.latest_state()
        assert state is not None and state.assist is not None and state.assist.cause == "obstacle"
        x_stop = float(sim.pose().position[0])
        t_stop = float(sim.time)
        wait_until(lambda: sim.time > t_stop + 4.0, "4 s more of simulated time")  # stick still fully forward
        tips = sim.tip_positions()
        assert contacts_with(sim, "obstacle2") == 0
        assert float(np.max(tips[:, 0])) < CRATE_FACE_X
        assert float(sim.pose().position[0]) < x_stop + 0.02  # it stays stopped (the gait's last sway aside)
        assert console.latest_state().assist.action == "stop"  # type: ignore[union-attr]
    finally:
        if console is not None:
            console.close()
        service.stop()
