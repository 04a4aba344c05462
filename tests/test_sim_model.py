"""The MuJoCo model of the robot: geometry from the configuration, arc discretisation, servos, regulators."""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import ConfigError, ModuleConfig, RobotConfig
from common.kinematics.module import (
    PHI_MAX,
    centre_line_point,
    configuration_from_lengths,
    g,
    lengths_from_pressures,
    pma_lengths,
    pressures_from_lengths,
    project_to_backbone,
)
from common.kinematics.robot import limb_base_transforms, tip_positions
from robot_edge.sim.camera import StereoRenderer
from robot_edge.sim.config import SimCameraConfig, SimConfig, split_section
from robot_edge.sim.model import (
    TIP_PAD_HALF_ANGLE,
    TIP_PAD_PROTRUSION,
    build_mjcf,
    compile_model,
    hinge_angles,
    tip_pad,
)
from robot_edge.sim.simulation import Simulation
from robot_edge.sim.worlds import ROUGH_FLAT_RADIUS, ROUGH_GRID, ROUGH_HALF_SIZE, build_world, rough, rough_elevation

# After robot_edge.sim, which chooses MuJoCo's GL backend (EGL without a display) before MuJoCo is imported.
mujoco = importlib.import_module("mujoco")

pytestmark = pytest.mark.sim

ROBOT = RobotConfig()


def _pressures_for(robot: RobotConfig, theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """The gait side's map: eq. (1) then P = gain l + offset clipped to the range."""
    p = robot.pressure
    lengths = pma_lengths(theta, phi, robot.module.radius)
    return pressures_from_lengths(lengths, p.gain, p.offset, p.p_min, p.p_max).ravel()


# --- geometry comes from the configuration ---------------------------------------------------------


def test_masses_come_from_the_configuration() -> None:
    model, lay = compile_model(ROBOT, SimConfig(), build_world("carpet"))
    assert sum(model.body_mass) == pytest.approx(ROBOT.body.total_mass, rel=1e-12)
    assert model.body_mass[lay.hub_body] == pytest.approx(ROBOT.hub_mass, rel=1e-12)
    for j in range(1, 5):
        names = [f"limb{j}"] + [f"limb{j}_link{k}" for k in range(lay.links)]
        assert sum(model.body(n).mass[0] for n in names) == pytest.approx(ROBOT.module.mass, rel=1e-12)


def test_limb_frames_are_eq6_from_the_kinematics_package() -> None:
    model, lay = compile_model(ROBOT, SimConfig(), build_world("carpet"), fixed_base=True)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    hub_r = data.xmat[lay.hub_body].reshape(3, 3)
    expected = limb_base_transforms(ROBOT)
    for j in range(4):
        r = hub_r.T @ data.xmat[lay.limb_bodies[j]].reshape(3, 3)
        np.testing.assert_allclose(r, expected[j, :3, :3], atol=1e-8)


def test_straight_tips_match_the_kinematics_for_another_geometry() -> None:
    # No second copy of the geometry: a longer limb and a hub offset change the model accordingly.
    robot = RobotConfig(module=ModuleConfig(length=0.30), body=ROBOT.body.__class__(hub_radius=0.02))
    model, lay = compile_model(robot, SimConfig(), build_world("carpet"), fixed_base=True)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    hub_r = data.xmat[lay.hub_body].reshape(3, 3)
    tips = (data.site_xpos[lay.tip_sites] - data.xpos[lay.hub_body]) @ hub_r
    np.testing.assert_allclose(tips, tip_positions(robot, np.zeros(4), np.zeros(4)), atol=1e-9)


# --- the arc discretisation ------------------------------------------------------------------------


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.floats(-math.pi, math.pi), st.floats(0.0, PHI_MAX), st.integers(2, 16))
def test_hinge_pair_turns_the_link_axis_onto_the_arc(theta: float, phi: float, links: int) -> None:
    ax, ay = hinge_angles(theta, phi, links)
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    a = phi / links
    # eq. (3): R_Z(theta) R_Y(a) R_Z(-theta) applied to +Z
    expected = np.array([math.cos(theta) * math.sin(a), math.sin(theta) * math.sin(a), math.cos(a)])
    np.testing.assert_allclose(rx @ ry @ np.array([0.0, 0.0, 1.0]), expected, atol=1e-12)


