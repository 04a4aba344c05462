"""Drive the simulated robot with the gait core and measure what the physics makes of it.

This is the harness the locomotion tests and ``bench/sim_locomotion.py`` share: a stick (or manoeuvre)
command goes through :class:`common.gait.GaitCore` at a fixed control rate, the 12 pressures go to the
simulation exactly as the edge would send them, and the ground truth is sampled to measure

- the displacement in the robot's own starting frame (+X forward, +Y left, on the floor),
- the heading change (unwrapped, anti-clockwise positive, so clockwise is negative),
- the same two *averaged over whole gait cycles*, and the steady forward speed, lateral speed and yaw rate
  between the cycle means (the body swings by about +-13 degrees and +-46 mm every cycle, so a pose read at
  one instant mostly says where in the cycle the run ended; see :class:`CycleMeans`),
- the body tilt (angle of Limb1's axis from the vertical) and tipping events (tilt above a threshold),
- the static stability margin of the centre of mass over the simulated contact points, whenever at
  least three limbs touch the floor (:func:`common.kinematics.mass.stability_margin`), and which way the
  edge that sets it faces (the robot would tip over that edge first),
- the fraction of time each tip is off the floor (the swing half of a stiff limb lifts it).

Nothing here is scripted motion: the only inputs to the physics are the 12 pressures.

After a remap (``command.orientation`` not 0) every measurement is taken in the *role* frame: the body
rotation R times the orientation's g (:mod:`common.remap`), i.e. the frame in which the gaits' "forward"
and "Limb1 up" are meant, so a remapped robot is measured exactly like an as-built one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from common.gait import GaitCommand, GaitCore, GaitState
from common.kinematics.mass import nearest_edge_normal, stability_margin, support_polygon
from common.kinematics.robot import LIMB_COUNT
from common.remap import ORIENTATIONS
from robot_edge.imu.base import make_sample
from robot_edge.sim.simulation import Pose, Simulation
from robot_edge.steering import Steering

FloatArray = NDArray[np.float64]

TIP_THRESHOLD_DEG = 30.0
"""deg. A tilt of Limb1's axis from the vertical beyond this counts as a tipping event (the robot as built
tilts by about 5-15 degrees while crawling; 30 degrees is well on the way to falling onto its side)."""


@dataclass(frozen=True)
class CycleMeans:
    """The robot's motion from its poses averaged over whole gait cycles.

    The samples after a warm-up (the radii slewing in and the mode fading in) are cut into consecutive whole
    cycles; each cycle's mean hub position and mean unwrapped heading is one point of a smoothed path. The speeds
    are that path's steps projected on (and across) the mean heading of each step, so a turning robot's forward
    speed is along its own heading; the yaw rate is the first-to-last change of the mean heading over the time
    between them. With fewer than two whole cycles after the warm-up the rates are NaN.
    """

    cycles: int
    """Whole gait cycles averaged after the warm-up (0 if the run was shorter than warm-up plus one cycle)."""
    span: float
    """s. Time between the first and last cycle's centres (0 with fewer than two cycles)."""
    forward_speed: float
    """m/s. Mean speed along the robot's own (cycle-mean) heading, negative = backward."""
    lateral_speed: float
    """m/s. Mean speed to the left of the robot's own heading."""
    yaw_rate: float
    """rad/s. Mean rate of the cycle-mean heading, anti-clockwise positive."""
    forward: float
    """m. The last cycle's mean hub position from the start, along the starting heading."""
    lateral: float
    """m. The same, to the left of the starting heading."""
    heading_change: float
    """rad. The last cycle's mean unwrapped heading minus the starting heading."""


