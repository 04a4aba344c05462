"""Mass properties and static stability of the tetrahedral robot (paper Sec. II, IV-D).

Mass model. Each module's mass ``module.mass`` (0.15 kg, Sec. II) is spread uniformly along its centre
line, a constant-curvature arc (eq. 4), so a limb's centre of mass is the mean of its centre line,
``(1/L) * integral of p(s) ds = integral_0^1 p(xi) dxi``, integrated with Gauss-Legendre nodes along xi
(the integrand is an entire function of xi: 8 nodes are exact to rounding for every phi <= PHI_MAX).
The rest of the robot, ``total_mass - 4 * module.mass`` (0.05 kg: the tetrahedral joint and what it
carries), sits at the centre of the joint, the origin of {O_R}. With all limbs straight the four limb
centroids cancel and the CoG is at the origin, as Sec. IV-D says ("At rest, the CoG is at the center").

Support and stability. The robot stands on the limbs whose lowest centre-line point lies within a
tolerance of the ground plane (a tip, or the lowest point of an arc when the limb rolls onto its side;
found in closed form, see :func:`lowest_points`). The support polygon is the convex hull of those
contact points in the ground plane, and the static stability margin is the signed distance from the
CoG's vertical projection to the polygon's nearest edge: positive inside, negative outside (then minus
the distance to the polygon), the usual static criterion for a slow crawler.

Frames and units: {O_R} as in :mod:`common.kinematics.robot`; the world's +Z is up and the ground is the
plane z = ``ground_height``. Metres, radians, kilograms. Pure functions; no I/O.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.config import RobotConfig
from common.kinematics.module import centre_line_point
from common.kinematics.robot import LIMB_COUNT, base_transform, limb_base_transforms, limb_transforms

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

GAUSS_NODES: Final = 8
"""Default number of Gauss-Legendre nodes along xi for the limb centroids: exact to rounding for every
phi <= PHI_MAX (8 and 20 nodes agree to a few ulp of L; the quadrature error bound is below 1e-17 L,
see tests/test_mass.py)."""

CONTACT_TOLERANCE: Final = 0.002
"""m. A limb whose lowest point is within this height of the ground counts as touching it. The limbs'
compliant end caps (Fig. 2C) and carpet give about this much; it is not printed in the paper."""


@functools.lru_cache(maxsize=8)
def _gauss_legendre(nodes: int) -> tuple[FloatArray, FloatArray]:
    """Nodes and weights on [0, 1] (read-only arrays; the weights sum to 1)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    xi, weights = 0.5 * (x + 1.0), 0.5 * w
    xi.setflags(write=False)
    weights.setflags(write=False)
    return xi, weights


def _check_nodes(nodes: int) -> None:
    if isinstance(nodes, bool) or not isinstance(nodes, int) or not 1 <= nodes <= 64:
        raise ValueError(f"nodes = {nodes!r}: expected an integer in [1, 64]")