def _posed_tip(model: object, lay: object, theta: float, phi: float) -> np.ndarray:
    """Tips in their limb frames with every hinge set exactly to its target (kinematics only)."""
    data = mujoco.MjData(model)
    angles = hinge_angles(theta, phi, lay.links)
    data.qpos[lay.hinge_qpos.reshape(-1)] = np.broadcast_to(angles, lay.hinge_qpos.shape).reshape(-1)
    mujoco.mj_kinematics(model, data)
    out = []
    for j in range(4):
        b = lay.limb_bodies[j]
        out.append(data.xmat[b].reshape(3, 3).T @ (data.site_xpos[lay.tip_sites[j]] - data.xpos[b]))
    return np.array(out)


# the servo limbs: their hinges are X then Y at every joint, as hinge_angles assumes (the compliant limbs
# alternate the order, tests/test_sim_compliant.py)
_KIN_MODEL = compile_model(ROBOT, SimConfig(limb_model="servo"), build_world("carpet"), fixed_base=True)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.floats(-math.pi, math.pi), st.floats(0.0, 1.6))
def test_chain_tip_follows_eq4_to_the_discretisation_bound(theta: float, phi: float) -> None:
    model, lay = _KIN_MODEL
    tips = _posed_tip(model, lay, theta, phi)
    expected = centre_line_point(theta, phi, 1.0, ROBOT.module.length)
    # Trapezoidal rule on the tangent: |error| <= L phi^2 / (12 N^2). Plus the hinge pairs' residual twist:
    # each universal joint twists the chain by about a^2 sin(2 theta) / 4 (a = phi / N) about the link axis,
    # so joint k bends in a plane turned by at most k times that; the tip moves by at most
    # N a^2 |sin 2 theta| / 4 times its lateral reach L g(phi).
    n, length = lay.links, ROBOT.module.length
    a = phi / n
    twist = n * a * a * abs(math.sin(2.0 * theta)) / 4.0
    bound = length * phi**2 / (12 * n * n) + twist * length * float(g(phi)) + 1e-9
    for j in range(4):
        assert np.linalg.norm(tips[j] - expected) <= bound


# --- the limbs carry themselves: held in the air, tips match eq. (4) ----------------------------------


@pytest.fixture(scope="module", params=["servo", "compliant"])
def hung(request: pytest.FixtureRequest) -> Simulation:
    """A robot hung in the air, with either limb model (both must hold the paper's arcs)."""
    return Simulation(ROBOT, SimConfig(regulator_tau=0.1, limb_model=request.param), fixed_base=True, threaded=False)


@pytest.mark.parametrize(("theta", "phi"), [(0.0, 0.3), (1.0, 0.6), (-2.0, 0.45), (2.6, 0.2), (-0.7, 0.5)])
def test_limb_held_in_air_matches_eq4_under_gravity(hung: Simulation, theta: float, phi: float) -> None:
    th, ph = np.full(4, theta), np.full(4, phi)
    hung.set_pressures(_pressures_for(ROBOT, th, ph))
    hung.run_for(1.5)  # 15 regulator time constants
    realised_theta, realised_phi = hung.configuration()
    np.testing.assert_allclose(realised_phi, phi, atol=1e-5)
    np.testing.assert_allclose(np.cos(realised_theta - theta), 1.0, atol=1e-8)
    tips = hung.tips_in_limb_frames()
    expected = centre_line_point(th, ph, 1.0, ROBOT.module.length)
    err = np.linalg.norm(tips - expected, axis=1)
    # Measured at most 0.2 mm for the vertical Limb1 and 0.6 mm for the ground limbs, which hang sideways and
    # sag under their own 0.15 kg (servo limbs; compliant ones alike, same stiffness): 1.5 mm is 0.6 % of
    # the limb length.
    assert np.all(err < 1.5e-3), err


