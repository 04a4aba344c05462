"""Obstacles above the floor: the camera's pose from the limb shape, the floor in the disparity map, objects.

The stereo camera rides on Limb1's tip (Sec. V-C), looking ahead and down, so most of its image is floor. A
surface is an obstacle only if it stands *above* the floor; a floor that drops away ahead (a ledge, Fig. 9) is a
hazard too. Per map:

1. **Camera pose** (:func:`camera_pose`): the limb shape in force (the written pressures followed with the
   limbs' lag, :class:`ShapeHolder`; eq. 4 for each limb's tip frame, eq. 6 for
   the limb bases in {O_R}) gives Limb1's tip frame, hence the left camera's pose in {O_R} through the mount
   (tilt, height above the tip, half the baseline to the left), and the three ground limbs' tips, hence the
   floor: the plane through them, lowered by the tip's clearance (the end cap's radius). With an IMU, its
   gravity direction replaces the plane's normal (the floor is then taken level) and the lowest foot sets the
   height. Result: the floor's upward normal ``n`` in the rectified left camera's frame (OpenCV: x right, y
   down, z forward) and the camera's height ``h`` above it.
2. **Floor in the image** (:func:`analyse`): a floor point seen along the ray ``r = ((u - cx)/f, (v - cy)/f, 1)``
   lies at depth ``Z = -h / (n . r)``, so its disparity ``d = f B / Z = -(f B / h) (n . r)`` is a plane in
   (u, v, d): predicted per pixel from the pose. The pixels within 1 px of it (and within 0.25 of its value) are
   fitted by least squares with a plane ``d = a u + b v + c``, twice (the second round on the first fit's
   inliers); the fit is accepted when it has enough pixels and stays within ``floor_max_correction_deg`` and 30 %
   of the height of the prediction (so a wall in front of the camera is never taken for the floor), and then
   replaces the prediction (``n`` and ``h`` follow from ``a, b, c``). Otherwise the prediction stands.
3. **Height above the floor** of every matched pixel: ``h + Z (n . r)`` with ``Z = f B / d``.
4. **Obstacles**: pixels higher than ``obstacle_min_height_m`` (and between ``obstacle_min_range_m``, inside
   which the camera sees only the robot's own forward limb, and ``obstacle_max_range_m`` on the floor), with
   depth discontinuities cut, grouped into 8-connected regions (cv2.connectedComponentsWithStats); regions of at
   least ``obstacle_min_pixels`` px are objects. Each gets its ground distance (5th percentile of its pixels'
   horizontal distance from the point below the camera), bearing (of its median point, positive left), width
   (5-95 % spread across the line of sight), height (95th percentile above the floor) and box. The nearest few
   are published, and the nearest in the robot's corridor along the direction of travel.
5. **Ledge**: in that corridor, the pixels where the floor is predicted within ``ledge_lookahead_m`` are binned by
   that predicted distance; the floor ends at the nearest of two consecutive bins in which pixels lying more
   than ``ledge_drop_m`` *below* the floor outnumber those on it.

Everything runs on the map subsampled by 2 in each direction (a 160x120 grid for 320x240 eyes).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from common.config import RobotConfig
from common.mapcodec import MAX_OBSTACLES, Obstacle

FloatArray = NDArray[np.float64]

STEP = 2
"""The floor and the objects are analysed on every STEP-th row and column of the map."""


# -- the seam: the gait state at a frame's capture time ------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LimbShape:
    """What the control loop commanded on one tick, for the vision worker (:class:`ShapeHolder`)."""

    time: float
    """s, ``time.monotonic()`` of the tick (the camera's capture times are on the same clock)."""
    theta: tuple[float, ...]
    """rad. Eq. (5a) orientation angle of each physical limb (GaitOutput.theta)."""
    phi: tuple[float, ...]
    """rad. Eq. (5b) bending angle of each physical limb (GaitOutput.phi)."""
    roles: tuple[int, int, int, int] = (1, 2, 3, 4)
    """Physical limb playing roles 1..4 (GaitOutput.roles): the camera's limb must play role 1 (the top)."""
    travel: tuple[float, float] = (1.0, 0.0)
    """Direction of travel on the floor in {O_R} (x forward, y left; any length, (0, 0): not moving)."""
    up: tuple[float, float, float] | None = None
    """The IMU's upward vertical in {O_R}, if there is an IMU."""


LIMB_LAG_S = 0.15
"""s. First-order time constant with which the limbs follow their commanded pressures: the regulators' and the
PMAs' lag (the simulation's ``sim.regulator_tau`` and the ``lag`` regulator driver's ``tau``). Measured in the
simulation while crawling: the commanded shape puts the floor up to 15 degrees off, the shape lagged by 0.15 s
within about 1 degree (docs/vision.md)."""


class ShapeHolder:
    """Thread-safe holder of the limb shapes in force: the control loop :meth:`publish_pressures` es the 12
    pressures it writes on every tick; the holder follows them with the limbs' first-order lag (``lag_s``) and
    turns the lagged pressures into each limb's (theta, phi) (eq. 2 on the pressure map's inverse); the vision
    worker asks for the shape in force when a frame was captured (:meth:`at`)."""

    def __init__(self, robot: RobotConfig | None = None, lag_s: float = LIMB_LAG_S, history: int = 256) -> None:
        self._lock = threading.Lock()
        self._shapes: deque[LimbShape] = deque(maxlen=history)
        self._robot = robot if robot is not None else RobotConfig()
        self._lag = float(lag_s)
        self._lagged: FloatArray | None = None
        self._command: FloatArray | None = None
        self._last: float | None = None

    def publish(self, shape: LimbShape) -> None:
        """Keep ``shape`` as it is (no lag applied)."""
        with self._lock:
            self._shapes.append(shape)

    def publish_pressures(self, time_s: float, pressures: Sequence[float], roles: Sequence[int],
                          travel: tuple[float, float] = (1.0, 0.0),
                          up: tuple[float, float, float] | None = None) -> None:  # fmt: skip
        """The control loop wrote ``pressures`` (bar, 12) at ``time_s``: advance the lagged pressures to that
        instant under the previous command, keep the shape they give, then follow the new command. ``up`` is the
        IMU's upward vertical in {O_R} at that instant (None without a fresh IMU sample)."""
        from common.kinematics.module import configuration_from_lengths, lengths_from_pressures, project_to_backbone

        command = np.asarray(pressures, dtype=np.float64).reshape(4, 3)
        with self._lock:
            if self._lagged is None or self._command is None or self._last is None:
                self._lagged = command.copy()
            else:
                dt = max(0.0, time_s - self._last)
                keep = math.exp(-dt / self._lag) if self._lag > 0 else 0.0
                self._lagged = self._command + (self._lagged - self._command) * keep
            p = self._robot.pressure
            lengths = project_to_backbone(lengths_from_pressures(self._lagged, p.gain, p.offset))
            theta, phi = configuration_from_lengths(lengths, self._robot.module.radius)
            shape = LimbShape(
                float(time_s),
                tuple(float(v) for v in theta),
                tuple(float(v) for v in phi),
                tuple(int(r) for r in roles),  # type: ignore[arg-type]
                travel,
                up,
            )
            self._shapes.append(shape)
            self._command = command
            self._last = float(time_s)

    def at(self, t: float) -> LimbShape | None:
        """The shape in force at or before ``t`` (the oldest kept if all are later), None if none yet."""
        with self._lock:
            shapes = list(self._shapes)
        if not shapes:
            return None
        best = shapes[0]
        for shape in shapes:
            if shape.time <= t:
                best = shape
            else:
                break
        return best


def travel_from_stick(sigma_x: float, sigma_y: float) -> tuple[float, float]:
    """Direction of travel in {O_R} (x forward, y left) for the stick (right +, forward +); ahead at rest."""
    return (float(sigma_y), -float(sigma_x)) if (sigma_x or sigma_y) else (1.0, 0.0)


def shape_from_gait(time_s: float, output: object, sigma_x: float = 0.0, sigma_y: float = 0.0) -> LimbShape:
    """A :class:`LimbShape` from a :class:`common.gait.GaitOutput` as commanded (no lag) and the stick."""
    theta = tuple(float(v) for v in output.theta)  # type: ignore[attr-defined]
    phi = tuple(float(v) for v in output.phi)  # type: ignore[attr-defined]
    roles = tuple(int(v) for v in output.roles)  # type: ignore[attr-defined]
    return LimbShape(time_s, theta, phi, roles, travel_from_stick(sigma_x, sigma_y))  # type: ignore[arg-type]


# -- 1. the camera's pose relative to the floor --------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CameraMount:
    """Where the left camera sits on Limb1's tip (the simulated robot's mount by default)."""

    tilt_rad: float = math.radians(10.0)
    """Pitch of the optical axis below the plane normal to the limb's axis."""
    height_m: float = 0.025
    """Along the limb's axis beyond the tip."""
    baseline_m: float = 0.060
    """The left camera sits half of it to the left (the tip frame's +Y)."""


@dataclass(frozen=True, slots=True)
class FloorPose:
    """The floor as the rectified left camera sees it (OpenCV frame: x right, y down, z forward)."""

    normal: tuple[float, float, float]
    """Upward unit normal of the floor."""
    height_m: float
    """Camera height above the floor."""
    forward: tuple[float, float, float]
    """Unit vector on the floor along the robot's +X (bearing 0)."""
    travel: tuple[float, float, float] | None = None
    """Unit vector on the floor along the direction of travel (None: along ``forward``)."""

    def frame(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(up, forward, left) unit vectors in the camera frame, forward re-orthogonalised to the normal."""
        n = np.asarray(self.normal, float)
        f = np.asarray(self.forward, float)
        f = f - (f @ n) * n
        f /= math.sqrt(float(f @ f))
        return n, f, _cross(n, f)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b of two 3-vectors (np.cross costs tens of microseconds per call, once per map)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _tip_to_camera(mount: CameraMount) -> tuple[FloatArray, FloatArray]:
    """Rotation (columns: the OpenCV camera's x, y, z in the tip frame) and position of the left camera."""
    t = mount.tilt_rad
    forward = np.array([math.cos(t), 0.0, -math.sin(t)])
    up = np.array([math.sin(t), 0.0, math.cos(t)])
    right = _cross(forward, up)  # the tip frame's -Y when not tilted
    rotation = np.column_stack([right, -up, forward])
    return rotation, np.array([0.0, mount.baseline_m / 2.0, mount.height_m])


def camera_pose(
    robot: RobotConfig, shape: LimbShape, mount: CameraMount, tip_clearance_m: float | None = None
) -> FloorPose | None:
    """The floor seen from the left camera for this commanded limb shape (eqs. 4 and 6), or None when the
    camera's limb is not the top one (after a remap that puts Limb1 on the floor) or the geometry is degenerate.

    ``tip_clearance_m`` is how far the floor lies below a ground limb's tip (default: the limb's radius plus the
    end cap's 1.5 mm tape).
    """
    from common.kinematics.robot import limb_transforms

    if shape.roles[0] != 1 or len(shape.theta) != 4 or len(shape.phi) != 4:
        return None
    clearance = robot.module.diameter / 2.0 + 0.0015 if tip_clearance_m is None else tip_clearance_m
    transforms = limb_transforms(robot, np.asarray(shape.theta, float), np.asarray(shape.phi, float), 1.0)
    tip = transforms[0]
    r_tip_cam, p_tip_cam = _tip_to_camera(mount)
    rotation = tip[:3, :3] @ r_tip_cam  # camera axes in {O_R}
    position = tip[:3, :3] @ p_tip_cam + tip[:3, 3]
    feet = transforms[1:, :3, 3]
    n = np.asarray(shape.up, float) if shape.up is not None else _cross(feet[1] - feet[0], feet[2] - feet[0])
    norm = math.sqrt(float(n @ n))
    if not (norm > 1e-9 and math.isfinite(norm)):
        return None
    n = n / norm
    if n @ (position - feet.mean(axis=0)) < 0:
        n = -n
    height = float(np.max((position - feet) @ n)) + clearance  # the lowest foot's tip is that far above the floor
    if not height > 0.0:
        return None
    forward = np.array([1.0, 0.0, 0.0])
    travel = np.array([shape.travel[0], shape.travel[1], 0.0])
    out_travel = None
    if float(np.linalg.norm(travel)) > 1e-9:
        out_travel = tuple(float(v) for v in _on_floor(rotation.T @ travel, rotation.T @ n))
    n_cam = rotation.T @ n
    return FloorPose(
        normal=(float(n_cam[0]), float(n_cam[1]), float(n_cam[2])), height_m=height,
        forward=tuple(float(v) for v in _on_floor(rotation.T @ forward, n_cam)),  # type: ignore[arg-type]
        travel=out_travel,  # type: ignore[arg-type]
    )  # fmt: skip


def _on_floor(v: FloatArray, n: FloatArray) -> FloatArray:
    p = v - (v @ n) * n
    norm = math.sqrt(float(p @ p))
    return p / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


# -- 2.-5. the floor, the objects and the ledge in one map ---------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FloorSettings:
    """The ``[vision]`` keys of the floor and obstacle analysis (robot_edge/vision/config.py documents them)."""

    min_height_m: float = 0.04
    min_range_m: float = 0.3
    max_range_m: float = 1.5
    min_pixels: int = 120
    corridor_half_width_m: float = 0.2
    ledge_drop_m: float = 0.05
    ledge_lookahead_m: float = 1.0
    max_correction_deg: float = 10.0
    fit: bool = True
    max_obstacles: int = 4


@dataclass(frozen=True, slots=True)
class FloorResult:
    """What :func:`analyse` found in one map."""

    obstacles: tuple[Obstacle, ...]
    """Nearest first, at most ``max_obstacles``."""
    ahead_index: int
    """Index of the nearest obstacle in the corridor of travel, -1 if none."""
    ledge_m: float
    """m. Ground distance at which the floor ahead ends, NaN if it does not within the look-ahead."""
    pose: FloorPose
    """The floor used: the fitted one if :attr:`seen`, else the predicted one."""
    seen: bool
    """Whether the floor was found in the image (the fit was accepted)."""
    floor_pixels: int
    """Grid pixels within 1 px of the floor's disparity."""


class _Grid:
    """Per image size and calibration: the rays of the analysis grid (cached)."""

    def __init__(self, height: int, width: int, focal: float, cx: float, cy: float) -> None:
        v, u = np.mgrid[0:height:STEP, 0:width:STEP]
        self.u = u.astype(np.float32)
        self.v = v.astype(np.float32)
        self.ru = ((self.u - np.float32(cx)) / np.float32(focal)).astype(np.float32)
        self.rv = ((self.v - np.float32(cy)) / np.float32(focal)).astype(np.float32)
        self.r2 = (self.ru * self.ru + self.rv * self.rv + np.float32(1.0)).astype(np.float32)
        self.key = (height, width, focal, cx, cy)


_GRIDS: dict[tuple[int, int, float, float, float], _Grid] = {}


def _grid(height: int, width: int, focal: float, cx: float, cy: float) -> _Grid:
    key = (height, width, focal, cx, cy)
    grid = _GRIDS.get(key)
    if grid is None:
        if len(_GRIDS) > 8:
            _GRIDS.clear()
        grid = _GRIDS[key] = _Grid(height, width, focal, cx, cy)
    return grid


def analyse(
    disparity: NDArray[np.int16],
    focal_px: float,
    baseline_m: float,
    cx: float,
    cy: float,
    prior: FloorPose,
    settings: FloorSettings,
    min_disparity: int = 0,
) -> FloorResult:
    """The floor, the objects above it and the ledge ahead in an OpenCV fixed-point disparity map (see the
    module docstring). ``cx, cy`` is the rectified left camera's principal point (px)."""
    g = _grid(disparity.shape[0], disparity.shape[1], float(focal_px), float(cx), float(cy))
    raw = disparity[::STEP, ::STEP]
    d = raw.astype(np.float32) * np.float32(1.0 / 16.0)
    valid = raw >= max(1, 16 * min_disparity)
    fb = np.float32(focal_px * baseline_m)
    pose, seen, floor_count = prior, False, 0
    n = np.asarray(prior.normal, np.float32)
    nr = g.ru * n[0] + g.rv * n[1] + n[2]
    predicted = -(fb / np.float32(prior.height_m)) * nr
    near = valid & (np.abs(d - predicted) < np.maximum(np.float32(1.0), np.float32(0.25) * predicted))
    if settings.fit:
        fitted = _fit_floor(d, near, g, focal_px, baseline_m, cx, cy, prior, settings)
        if fitted is not None:
            pose, floor_count = fitted
            seen = True
            n = np.asarray(pose.normal, np.float32)
            nr = g.ru * n[0] + g.rv * n[1] + n[2]
    if not seen:
        floor_count = int(np.count_nonzero(near))
    h = np.float32(pose.height_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = fb / np.where(valid, d, np.float32(0.0))  # inf where invalid
        height = h + z * nr  # -inf or nan where unmatched (z = inf): never an obstacle
        ground = z * np.sqrt(np.maximum(g.r2 - nr * nr, np.float32(0.0)))  # horizontal distance
    mask = (height > np.float32(settings.min_height_m)) & (ground < np.float32(settings.max_range_m))
    mask &= ground > np.float32(settings.min_range_m)  # nearer is the robot's own forward limb
    # cut the mask at depth discontinuities so that two objects one behind the other stay apart
    jump = np.maximum(np.float32(2.0), np.float32(0.15) * d)
    mask[:, 1:] &= np.abs(np.diff(d, axis=1)) <= jump[:, 1:]
    mask[1:, :] &= np.abs(np.diff(d, axis=0)) <= jump[1:, :]
    _up, fwd, left = (np.asarray(a, np.float32) for a in pose.frame())
    travel = np.asarray(pose.travel if pose.travel is not None else pose.forward, np.float32)
    t_dir = np.array([travel @ fwd, travel @ left], np.float32)
    t_dir /= max(float(np.linalg.norm(t_dir)), 1e-9)
    obstacles = _objects(mask, z, g, fwd, left, ground, height, t_dir, settings) if mask.any() else []
    obstacles.sort(key=lambda item: item[0].distance_m)
    kept = obstacles[: min(settings.max_obstacles, MAX_OBSTACLES)]
    ahead = next((i for i, (_o, in_corridor) in enumerate(kept) if in_corridor), -1)
    if ahead < 0:  # the nearest in the corridor may lie beyond the few nearest: put it last
        beyond = next((item for item in obstacles[len(kept) :] if item[1]), None)
        if beyond is not None and kept:
            kept = [*kept[:-1], beyond]
            ahead = len(kept) - 1
    ledge = _ledge(height, nr, h, g, fwd, left, t_dir, settings)
    return FloorResult(tuple(o for o, _ in kept), ahead, ledge, pose, seen, floor_count)


def _fit_floor(
    d: NDArray[np.float32], near: NDArray[np.bool_], g: _Grid, focal: float, baseline: float, cx: float, cy: float,
    prior: FloorPose, settings: FloorSettings,
) -> tuple[FloorPose, int] | None:  # fmt: skip
    """Least-squares plane d = a u + b v + c through the pixels near the predicted floor (two rounds), as a
    FloorPose, if it is supported by enough pixels and close enough to the prediction."""
    selected = near
    coeffs = None
    count = 0
    for _round in range(2):
        count = int(np.count_nonzero(selected))
        if count < 200:
            return None
        uu, vv, dd = g.u[selected], g.v[selected], d[selected]
        if count > 4000:  # enough for three parameters
            pick = slice(None, None, count // 4000 + 1)
            uu, vv, dd = uu[pick], vv[pick], dd[pick]
        coeffs = _plane_fit(uu.astype(np.float64), vv.astype(np.float64), dd.astype(np.float64))
        if coeffs is None:
            return None
        plane = g.u * np.float32(coeffs[0]) + g.v * np.float32(coeffs[1]) + np.float32(coeffs[2])
        selected = near & (np.abs(d - plane) < np.float32(1.0))
    assert coeffs is not None
    count = int(np.count_nonzero(selected))
    a_, b_, c_ = (float(v) for v in coeffs)
    m = np.array([a_, b_, (c_ + a_ * cx + b_ * cy) / focal])
    k = float(np.linalg.norm(m))
    if not k > 0:
        return None
    normal = -m / k
    height = baseline / k
    prior_n = np.asarray(prior.normal)
    angle = math.degrees(math.acos(max(-1.0, min(1.0, float(normal @ prior_n)))))
    if angle > settings.max_correction_deg or abs(height - prior.height_m) > 0.3 * prior.height_m:
        return None
    pose = FloorPose(normal=(float(normal[0]), float(normal[1]), float(normal[2])), height_m=height,
                     forward=prior.forward, travel=prior.travel)  # fmt: skip
    return pose, count


def _plane_fit(u: FloatArray, v: FloatArray, d: FloatArray) -> FloatArray | None:
    """Least-squares (a, b, c) of d = a u + b v + c by the normal equations, in coordinates centred on the
    pixels' mean (well conditioned); None when the pixels lie on a line. (An SVD through np.linalg.lstsq cost
    ten times more per map.)"""
    u0, v0 = float(u.mean()), float(v.mean())
    uc, vc = u - u0, v - v0
    suu, suv, svv = float(uc @ uc), float(uc @ vc), float(vc @ vc)
    det = suu * svv - suv * suv
    if not det > 1e-9 * max(suu * svv, 1e-300):
        return None
    sud, svd = float(uc @ d), float(vc @ d)
    a = (sud * svv - svd * suv) / det
    b = (svd * suu - sud * suv) / det
    return np.array([a, b, float(d.mean()) - a * u0 - b * v0])


def _objects(
    mask: NDArray[np.bool_], z: NDArray[np.floating[Any]], g: _Grid, fwd: NDArray[np.float32],
    left: NDArray[np.float32], ground: NDArray[np.float32], height: NDArray[np.float32], t_dir: NDArray[np.float32],
    settings: FloorSettings,
) -> list[tuple[Obstacle, bool]]:  # fmt: skip
    import cv2

    _count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    min_area = max(1, settings.min_pixels // (STEP * STEP))
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = np.flatnonzero(areas >= min_area) + 1
    if not big.size:
        return []
    big = big[np.argsort(-areas[big - 1], kind="stable")][:32]  # bounds the work per frame
    lab = labels[mask]
    order = np.argsort(lab, kind="stable")
    lab_sorted = lab[order]
    zm = z[mask]
    ru, rv = g.ru[mask], g.rv[mask]
    xf = zm * (ru * fwd[0] + rv * fwd[1] + fwd[2])
    xl = zm * (ru * left[0] + rv * left[1] + left[2])
    values = np.stack([xf, xl, ground[mask], height[mask]])[:, order]
    starts = np.searchsorted(lab_sorted, big)
    ends = np.searchsorted(lab_sorted, big, side="right")
    half = settings.corridor_half_width_m
    out = []
    for k, s, e in zip(big, starts, ends, strict=True):
        f_, l_, gr, hg = values[:, s:e]
        n = e - s
        lo_k, mid_k, hi_k = n // 20, n // 2, n - 1 - n // 20  # 5th percentile, (upper) median, 95th
        distance = float(np.partition(gr, lo_k)[lo_k])
        bearing = math.atan2(float(np.partition(l_, mid_k)[mid_k]), float(np.partition(f_, mid_k)[mid_k]))
        c, sn = math.cos(bearing), math.sin(bearing)
        lo, hi = np.partition(-sn * f_ + c * l_, (lo_k, hi_k))[[lo_k, hi_k]]
        # in the corridor of travel: its lateral extent overlaps the robot's half width, and it lies ahead
        side_lo, side_hi = np.partition(-t_dir[1] * f_ + t_dir[0] * l_, (lo_k, hi_k))[[lo_k, hi_k]]
        along_t = np.partition(t_dir[0] * f_ + t_dir[1] * l_, mid_k)[mid_k]
        in_corridor = bool(side_lo < half and side_hi > -half and along_t > 0)
        top = float(np.partition(hg, hi_k)[hi_k])
        x0, y0 = int(stats[k, cv2.CC_STAT_LEFT]) * STEP, int(stats[k, cv2.CC_STAT_TOP]) * STEP
        x1 = x0 + int(stats[k, cv2.CC_STAT_WIDTH]) * STEP
        y1 = y0 + int(stats[k, cv2.CC_STAT_HEIGHT]) * STEP
        obstacle = Obstacle(distance_m=distance, bearing_rad=bearing, width_m=float(hi - lo), height_m=top,
                            x0=x0, y0=y0, x1=x1, y1=y1)  # fmt: skip
        out.append((obstacle, in_corridor))
    return out


LEDGE_BIN_M = 0.05
"""m. Width of the distance bins of the ledge test."""
LEDGE_MIN_PIXELS = 12
"""Grid pixels below the floor a bin needs to count as a drop."""


def _ledge(
    height: NDArray[np.float32], nr: NDArray[np.float32], h: np.float32, g: _Grid, fwd: NDArray[np.float32],
    left: NDArray[np.float32], t_dir: NDArray[np.float32], settings: FloorSettings,
) -> float:  # fmt: skip
    """Ground distance at which the floor ahead ends (module docstring, step 5), NaN if it does not."""
    # where each ray meets the predicted floor (rays that point down enough to meet it within the look-ahead)
    down = nr < -h / np.float32(settings.ledge_lookahead_m * 3.0)
    nrd = nr[down]
    zf = -h / nrd
    ru, rv = g.ru[down], g.rv[down]
    ray_f = ru * fwd[0] + rv * fwd[1] + fwd[2]
    ray_l = ru * left[0] + rv * left[1] + left[2]
    along = zf * (t_dir[0] * ray_f + t_dir[1] * ray_l)
    side = zf * (-t_dir[1] * ray_f + t_dir[0] * ray_l)
    corridor = (np.abs(side) < np.float32(settings.corridor_half_width_m)) & (along > 0)
    corridor &= along < np.float32(settings.ledge_lookahead_m)
    if not corridor.any():
        return math.nan
    bins = (along[corridor] / np.float32(LEDGE_BIN_M)).astype(np.int32)
    n_bins = math.ceil(settings.ledge_lookahead_m / LEDGE_BIN_M) + 1
    hc = height[down][corridor]
    drop = np.float32(settings.ledge_drop_m)
    below_count = np.bincount(bins, weights=(hc < -drop) & np.isfinite(hc), minlength=n_bins)  # -inf: unmatched
    floor_count = np.bincount(bins, weights=np.abs(hc) <= drop, minlength=n_bins)
    dropped = (below_count >= LEDGE_MIN_PIXELS) & (below_count > floor_count)
    hits = np.flatnonzero(dropped[:-1] & dropped[1:])
    return float(hits[0] * LEDGE_BIN_M) if hits.size else math.nan
