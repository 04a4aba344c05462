"""Toppling: the IMU tells which limb is on top, the remap is suggested (and optionally applied), and the
gaits crawl forward in the new pose (paper Sec. V-E, Fig. 9)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import RobotConfig
from common.gait import GaitCommand, GaitCore
from common.remap import ORIENTATIONS
from robot_edge.sim.config import SimConfig
from robot_edge.sim.locomotion import TIP_THRESHOLD_DEG, run_gait
from robot_edge.sim.simulation import Simulation
from robot_edge.sim.topple import ToppleMonitor

pytestmark = pytest.mark.sim

ROBOT = RobotConfig()
ONE_PER_TOP_LIMB = [next(o.index for o in ORIENTATIONS if o.top_limb == top) for top in (1, 2, 3, 4)]


def _role_frame(sim: Simulation, orientation: int) -> np.ndarray:
    """World rotation of the role robot (common.remap: a body at R behaves as an as-built robot at R g)."""
    return sim.pose().rotation @ ORIENTATIONS[orientation].rotation


# --- the monitor on its own --------------------------------------------------------------------------------


@pytest.mark.parametrize("index", range(12))
def test_monitor_waits_for_rest_then_suggests_the_orientation_with_the_right_top_limb(index: int) -> None:
    o = ORIENTATIONS[index]
    rotation = o.rotation.T  # the body pose whose role robot (R g) stands as built
    monitor = ToppleMonitor(auto_remap=True, settle_time=1.0)
    moving = monitor.update(0.0, rotation, [0.0, 2.0, 0.0], 0)
    assert moving.top_limb == o.top_limb and not moving.settled and not moving.needs_remap
    calm = [monitor.update(t, rotation, [0.0, 0.0, 0.01], 0) for t in (0.1, 0.6, 1.05, 1.2, 1.3)]
    assert [s.settled for s in calm] == [False, False, False, True, True]
    expected = o.top_limb != 1
    assert calm[-1].needs_remap is expected
    if expected:
        assert ORIENTATIONS[calm[-1].suggested].top_limb == o.top_limb
        assert [s.apply for s in calm] == [False, False, False, True, False]  # applied once, not every sample
    # In the suggested orientation nothing more needs remapping, and the role robot is upright.
    after = monitor.update(1.4, rotation, [0.0, 0.0, 0.0], calm[-1].suggested)
    assert not after.needs_remap and after.tilt < 1e-6


def test_monitor_without_auto_remap_only_suggests() -> None:
    rotation = ORIENTATIONS[ONE_PER_TOP_LIMB[2]].rotation.T
    monitor = ToppleMonitor(settle_time=0.0)
    status = monitor.update(0.0, rotation, np.zeros(3), 0)
    assert status.needs_remap and not status.apply and status.as_state()["top_limb"] == 3


def test_monitor_rejects_bad_samples() -> None:
    monitor = ToppleMonitor()
    with pytest.raises(ValueError, match="orientation"):
        monitor.update(0.0, np.eye(3), np.zeros(3), 12)
    with pytest.raises(ValueError, match="finite"):
        monitor.update(0.0, np.full((3, 3), math.nan), np.zeros(3), 0)
    with pytest.raises(ValueError, match="settle_time"):
        ToppleMonitor(settle_time=-1.0)


# --- in the simulation -----------------------------------------------------------------------------------


@pytest.mark.parametrize("top", [1, 2, 3, 4])
def test_imu_detects_the_top_limb_of_a_robot_resting_on_any_face(top: int) -> None:
    index = ONE_PER_TOP_LIMB[top - 1]
    sim = Simulation(ROBOT, SimConfig(imu_noise=0.01, seed=top), threaded=False)
    sim.place(0.0, 0.0, 0.0, rotation=ORIENTATIONS[index].rotation.T)
    sim.run_for(1.0)
    monitor = ToppleMonitor(settle_time=0.2)
    status = None
    for _ in range(30):
        sim.run_for(0.02)
        imu = sim.imu()
        status = monitor.update(imu.time, imu.rotation, imu.gyro, 0)
    assert status is not None and status.settled
    assert status.top_limb == top
    assert ORIENTATIONS[status.suggested].top_limb == top


def _crawl(index: int) -> tuple[float, float, float]:
    """Forward stick 0.068 for 12 s from a pose whose role robot stands as built; (forward, lateral, dpsi)."""
    sim = Simulation(ROBOT, threaded=False)
    sim.place(0.0, 0.0, 0.0, rotation=ORIENTATIONS[index].rotation.T)
    trial = run_gait(sim, GaitCommand(sigma_y=0.068, orientation=index), 12.0)
    assert trial.final_upright > 0.9
    return trial.forward, trial.lateral, trial.heading_change


@pytest.fixture(scope="module")
def as_built_crawl() -> tuple[float, float, float]:
    return _crawl(0)


@pytest.mark.slow
@pytest.mark.parametrize("top", [2, 3, 4])
def test_remapped_gait_is_the_as_built_gait_while_no_pressure_clips(
    top: int, as_built_crawl: tuple[float, float, float]
) -> None:
    # The robot is symmetric, so in any pose the remapped gait must move it exactly as the as-built one, as
    # long as no PMA pressure is clipped (stick 0.068: phi <= 0.493 rad; clipping starts at 0.5 rad). At this
    # small stick the simulated robot crawls slowly and drifts sideways (docs/simulation.md): the whole planar
    # motion and the heading are compared, against an as-built crawl that really moves.
    remapped = _crawl(ONE_PER_TOP_LIMB[top - 1])
    travel = math.hypot(as_built_crawl[0], as_built_crawl[1])
    assert travel > 20e-3, as_built_crawl
    # Not to the micrometre: a hinge pair leaves a residual twist of about a^2 sin(2 theta) / 4 per joint
    # (robot_edge.sim.model.hinge_angles), and a remap shifts every theta by its twist (+-120 degrees). With
    # Coulomb contacts that second-order difference shows: 8 links per limb, 54 mm as built against 56 mm
    # remapped in 12 s; 16 links, 102.7 against 103.1 mm. 5 % of the travel covers the 8-link model.
    np.testing.assert_allclose(remapped[:2], as_built_crawl[:2], atol=max(2e-3, 0.05 * travel))
    assert abs(remapped[2] - as_built_crawl[2]) < math.radians(1.0)


def _touches_the_platform(sim: Simulation) -> bool:
    """Whether any part of the robot touches the ledge world's platform (its face, after the fall)."""
    import mujoco

    platform = int(mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "platform"))
    assert platform >= 0
    with sim.lock:
        pairs = [(int(c.geom1), int(c.geom2)) for c in sim.data.contact[: sim.data.ncon]]
    body = sim.model.geom_bodyid  # the platform is the world's (body 0); the robot's geoms are on its bodies
    return any(platform in (g1, g2) and body[g2 if g1 == platform else g1] > 0 for g1, g2 in pairs)