def test_clipped_pressures_bend_as_the_backbone_projection_says(hung: Simulation) -> None:
    # Large bends clip PMAs at 0 bar; the realised arc is what the kinematics package's projection gives.
    th = np.array([0.3, -1.2, 2.0, 3.0])
    ph = np.array([1.2, 1.0, 0.9, 1.4])
    pressures = _pressures_for(ROBOT, th, ph)
    assert np.any(pressures == ROBOT.pressure.p_min)
    hung.set_pressures(pressures)
    hung.run_for(1.5)
    p = ROBOT.pressure
    oracle = configuration_from_lengths(
        project_to_backbone(lengths_from_pressures(pressures.reshape(4, 3), p.gain, p.offset)), ROBOT.module.radius
    )
    theta, phi = hung.configuration()
    np.testing.assert_allclose(phi, oracle[1], atol=1e-6)
    np.testing.assert_allclose(np.cos(theta - oracle[0]), 1.0, atol=1e-9)
    assert np.all(phi < ph)  # clipping loses bend
    tips = hung.tips_in_limb_frames()
    assert np.all(np.linalg.norm(tips - centre_line_point(theta, phi, 1.0, ROBOT.module.length), axis=1) < 4e-3)


def test_regulator_lag_is_first_order_with_the_configured_time_constant() -> None:
    tau = 0.2
    sim = Simulation(ROBOT, SimConfig(regulator_tau=tau), fixed_base=True, threaded=False)
    target = np.full(12, 2.0)
    sim.set_pressures(target)
    start = ROBOT.pressure.offset
    for t in (0.1, 0.2, 0.6):
        sim.run_for(t - sim.time)
        expected = target[0] + (start - target[0]) * math.exp(-t / tau)
        np.testing.assert_allclose(sim.pressures, expected, rtol=1e-9)


# --- the robot stands on its limbs ----------------------------------------------------------------------


def test_standing_robot_carries_its_weight_with_little_sag() -> None:
    sim = Simulation(ROBOT, threaded=False)
    sim.run_for(2.0)
    pose = sim.pose()
    rigid = -float(tip_positions(ROBOT, np.zeros(4), np.zeros(4))[:, 2].min()) + ROBOT.module.diameter / 2
    sag = rigid - pose.position[2]
    # Measured 1.5 mm below a rigid robot on its shells' ends (the pads stand 1.5 mm proud where the robot
    # touches): soft-contact penetration plus hinge compliance.
    assert 0.0 < sag < 4e-3, sag
    assert sim.tip_contacts()[1:].all() and not sim.tip_contacts()[0]
    assert pose.rotation[2, 2] > math.cos(math.radians(1.0))  # level
    assert np.linalg.norm(sim.data.qvel[:6]) < 1e-3  # at rest


def test_tape_covers_the_end_cap_the_robot_stands_on_not_the_side_of_the_limb() -> None:
    radius = ROBOT.module.diameter / 2.0
    pad_r, offset = tip_pad(radius)

    def proud(b: float) -> float:
        """m. How far the pad's surface lies outside the shell's hemispherical end, at angle b from the axis."""
        return offset * math.cos(b) + pad_r - radius  # support functions of the two spheres in direction b

    assert proud(0.0) == pytest.approx(TIP_PAD_PROTRUSION, abs=1e-12)
    assert proud(TIP_PAD_HALF_ANGLE) == pytest.approx(0.0, abs=1e-12)
    standing = math.pi / 2 - (ROBOT.body.limb_angle - math.pi / 2)  # floor normal vs a straight limb's axis
    assert math.degrees(standing) == pytest.approx(70.5, abs=0.1)
    assert proud(standing) > 1e-3  # the standing robot is on the tape, clear of the soft contact's penetration
    assert proud(math.pi / 2) < 0.0  # the side of the limb is shell


def test_standing_robot_stands_on_its_taped_tips() -> None:
    sim = Simulation(ROBOT, threaded=False)
    sim.run_for(1.0)
    pads = {int(g) for g in sim.layout.tip_geoms}
    robot = {int(g) for g in sim.layout.robot_geoms}
    tip_links = {int(sim.model.geom_bodyid[g]) for g in pads}
    load: dict[int, float] = {}
    force = np.zeros(6)
    for i, c in enumerate(sim.data.contact[: sim.data.ncon]):
        g = int(c.geom1) if int(c.geom1) in robot else int(c.geom2)
        mujoco.mj_contactForce(sim.model, sim.data, i, force)
        load[g] = load.get(g, 0.0) + float(force[0])
    # Only the tip links of Limbs 2-4 touch: their pads, and the shell right beside a pad where the soft
    # contact sinks in by more than the 1.5 mm the tape stands proud there (measured: 97 % on the pads).
    limb1_tip = int(sim.model.geom_bodyid[sim.layout.tip_geoms[0]])
    assert {int(sim.model.geom_bodyid[g]) for g in load} == tip_links - {limb1_tip}
    assert sum(load[g] for g in pads if g in load) > 0.9 * sum(load.values()), load
    assert sum(load.values()) == pytest.approx(ROBOT.body.total_mass * 9.81, rel=0.02)