def cycle_means(
    times: FloatArray,
    xy: FloatArray,
    heading: FloatArray,
    period: float,
    warmup: float,
    start_xy: FloatArray,
    start_heading: float,
) -> CycleMeans:
    """Average samples over whole cycles of ``period`` s (see :class:`CycleMeans`).

    ``times`` (s, from the gait's start), ``xy`` (m, (n, 2) hub positions in the world), ``heading`` (rad,
    unwrapped, the same n); samples before ``warmup`` s are skipped. Cycles are binned by time, so any sampling
    interval that divides the period evenly gives every cycle the same number of samples.
    """
    nan = math.nan
    keep = times >= warmup - 1e-9
    t, p, h = times[keep], xy[keep], heading[keep]
    cycles = math.floor((float(t[-1]) - warmup) / period + 1e-9) if len(t) else 0
    if cycles < 1:
        return CycleMeans(0, 0.0, nan, nan, nan, nan, nan, nan)
    # whole cycles from the warm-up on; the samples of a last, partial cycle (index == cycles) are left out
    edges = warmup + period * np.arange(cycles + 1)
    index = np.clip(np.floor((t - warmup) / period + 1e-9).astype(int), 0, cycles)
    means_p = np.array([p[index == k].mean(axis=0) for k in range(cycles)])
    means_h = np.array([h[index == k].mean() for k in range(cycles)])
    c0, s0 = math.cos(start_heading), math.sin(start_heading)
    d = means_p[-1] - start_xy
    forward = float(c0 * d[0] + s0 * d[1])
    lateral = float(-s0 * d[0] + c0 * d[1])
    change = float(means_h[-1] - start_heading)
    if cycles < 2:
        return CycleMeans(1, 0.0, nan, nan, nan, forward, lateral, change)
    span = float(edges[cycles - 1] - edges[0])
    steps = np.diff(means_p, axis=0)
    mid = 0.5 * (means_h[1:] + means_h[:-1])
    along = float(np.sum(np.cos(mid) * steps[:, 0] + np.sin(mid) * steps[:, 1]))
    across = float(np.sum(-np.sin(mid) * steps[:, 0] + np.cos(mid) * steps[:, 1]))
    return CycleMeans(
        cycles, span, along / span, across / span, float(means_h[-1] - means_h[0]) / span, forward, lateral, change
    )


@dataclass
class Trial:
    """What one run of the gait did to the robot."""

    command: GaitCommand
    seconds: float
    """s. Simulated duration of the commanded gait (after the settling time)."""
    period: float
    """s. Gait period used."""
    start: Pose
    end: Pose
    forward: float = 0.0
    """m. Displacement of the hub along the starting heading (+X of the starting role frame on the floor)."""
    lateral: float = 0.0
    """m. Displacement to the left of the starting heading."""
    heading_change: float = 0.0
    """rad. Accumulated (unwrapped) heading change, anti-clockwise positive."""
    max_tilt: float = 0.0
    """rad. Largest angle of the role Limb1's axis (the limb on top) from the world vertical."""
    mean_tilt: float = 0.0
    """rad. Mean angle of Limb1's axis from the vertical."""
    max_pitch: float = 0.0
    """rad. Largest lean of Limb1's axis forward or backward (its angle from the vertical in the plane of the
    heading): the tilt a torque from the rear limbs' ground reactions would show (Sec. IV-D)."""
    max_roll: float = 0.0
    """rad. Largest lean of Limb1's axis to either side (in the vertical plane across the heading)."""
    max_roll_after_warmup: float = 0.0
    """rad. The same after the warm-up of the cycle means (the steady crawl)."""
    tipping_events: int = 0
    """Times the tilt rose above TIP_THRESHOLD_DEG (with 5 degrees of hysteresis)."""
    min_margin: float = math.inf
    """m. Smallest static stability margin seen while at least three limbs touched the floor."""
    mean_margin: float = math.nan
    """m. Mean of that margin."""
    min_margin_edge: float = math.nan
    """rad. Direction, in the role frame's ground plane (0 = forward, +pi/2 = left, +-pi = rear), of the outward
    normal of the support edge nearest to the CoM when the margin was smallest: where the robot was closest to
    tipping over. NaN if the CoM was never inside a three-pad support."""
    rear_edge_fraction: float = math.nan
    """Fraction of the three-pad samples (CoM inside) in which the nearest edge faced backward (normal within 45
    degrees of -X): only then does moving the CoM forward (Sec. IV-D's CoG shift) raise the margin."""
    lift_fraction: FloatArray = field(default_factory=lambda: np.zeros(LIMB_COUNT))
    """Per limb, fraction of samples in which its taped end cap (pad) did not touch the world."""
    final_upright: float = 1.0
    """World z component of Limb1's axis at the end (1 = upright as built)."""
    cycle: CycleMeans = field(default_factory=lambda: CycleMeans(0, 0.0, *(math.nan,) * 6))
    """The motion averaged over whole gait cycles (``forward``, ``lateral`` and ``heading_change`` above are read
    at the last instant and include where in its swing the body was)."""

    @property
    def speed(self) -> float:
        """m/s. Net planar displacement per second."""
        return math.hypot(self.forward, self.lateral) / self.seconds

    @property
    def forward_speed(self) -> float:
        """m/s. Displacement along the starting heading per second (negative = backward)."""
        return self.forward / self.seconds

    @property
    def turn_rate(self) -> float:
        """rad/s. Heading change per second (negative = clockwise)."""
        return self.heading_change / self.seconds

    def summary(self) -> str:
        """One line for logs and benchmark tables."""
        c = self.cycle
        return (
            f"fwd {self.forward * 1000:+7.1f} mm  lat {self.lateral * 1000:+6.1f} mm  "
            f"v {self.forward_speed * 1000:+5.1f} mm/s  dpsi {math.degrees(self.heading_change):+6.1f} deg  "
            f"cycle-mean: fwd {c.forward * 1000:+7.1f} mm lat {c.lateral * 1000:+6.1f} mm "
            f"dpsi {math.degrees(c.heading_change):+6.1f} deg, v {c.forward_speed * 1000:+5.1f} mm/s "
            f"yaw {math.degrees(c.yaw_rate):+5.2f} deg/s  "
            f"tilt max {math.degrees(self.max_tilt):4.1f} deg  tips {self.tipping_events}  "
            f"margin min {self.min_margin * 1000:+6.1f} mm (edge at {math.degrees(self.min_margin_edge):+4.0f} deg, "
            f"rear edge nearest {self.rear_edge_fraction:.0%})"
        )


