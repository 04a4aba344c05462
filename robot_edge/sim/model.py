"""The MuJoCo model of the tetrahedral robot, generated from :class:`common.config.RobotConfig`.

There is no second copy of the geometry: the limb frames come from eq. (6) as the kinematics package
implements it (:func:`common.kinematics.robot.limb_base_transforms`, corrected order, erratum E1), the
lengths, diameter and masses from the configuration.

Each limb is a chain of ``N = links_per_limb`` capsules (the authors' PyBullet model: 8 links, two revolute
joints each). The joints sit at the arc points ``xi = (k + 1/2) / N``, k = 0..N-1: a half-length stub is
fixed to the hub, then N - 1 full links and a half-length tip link. Giving every joint the same bend
``phi / N`` about the arc's bending axis makes the chain the trapezoidal-rule discretisation of the
constant-curvature arc of eq. (4): its tip direction is exact and its tip position is off by about
``L phi^2 / (12 N^2)`` (0.5 mm at phi = 1.2 rad, N = 8). With joints at the link bases instead (the naive
choice) the whole chain would lean by half a joint angle and the tip would miss eq. (4) by centimetres.

Each joint is two hinges, about the limb frame's X then Y (a universal joint). The pair of angles that turns
the link's axis exactly onto the arc's is :func:`hinge_angles`. The hinges are driven by MuJoCo position
servos (stiffness kp) with the servo damping kv as joint damping, which MuJoCo's Euler integrator treats
implicitly (the same force as a position actuator's kv, integrated as stably as ``implicitfast`` does, and
with the sparse Jacobian about a quarter cheaper per step); the simulation writes the servo targets (see
:mod:`robot_edge.sim.simulation`).

With ``sim.limb_model = "compliant"`` the same chain is driven by forces instead of servos: every hinge is an
elastic backbone segment (joint stiffness ``kp``, damping ``kv``), and each limb's three PMAs are fixed tendons
whose length is eq. (1)'s ``l_i`` of the hinge angles (the PMA sits in the cable carrier's groove at the module
radius ``r``, so its moment arm about every joint is ``r``), each pushed by a motor with the force
``pma_force_gain * P`` of its realised pressure. The shape is the equilibrium of the PMA moments and the
backbone's elasticity (:func:`pma_force_gain` makes it eqs. (1)-(2) with the paper's map), and anything that
touches the limb bends it (:func:`tip_lateral_stiffness`).

Contacts: every capsule is the limb's hard plastic shell (floor friction ``ground_friction``); the tip link also
carries a sphere, the taped end cap (:func:`tip_pad`), with contact priority and ``tip_friction``. The tape
covers the dome the robot stands on, not the side of the limb, so a limb curled up in its swing and rolled
onto slides on plastic instead of gripping with the tape (docs/simulation.md, "What the physics says").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.config import RobotConfig
from common.kinematics.module import PHI_MAX
from common.kinematics.robot import LIMB_COUNT, limb_base_transforms, tip_positions
from robot_edge.sim.config import SimCameraConfig, SimConfig
from robot_edge.sim.worlds import World

FloatArray = NDArray[np.float64]

ROBOT_COLLISION: Final = 'contype="1" conaffinity="2"'
"""Collision bits of every robot geom: it touches the world (group 2), never itself."""

SHELL_FRICTION: Final = 0.1
"""Friction coefficient given to the limbs' plastic shells and the hub. MuJoCo takes the larger of two
geoms' coefficients, so a shell touching the floor or an obstacle gets the world's ``ground_friction``
(hard plastic on carpet, 0.3); the taped end caps (:func:`tip_pad`) have priority 1, so a contact on the
tape gets ``tip_friction`` whatever the surface (the paper's friction tape, Sec. VI-B). Both are what the
locomotion study varies."""

TIP_PAD_PROTRUSION: Final = 0.008
"""m. How far the taped end cap stands proud of the limb's shell along the limb axis: the compliant end cap
and extension cap of Fig. 2C (iv, v) beyond the module's effective length, with the friction tape on it."""
TIP_PAD_HALF_ANGLE: Final = math.radians(80.0)
"""rad. How far round the end cap, from the limb axis, the friction tape reaches. A straight limb of the standing
robot touches the floor 70.5 degrees from its axis (the limbs point 19.5 degrees down), so the robot stands on
the tape; a contact farther round (a limb curled up in its swing, the robot rolled onto it) is on the plastic."""


def tip_pad(limb_radius: float) -> tuple[float, float]:
    """``(radius, offset)`` (m) of the sphere that models a limb's taped end cap.

    The pad is centred ``offset`` beyond the end of the limb's centre line and reaches
    ``limb_radius + TIP_PAD_PROTRUSION`` along the axis. In a direction at angle ``b`` from the axis it stands
    ``p - offset (1 - cos b)`` proud of the shell's hemispherical end (p the protrusion), which is zero at
    ``b = TIP_PAD_HALF_ANGLE``: ``offset = p / (1 - cos b*)``. Inside that angle a floor contact is on the tape
    (priority, ``tip_friction``); outside it, or on the side of the limb, it is on the hard plastic shell
    (``ground_friction``), as on the robot (Sec. VI-B: tape on the tip "to generate sufficient propulsion").
    With the defaults the pad is 1.5 mm proud where the standing robot touches (70.5 degrees).
    """
    offset = TIP_PAD_PROTRUSION / (1.0 - math.cos(TIP_PAD_HALF_ANGLE))
    return limb_radius + TIP_PAD_PROTRUSION - offset, offset


LIMB_COLOURS: Final = ("0.20 0.45 0.90 1", "0.90 0.25 0.20 1", "0.95 0.80 0.15 1", "0.25 0.70 0.30 1")
"""Tip colours of Limbs 1-4 (blue, red, yellow, green), so renders show which limb is where (Fig. 9)."""


def hinge_angles(theta: ArrayLike, phi: ArrayLike, links: int) -> FloatArray:
    """Angles (rad) of the X and Y hinges of every joint of a limb bent to ``(theta, phi)``, shape ``(..., 2)``.

    Every joint of a constant-curvature arc turns by ``a = phi / links`` about the bending axis
    ``u = (-sin theta, cos theta, 0)`` of eq. (3) (``R_Z(theta) R_Y(a) R_Z(-theta)``). Two hinges
    ``R_X(ax) R_Y(ay)`` cannot produce that rotation exactly, but they can send the link's axis +Z to the
    same direction ``(cos theta sin a, sin theta sin a, cos a)``:

        ay = asin(cos theta sin a),   ax = atan2(-sin theta sin a, cos a)

    The residual twist about the link axis is of order a^2 sin(2 theta) / 4 per joint (a few mrad) and does
    not move the centre line.
    """
    theta = np.asarray(theta, dtype=np.float64)
    a = np.asarray(phi, dtype=np.float64) / links
    sa = np.sin(a)
    ay = np.arcsin(np.clip(np.cos(theta) * sa, -1.0, 1.0))
    ax = np.arctan2(-np.sin(theta) * sa, np.cos(a))
    return np.stack(np.broadcast_arrays(ax, ay), axis=-1)


PMA_ANGLES: Final = tuple(2.0 * math.pi * i / 3.0 for i in range(3))
"""rad. Where PMAs 1-3 sit round each module, from its frame's +X (eq. (1): ``cos(2 pi (i - 1) / 3 - theta)``)."""


def pma_tendon_coefficients(radius: float) -> FloatArray:
    """``(3, 2)``: d l_i / d(hinge angle) of PMA i for the X and Y hinge of any one joint of a limb.

    A PMA at ``r (cos a, sin a)`` from the centre line lengthens by ``r sin a`` per radian of the X hinge and
    shortens by ``r cos a`` per radian of the Y hinge. Summed over the N joints of a limb bent to
    ``(theta, phi)`` (each joint about ``(-sin theta, cos theta, 0)`` by ``phi / N``) this is exactly eq. (1),
    ``l_i = -r phi cos(a_i - theta)``, and the sum is zero over the three PMAs (the inextensible backbone).
    """
    return np.array([[radius * math.sin(a), -radius * math.cos(a)] for a in PMA_ANGLES])


def pma_force_gain(robot: RobotConfig, sim: SimConfig) -> float:
    """N/bar. PMA force per bar that makes the compliant limb's equilibrium shape the paper's model.

    At equilibrium every hinge's stiffness ``k`` balances the PMA moments: ``k q = J^T F`` with ``J`` the
    tendon coefficients of all N joints, so the PMA lengths are ``J q = (3 N r^2 / (2 k)) (F - mean F)``
    (``J J^T = (3/2) N r^2 (I - 1/3)``). With ``F = G P`` that is the paper's ``l = (P - offset) / gain``
    projected onto the backbone, and eqs. (1)-(2) hold, exactly when ``G = 2 k / (3 N r^2 gain)``. The offset
    and any common pressure cancel in the moments (they load the inextensible backbone axially), so the PMAs
    only ever push (``P >= 0``), as extending McKibben muscles do.
    """
    r = robot.module.radius
    return 2.0 * sim.kp / (3.0 * sim.links_per_limb * r * r * robot.pressure.gain)


def tip_lateral_stiffness(robot: RobotConfig, sim: SimConfig) -> float:
    """N/m. Tip force per metre of sideways tip deflection of a straight compliant limb (small deflections).

    Joint k (at ``s_k = (k + 1/2) L / N``) turns by ``F (L - s_k) / kp`` under a tip force F perpendicular to
    the limb, which moves the tip by ``(L - s_k)`` times that: ``1 / K = sum_k (L - s_k)^2 / kp``
    (the discrete form of a cantilever's ``3 EI / L^3``).
    """
    n, length = sim.links_per_limb, robot.module.length
    arms = length - (np.arange(n) + 0.5) * length / n
    return float(sim.kp / np.sum(arms * arms))


def _vec(values: ArrayLike) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.asarray(values, dtype=np.float64).ravel())