@pytest.mark.parametrize(("push", "slides"), [(1.0, False), (12.0, True)])
def test_a_pushed_robot_sticks_below_the_friction_limit_and_slides_above_it(push: float, slides: bool) -> None:
    # Coulomb's law as the oracle: the taped tips (mu 1.2) hold the 6.4 N robot against a sideways push well below
    # about 7.7 N and let it slide beyond that. MuJoCo's soft contacts without the no-slip post-solve crept at
    # 7.2 mm/s under 1 N (friction acting as a damper); with it the robot gives a fraction of a millimetre.
    sim = Simulation(ROBOT, threaded=False)
    sim.run_for(1.0)
    sim.data.xfrc_applied[sim.layout.hub_body, 1] = push  # along world +Y: across Limb2, between Limb3 and Limb4
    start = sim.pose().position.copy()
    sim.run_for(1.0)
    middle = sim.pose().position.copy()
    sim.run_for(2.0)
    end = sim.pose().position.copy()
    if slides:
        assert end[1] - middle[1] > 0.1, end - middle
    else:
        assert abs(middle[1] - start[1]) < 1e-3, middle - start  # the contacts' elastic give
        assert abs(end[1] - middle[1]) < 1e-3, end - middle  # 0.25 mm in 2 s (14 mm without the post-solve)


def test_set_pressures_validates_and_clamps() -> None:
    sim = Simulation(ROBOT, threaded=False)
    good = np.linspace(-1.0, 4.0, 12)
    out = sim.set_pressures(good)
    np.testing.assert_array_equal(out, np.clip(good, 0.0, 3.0))
    bad = good.copy()
    bad[4] = math.nan
    with pytest.raises(ValueError, match="index 4"):
        sim.set_pressures(bad)
    with pytest.raises(ValueError, match="shape"):
        sim.set_pressures(np.zeros(11))
    np.testing.assert_array_equal(sim.commanded_pressures, out)  # the last good command stays


# --- configuration ----------------------------------------------------------------------------------------


def test_config_validation_names_the_key() -> None:
    with pytest.raises(ConfigError, match=r"sim\.regulator_tau = -1"):
        SimConfig(regulator_tau=-1)
    with pytest.raises(ConfigError, match=r"sim\.world"):
        SimConfig(world="moon")
    with pytest.raises(ConfigError, match=r"camera\.fovy_deg"):
        SimCameraConfig(fovy_deg=0.0)
    with pytest.raises(ConfigError, match=r"unknown key 'sim\.stiffnes'"):
        SimConfig.from_mapping({"stiffnes": 1.0})
    with pytest.raises(ConfigError, match="unknown key 'gravity'"):
        split_section({"driver": "sim", "gravity": 1.0})
    sim, cam = split_section({"driver": "sim", "world": "ledge", "fps": 30.0})
    assert sim.world == "ledge" and cam.fps == 30.0


@pytest.mark.parametrize("world", ["carpet", "obstacle_course", "ledge", "rough"])
def test_every_world_compiles_and_the_robot_starts_on_its_floor(world: str) -> None:
    sim = Simulation(ROBOT, SimConfig(world=world), threaded=False)
    sim.run_for(0.5)
    # On the ledge Limb2 reaches out over the edge (the robot is about to fall, Fig. 9); the rear limbs stand.
    standing = [2, 3] if world == "ledge" else [1, 2, 3]
    assert sim.tip_contacts()[standing].all()
    tips = sim.tip_positions()
    assert abs(float(tips[standing, 2].min()) - sim.world.floor_height - ROBOT.module.diameter / 2) < 4e-3
    assert sim.pose().rotation[2, 2] > math.cos(math.radians(15.0))  # standing, not fallen