def run_gait(
    sim: Simulation,
    command: GaitCommand,
    seconds: float,
    *,
    control_rate: float = 50.0,
    settle: float = 0.5,
    core: GaitCore | None = None,
    state: GaitState | None = None,
    sample_every: int = 5,
    warmup: float | None = None,
    steering: Steering | None = None,
) -> Trial:
    """Run ``command`` through the gait core for ``seconds`` of simulated time and measure the result.

    ``settle`` seconds at rest pressures come first so the robot stands still on the floor. The gait
    core ticks at ``control_rate`` Hz (the paper's Simulink model: 50 Hz); the simulation is stepped in
    between as fast as the CPU allows. Measurements are taken every ``sample_every`` control ticks.
    ``warmup`` (s, default one gait period) is skipped before the cycle means (:class:`CycleMeans`).
    ``steering`` (the edge's closed-loop controllers, :mod:`robot_edge.steering`) shapes every tick's command from the
    simulated hub IMU, read once per tick as the edge's IMU reader would hand it over (age 0).
    """
    core = core if core is not None else GaitCore(sim.robot)
    state = state if state is not None else core.initial_state(orientation=command.orientation)
    if settle > 0.0:
        sim.set_pressures(sim.rest_pressures)
        sim.run_for(settle)
    dt = 1.0 / control_rate
    steps_per_tick = max(1, round(dt / sim.config.timestep))
    ticks = max(1, round(seconds / dt))
    g = ORIENTATIONS[command.orientation].rotation

    def role(pose: Pose) -> FloatArray:
        out: FloatArray = pose.rotation @ g
        return out

    def heading(pose: Pose) -> float:
        r = role(pose)
        return math.atan2(float(r[1, 0]), float(r[0, 0]))

    start = sim.pose()
    heading0 = heading(start)
    prev_heading = heading0
    unwrapped = 0.0
    tilts: list[float] = []
    pitch = roll = roll_late = 0.0
    late = sim.robot.gait.period if warmup is None else warmup
    margins: list[float] = []
    edges: list[tuple[float, float]] = []  # (margin, direction of the nearest edge's normal) while inside
    lifted = np.zeros(LIMB_COUNT)
    track: list[tuple[float, float, float, float]] = []  # (time from the gait's start, x, y, unwrapped heading)
    samples = 0
    tipping = 0
    tipped = False
    threshold = math.radians(TIP_THRESHOLD_DEG)
    for tick in range(ticks):
        if steering is not None:
            r = sim.imu()
            sample = make_sample(r.time, r.quaternion, r.gyro, r.accel)
            state, out = core.step(state, steering.command(command, sample, 0.0, dt, command.orientation), dt)
        else:
            state, out = core.step(state, command, dt)
        sim.set_pressures(out.pressures)
        sim.step(steps_per_tick)
        if tick % sample_every:
            continue
        pose = sim.pose()
        now = heading(pose)
        dpsi = (now - prev_heading + math.pi) % (2.0 * math.pi) - math.pi
        unwrapped += dpsi
        prev_heading = now
        track.append(((tick + 1) * dt, float(pose.position[0]), float(pose.position[1]), heading0 + unwrapped))
        r = role(pose)
        tilt = math.acos(max(-1.0, min(1.0, float(r[2, 2]))))
        tilts.append(tilt)
        up = r[:, 2]  # Limb1's axis in the world; its lean along and across the heading
        along = math.cos(now) * up[0] + math.sin(now) * up[1]
        across = -math.sin(now) * up[0] + math.cos(now) * up[1]
        pitch = max(pitch, abs(math.atan2(along, up[2])))
        roll = max(roll, abs(math.atan2(across, up[2])))
        if (tick + 1) * dt >= late - 1e-9:
            roll_late = max(roll_late, abs(math.atan2(across, up[2])))
        if not tipped and tilt > threshold:
            tipping += 1
            tipped = True
        elif tipped and tilt < threshold - math.radians(5.0):
            tipped = False
        contacts = sim.tip_contacts()
        lifted += ~contacts
        samples += 1
        if int(contacts.sum()) >= 3:
            tips = sim.tip_positions()[contacts, :2]
            com = sim.centre_of_mass()[:2]
            polygon = support_polygon(tips)
            margin = float(stability_margin(com, polygon))
            margins.append(margin)
            if margin > 0.0 and len(polygon) >= 3:
                nx, ny = nearest_edge_normal(com, polygon)
                edge = math.atan2(ny, nx) - now  # into the role frame (heading = its X axis on the floor)
                edges.append((margin, (edge + math.pi) % (2.0 * math.pi) - math.pi))
    end = sim.pose()
    delta = end.position - start.position
    c, s = math.cos(heading0), math.sin(heading0)
    period = sim.robot.gait.period
    samples_array = np.array(track, dtype=float).reshape(-1, 4)
    cycle = cycle_means(
        samples_array[:, 0],
        samples_array[:, 1:3],
        samples_array[:, 3],
        period,
        period if warmup is None else warmup,
        start.position[:2],
        heading0,
    )
    return Trial(
        command=command,
        seconds=ticks * dt,
        period=period,
        start=start,
        end=end,
        forward=float(c * delta[0] + s * delta[1]),
        lateral=float(-s * delta[0] + c * delta[1]),
        heading_change=unwrapped,
        max_tilt=max(tilts) if tilts else 0.0,
        max_pitch=pitch,
        max_roll=roll,
        max_roll_after_warmup=roll_late,
        mean_tilt=float(np.mean(tilts)) if tilts else 0.0,
        tipping_events=tipping,
        min_margin=min(margins) if margins else math.inf,
        mean_margin=float(np.mean(margins)) if margins else math.nan,
        min_margin_edge=min(edges)[1] if edges else math.nan,
        rear_edge_fraction=(sum(abs(e) > 0.75 * math.pi for _, e in edges) / len(edges)) if edges else math.nan,
        lift_fraction=lifted / max(samples, 1),
        final_upright=float(role(end)[2, 2]),
        cycle=cycle,
    )