def _limb_arrays(theta: ArrayLike, phi: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``theta``, ``phi`` as broadcast float arrays with a trailing axis of 4 limbs."""
    t, p = np.broadcast_arrays(np.asarray(theta, dtype=np.float64), np.asarray(phi, dtype=np.float64))
    if t.ndim == 0 or t.shape[-1] != LIMB_COUNT:
        raise ValueError(f"expected theta and phi with a trailing axis of 4 limbs, got shape {t.shape}")
    return t, p


def limb_centroids(config: RobotConfig, theta: ArrayLike, phi: ArrayLike, *, nodes: int = GAUSS_NODES) -> FloatArray:
    """Centre of mass of each limb in {O_R}, shape ``(..., 4, 3)`` m: the mean of its centre line (eq. 4).

    ``theta``, ``phi`` (rad) have a trailing axis of 4 (limbs 1..4) and broadcast against each other.
    Gauss-Legendre quadrature with ``nodes`` nodes on xi in [0, 1]; finite and exact at phi = 0 (a straight
    limb's centroid is half-way along its axis).
    """
    _check_nodes(nodes)
    t, p = _limb_arrays(theta, phi)
    xi, weights = _gauss_legendre(nodes)
    # (..., nodes, 4, 3): the centre line of every limb at every node, in the limb's base frame
    local = centre_line_point(t[..., None, :], p[..., None, :], xi[:, None], config.module.length)
    mean_local = np.einsum("n,...nlk->...lk", weights, local)
    bases = limb_base_transforms(config)
    centroids: FloatArray = np.einsum("lij,...lj->...li", bases[:, :3, :3], mean_local) + bases[:, :3, 3]
    return centroids


def centre_of_gravity(config: RobotConfig, theta: ArrayLike, phi: ArrayLike, *, nodes: int = GAUSS_NODES) -> FloatArray:
    """The robot's centre of gravity in {O_R}, shape ``(..., 3)`` m, from its limb shapes (Sec. IV-D).

    ``sum_j m_module c_j + m_hub * 0`` over the total mass, with ``c_j`` from :func:`limb_centroids` and
    the hub (``config.hub_mass``) at the origin of {O_R}.
    """
    centroids = limb_centroids(config, theta, phi, nodes=nodes)
    cog: FloatArray = config.module.mass * centroids.sum(axis=-2) / config.body.total_mass
    return cog


def centre_of_gravity_world(
    config: RobotConfig, q_b: ArrayLike, theta: ArrayLike, phi: ArrayLike, *, nodes: int = GAUSS_NODES
) -> FloatArray:
    """The centre of gravity in the world, ``(..., 3)`` m, for the floating-base pose ``q_b`` of eq. (7)."""
    pose = base_transform(q_b)
    cog: FloatArray = centre_of_gravity(config, theta, phi, nodes=nodes) @ pose[:3, :3].T + pose[:3, 3]
    return cog


def lowest_points(config: RobotConfig, q_b: ArrayLike, theta: ArrayLike, phi: ArrayLike) -> FloatArray:
    """The lowest point (world z) of each limb's centre line in the world, shape ``(..., 4, 3)`` m.

    Closed form, no sampling. In the world, limb j's centre line has height
    ``z(a) = z_0 + (L / phi) ((1 - cos a) U + sin a Z)`` for ``a = xi phi`` in ``[0, phi]``, where U and Z
    are the world-z components of the limb's bending direction ``R_Z(theta) e_x`` and axis ``e_z``. With
    ``(U, Z) = rho (cos psi, sin psi)``, ``dz/da`` is proportional to ``sin(a + psi)`` and the only interior
    minimum is at ``a* = -psi (mod 2 pi)``; the lowest point is the lowest of xi = 0, xi = 1 and
    ``xi = a* / phi`` when ``a* < phi``. ``q_b`` is one pose (eq. 7); ``theta``, ``phi`` are ``(..., 4)``.
    """
    t, p = _limb_arrays(theta, phi)
    pose = base_transform(q_b)
    rotation = pose[:3, :3] @ limb_base_transforms(config)[:, :3, :3]  # (4, 3, 3) world <- limb base
    u = rotation[:, 2, 0] * np.cos(t) + rotation[:, 2, 1] * np.sin(t)  # world z of R_Z(theta) e_x
    z = np.broadcast_to(rotation[:, 2, 2], t.shape)
    a_star = np.remainder(np.arctan2(-z, u), 2.0 * np.pi)
    interior = (p > 0.0) & (a_star < p)
    xi_star = np.where(interior, a_star / np.where(interior, p, 1.0), 1.0)
    candidates = np.stack([np.zeros_like(t), np.ones_like(t), xi_star], axis=0)  # (3, ..., 4)
    frames = limb_transforms(config, t, p, candidates)  # (3, ..., 4, 4, 4)
    points = frames[..., :3, 3] @ pose[:3, :3].T + pose[:3, 3]  # (3, ..., 4, 3)
    lowest = np.argmin(points[..., 2], axis=0)  # (..., 4)
    result: FloatArray = np.take_along_axis(points, lowest[None, ..., None], axis=0)[0]
    return result


def support_polygon(points_xy: ArrayLike) -> FloatArray:
    """Convex hull of ground contact points, as its vertices anti-clockwise, shape ``(k, 2)`` m.

    Andrew's monotone chain; collinear and duplicate points are dropped, so ``k`` is 0 (no contact), 1 (a
    point), 2 (a segment) or >= 3 (a proper polygon).
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(pts)):
        raise ValueError("support_polygon: contact points contain NaN or infinity")
    unique = sorted({(float(x), float(y)) for x, y in pts})
    if len(unique) <= 2:
        return np.array(unique, dtype=np.float64).reshape(-1, 2)

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for q in unique:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0.0:
            lower.pop()
        lower.append(q)
    upper: list[tuple[float, float]] = []
    for q in reversed(unique):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0.0:
            upper.pop()
        upper.append(q)
    hull = lower[:-1] + upper[:-1]
    return np.array(hull, dtype=np.float64).reshape(-1, 2)


