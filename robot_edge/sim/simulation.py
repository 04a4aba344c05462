"""The simulated robot: MuJoCo world, regulators, limb servos, IMU and ground truth.

What the simulation does, in order, for each of the four limbs:

1. regulator lag: each of the 12 realised pressures follows its command as a first-order system,
   ``dp/dt = (p_cmd - p) / tau``, discretised exactly: ``p += (p_cmd - p) (1 - exp(-dt / tau))``
   (steps 1-5 run every ``SERVO_PERIOD`` = 2 ms, with dt that interval);
2. inverse pressure map (Sec. III-A): PMA length changes ``l = (p - offset) / gain``;
3. zero-sum projection: the inextensible backbone only lets the PMAs realise ``l - mean(l)``
   (this is where pressures clipped at the regulator's range lose part of the bend, as on the robot);
4. eq. (2): ``(theta, phi)`` of the constant-curvature arc, ``phi`` limited to the workspace (PHI_MAX);
5. hinge targets: every joint of the limb gets ``phi / N`` about the arc's bending axis
   (:func:`robot_edge.sim.model.hinge_angles`), and MuJoCo's position servos pull the hinges there.

With ``limb_model = "compliant"`` steps 2-5 only report the arc (:meth:`Simulation.configuration`, the shape
the pressures ask for); what drives the limbs is step 1's realised pressure itself, the control of each PMA's
motor (force ``pma_force_gain * P`` along the PMA, :mod:`robot_edge.sim.model`), against the elastic backbone.

The simulation runs either on its own thread, paced to the wall clock (``start()``/``stop()``, or
``acquire()``/``release()`` when several devices share it), or is stepped by its caller as fast as the CPU
allows (``step(n)``, ``run_for(seconds)``) for tests and benchmarks. Every access to the MuJoCo state holds
one lock (the physics thread holds it for one 2 ms servo period at a time), so the regulator driver, the
camera and the state reader may call in from any thread; the pressure command alone is lock-free, so the
edge's control loop never waits for the physics.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.config import RobotConfig
from common.kinematics.module import PHI_MAX
from common.kinematics.robot import LIMB_COUNT
from kit.process import BackgroundLoop
from robot_edge.sim.config import SimCameraConfig, SimConfig
from robot_edge.sim.model import compile_model, quat_from_matrix, spawn_height
from robot_edge.sim.worlds import World, build_world

FloatArray = NDArray[np.float64]
log = logging.getLogger(__name__)

PRESSURE_COUNT = 3 * LIMB_COUNT
SERVO_PERIOD = 0.002
"""s. Interval at which the regulator lag and the hinge servo targets are updated (see Simulation.step)."""
_SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class Pose:
    """Ground-truth pose of the robot frame {O_R} (the hub) in the world."""

    time: float
    """s. Simulated time."""
    position: FloatArray
    """m, (3,). Centre of the hub in world coordinates."""
    rotation: FloatArray
    """(3, 3). R_world_robot: columns are {O_R}'s axes in world coordinates."""

    @property
    def heading(self) -> float:
        """rad. Yaw of {O_R}'s X axis projected on the floor, from world +X, anti-clockwise positive."""
        return math.atan2(float(self.rotation[1, 0]), float(self.rotation[0, 0]))