def test_obstacle_course_gap_is_narrower_than_the_robot() -> None:
    model, _ = compile_model(ROBOT, SimConfig(world="obstacle_course"), build_world("obstacle_course"))
    left = model.geom("gap_left")
    right = model.geom("gap_right")
    gap = (left.pos[1] - left.size[1]) - (right.pos[1] + right.size[1])
    tips = tip_positions(ROBOT, np.zeros(4), np.zeros(4))
    width = tips[:, 1].max() - tips[:, 1].min() + ROBOT.module.diameter
    assert 0.0 < gap < width
    assert sum(1 for g in range(model.ngeom) if model.geom(g).name.startswith("obstacle")) == 3


def test_mjcf_is_deterministic() -> None:
    w = build_world("carpet")
    assert build_mjcf(ROBOT, SimConfig(), w) == build_mjcf(ROBOT, SimConfig(), w)


# --- the rough world and the camera payload --------------------------------------------------------


def _ground_height(sim: Simulation, x: float, y: float) -> float:
    geom = np.array([-1], dtype=np.int32)
    distance = mujoco.mj_ray(sim.model, sim.data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geom)
    assert sim.model.geom(int(geom[0])).name == "terrain"
    return 1.0 - float(distance)


def test_rough_world_is_the_terrain_it_was_asked_for() -> None:
    height, seed = 0.05, 3
    sim = Simulation(ROBOT, SimConfig(world="rough", terrain_height=height, terrain_seed=seed), threaded=False)
    sim.place(3.0, 3.0, 0.0)  # off the terrain, out of the rays' way
    z = rough_elevation(height, seed)
    assert float(z.max() - z.min()) == pytest.approx(height, rel=1e-12)  # peak to peak, about the start level
    assert abs(float(z.max() + z.min())) < 0.2 * height
    step = 2.0 * ROUGH_HALF_SIZE / (ROUGH_GRID - 1)
    rng = np.random.default_rng(0)
    for i, j in rng.integers(0, ROUGH_GRID, size=(100, 2)):
        # what the robot's contacts see (a ray cast on the compiled heightfield) is the generated terrain
        x, y = -ROUGH_HALF_SIZE + j * step, -ROUGH_HALF_SIZE + i * step
        assert _ground_height(sim, x, y) == pytest.approx(z[i, j], abs=1e-6)
    for r in (0.0, 0.1, ROUGH_FLAT_RADIUS[0] - step):  # flat where the robot starts
        assert abs(_ground_height(sim, r, 0.0)) < 1e-6 and abs(_ground_height(sim, 0.0, -r)) < 1e-6
    assert not np.array_equal(z, rough_elevation(height, seed + 1))
    np.testing.assert_array_equal(z, rough_elevation(height, seed))  # a seed names one terrain
    with pytest.raises(ValueError, match="height"):
        rough(0.0)
    for bad in ({"terrain_height": 0.0}, {"terrain_height": 0.5}, {"terrain_seed": -1}, {"payload_mass": -0.1}):
        with pytest.raises(ConfigError):
            SimConfig(**bad)  # type: ignore[arg-type]


def test_camera_payload_sits_on_limb1s_tip_and_hides_nothing() -> None:
    payload = 0.12
    plain = Simulation(ROBOT, SimConfig(), fixed_base=True, threaded=False)
    loaded = Simulation(ROBOT, SimConfig(payload_mass=payload), fixed_base=True, threaded=False)
    assert sum(loaded.model.body_mass) == pytest.approx(ROBOT.body.total_mass + payload, rel=1e-12)
    geom = loaded.model.geom("payload")
    assert geom.contype[0] == 0 and geom.conaffinity[0] == 0  # touches nothing
    # the whole robot's centre of mass moves towards Limb1's tip by the lever rule
    tip = loaded.tip_positions()[0]
    com0, com1 = plain.centre_of_mass(), loaded.centre_of_mass()
    expected = (ROBOT.body.total_mass * com0 + payload * tip) / (ROBOT.body.total_mass + payload)
    np.testing.assert_allclose(com1, expected, atol=1e-9)
    # not rendered: the cameras see exactly what they see without it
    images = []
    for sim in (plain, loaded):
        renderer = StereoRenderer(sim)
        try:
            images.append(renderer.merged_bgr())
        finally:
            renderer.close()
    np.testing.assert_array_equal(images[0], images[1])