def _segment_distance(points: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance from ``points`` (..., 2) to the segment from ``a`` to ``b`` (2,), vectorised."""
    edge = b - a
    length2 = float(edge @ edge)
    rel = points - a
    t = np.clip((rel @ edge) / length2, 0.0, 1.0) if length2 > 0.0 else np.zeros(points.shape[:-1])
    distance: FloatArray = np.linalg.norm(rel - t[..., None] * edge, axis=-1)
    return distance


def _edge_lines(pts: FloatArray, poly: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """For a polygon (k, 2) anti-clockwise: its edge vectors (k, 2), their lengths (k,), and the signed distance
    of every point (..., 2) to every edge's line (..., k), positive on the edge's left (inside)."""
    edges = np.roll(poly, -1, axis=0) - poly
    lengths = np.linalg.norm(edges, axis=-1)
    rel = pts[..., None, :] - poly  # (..., k, 2)
    signed = (edges[:, 0] * rel[..., 1] - edges[:, 1] * rel[..., 0]) / lengths
    return edges, lengths, signed


def stability_margin(points_xy: ArrayLike, polygon: ArrayLike) -> FloatArray:
    """Signed distance (m) from ground-plane points ``(..., 2)`` to the edge of a support polygon.

    ``polygon`` is :func:`support_polygon`'s output (anti-clockwise). Positive inside: the distance to the
    nearest edge; negative outside: minus the distance to the polygon. A point or segment support has no
    inside (the margin is at most 0), and no support at all gives ``-inf``.
    """
    pts = np.asarray(points_xy, dtype=np.float64)
    if pts.ndim == 0 or pts.shape[-1] != 2:
        raise ValueError(f"stability_margin: expected points with a trailing axis of 2, got shape {pts.shape}")
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if len(poly) == 0:
        return np.full(pts.shape[:-1], -np.inf)
    if len(poly) == 1:
        outside: FloatArray = -np.linalg.norm(pts - poly[0], axis=-1)
        return outside
    if len(poly) == 2:
        on_segment: FloatArray = -_segment_distance(pts, poly[0], poly[1])
        return on_segment
    starts, ends = poly, np.roll(poly, -1, axis=0)
    _, _, signed = _edge_lines(pts, poly)
    inside = np.min(signed, axis=-1)
    to_edges = np.stack([_segment_distance(pts, a, b) for a, b in zip(starts, ends, strict=True)], axis=-1)
    margin: FloatArray = np.where(inside >= 0.0, inside, -np.min(to_edges, axis=-1))
    return margin


def nearest_edge_normal(point_xy: ArrayLike, polygon: ArrayLike) -> FloatArray:
    """Outward unit normal (2,) of the support polygon's edge nearest to a point inside it.

    The edge that sets :func:`stability_margin`: the robot would tip over it first, towards this normal.
    ``polygon`` is :func:`support_polygon`'s output with at least three vertices; the point must be inside
    (margin >= 0), where "nearest edge" is unambiguous up to ties (the first is returned).
    """
    pt = np.asarray(point_xy, dtype=np.float64)
    poly = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if pt.shape != (2,) or len(poly) < 3:
        raise ValueError(
            f"nearest_edge_normal: expected one point (2,) and a polygon of >= 3 vertices, got "
            f"{pt.shape} and {len(poly)}"
        )
    edges, lengths, signed = _edge_lines(pt, poly)
    if signed.min() < 0.0:
        raise ValueError("nearest_edge_normal: the point is outside the polygon")
    k = int(np.argmin(signed))
    normal: FloatArray = np.array([edges[k, 1], -edges[k, 0]]) / lengths[k]  # right of an anti-clockwise edge
    return normal


@dataclass(frozen=True)
class StaticStability:
    """Static stability of one robot configuration (Sec. IV-D); world frame, metres.

    Attributes:
        cog: (3,) centre of gravity in the world.
        lowest: (4, 3) lowest centre-line point of each limb in the world.
        contacts: (4,) which limbs touch the ground (lowest point within the tolerance of it).
        polygon: (k, 2) support polygon, anti-clockwise, in the ground plane.
        margin: signed distance of the CoG's ground projection to the polygon's edge (positive inside).
    """

    cog: FloatArray = field(compare=False)
    lowest: FloatArray = field(compare=False)
    contacts: BoolArray = field(compare=False)
    polygon: FloatArray = field(compare=False)
    margin: float

    @property
    def stable(self) -> bool:
        """True when the CoG projects strictly inside the support polygon."""
        return self.margin > 0.0


def static_stability(
    config: RobotConfig,
    theta: ArrayLike,
    phi: ArrayLike,
    q_b: ArrayLike = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    *,
    ground_height: float | None = None,
    tolerance: float = CONTACT_TOLERANCE,
    nodes: int = GAUSS_NODES,
) -> StaticStability:
    """CoG, ground contacts, support polygon and stability margin of one configuration.

    ``theta``, ``phi``: rad, shape (4,), limbs 1..4; ``q_b``: the base pose of eq. (7). The ground is the
    plane z = ``ground_height`` (m); ``None`` puts it under the robot's lowest point, i.e. the robot rests
    on the ground in the body orientation of ``q_b`` (a rigid-body picture: it does not tilt the body onto
    its limbs). Limbs within ``tolerance`` (m) of the ground are in contact.
    """
    t, p = _limb_arrays(theta, phi)
    if t.shape != (LIMB_COUNT,):
        raise ValueError(f"static_stability takes one configuration (4 limbs), got shape {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise ValueError("static_stability: theta and phi must be finite")
    pose = np.asarray(q_b, dtype=np.float64)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"q_b = {q_b!r}: expected 6 finite numbers (alpha, beta, gamma in rad; x, y, z in m)")
    if not (isinstance(tolerance, int | float) and math.isfinite(tolerance) and tolerance >= 0.0):
        raise ValueError(f"tolerance = {tolerance!r}: expected a finite length >= 0 m")
    lowest = lowest_points(config, q_b, t, p)
    ground = float(np.min(lowest[:, 2])) if ground_height is None else float(ground_height)
    contacts = lowest[:, 2] <= ground + tolerance
    polygon = support_polygon(lowest[contacts, :2])
    cog = centre_of_gravity_world(config, q_b, t, p, nodes=nodes)
    margin = float(stability_margin(cog[:2], polygon))
    return StaticStability(cog=cog, lowest=lowest, contacts=contacts, polygon=polygon, margin=margin)