@dataclass(frozen=True)
class ImuReading:
    """What an IMU on the hub reports (orientation as fused by its filter, rate, specific force)."""

    time: float
    """s. Simulated time."""
    quaternion: FloatArray
    """(4,) w, x, y, z: orientation of the hub in the world (with the configured noise)."""
    gyro: FloatArray
    """rad/s, (3,): angular velocity in the hub frame."""
    accel: FloatArray
    """m/s^2, (3,): specific force in the hub frame (+9.81 along the hub's up when at rest)."""

    @property
    def rotation(self) -> FloatArray:
        """(3, 3) R_world_robot from :attr:`quaternion`."""
        return quat_to_matrix(self.quaternion)


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix of the unit quaternion ``q = (w, x, y, z)``."""
    w, x, y, z = (float(v) for v in np.asarray(q, dtype=np.float64) / np.linalg.norm(q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


class Simulation(BackgroundLoop):
    """The simulated tetrahedral robot in one MuJoCo world.

    ``robot`` gives the geometry and the pressure map, ``sim`` the physics, ``camera`` the stereo optics
    (used only to place the cameras in the model; rendering lives in :mod:`robot_edge.sim.camera`).
    ``fixed_base`` hangs the hub in the air (for the limb-bending tests). ``threaded`` says whether
    :meth:`acquire` starts the real-time thread (the edge) or leaves stepping to the caller (tests).
    """

    def __init__(
        self,
        robot: RobotConfig,
        sim: SimConfig | None = None,
        camera: SimCameraConfig | None = None,
        *,
        world: World | None = None,
        fixed_base: bool = False,
        threaded: bool = True,
    ) -> None:
        import mujoco

        self._mj = mujoco
        self.robot = robot
        self.config = sim if sim is not None else SimConfig()
        self.camera_config = camera if camera is not None else SimCameraConfig()
        self.world = world if world is not None else build_world(self.config.world, self.config)
        self.model, self.layout = compile_model(
            robot, self.config, self.world, self.camera_config, fixed_base=fixed_base
        )
        self.data = mujoco.MjData(self.model)
        self.threaded = threaded
        self.lock = threading.RLock()
        self._rng = np.random.default_rng(self.config.seed)
        p = robot.pressure
        self._rest = np.full(PRESSURE_COUNT, p.offset)
        self._command = self._rest.copy()
        self._pressure = self._rest.copy()
        self.servo_steps = max(1, round(SERVO_PERIOD / self.config.timestep))
        """Physics steps per regulator/servo update."""
        self._phase = 0
        tau = self.config.regulator_tau
        interval = self.servo_steps * self.config.timestep
        self._alpha = 1.0 if tau == 0.0 else -math.expm1(-interval / tau)
        self._theta = np.zeros(LIMB_COUNT)
        self._phi = np.zeros(LIMB_COUNT)
        self._targets = np.zeros((LIMB_COUNT, 2))
        self._configuration_stale = False
        self.compliant = self.config.limb_model == "compliant"
        """Whether the limbs are PMA forces against an elastic backbone (else hinge position servos)."""
        if self.compliant:
            if not np.array_equal(self.layout.pma_actuators, np.arange(PRESSURE_COUNT).reshape(LIMB_COUNT, 3)):
                raise RuntimeError("model actuators are not the 12 PMA motors in physical-limb order")
            self._ctrl_view = self.data.ctrl.reshape(LIMB_COUNT, 3)
        else:
            expected = np.arange(LIMB_COUNT * self.layout.links * 2).reshape(LIMB_COUNT, self.layout.links, 2)
            if not np.array_equal(self.layout.actuators, expected):
                raise RuntimeError("model actuators are not in limb-major (limb, joint, x|y) order")
            self._ctrl_view = self.data.ctrl.reshape(LIMB_COUNT, self.layout.links, 2)
        BackgroundLoop.__init__(self, "tetra-sim")
        self._users = 0
        self.overruns = 0
        """Times the real-time thread fell more than 0.25 s behind the wall clock and skipped ahead."""
        if self.compliant:
            self.data.ctrl[:] = self._rest
        mujoco.mj_forward(self.model, self.data)

    # --- commands -----------------------------------------------------------------------------------

    @property
    def rest_pressures(self) -> FloatArray:
        """bar, (12,). Every PMA at the pressure map's offset: straight limbs."""
        return self._rest.copy()

    def set_pressures(self, pressures: ArrayLike) -> FloatArray:
        """Command the 12 regulator pressures (bar, physical-limb order); returns what was commanded.

        Values are clamped to the regulator range ``[p_min, p_max]``. A wrong shape or a non-finite value
        raises ValueError and leaves the previous command in force.
        """
        values = np.asarray(pressures, dtype=np.float64)
        if values.shape != (PRESSURE_COUNT,):
            raise ValueError(f"pressures: expected shape ({PRESSURE_COUNT},), got {values.shape}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"pressures: non-finite value at index {int(np.argmin(np.isfinite(values)))}")
        p = self.robot.pressure
        clamped = np.clip(values, p.p_min, p.p_max)
        # No lock: rebinding one attribute is atomic, the physics reads it once per servo update, and the
        # edge's control loop must never wait for a physics chunk to finish.
        self._command = clamped
        return clamped.copy()

    @property
    def commanded_pressures(self) -> FloatArray:
        """bar, (12,). The command in force."""
        with self.lock:
            return self._command.copy()

    @property
    def pressures(self) -> FloatArray:
        """bar, (12,). The realised (lagged) regulator pressures."""
        with self.lock:
            return self._pressure.copy()

    # --- stepping -----------------------------------------------------------------------------------

    def _update_targets(self) -> None:
        """Steps 1-5 of the module docstring for one physics step.

        Plain ``math`` on 4 limbs: the NumPy version of the same formulas (the kinematics package's
        ``lengths_from_pressures``, ``project_to_backbone``, ``configuration_from_lengths``, ``hinge_angles``)
        costs more per call than the physics step itself; :meth:`configuration` is checked against it in
        the tests.
        """
        pressure = self._pressure
        pressure += (self._command - pressure) * self._alpha  # step 1, exact first-order lag (one read)
        if self.compliant:
            self.data.ctrl[:] = pressure  # the PMA motors push with the realised pressures
            self._configuration_stale = True  # steps 2-4 only report the arc: computed when asked for
            return
        self._arcs_from_pressures()
        links = self.layout.links
        targets = self._targets
        for j in range(LIMB_COUNT):
            theta, phi = self._theta[j], self._phi[j]
            a = phi / links  # step 5: see robot_edge.sim.model.hinge_angles
            sa = math.sin(a)
            targets[j, 0] = math.atan2(-math.sin(theta) * sa, math.cos(a))
            targets[j, 1] = math.asin(max(-1.0, min(1.0, math.cos(theta) * sa)))
        self._ctrl_view[:] = targets[:, None, :]

    def _arcs_from_pressures(self) -> None:
        """Steps 2-4: the ``(theta, phi)`` of every limb for the realised pressures, into ``_theta``, ``_phi``."""
        p = self.robot.pressure
        inv_gain, offset = 1.0 / p.gain, p.offset
        two_over_r = 2.0 / self.robot.module.radius
        values = self._pressure.tolist()
        for j in range(LIMB_COUNT):
            l1, l2, l3 = ((v - offset) * inv_gain for v in values[3 * j : 3 * j + 3])  # step 2
            mean = (l1 + l2 + l3) / 3.0  # step 3: the backbone keeps only the zero-sum part
            l2 -= mean
            l3 -= mean
            phi = two_over_r * math.sqrt(max(l2 * l2 + l3 * l3 + l2 * l3, 0.0) / 3.0)  # eq. (2a)
            self._theta[j] = math.atan2(l3 - l2, _SQRT3 * (l2 + l3))  # eq. (2b)
            self._phi[j] = min(phi, PHI_MAX)
        self._configuration_stale = False

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (``n * timestep`` simulated seconds) as fast as possible.

        The regulators and servo targets are updated every :attr:`servo_steps` physics steps (2 ms):
        far faster than anything they model (a 0.15 s lag, limbs bending in tenths of a second), and it
        saves a fifth of the cost of a step.
        """
        mj_step, model, data = self._mj.mj_step, self.model, self.data
        k = self.servo_steps
        with self.lock:
            while n > 0:
                if self._phase == 0:
                    self._update_targets()
                chunk = min(n, k - self._phase)
                mj_step(model, data, chunk)
                self._phase = (self._phase + chunk) % k
                n -= chunk

    def run_for(self, seconds: float) -> None:
        """Advance by ``seconds`` of simulated time (rounded to whole steps)."""
        self.step(max(0, round(seconds / self.config.timestep)))

    @property
    def time(self) -> float:
        """s. Simulated time."""
        return float(self.data.time)

    # --- real-time thread ---------------------------------------------------------------------------

    # start(), stop() and running come from BackgroundLoop: start() runs the physics on a thread at
    # ``realtime_factor`` times the wall clock, stop() ends it.

    def _run(self) -> None:
        chunk = self.servo_steps  # one servo period (2 ms) of physics per lock hold
        rate = self.config.realtime_factor
        wall0, sim0 = time.monotonic(), self.time
        try:
            while not self._stop.is_set():
                self.step(chunk)
                ahead = (self.time - sim0) / rate - (time.monotonic() - wall0)
                if ahead > 0.0:
                    self._stop.wait(ahead)
                elif ahead < -0.25:
                    self.overruns += 1
                    wall0, sim0 = time.monotonic(), self.time
        except Exception:  # a physics failure must not vanish silently on a daemon thread
            log.exception("simulation thread stopped")
            raise

    def acquire(self) -> Simulation:
        """Register one more device using this simulation; the first one starts the thread if ``threaded``."""
        with self.lock:
            self._users += 1
            first = self._users == 1
        if first and self.threaded:
            self.start()
        return self

    def release(self) -> None:
        """Unregister a device; when the last one goes the thread stops and the limbs go to rest."""
        with self.lock:
            self._users = max(0, self._users - 1)
            last = self._users == 0
            if last:
                self._command = self._rest.copy()
        if last:
            self.stop()

    def __enter__(self) -> Simulation:
        return self.acquire()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()

    # --- state --------------------------------------------------------------------------------------

    def configuration(self) -> tuple[FloatArray, FloatArray]:
        """``(theta, phi)`` (rad, each (4,)) the limbs are being driven to (after lag, projection, eq. 2).

        For compliant limbs this is the arc the realised pressures ask for, the free-space equilibrium; what
        a limb touching something really does is in :meth:`tips_in_limb_frames`.
        """
        with self.lock:
            if self._configuration_stale:
                self._arcs_from_pressures()
            return self._theta.copy(), self._phi.copy()

    def pose(self) -> Pose:
        """Ground-truth pose of {O_R}."""
        with self.lock:
            hub = self.layout.hub_body
            return Pose(self.time, self.data.xpos[hub].copy(), self.data.xmat[hub].reshape(3, 3).copy())

    def imu(self) -> ImuReading:
        """The hub IMU: orientation (with ``imu_noise`` rad of random rotation), rate and specific force."""
        lay = self.layout
        with self.lock:
            s = self.data.sensordata
            q = s[lay.imu_quat_adr : lay.imu_quat_adr + 4].copy()
            gyro = s[lay.imu_gyro_adr : lay.imu_gyro_adr + 3].copy()
            acc = s[lay.imu_acc_adr : lay.imu_acc_adr + 3].copy()
            t = self.time
            noise = self._rng.normal(0.0, self.config.imu_noise, 3) if self.config.imu_noise > 0 else None
        if noise is not None:
            angle = float(np.linalg.norm(noise))
            if angle > 0.0:
                axis = noise / angle
                dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
                q = _quat_mul(dq, q)
        return ImuReading(t, q / np.linalg.norm(q), gyro, acc)

    def tip_positions(self) -> FloatArray:
        """m, (4, 3). Limb tips (centre line, xi = 1) in world coordinates."""
        with self.lock:
            return np.array(self.data.site_xpos[self.layout.tip_sites], dtype=np.float64)

    def tips_in_limb_frames(self) -> FloatArray:
        """m, (4, 3). Each limb's tip in its own base frame {O_j}: comparable with eq. (4)."""
        with self.lock:
            out = np.empty((LIMB_COUNT, 3))
            for j in range(LIMB_COUNT):
                b = self.layout.limb_bodies[j]
                r = self.data.xmat[b].reshape(3, 3)
                out[j] = r.T @ (self.data.site_xpos[self.layout.tip_sites[j]] - self.data.xpos[b])
            return out

    def tip_contacts(self) -> NDArray[np.bool_]:
        """(4,) bool: whether each limb's taped end cap (its pad) touches the world now."""
        with self.lock:
            touching = np.zeros(LIMB_COUNT, dtype=bool)
            tips = {int(g): j for j, g in enumerate(self.layout.tip_geoms)}
            for c in self.data.contact[: self.data.ncon]:
                for g in (int(c.geom1), int(c.geom2)):
                    if g in tips:
                        touching[tips[g]] = True
            return touching

    def centre_of_mass(self) -> FloatArray:
        """m, (3,). The whole robot's centre of mass in world coordinates."""
        with self.lock:
            return np.array(self.data.subtree_com[self.layout.hub_body], dtype=np.float64)

    def snapshot(self) -> tuple[float, FloatArray]:
        """``(time, qpos)``: enough to render this instant on another MjData without holding the lock."""
        with self.lock:
            return self.time, self.data.qpos.copy()

    def reset(self) -> None:
        """Back to the spawn pose, straight limbs, rest pressures, time 0."""
        with self.lock:
            self._mj.mj_resetData(self.model, self.data)
            self._command = self._rest.copy()
            self._pressure = self._rest.copy()
            self._theta[:] = 0.0
            self._phi[:] = 0.0
            self.data.ctrl[:] = self._rest if self.compliant else 0.0
            self._phase = 0
            self._mj.mj_forward(self.model, self.data)

    def place(self, x: float, y: float, yaw: float, z: float | None = None, rotation: Any = None) -> None:
        """Put the robot at ``(x, y)`` (m) with heading ``yaw`` (rad), or with full ``rotation`` (3x3).

        ``z`` defaults to the spawn height. Velocities are zeroed.
        """
        lay = self.layout
        if lay.free_qpos < 0:
            raise ValueError("place: this simulation has a fixed base")
        c, s = math.cos(yaw), math.sin(yaw)
        r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) if rotation is None else np.asarray(rotation)
        with self.lock:
            height = spawn_height(self.robot, self.config, self.world.floor_height) if z is None else z
            self.data.qpos[lay.free_qpos : lay.free_qpos + 3] = (x, y, height)
            self.data.qpos[lay.free_qpos + 3 : lay.free_qpos + 7] = quat_from_matrix(r)
            self.data.qvel[:] = 0.0
            self._mj.mj_forward(self.model, self.data)


