"""Compliant limbs (``sim.limb_model = "compliant"``): PMA forces against an elastic backbone.

The shape must come out of the physics as the paper's model predicts it (eqs. (1)-(4) with P = 80 l + 0.5),
the bend must follow a pressure step with the regulator's lag, and a force on the tip must bend the limb by
the stiffness the model is built with (docs/simulation.md, "Compliant limbs").
"""

from __future__ import annotations

import importlib
import itertools
import math

import numpy as np
import pytest

from common.config import ConfigError, RobotConfig
from common.kinematics.module import (
    centre_line_point,
    configuration_from_lengths,
    lengths_from_pressures,
    project_to_backbone,
)
from robot_edge.sim.config import SimConfig
from robot_edge.sim.model import pma_force_gain, pma_tendon_coefficients, tip_lateral_stiffness
from robot_edge.sim.simulation import Simulation

mujoco = importlib.import_module("mujoco")

pytestmark = pytest.mark.sim

ROBOT = RobotConfig()
COMPLIANT = SimConfig(limb_model="compliant")


def _paper_tips(pressures: np.ndarray) -> np.ndarray:
    """Eq. (4) tips (limb frames, m, (4, 3)) of the paper's model for 12 pressures: map, backbone, eq. (2)."""
    p = ROBOT.pressure
    lengths = project_to_backbone(lengths_from_pressures(pressures.reshape(4, 3), p.gain, p.offset))
    theta, phi = configuration_from_lengths(lengths, ROBOT.module.radius)
    return centre_line_point(theta, phi, 1.0, ROBOT.module.length)


def _hung(sim_cfg: SimConfig, gravity: bool = False) -> Simulation:
    sim = Simulation(ROBOT, sim_cfg, fixed_base=True, threaded=False)
    if not gravity:
        sim.model.opt.gravity[:] = 0.0
    return sim


def test_limb_model_is_validated() -> None:
    with pytest.raises(ConfigError, match="limb_model"):
        SimConfig(limb_model="rubber")
    assert SimConfig.from_mapping({"limb_model": "compliant"}).limb_model == "compliant"


def test_pma_tendons_are_eq1_of_the_hinge_angles() -> None:
    """Summed over the joints of a limb bent to (theta, phi), the tendon lengths are eq. (1)'s l_i."""
    coef = pma_tendon_coefficients(ROBOT.module.radius)
    n = COMPLIANT.links_per_limb
    for theta, phi in [(0.0, 0.4), (1.1, 1.3), (-2.5, 2.0)]:
        hinge = np.array([-math.sin(theta), math.cos(theta)]) * phi / n  # the arc's rotation per joint, small-angle
        lengths = n * coef @ hinge
        expected = -ROBOT.module.radius * phi * np.cos(2 * np.pi * np.arange(3) / 3 - theta)
        np.testing.assert_allclose(lengths, expected, atol=1e-15)


def test_compliant_model_has_pma_motors_and_an_elastic_backbone_not_servos() -> None:
    sim = _hung(COMPLIANT)
    m = sim.model
    assert m.nu == 12 and m.ntendon == 12
    assert np.all(m.actuator_trntype == mujoco.mjtTrn.mjTRN_TENDON)
    np.testing.assert_allclose(m.actuator_gear[:, 0], pma_force_gain(ROBOT, COMPLIANT))
    hinges = sim.layout.hinge_dof.ravel()
    np.testing.assert_allclose(m.jnt_stiffness[m.dof_jntid[hinges]], COMPLIANT.kp)
    servo = _hung(SimConfig())
    assert servo.model.ntendon == 0 and np.all(servo.model.jnt_stiffness == 0.0)


def test_free_space_shape_matches_the_paper_model_on_a_grid_of_pressures() -> None:
    """Every PMA at 0, 1, 2 and 3 bar (64 combinations, four limbs at a time), no gravity, steady state:
    the tip is eq. (4) of eq. (2) of the paper's map within 5 mm (the issue's tolerance; the model gives
    about 1.4 mm at the largest bend, 2 rad, from the chain's discretisation)."""
    sim = _hung(COMPLIANT.replace(regulator_tau=0.0))
    grid = np.array(list(itertools.product((0.0, 1.0, 2.0, 3.0), repeat=3)))
    worst = 0.0
    for k in range(0, len(grid), 4):
        pressures = grid[k : k + 4].ravel()
        sim.set_pressures(pressures)
        sim.run_for(0.6)
        error = np.linalg.norm(sim.tips_in_limb_frames() - _paper_tips(pressures), axis=1)
        worst = max(worst, float(error.max()))
        assert np.all(error < 5e-3), (pressures, error)
        assert np.linalg.norm(sim.data.qvel) < 1e-3  # at rest: this is the equilibrium, not a passing moment
    assert worst > 1e-4  # the limbs really bent (the grid reaches phi = 2 rad)