def quat_from_matrix(r: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z) of the rotation matrix ``r`` (Shepperd's method)."""
    tr = float(np.trace(r))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    out = np.asarray(q, dtype=np.float64)
    return out / np.linalg.norm(out)


def spawn_height(robot: RobotConfig, sim: SimConfig, floor_height: float) -> float:
    """m. Hub height at which the straight robot stands with its tips 2 mm above ``floor_height``."""
    tips = tip_positions(robot, np.zeros(LIMB_COUNT), np.zeros(LIMB_COUNT))
    lowest = min(float(tips[:, 2].min()), -sim.hub_radius)
    return floor_height - lowest + robot.module.diameter / 2.0 + TIP_PAD_PROTRUSION + 0.002


def _limb_xml(robot: RobotConfig, sim: SimConfig, cam: SimCameraConfig | None, limb: int) -> str:
    """The bodies of one limb (index 0..3), to be nested in the hub body."""
    n = sim.links_per_limb
    length, mass = robot.module.length, robot.module.mass
    full, half = length / n, length / (2.0 * n)
    base = limb_base_transforms(robot)[limb]
    hinge_limit = 1.5 * PHI_MAX / n  # room for overshoot under load; the servo targets stay within PHI_MAX / n
    j = limb + 1
    pad = "      "
    lines = [
        f'{pad}<body name="limb{j}" pos="{_vec(base[:3, 3])}" quat="{_vec(quat_from_matrix(base[:3, :3]))}">',
        f'{pad}  <geom name="limb{j}_stub" class="limb" fromto="0 0 0 0 0 {half:.9g}" mass="{mass / (2 * n):.9g}"/>',
    ]
    depth = 1
    for k in range(n):
        seg = half if k == n - 1 else full
        seg_mass = mass / (2 * n) if k == n - 1 else mass / n
        z0 = half if k == 0 else full
        ind = pad + "  " * (depth + 1)
        lines.append(f'{ind[:-2]}<body name="limb{j}_link{k}" pos="0 0 {z0:.9g}">')
        limits = f'range="{-hinge_limit:.6f} {hinge_limit:.6f}"'
        hinges = [
            f'{ind}<joint name="limb{j}_j{k}{ax}" class="hinge" axis="{axis}" {limits}/>'
            for ax, axis in (("x", "1 0 0"), ("y", "0 1 0"))
        ]
        if sim.limb_model == "compliant" and k % 2 == 1:
            # Y before X on every other joint: a universal joint twists its link by about a^2 sin(2 theta) / 4,
            # with the opposite sign when the hinge order is swapped, so alternating cancels the twist that
            # would otherwise turn the bending plane along the limb (7 mm at the tip at phi = 2 rad)
            hinges.reverse()
        lines.extend(hinges)
        rgba = f' rgba="{LIMB_COLOURS[limb]}"' if k == n - 1 else ""
        lines.append(
            f'{ind}<geom name="limb{j}_link{k}" class="limb" fromto="0 0 0 0 0 {seg:.9g}" mass="{seg_mass:.9g}"{rgba}/>'
        )
        if k == n - 1:
            pad_r, pad_z = tip_pad(robot.module.diameter / 2.0)
            lines.append(
                f'{ind}<geom name="limb{j}_pad" class="tip" type="sphere" size="{pad_r:.9g}" '
                f'pos="0 0 {seg + pad_z:.9g}" mass="0"{rgba}/>'
            )
            lines.append(f'{ind}<site name="limb{j}_tip" pos="0 0 {seg:.9g}" size="0.004"/>')
            if limb == 0 and sim.payload_mass > 0.0:
                # the camera's mass at the tip's centre; no collision, and group 4 is not rendered, so it
                # neither touches anything nor hides the cameras' view
                lines.append(
                    f'{ind}<geom name="payload" type="sphere" size="0.015" pos="0 0 {seg:.9g}" '
                    f'mass="{sim.payload_mass:.9g}" contype="0" conaffinity="0" group="4"/>'
                )
            if limb == 0 and cam is not None:
                lines.extend(_camera_xml(cam, seg, ind))
        depth += 1
    for d in range(depth - 1, 0, -1):
        lines.append(pad + "  " * d + "</body>")
    lines.append(f"{pad}</body>")
    return "\n".join(lines)


def _camera_xml(cam: SimCameraConfig, tip_z: float, ind: str) -> list[str]:
    """Two cameras ``baseline`` apart across Limb1's tip, looking along the robot's +X, pitched down.

    A MuJoCo camera looks along its -Z with +Y up: z_cam = -forward, y_cam = up, x_cam = y x z (to the
    right, i.e. the robot's -Y). The left eye sits at +Y (the robot's left).
    """
    t = math.radians(cam.tilt_deg)
    forward = np.array([math.cos(t), 0.0, -math.sin(t)])
    up = np.array([math.sin(t), 0.0, math.cos(t)])
    x_cam = np.cross(up, -forward)
    axes = _vec(np.concatenate([x_cam, up]))
    z = tip_z + cam.mount_height
    b = cam.baseline / 2.0
    return [
        f'{ind}<camera name="cam_left" pos="0 {b:.9g} {z:.9g}" xyaxes="{axes}" fovy="{cam.fovy_deg:.9g}"/>',
        f'{ind}<camera name="cam_right" pos="0 {-b:.9g} {z:.9g}" xyaxes="{axes}" fovy="{cam.fovy_deg:.9g}"/>',
    ]


def build_mjcf(
    robot: RobotConfig, sim: SimConfig, world: World, camera: SimCameraConfig | None = None, *, fixed_base: bool = False
) -> str:
    """The MJCF text of the robot in ``world``.

    ``fixed_base`` welds the hub in the air (no free joint) for the tests that hold a limb up and compare
    its tip with eq. (4). ``camera`` adds the stereo pair on Limb1's tip (default optics if None).
    """
    cam = camera if camera is not None else SimCameraConfig()
    n = sim.links_per_limb
    radius = robot.module.diameter / 2.0
    hub_z = spawn_height(robot, sim, world.floor_height) + (0.3 if fixed_base else 0.0)
    x0, y0 = world.spawn_xy
    limbs = "\n".join(_limb_xml(robot, sim, cam, limb) for limb in range(LIMB_COUNT))
    compliant = sim.limb_model == "compliant"
    tendons = ""
    if compliant:
        coef = pma_tendon_coefficients(robot.module.radius)
        gear = pma_force_gain(robot, sim)
        p = robot.pressure
        tendons = (
            "  <tendon>\n"
            + "\n".join(
                f'    <fixed name="limb{j}_pma{i + 1}">'
                + "".join(
                    f'<joint joint="limb{j}_j{k}{ax}" coef="{coef[i, a]:.9g}"/>'
                    for k in range(n)
                    for a, ax in enumerate(("x", "y"))
                )
                + "</fixed>"
                for j in range(1, LIMB_COUNT + 1)
                for i in range(3)
            )
            + "\n  </tendon>\n"
        )
        actuators = "\n".join(
            f'    <motor name="limb{j}_pma{i + 1}" tendon="limb{j}_pma{i + 1}" gear="{gear:.9g}" '
            f'ctrlrange="{p.p_min:.9g} {p.p_max:.9g}"/>'
            for j in range(1, LIMB_COUNT + 1)
            for i in range(3)
        )
        elastic = f' stiffness="{sim.kp:.9g}" springref="0"'
    else:
        hinge_limit = PHI_MAX / n
        actuators = "\n".join(
            f'    <position name="limb{j}_j{k}{ax}" joint="limb{j}_j{k}{ax}" class="servo" '
            f'ctrlrange="{-hinge_limit:.6f} {hinge_limit:.6f}"/>'
            for j in range(1, LIMB_COUNT + 1)
            for k in range(n)
            for ax in ("x", "y")
        )
        elastic = ""
    freejoint = "" if fixed_base else '      <freejoint name="root"/>\n'
    return f"""<mujoco model="tetra">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{sim.timestep:.9g}" integrator="Euler" jacobian="sparse" gravity="0 0 -9.81"
          noslip_iterations="{sim.noslip_iterations}"/>
  <statistic extent="1" center="0 0 0.1"/>
  <visual>
    <global offwidth="{max(cam.width, 640)}" offheight="{max(cam.height, 480)}"/>
    <map znear="{cam.near:.9g}" zfar="{cam.far:.9g}"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>
    <default class="env">
      <geom friction="{sim.ground_friction:.9g} 0.005 0.0001"/>
    </default>
    <default class="limb">
      <geom type="capsule" size="{radius:.9g}" {ROBOT_COLLISION} condim="3"
            friction="{SHELL_FRICTION} 0.005 0.0001" rgba="0.85 0.85 0.82 1"/>
    </default>
    <default class="tip">
      <geom type="capsule" size="{radius:.9g}" {ROBOT_COLLISION} condim="3" priority="1"
            friction="{sim.tip_friction:.9g} 0.005 0.0001"/>
    </default>
    <default class="hinge">
      <joint type="hinge" armature="{sim.hinge_armature:.9g}" damping="{sim.kv:.9g}" limited="true"{elastic}/>
    </default>
    <default class="servo">
      <position kp="{sim.kp:.9g}"/>
    </default>
  </default>
  <asset>{world.assets}  </asset>
  <worldbody>
{world.bodies}    <body name="hub" pos="{x0:.9g} {y0:.9g} {hub_z:.9g}">
{freejoint}      <geom name="hub" type="sphere" size="{sim.hub_radius:.9g}" mass="{robot.hub_mass:.9g}"
            {ROBOT_COLLISION} friction="{SHELL_FRICTION} 0.005 0.0001" rgba="0.3 0.3 0.3 1"/>
      <site name="imu" size="0.005"/>
      <camera name="chase" mode="trackcom" pos="-0.9 -0.9 0.8" xyaxes="0.707 -0.707 0 0.4 0.4 0.82"/>
{limbs}
    </body>
  </worldbody>
{tendons}  <actuator>
{actuators}
  </actuator>
  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
  </sensor>
</mujoco>
"""


@dataclass(frozen=True)
class ModelLayout:
    """Indices into a compiled model: where each limb's hinges, servos and tip live."""

    links: int
    hinge_qpos: Any
    """int array (4, links, 2): qpos address of every (limb, joint, x|y) hinge."""
    hinge_dof: Any
    """int array (4, links, 2): dof address of every hinge."""
    actuators: Any
    """int array (4, links, 2): actuator index of every hinge's servo ("servo" limbs; empty for "compliant")."""
    pma_actuators: Any
    """int array (4, 3): actuator index of every PMA's motor ("compliant" limbs; empty for "servo")."""
    tip_sites: Any
    """int array (4,): site index of every limb tip."""
    limb_bodies: Any
    """int array (4,): body index of every limb's base (the stub fixed to the hub)."""
    tip_geoms: Any
    """int array (4,): geom index of every limb's taped end cap (the pad sphere of :func:`tip_pad`)."""
    robot_geoms: Any
    """int array: every geom of the robot (hub and limbs)."""
    hub_body: int
    imu_site: int
    imu_quat_adr: int
    imu_gyro_adr: int
    imu_acc_adr: int
    free_qpos: int
    """qpos address of the free joint (-1 for a fixed-base model)."""
    free_dof: int


def layout(model: Any, links: int) -> ModelLayout:
    """Look up every index the simulation needs in a model compiled from :func:`build_mjcf`."""
    import mujoco

    def jid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name))

    def aid(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name))

    def obj(kind: Any, name: str) -> int:
        idx = int(mujoco.mj_name2id(model, kind, name))
        if idx < 0:
            raise ValueError(f"model has no {kind} named {name!r}")
        return idx

    names = [[[f"limb{j}_j{k}{ax}" for ax in ("x", "y")] for k in range(links)] for j in range(1, LIMB_COUNT + 1)]
    joints = np.array([[[jid(n) for n in pair] for pair in limb] for limb in names])
    if np.any(joints < 0):
        raise ValueError("model does not have the expected hinges (was it built with the same links_per_limb?)")
    hub = obj(mujoco.mjtObj.mjOBJ_BODY, "hub")
    root = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "root"))

    def sensor_adr(name: str) -> int:
        return int(model.sensor_adr[obj(mujoco.mjtObj.mjOBJ_SENSOR, name)])

    robot_bodies = {hub} | {b for b in range(model.nbody) if _is_descendant(model, b, hub)}
    servos = np.array([[[aid(n) for n in pair] for pair in limb] for limb in names])
    pmas = np.array([[aid(f"limb{j}_pma{i}") for i in (1, 2, 3)] for j in range(1, LIMB_COUNT + 1)])
    if np.all(servos >= 0) and np.all(pmas < 0):
        pmas = np.zeros((0, 3), dtype=int)
    elif np.all(pmas >= 0) and np.all(servos < 0):
        servos = np.zeros((0, links, 2), dtype=int)
    else:
        raise ValueError("model has neither a full set of hinge servos nor of PMA motors")
    return ModelLayout(
        links=links,
        hinge_qpos=model.jnt_qposadr[joints],
        hinge_dof=model.jnt_dofadr[joints],
        actuators=servos,
        pma_actuators=pmas,
        tip_sites=np.array([obj(mujoco.mjtObj.mjOBJ_SITE, f"limb{j}_tip") for j in range(1, LIMB_COUNT + 1)]),
        limb_bodies=np.array([obj(mujoco.mjtObj.mjOBJ_BODY, f"limb{j}") for j in range(1, LIMB_COUNT + 1)]),
        tip_geoms=np.array([obj(mujoco.mjtObj.mjOBJ_GEOM, f"limb{j}_pad") for j in range(1, LIMB_COUNT + 1)]),
        robot_geoms=np.array([g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in robot_bodies]),
        hub_body=hub,
        imu_site=obj(mujoco.mjtObj.mjOBJ_SITE, "imu"),
        imu_quat_adr=sensor_adr("imu_quat"),
        imu_gyro_adr=sensor_adr("imu_gyro"),
        imu_acc_adr=sensor_adr("imu_acc"),
        free_qpos=int(model.jnt_qposadr[root]) if root >= 0 else -1,
        free_dof=int(model.jnt_dofadr[root]) if root >= 0 else -1,
    )


def _is_descendant(model: Any, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(model.body_parentid[body])
    return False


def compile_model(
    robot: RobotConfig, sim: SimConfig, world: World, camera: SimCameraConfig | None = None, *, fixed_base: bool = False
) -> tuple[Any, ModelLayout]:
    """Compile :func:`build_mjcf` into a ``mujoco.MjModel`` and look up its :class:`ModelLayout`."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(robot, sim, world, camera, fixed_base=fixed_base))
    return model, layout(model, sim.links_per_limb)
