"""The ``sim`` regulator driver and the simulated camera as the edge builds them (through the factories)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import ConfigError, RobotConfig
from common.remap import detect_top_limb
from robot_edge.camera.base import CameraError
from robot_edge.camera.factory import open_camera
from robot_edge.pose import ToppleWatch
from robot_edge.regulators.base import RegulatorError
from robot_edge.regulators.config import SimRegulatorConfig
from robot_edge.regulators.factory import open_regulator
from robot_edge.sim.camera import StereoRenderer, ideal_calibration
from robot_edge.sim.config import SimCameraConfig, SimConfig
from robot_edge.sim.driver import SimRegulatorDriver
from robot_edge.sim.ground_truth import GroundTruthPart
from robot_edge.sim.simulation import SHARED_KEY, Simulation
from robot_edge.sim.topple import ToppleMonitor
from robot_edge.vision.calibration import StereoCalibration
from tests.support import wait_for

pytestmark = pytest.mark.sim

ROBOT = RobotConfig()


def test_factory_builds_the_sim_driver_and_write_returns_the_clamped_command() -> None:
    shared: dict[str, object] = {}
    physics = SimConfig(world="carpet", regulator_tau=0.1, auto_remap=True)
    driver = open_regulator(SimRegulatorConfig(), ROBOT, shared, sim=physics)
    assert isinstance(driver, SimRegulatorDriver)
    with driver:
        sim = shared[SHARED_KEY]
        assert isinstance(sim, Simulation) and sim.running
        request = np.array([0.5, 1.0, 4.0, -1.0, math.nan, 2.0, 0.5, 0.5, 0.5, math.inf, 0.5, 0.5])
        out = driver.write(request)
        expected = np.array([0.5, 1.0, 3.0, 0.0, 0.0, 2.0, 0.5, 0.5, 0.5, 0.0, 0.5, 0.5])
        np.testing.assert_array_equal(out, expected)
        np.testing.assert_array_equal(sim.commanded_pressures, expected)
        # The real-time thread advances the physics and the lagged pressures follow the command.
        assert wait_for(lambda: sim.time > 0.5)
        assert abs(sim.pressures[2] - 3.0) < 0.1
        assert driver.status()["world"] == "carpet"
        # The edge reads the simulated IMU through the driver's typed pose source, a topple watch.
        watch = driver.pose_source()
        assert isinstance(watch, ToppleWatch)
        rotation = watch.imu().rotation
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
        assert detect_top_limb(rotation) == 1
        assert isinstance(watch.monitor, ToppleMonitor) and watch.monitor.auto_remap
        imu = watch.imu()
        assert watch.monitor.update(imu.time, imu.rotation, imu.gyro, 0).top_limb == 1
        # ... and runs the ground-truth publisher the driver adds as an edge part.
        (part,) = driver.edge_parts()
        assert isinstance(part, GroundTruthPart) and part.sim is sim
    assert not sim.running
    np.testing.assert_array_equal(sim.commanded_pressures, sim.rest_pressures)  # close -> limbs at rest
    with pytest.raises(RegulatorError):
        driver.write(np.full(12, 0.5))


def test_sim_driver_rejects_unknown_keys_and_bad_values() -> None:
    with pytest.raises(ConfigError, match="stifness"):
        SimRegulatorDriver({"stifness": 1.0}, ROBOT, {})
    with pytest.raises(ConfigError, match="regulator_tau"):
        SimRegulatorDriver({"regulator_tau": -0.1}, ROBOT, {})
    with pytest.raises(RegulatorError, match="12 pressures"):
        d = SimRegulatorDriver({}, ROBOT, {SHARED_KEY: Simulation(ROBOT, threaded=False)})
        with d:
            d.write(np.zeros(5))


def test_driver_reuses_a_simulation_in_shared_and_does_not_start_its_thread_when_unthreaded() -> None:
    sim = Simulation(ROBOT, threaded=False)
    shared: dict[str, object] = {SHARED_KEY: sim}
    with SimRegulatorDriver({}, ROBOT, shared) as driver:
        assert shared[SHARED_KEY] is sim and not sim.running
        driver.write(np.full(12, 1.0))
        sim.run_for(0.2)  # the caller steps it: faster than real time
        assert sim.time == pytest.approx(0.2)
        assert np.all(sim.pressures > 0.5)


def test_stereo_render_is_the_merged_format_and_its_depth_matches_the_floor_geometry() -> None:
    sim = Simulation(ROBOT, threaded=False)
    sim.run_for(0.5)
    renderer = StereoRenderer(sim)
    try:
        frame = renderer.merged_bgr()
        depth_left, _ = renderer.render_depth()
    finally:
        renderer.close()
    cfg = sim.camera_config
    assert frame.shape == (240, 640, 3) and frame.dtype == np.uint8
    assert not np.array_equal(frame[:, :320], frame[:, 320:])  # two viewpoints, not one image twice
    # Independent oracle: the floor seen by the left eye. A pixel row v below the horizon looks down at
    # angle a = tilt + atan((v - cy) / f) (camera pitched down by tilt); the floor at height h below the
    # optical centre is at range h / sin(a) and at depth (along the optical axis) range * cos(a - tilt).
    mj = sim._mj
    cam_id = mj.mj_name2id(sim.model, mj.mjtObj.mjOBJ_CAMERA, "cam_left")
    height = float(sim.data.cam_xpos[cam_id][2])
    forward = -sim.data.cam_xmat[cam_id].reshape(3, 3)[:, 2]
    tilt = -math.asin(forward[2])
    f, cy = cfg.focal_px, (cfg.height - 1) / 2.0
    for v in (200, 220, 239):
        a = tilt + math.atan((v - cy) / f)
        expected = height / math.sin(a) * math.cos(a - tilt)
        assert depth_left[v, cfg.width // 2] == pytest.approx(expected, rel=0.01)


def test_block_matching_on_the_render_with_the_written_calibration_recovers_the_true_depth(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import cv2

    sim = Simulation(ROBOT, SimConfig(world="obstacle_course"), threaded=False)
    sim.place(0.15, 0.3, 0.3)
    sim.run_for(0.5)
    renderer = StereoRenderer(sim)
    try:
        frame = renderer.merged_bgr()
        truth, _ = renderer.render_depth()
    finally:
        renderer.close()
    path = tmp_path / "sim_calibration.yaml"
    ideal_calibration(sim.camera_config).save(path)
    cal = StereoCalibration.load(path)
    assert cal.baseline_m == pytest.approx(0.060)
    assert cal.focal_px == pytest.approx(sim.camera_config.focal_px)
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    bm = cv2.StereoBM_create(numDisparities=64, blockSize=21)  # the paper's block size (Sec. V-D)
    disparity = bm.compute(grey[:, :320], grey[:, 320:]).astype(np.float64) / 16.0
    valid = (disparity > 0) & (truth < 3.0)
    assert valid.mean() > 0.15  # the random-dot textures give the matcher something to match
    depth = cal.focal_px * cal.baseline_m / disparity[valid]
    rel = np.abs(depth - truth[valid]) / truth[valid]
    assert np.median(rel) < 0.05


def test_sim_camera_through_the_factory_delivers_frames_as_simulated_time_passes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    sim = Simulation(ROBOT, camera=SimCameraConfig(fps=20.0), threaded=False)
    shared: dict[str, object] = {SHARED_KEY: sim, "config_dir": tmp_path}
    camera = open_camera({"driver": "sim", "fps": 20.0, "calibration_file": "cal/sim.yaml"}, ROBOT, shared)
    with camera:
        first = camera.read(timeout=30.0)
        assert first is not None and first.image.shape == (240, 640, 3)
        assert first.left.shape == (240, 320, 3)
        assert camera.read(timeout=0.2) is None  # simulated time stands still: no new frame
        sim.run_for(0.2)  # four frame periods of simulated time
        second = camera.read(timeout=30.0)
        assert second is not None and second.sequence > first.sequence
        status = camera.status()
        assert status["driver"] == "sim" and status["connected"]
    assert (tmp_path / "cal" / "sim.yaml").exists()
    assert StereoCalibration.load(tmp_path / "cal" / "sim.yaml").image_size == (320, 240)
    with pytest.raises(CameraError):
        camera.read(timeout=0.0)


def test_sim_camera_rejects_unknown_keys() -> None:
    with pytest.raises(CameraError, match="unknown key"):
        open_camera({"driver": "sim", "fov": 50}, ROBOT, {})


def test_vision_pipeline_runs_unchanged_on_the_sim_camera_and_measures_the_true_depth(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from common.mapcodec import decode_map, depth_m
    from robot_edge.vision.pipeline import VisionWorker

    sim = Simulation(ROBOT, SimConfig(world="obstacle_course"), threaded=False)
    # Face obstacle1 (a 0.2 m crate at x = 0.55, y = 0.45) from 0.6 m away.
    sim.place(-0.05, 0.45, 0.0)
    sim.run_for(0.5)
    shared: dict[str, object] = {SHARED_KEY: sim, "config_dir": tmp_path}
    camera = open_camera({"driver": "sim", "calibration_file": "sim.yaml"}, ROBOT, shared)
    messages: list[bytes] = []
    with camera:
        frame = camera.read(timeout=30.0)
        assert frame is not None
        worker = VisionWorker(camera, {"calibration": "sim.yaml"}, messages.append, base_dir=tmp_path)
        assert worker.process(frame) is not None
    status = worker.status()
    assert status["calibration"] != "nominal"  # it loaded the simulated camera's file
    header, disparity = decode_map(messages[0])
    depth = depth_m(header, disparity)
    renderer = StereoRenderer(sim)
    try:
        truth, _ = renderer.render_depth()
    finally:
        renderer.close()
    # Compare every valid map pixel with the true depth at the same place (the map may be downsampled).
    h, w = depth.shape
    ys = ((np.arange(h) + 0.5) * truth.shape[0] / h).astype(int)
    xs = ((np.arange(w) + 0.5) * truth.shape[1] / w).astype(int)
    expected = truth[np.ix_(ys, xs)]
    ok = np.isfinite(depth) & (expected < 3.0)
    assert ok.mean() > 0.2
    assert (expected[ok] < 0.9).mean() > 0.1  # the crate is a good part of what it measured
    assert np.median(np.abs(depth[ok] - expected[ok]) / expected[ok]) < 0.05
    assert status["nearest"] is not None


def test_ground_truth_pose_message_and_publisher() -> None:
    import msgpack

    from robot_edge.sim.ground_truth import GroundTruthPublisher, pose_message

    sim = Simulation(ROBOT, threaded=False)
    sim.place(0.3, -0.2, 0.5)
    sim.run_for(0.3)
    message = msgpack.unpackb(pose_message(sim), raw=False)
    pose = sim.pose()
    assert message["schema"] == 1 and message["top_limb"] == 1
    assert message["time"] == pytest.approx(sim.time)
    np.testing.assert_allclose(message["position"], pose.position)
    np.testing.assert_allclose(message["rotation"], pose.rotation)
    assert message["heading"] == pytest.approx(0.5, abs=0.02)
    w, x, y, z = message["quaternion"]
    assert math.isclose(w * w + x * x + y * y + z * z, 1.0, rel_tol=1e-12)
    received: list[bytes] = []
    failing = {"n": 0}

    def put(payload: bytes) -> None:
        failing["n"] += 1
        if failing["n"] == 2:
            raise OSError("link down")  # counted, never raised into the publisher's thread
        received.append(payload)

    publisher = GroundTruthPublisher(sim, put, rate=200.0)
    publisher.start()
    try:
        assert wait_for(lambda: len(received) >= 3)
    finally:
        publisher.stop()
    assert publisher.errors == 1 and publisher.sent >= 3
    with pytest.raises(ValueError):
        GroundTruthPublisher(sim, put, rate=0.0)


def test_sim_camera_refuses_instead_of_aborting_when_mujoco_has_no_offscreen_backend() -> None:
    # MuJoCo imported first with no MUJOCO_GL and no display picks GLFW, which would abort the process on the
    # first render; the camera must turn that into a CameraError.
    import os
    import subprocess
    import sys

    script = (
        "import mujoco\n"
        "from common.config import RobotConfig\n"
        "from robot_edge.camera.base import CameraError\n"
        "from robot_edge.camera.factory import open_camera\n"
        "from robot_edge.sim.simulation import SHARED_KEY, Simulation\n"
        "robot = RobotConfig()\n"
        "camera = open_camera({'driver': 'sim'}, robot, {SHARED_KEY: Simulation(robot, threaded=False)})\n"
        "try:\n"
        "    camera.connect()\n"
        "except CameraError as exc:\n"
        "    print('refused:', exc)\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 0, result.stderr
    assert "refused:" in result.stdout and "MUJOCO_GL=egl" in result.stdout


def test_sim_camera_that_cannot_write_its_calibration_fails_cleanly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    sim = Simulation(ROBOT, threaded=False)
    camera = open_camera({"driver": "sim", "calibration_file": str(blocker / "cal.yaml")}, ROBOT, {SHARED_KEY: sim})
    with pytest.raises(CameraError, match="calibration"):
        camera.connect()
    # it let go of the simulation: a driver can still start and stop it
    with SimRegulatorDriver({}, ROBOT, {SHARED_KEY: sim}):
        pass
    assert sim._users == 0


def test_sim_driver_builds_compliant_limbs_from_its_table() -> None:
    """``limb_model = "compliant"`` in the [sim] table: the shared world's limbs are PMA motors, and the
    pressures the edge writes reach them (the realised pressures are the motors' controls)."""
    shared: dict[str, object] = {}
    driver = open_regulator(
        SimRegulatorConfig(),
        ROBOT,
        shared,
        sim=SimConfig.from_mapping({"limb_model": "compliant", "regulator_tau": 0.05}),
    )
    with driver:
        sim = shared[SHARED_KEY]
        assert isinstance(sim, Simulation) and sim.compliant and sim.model.nu == 12
        driver.write(np.array([2.0, 0.0, 0.5] + [0.5] * 9))
        assert wait_for(lambda: sim.time > 0.4)
        with sim.lock:
            controls = sim.data.ctrl.copy()
        np.testing.assert_allclose(controls[:3], (2.0, 0.0, 0.5), atol=0.05)
    with pytest.raises(ConfigError, match="limb_model"):  # refused where the [sim] table is read
        SimConfig.from_mapping({"limb_model": "jelly"})