def test_under_gravity_the_limbs_sag_by_their_weight_only() -> None:
    """Hub held up, gravity on: the tips stay within 5 mm of the paper's model at moderate pressures."""
    sim = _hung(COMPLIANT, gravity=True)
    rng = np.random.default_rng(3)
    for _ in range(3):
        pressures = rng.uniform(0.0, 2.0, 12)
        sim.set_pressures(pressures)
        sim.run_for(1.5)
        error = np.linalg.norm(sim.tips_in_limb_frames() - _paper_tips(pressures), axis=1)
        assert np.all(error < 5e-3), error


def test_bend_follows_a_pressure_step_with_the_regulator_lag() -> None:
    """The tip's step response is first order with the regulator's time constant: the backbone and PMAs add
    only milliseconds (their own mode is about 35 Hz)."""
    tau = COMPLIANT.regulator_tau
    sim = _hung(COMPLIANT)
    pressures = sim.rest_pressures
    pressures[0:3] = (2.0, 0.0, 0.5)  # Limb1 bends by about 1.1 rad
    final = _paper_tips(pressures)[0]
    start = sim.tips_in_limb_frames()[0]
    sim.set_pressures(pressures)
    times, fractions = [], []
    for _ in range(600):  # 1.2 s, 8 time constants
        sim.step(2)
        moved = np.dot(sim.tips_in_limb_frames()[0] - start, final - start) / np.dot(final - start, final - start)
        times.append(sim.time)
        fractions.append(moved)
    fractions_arr = np.asarray(fractions)
    t63 = float(np.interp(1.0 - math.exp(-1.0), fractions_arr, times))
    assert t63 == pytest.approx(tau, rel=0.1)
    assert fractions_arr.max() < 1.03  # no overshoot worth the name
    assert fractions_arr[-1] == pytest.approx(1.0, abs=0.01)
    first_order = 1.0 - np.exp(-np.asarray(times) / tau)
    assert np.abs(fractions_arr - first_order).max() < 0.06  # the limb's own mode lags it by ~10 ms at first


def _tip_deflection(sim_cfg: SimConfig, force: float) -> float:
    """m. Sideways (limb-frame +X) tip deflection of Limb1, straight, no gravity, under ``force`` N at its tip."""
    sim = _hung(sim_cfg)
    lay = sim.layout
    site = int(lay.tip_sites[0])
    body = int(sim.model.site_bodyid[site])
    base = int(lay.limb_bodies[0])
    direction = sim.data.xmat[base].reshape(3, 3)[:, 0]
    start = sim.tips_in_limb_frames()[0, 0]
    for _ in range(400):
        sim.data.qfrc_applied[:] = 0.0
        mujoco.mj_applyFT(
            sim.model, sim.data, force * direction, np.zeros(3), sim.data.site_xpos[site], body, sim.data.qfrc_applied
        )
        sim.step(2)
    return float(sim.tips_in_limb_frames()[0, 0] - start)


def test_a_force_on_the_tip_bends_the_limb_by_its_lateral_stiffness() -> None:
    """0.5 N sideways on a straight limb's tip: deflection F / K with K from the backbone stiffness, and K
    within 0.2-2 N/mm (the range docs/simulation.md argues for soft pneumatic limbs of this size)."""
    stiffness = tip_lateral_stiffness(ROBOT, COMPLIANT)
    assert 200.0 <= stiffness <= 2000.0
    deflection = _tip_deflection(COMPLIANT, 0.5)
    assert deflection == pytest.approx(0.5 / stiffness, rel=0.05)
    softer = COMPLIANT.replace(limb_stiffness=0.5)
    assert _tip_deflection(softer, 0.5) == pytest.approx(2 * deflection, rel=0.05)


@pytest.mark.slow
def test_compliant_robot_stands_and_crawls_forward() -> None:
    """The free robot on the carpet stands on its taped tips and the forward stick moves it forward."""
    from common.gait import GaitCommand
    from robot_edge.sim.locomotion import run_gait

    sim = Simulation(ROBOT, COMPLIANT, threaded=False)
    sim.run_for(1.0)
    assert int(sim.tip_contacts().sum()) == 3
    trial = run_gait(sim, GaitCommand(sigma_y=0.12), 8.0)
    assert trial.forward > 0.03
    assert trial.tipping_events == 0
