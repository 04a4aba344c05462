"""Settings of the simulated robot: physics, regulators and the simulated stereo camera.

The geometry (lengths, masses, limb frames) is *not* here: it comes from :class:`common.config.RobotConfig`
so that the simulation and the gait core can never disagree about the robot. What is here is what only a
simulation needs: the integrator, how stiff the simulated limbs are, the regulator lag, ground friction,
the world, and the virtual camera's optics.

Both are :class:`common.config.Section` s: frozen, typed, each field's unit and range declared on it; a bad
value raises :class:`common.config.ConfigError` naming the key, the value and the allowed range, and
``from_mapping`` rejects unknown keys. :class:`SimConfig` is the ``[sim]`` table; :class:`SimCameraConfig` is the
``[camera]`` table of the ``"sim"`` camera driver.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Mapping
from typing import Annotated, Any, ClassVar, Literal

from common.config import ConfigError, Section, between, check_range, section_fields, unknown_key

World = Literal["carpet", "obstacle_course", "ledge", "rough"]
WORLD_NAMES: tuple[str, ...] = typing.get_args(World)
"""Worlds :mod:`robot_edge.sim.worlds` can build (chosen by ``world`` in the configuration)."""
LimbModel = Literal["servo", "compliant"]
LIMB_MODELS: tuple[str, ...] = typing.get_args(LimbModel)
"""How the simulated limbs are driven (``limb_model``): "servo" (pressures -> arc -> hinge position servos) or
"compliant" (pressures -> PMA forces against an elastic backbone; docs/simulation.md)."""

#: Keys a driver table may carry that belong to the edge, not to the simulation.
DRIVER_KEYS = frozenset({"driver"})


class SimConfig(Section, frozen=True):
    """Physics of the simulated robot (MuJoCo): the ``[sim]`` table."""

    SECTION: ClassVar[str] = "sim"

    world: World = "carpet"
    """Which world to build: "carpet" (flat floor), "obstacle_course" (Fig. 10/11), "ledge" (Fig. 9), "rough"
    (uneven carpet, Sec. IV-D)."""
    terrain_height: Annotated[float, between(0.0, 0.2, "m", lo_open=True)] = 0.03
    """m. Peak-to-peak height of the "rough" world's bumps (about 80 mm across; other worlds ignore it)."""
    terrain_seed: Annotated[int, between(0, 2**32 - 1)] = 0
    """Seed of the "rough" world's random terrain, so that a terrain can be named and driven again."""
    payload_mass: Annotated[float, between(0.0, 2.0, "kg")] = 0.0
    """kg. Mass carried on Limb1's tip: the stereo camera and its mount. The paper gives 0.65 kg for the robot
    and 0.15 kg per module but no mass for the camera it carries; 0 keeps the paper's totals. A lab that weighs
    its camera sets it here (it raises the centre of mass and swings with Limb1's CoG shift)."""
    limb_model: LimbModel = "servo"
    """How the limbs are driven (docs/simulation.md, "Compliant limbs"): "servo" (the realised pressures give
    an arc by eqs. (1)-(2) and position servos pull every hinge onto it) or "compliant" (each PMA pushes with a force
    proportional to its realised pressure, at the module radius, against the backbone's bending stiffness
    ``hinge_kp``: the arc is the equilibrium, and a contact force bends the limb)."""
    timestep: Annotated[float, between(1e-5, 0.01, "s")] = 0.001
    """s. MuJoCo integration step (1 ms: stable with the stiff limbs below, their damping integrated implicitly)."""
    noslip_iterations: Annotated[int, between(0, 100)] = 3
    """Iterations of MuJoCo's no-slip post-solve on the contact friction. MuJoCo's soft contacts otherwise
    let a sticking contact creep: the standing robot pushed sideways by 1 N (a seventh of what its taped
    tips hold) slid at 7.2 mm/s for as long as it was pushed, so friction acted like a viscous damper and the
    crawl measured that creep as much as the gait. With 3 iterations it gives a fraction of a millimetre and
    then creeps at about 0.1 mm/s
    (docs/simulation.md). 0 turns the post-solve off."""
    links_per_limb: Annotated[int, between(2, 32)] = 8
    """Capsule links per limb, each with two bending hinges at its base (the authors' PyBullet model: 8)."""
    regulator_tau: Annotated[float, between(0.0, 5.0, "s")] = 0.15
    """s. Time constant of the first-order lag between a commanded and a realised PMA pressure (an SMC
    ITV3050 responds in about 0.1 s; the tubing adds some)."""
    limb_stiffness: Annotated[float, between(0.0, 100.0, lo_open=True)] = 1.0
    """Scale on the hinge stiffness and damping below (1 = nominal). The locomotion study varies it +-25 %."""
    hinge_kp: Annotated[float, between(0.0, 1e5, "N m/rad", lo_open=True)] = 150.0
    """N m/rad. Stiffness of one hinge: the position servo's kp ("servo" limbs) or the elastic backbone's
    bending stiffness per joint ("compliant" limbs; a straight limb's tip then yields 0.98 N/mm sideways,
    ``robot_edge.sim.model.tip_lateral_stiffness``; the servo yields as much about its target).
    Chosen so the limbs carry the robot as the real ones
    do: standing, the hub sits about 2 mm lower than a rigid robot's (contact included), a limb held out
    sideways sags about 1 mm at the tip, and forward crawling does not hinge on the exact stiffness
    (docs/simulation.md; at 60 N m/rad the forward speed at a 1.5 s period fell to 2 mm/s)."""
    hinge_kv: Annotated[float, between(0.0, 1e3, "N m s/rad")] = 1.0
    """N m s/rad. Damping of one hinge (servo or backbone) (modelled as joint damping, implicit in MuJoCo's Euler
    integrator): about critical for a limb's root joint, which carries the whole limb
    (2 sqrt(kp m L^2 / 3) = 1.3 N m s/rad)."""
    hinge_armature: Annotated[float, between(0.0, 1.0, "kg m^2")] = 4e-4
    """kg m^2. Rotor-like inertia added to every hinge. The distal links alone are so light (about 10 g)
    that a stiff servo on them would need a step below 0.1 ms; the armature keeps a 1 ms step stable
    (sqrt(kp / armature) dt = 0.6) and leaves the whole-body dynamics (hub and limb masses) untouched."""
    ground_friction: Annotated[float, between(0.0, 10.0, lo_open=True)] = 0.3
    """Sliding friction coefficient of the floor and obstacles against the limbs' hard plastic shells (the
    paper's carpet; not measured in the paper). Low: the paper had to add friction tape to the tips for the
    robot to propel itself (Sec. VI-B), so bare shell on carpet slips. At 0.8 (a shell gripping almost like
    the tape) a limb rolled onto in its swing drags the robot backward (docs/simulation.md)."""
    tip_friction: Annotated[float, between(0.0, 10.0, lo_open=True)] = 1.2
    """Sliding friction coefficient of the taped end cap of a limb on any surface (the paper adds friction
    tape to the tips, Sec. VI-B). The pads (``robot_edge.sim.model.tip_pad``) have contact priority, so this
    is the coefficient of every contact on the tape; the rest of the limb is shell."""
    hub_radius: Annotated[float, between(0.001, 0.5, "m")] = 0.03
    """m. Radius of the sphere standing in for the 3D-printed tetrahedral joint (collision and inertia)."""
    imu_noise: Annotated[float, between(0.0, 1.0, "rad")] = 0.0
    """rad. Standard deviation of the orientation sensor's noise (0: perfect IMU)."""
    seed: int = 0
    """Seed of the IMU noise generator, so that noisy runs are reproducible."""
    auto_remap: bool = False
    """Remap the limb roles by itself once the robot has come to rest with another limb on top (beyond the
    paper, where the operator confirms the suggested remap). Used by :class:`robot_edge.sim.topple.ToppleMonitor`."""
    realtime_factor: Annotated[float, between(0.01, 100.0)] = 1.0
    """Simulated seconds per wall second when the simulation runs on its own thread (1 = real time)."""
    pose_rate: Annotated[float, between(0.0, 1000.0, "Hz", lo_open=True)] = 20.0
    """Hz (wall clock). Rate at which the edge publishes the ground-truth pose on ``tetra/<id>/sim/pose``
    (:class:`robot_edge.sim.ground_truth.GroundTruthPublisher`; recordings and ``tetra demo`` use it)."""

    @property
    def kp(self) -> float:
        """N m/rad. Effective hinge stiffness (``hinge_kp * limb_stiffness``)."""
        return self.hinge_kp * self.limb_stiffness

    @property
    def kv(self) -> float:
        """N m s/rad. Effective hinge damping, scaled with the stiffness so the damping ratio is kept."""
        return self.hinge_kv * math.sqrt(self.limb_stiffness)


