"""viewer.scene and common.sim_pose: the pure derivations the Foxglove bridge and the recordings draw."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from common.config import RobotConfig
from common.gait import rest_pressures
from common.kinematics.mass import static_stability
from common.kinematics.robot import base_transform, tip_positions
from common.mapcodec import Nearest, decode_codes, encode_map
from common.remap import ORIENTATIONS
from common.sim_pose import SimPoseError, decode_sim_pose
from viewer import scene

CONFIG = RobotConfig()


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def quat_to_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_euler_and_quaternion_reproduce_every_orientation_and_random_rotations() -> None:
    rng = np.random.default_rng(3)
    rotations = [scene.orientation_rotation(o) for o in range(12)] + [random_rotation(rng) for _ in range(200)]
    rotations.append(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))  # gimbal lock, beta = +90 deg
    rotations.append(np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]))  # beta = -90 deg
    for r in rotations:
        a, b, g = scene.euler_zyx(r)
        assert base_transform((a, b, g, 0, 0, 0))[:3, :3] == pytest.approx(r, abs=1e-9)
        assert quat_to_matrix(*scene.quaternion_xyzw(r)) == pytest.approx(r, abs=1e-12)


def test_orientation_rotation_puts_the_top_limb_up() -> None:
    for o in ORIENTATIONS:
        r = scene.orientation_rotation(o.index)
        axis = r @ CONFIG_LIMB_AXES[o.top_limb - 1]
        assert axis == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)


CONFIG_LIMB_AXES = tip_positions(CONFIG, np.zeros(4), np.zeros(4)) / CONFIG.module.length  # straight limbs: unit axes


def test_shape_at_rest_is_the_paper_tetrahedron_standing_on_three_limbs() -> None:
    shape = scene.robot_shape(CONFIG, rest_pressures(CONFIG), scene.orientation_rotation(0))
    assert shape.phi == pytest.approx(np.zeros(4), abs=1e-12)
    assert shape.arcs[:, -1] == pytest.approx(tip_positions(CONFIG, shape.theta, shape.phi), abs=1e-12)
    assert shape.contacts.tolist() == [False, True, True, True]
    assert len(shape.polygon) == 3 and shape.margin > 0.0
    # the ground is L cos(180 deg - 109.47 deg) = L / 3 below the hub, the CoG projects to the centre
    assert shape.ground_z == pytest.approx(-CONFIG.module.length / 3.0)
    assert shape.polygon[:, 2] == pytest.approx(np.full(3, -CONFIG.module.length / 3.0))
    assert shape.cog_ground[:2] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_shape_matches_static_stability_in_any_pose() -> None:
    rng = np.random.default_rng(5)
    pressures = rng.uniform(CONFIG.pressure.p_min, CONFIG.pressure.p_max, 12)
    r = scene.orientation_rotation(7)
    shape = scene.robot_shape(CONFIG, pressures, r)
    oracle = static_stability(CONFIG, shape.theta, shape.phi, (*scene.euler_zyx(r), 0.0, 0.0, 0.0))
    assert shape.margin == pytest.approx(oracle.margin, abs=1e-12)
    assert (shape.lowest @ r.T) == pytest.approx(oracle.lowest, abs=1e-12)  # back in the world-aligned frame
    assert (shape.polygon @ r.T)[:, :2] == pytest.approx(oracle.polygon, abs=1e-12)
    assert (r @ shape.cog) == pytest.approx(oracle.cog, abs=1e-12)


def test_pressures_must_be_twelve_finite_values() -> None:
    with pytest.raises(ValueError, match="12 finite"):
        scene.configuration_from_pressures(CONFIG, [0.5] * 11)
    with pytest.raises(ValueError, match="12 finite"):
        scene.configuration_from_pressures(CONFIG, [math.nan] * 12)


def test_camera_mount_is_a_right_handed_optical_frame_looking_ahead_and_down() -> None:
    m = scene.camera_mount(10.0, 0.025, 0.06)
    r = m[:3, :3]
    assert r.T @ r == pytest.approx(np.eye(3), abs=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
    assert r[:, 2] == pytest.approx([math.cos(math.radians(10)), 0.0, -math.sin(math.radians(10))])  # z: the view
    assert r[:, 0] == pytest.approx([0.0, -1.0, 0.0])  # x: image right = the robot's right (-Y)
    assert m[:3, 3] == pytest.approx([0.0, 0.03, 0.025])  # the left eye


def test_nearest_obstacle_in_the_camera_frame_accounts_for_downsampling() -> None:
    disparity = np.full((24, 32), 16 * 20, np.int16)
    z = 300.0 * 0.06 / 20.0
    message = encode_map(
        disparity,
        sequence=0,
        capture_time=0.0,
        focal_px=300.0,
        baseline_m=0.06,
        min_disparity=0,
        num_disparities=64,
        downsample=2,
        nearest=Nearest(z, 40.0, 12.0),
    )
    header, _ = decode_codes(message)
    f, cx, cy = scene.map_intrinsics(header)
    assert (f, cx, cy) == (150.0, 7.5, 5.5)
    assert scene.nearest_in_camera(header) == pytest.approx([(20 - 7.5) * z / 150.0, (6 - 5.5) * z / 150.0, z])
    none = encode_map(
        disparity, sequence=0, capture_time=0.0, focal_px=300.0, baseline_m=0.06, min_disparity=0, num_disparities=64
    )
    assert scene.nearest_in_camera(decode_codes(none)[0]) is None


def pose(**fields: object) -> bytes:
    base = {
        "schema": 1,
        "time": 1.0,
        "position": [0.0, 0.0, 0.1],
        "rotation": np.eye(3).tolist(),
        "quaternion": [1.0, 0.0, 0.0, 0.0],
        "heading": 0.0,
        "top_limb": 1,
    }
    return bytes(msgpack.packb({**base, **fields}))


def test_sim_pose_decodes_and_refuses_malformed_messages() -> None:
    assert decode_sim_pose(pose()).to_dict()["position"] == [0.0, 0.0, 0.1]
    for bad, match in [
        (pose(schema=2), "schema"),
        (pose(position=[0.0, 0.0]), "position"),
        (pose(rotation=(2 * np.eye(3)).tolist()), "rotation"),
        (pose(top_limb=5), "top_limb"),
        (pose(heading=math.nan), "heading"),
        (pose(extra=1), "fields"),
        (b"\xc1", "msgpack"),
        (bytes(msgpack.packb([1, 2])), "map"),
    ]:
        with pytest.raises(SimPoseError, match=match):
            decode_sim_pose(bad)