@pytest.mark.slow
@pytest.mark.parametrize("limb_model", ["servo", "compliant"])
def test_falling_off_the_ledge_changes_the_top_limb_and_after_the_remap_forward_is_forward(limb_model: str) -> None:
    """Fig. 9: crawl off the ledge, fall, the remap suggested at rest, then forward is forward again. A robot at
    rest may stand free (upright within 15 degrees) or lean with a limb against the platform's face, as in Fig.
    9's step (4) (the compliant limbs settle so, docs/simulation.md): then the crawl must push it off the face
    and away, and it ends upright."""
    sim = Simulation(ROBOT, SimConfig(world="ledge", limb_model=limb_model), threaded=False)
    sim.run_for(1.0)
    core = GaitCore(ROBOT)
    state = core.initial_state()
    monitor = ToppleMonitor(auto_remap=True)
    orientation, fallen, applied = 0, False, None
    for _ in range(50 * 40):  # at most 40 s: crawl to the edge, fall, come to rest
        # The operator crawls forward and lets go of the stick once the robot has fallen.
        command = GaitCommand(sigma_y=0.0 if fallen else 0.12, orientation=orientation)
        state, out = core.step(state, command, 0.02)
        sim.set_pressures(out.pressures)
        sim.step(20)
        imu = sim.imu()
        status = monitor.update(imu.time, imu.rotation, imu.gyro, orientation)
        fallen = fallen or status.top_limb != 1
        if status.apply:
            applied = status
            break
    assert applied is not None, "the robot never fell and came to rest"
    assert applied.top_limb != 1
    assert sim.pose().position[2] < sim.world.floor_height  # it is down on the lower floor
    orientation = applied.suggested
    assert ORIENTATIONS[orientation].top_limb == applied.top_limb
    upright = _role_frame(sim, orientation)[2, 2] > math.cos(math.radians(15.0))  # the role robot stands upright
    leaning = _touches_the_platform(sim)
    assert upright or leaning, "at rest neither upright nor leaning against the platform"
    # a lean beyond the tipping threshold (30 degrees) counts as one tipping event when the crawl starts
    lean_deg = math.degrees(math.acos(min(1.0, float(_role_frame(sim, orientation)[2, 2])))) if leaning else 0.0
    start_x = float(sim.pose().position[0])
    trial = run_gait(sim, GaitCommand(sigma_y=0.12, orientation=orientation), 20.0, core=core, state=state, settle=0.0)
    assert trial.forward > 0.02  # forward in its new pose (measured: ~55 mm in 20 s)
    assert trial.tipping_events == (1 if lean_deg > TIP_THRESHOLD_DEG else 0) and trial.final_upright > 0.9
    if leaning:  # pushed off the face and away from it (the face is at x = 0.16 m, the robot below it in +x)
        assert float(sim.pose().position[0]) > start_x + 0.02 and not _touches_the_platform(sim)