class SimCameraConfig(Section, frozen=True, tag_field="driver", tag="sim"):
    """The simulated stereo camera on Limb1's tip (the paper's Hotpet dual-lens camera, Sec. V-C): the
    ``[camera]`` table with ``driver = "sim"``. It renders from the simulated robot the ``[sim]`` table builds."""

    SECTION: ClassVar[str] = "camera"
    IMPLEMENTATION: ClassVar[str] = "robot_edge.sim.camera:SimCamera"

    fps: Annotated[float, between(0.0, 240.0, "Hz", lo_open=True)] = 15.0
    """Hz. Frames rendered per second of simulated time (software rendering: ~40 ms per view here)."""
    width: Annotated[int, between(16, 2048, "px")] = 320
    """px. Width of one eye's image; the merged frame is twice as wide (paper: 640x240 merged)."""
    height: Annotated[int, between(16, 2048, "px")] = 240
    """px. Height of one eye's image."""
    fovy_deg: Annotated[float, between(1.0, 170.0, "deg")] = 60.0
    """deg. Vertical field of view of each eye. The paper gives a 2 mm focal length but no sensor size."""
    baseline: Annotated[float, between(0.001, 1.0, "m")] = 0.060
    """m. Distance between the two eyes (paper: 60 mm)."""
    tilt_deg: Annotated[float, between(-90.0, 90.0, "deg")] = 10.0
    """deg. Downward pitch of the optical axes from Limb1's tip plane, so the floor ahead is in view."""
    mount_height: Annotated[float, between(0.0, 0.5, "m")] = 0.025
    """m. Height of the optical centres above Limb1's tip along its axis (on top of the end cap)."""
    near: Annotated[float, between(0.0, 1.0, "m", lo_open=True)] = 0.01
    """m. Near clipping plane of the render."""
    far: Annotated[float, between(0.0, 1e4, "m", lo_open=True)] = 10.0
    """m. Far clipping plane of the render."""
    calibration_file: str = ""
    """Where the simulated camera writes its (ideal) calibration on connect, in the vision pipeline's file
    format; relative paths are relative to the robot's TOML file. Empty: do not write one."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range("camera.far", self.far, self.near, 1e4, lo_open=True)

    @property
    def focal_px(self) -> float:
        """px. Focal length in pixels implied by the vertical field of view (square pixels)."""
        return 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2.0)


def split_section(section: Mapping[str, Any]) -> tuple[SimConfig, SimCameraConfig]:
    """Split one driver table that may hold both physics and camera keys into the two configurations.

    The simulated regulator driver is handed the ``[sim]`` physics with the simulated camera's optics (whichever
    sim device starts first builds the world, cameras included), so a key is accepted if either section knows it.
    """
    if not isinstance(section, Mapping):
        raise ConfigError(f"sim: expected a table, got {section!r}")
    sim_names, cam_names = set(section_fields(SimConfig)), set(section_fields(SimCameraConfig))
    unknown = sorted(set(section) - sim_names - cam_names - DRIVER_KEYS)
    if unknown:
        raise ConfigError(unknown_key(unknown[0], sim_names | cam_names))
    sim = SimConfig.from_mapping({k: v for k, v in section.items() if k in sim_names})
    cam = SimCameraConfig.from_mapping({k: v for k, v in section.items() if k in cam_names})
    return sim, cam