SHARED_KEY = "simulation"
"""Key of the one :class:`Simulation` in the edge's ``shared`` dict (the regulator driver and the camera
render and drive the same world)."""


def shared_simulation(
    shared: dict[str, object],
    robot: RobotConfig,
    sim: SimConfig | None = None,
    camera: SimCameraConfig | None = None,
    *,
    threaded: bool = True,
) -> Simulation:
    """The simulation in ``shared[SHARED_KEY]``, created from these settings if there is none yet.

    Whichever simulated device connects first builds the world; a later one with different settings gets
    the existing world and a warning (open the regulator driver, which carries the [sim] table, first).
    """
    existing = shared.get(SHARED_KEY)
    if existing is not None:
        if not isinstance(existing, Simulation):
            raise TypeError(f"shared[{SHARED_KEY!r}] holds a {type(existing).__name__}, not a Simulation")
        if sim is not None and sim != existing.config:
            log.warning("a simulated device asked for %s but the shared world was built with %s", sim, existing.config)
        if camera is not None and _optics(camera) != _optics(existing.camera_config):
            log.warning("the shared world's cameras were built with %s, not %s", existing.camera_config, camera)
        return existing
    created = Simulation(robot, sim, camera, threaded=threaded)
    shared[SHARED_KEY] = created
    return created


def _optics(camera: SimCameraConfig) -> SimCameraConfig:
    """The camera settings that are built into the model (not the frame rate or the calibration file)."""
    return camera.replace(fps=1.0, calibration_file="")
