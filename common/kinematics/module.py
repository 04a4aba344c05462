"""Kinematics of one soft module: three PMAs around an inextensible backbone (paper Sec. III-A).

Joint space: the PMA length changes ``l = (l1, l2, l3)`` in metres, with the backbone constraint
``l1 + l2 + l3 = 0``. Configuration space: ``q = (theta, phi)``, the orientation of the bending plane
(rad, about the module's +Z, from +X) and the bending angle (rad) of a constant-curvature arc of length L.
Task space: points ``p(q, xi)`` on the centre line, ``0 <= xi <= 1`` from base to tip.

Everything here is vectorised over NumPy arrays (broadcasting the usual way) and branch-free at
``phi -> 0``: the two ratios that blow up in the paper's form,

    sin(a) / a        = sinc(a / pi)                  (NumPy's normalised sinc)
    (1 - cos a) / a   = (a / 2) * sinc(a / (2 pi))**2

are exact and finite at ``a = 0``. The scalar functions at the bottom (``*_scalar``) are the same
mathematics in plain ``math`` for the control path, where NumPy's per-call overhead on four limbs
would cost more than the arithmetic.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

PHI_MAX: Final = 2.331122370414423
"""rad. The bending angle at which g(phi) = (1 - cos phi)/phi peaks (root of phi sin phi = 1 - cos phi).
On [0, PHI_MAX] g is strictly increasing, so eq. (5b) has exactly one solution there."""

G_MAX: Final = 0.7246113537767085
"""g(PHI_MAX): the farthest a tip gets from the module axis, as a fraction of L."""

_SQRT3: Final = math.sqrt(3.0)


class UnreachableError(ValueError):
    """A limb-tip target lies outside the module's workspace (farther than L * G_MAX off its axis)."""


# ---------------------------------------------------------------------------------------------------
# joint <-> configuration space: eqs. (1), (2)


def pma_lengths(theta: ArrayLike, phi: ArrayLike, radius: float) -> FloatArray:
    """Eq. (1): PMA length changes (m), shape ``(..., 3)``, for orientation ``theta`` and bend ``phi`` (rad).

    ``l_i = -r phi cos(2 pi (i - 1) / 3 - theta)``: the PMA on the inside of the bend shortens. ``l1`` is
    computed as ``-(l2 + l3)`` so the backbone constraint ``l1 + l2 + l3 = 0`` holds to one rounding.
    """
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    amplitude = -radius * phi
    # cos(2pi/3 - t) = -cos(t)/2 + (sqrt(3)/2) sin(t), cos(4pi/3 - t) = -cos(t)/2 - (sqrt(3)/2) sin(t):
    # one cos/sin pair instead of two cosines (same rounding, half the transcendental work)
    half_cos = -0.5 * np.cos(theta)
    half_sin = (0.5 * _SQRT3) * np.sin(theta)
    l2 = amplitude * (half_cos + half_sin)
    l3 = amplitude * (half_cos - half_sin)
    return np.stack(np.broadcast_arrays(-(l2 + l3), l2, l3), axis=-1)


def project_to_backbone(lengths: ArrayLike) -> FloatArray:
    """Remove the common-mode part of ``(..., 3)`` PMA length changes so that they sum to zero.

    The backbone is inextensible, so three PMA lengths that do not sum to zero (for example after the
    pressures were limited to the regulator range) can only realise their zero-sum projection.
    """
    values = np.asarray(lengths, dtype=np.float64)
    projected: FloatArray = values - values.mean(axis=-1, keepdims=True)
    return projected


def configuration_from_lengths(lengths: ArrayLike, radius: float) -> tuple[FloatArray, FloatArray]:
    """Eq. (2): ``(theta, phi)`` in rad from PMA length changes ``(..., 3)`` in m (only l2, l3 are used).

    (2a) ``phi = (2 / r) sqrt((l2^2 + l3^2 + l2 l3) / 3)``;
    (2b) ``theta = atan2(l3 - l2, sqrt(3) (l2 + l3))``, in (-pi, pi]; 0 for a straight module.
    The quadratic form under the root is positive semi-definite, so the root is always real.
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    l2, l3 = lengths[..., 1], lengths[..., 2]
    phi = (2.0 / radius) * np.sqrt(np.maximum(l2 * l2 + l3 * l3 + l2 * l3, 0.0) / 3.0)
    theta = np.arctan2(l3 - l2, _SQRT3 * (l2 + l3))
    return theta, phi


def pressures_from_lengths(lengths: ArrayLike, gain: float, offset: float, p_min: float, p_max: float) -> FloatArray:
    """Sec. III-A: regulator pressures (bar) ``P = gain * l + offset`` limited to ``[p_min, p_max]``."""
    return np.clip(gain * np.asarray(lengths, dtype=np.float64) + offset, p_min, p_max)


def lengths_from_pressures(pressures: ArrayLike, gain: float, offset: float) -> FloatArray:
    """Inverse of the pressure map (for the simulator): ``l = (P - offset) / gain`` in m."""
    return (np.asarray(pressures, dtype=np.float64) - offset) / gain


# ---------------------------------------------------------------------------------------------------
# configuration -> task space: eqs. (3), (4)


def g(phi: ArrayLike) -> FloatArray:
    """``(1 - cos phi) / phi``, exact and finite at 0 (value 0, slope 1/2)."""
    phi = np.asarray(phi, dtype=np.float64)
    return 0.5 * phi * np.sinc(phi / (2.0 * np.pi)) ** 2


def g_prime(phi: ArrayLike) -> FloatArray:
    """Derivative of :func:`g`: ``sin(phi)/phi - (1 - cos phi)/phi^2``, in sinc form (1/2 at 0)."""
    phi = np.asarray(phi, dtype=np.float64)
    return np.sinc(phi / np.pi) - 0.5 * np.sinc(phi / (2.0 * np.pi)) ** 2


def centre_line_point(theta: ArrayLike, phi: ArrayLike, xi: ArrayLike, length: float) -> FloatArray:
    """Eq. (4): the point at fraction ``xi`` of the centre line in the module's base frame, ``(..., 3)`` m.

    ``x = (L / phi) cos(theta) (1 - cos(xi phi))``, ``y = ... sin(theta) ...``, ``z = (L / phi) sin(xi phi)``,
    written as ``L xi g(xi phi)`` and ``L xi sinc(xi phi)`` so that a straight module (phi = 0) gives
    ``(0, 0, xi L)`` with no special case.
    """
    theta = np.asarray(theta, dtype=np.float64)
    a = np.asarray(xi, dtype=np.float64) * np.asarray(phi, dtype=np.float64)
    arc = length * np.asarray(xi, dtype=np.float64)
    radial = arc * g(a)
    z = arc * np.sinc(a / np.pi)
    x, y, z = np.broadcast_arrays(radial * np.cos(theta), radial * np.sin(theta), z)
    return np.stack([x, y, z], axis=-1)


def transform(theta: ArrayLike, phi: ArrayLike, xi: ArrayLike, length: float) -> FloatArray:
    """Eq. (3): the homogeneous transform ``T(q, xi)`` base -> point, shape ``(..., 4, 4)``.

    ``T = R_Z(theta) P_X(L/phi) R_Y(xi phi) P_X(-L/phi) R_Z(-theta)``; its rotation is
    ``R_Z(theta) R_Y(xi phi) R_Z(-theta)`` and its translation is eq. (4), both finite at phi = 0.
    """
    theta = np.asarray(theta, dtype=np.float64)
    a = np.asarray(xi, dtype=np.float64) * np.asarray(phi, dtype=np.float64)
    theta, a = np.broadcast_arrays(theta, a)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(a), np.sin(a)
    v = 1.0 - ca
    out = np.zeros((*theta.shape, 4, 4))
    # R_Z(t) R_Y(a) R_Z(-t): rotation by a about the axis (-sin t, cos t, 0).
    out[..., 0, 0] = 1.0 - v * ct * ct
    out[..., 0, 1] = -v * ct * st
    out[..., 0, 2] = sa * ct
    out[..., 1, 0] = -v * ct * st
    out[..., 1, 1] = 1.0 - v * st * st
    out[..., 1, 2] = sa * st
    out[..., 2, 0] = -sa * ct
    out[..., 2, 1] = -sa * st
    out[..., 2, 2] = ca
    out[..., :3, 3] = centre_line_point(theta, phi, xi, length)
    out[..., 3, 3] = 1.0
    return out


# ---------------------------------------------------------------------------------------------------
# task -> configuration space: eq. (5)
#
# Eq. (5b) asks for phi with g(phi) = s, s = sqrt(x^2 + y^2) / L. The paper solves it with an optimiser;
# we use a fixed-cost solver: a Chebyshev interpolant of the inverse in the variable
# u = sqrt(1 - s / G_MAX), in which phi(u) is analytic on the whole range [0, 1] (the square root absorbs
# the fold of g at PHI_MAX), followed by a fixed number of Newton steps on g(phi) = s.

_CHEB_DEGREE: Final = 12
_NEWTON_STEPS: Final = 1
"""Newton steps after the interpolant: one takes ~3e-9 rad to rounding (g_inverse_scalar writes it out)."""
_SERIES_LIMIT: Final = 1e-3
"""Below this s, phi = 2 s (1 + s^2 / 3 + 13 s^4 / 45) (the inverted Taylor series of g; the next term,
0.658 s^7, is below 1e-21 there) replaces the interpolant, which is only absolutely accurate (~1e-16 rad)
and would lose the relative accuracy of tiny bends (phi = 1e-300 must not come back as 0)."""
_NEWTON_MIN_SLOPE: Final = 1e-7
"""Below this g'(phi) (within about 3.4e-7 rad of PHI_MAX) the Newton step is skipped: its error from
the rounding of g, about eps / g', would exceed the interpolant's own error there."""


def _phi_of_u_by_bisection(u: FloatArray) -> FloatArray:
    """phi on [0, PHI_MAX] with sqrt(1 - g(phi)/G_MAX) = u, by vectorised bisection (set-up only).

    Bisection on a rounded g determines phi only to about eps / g'(phi); at u = 0 (the fold, g' = 0)
    that would be sqrt(eps), so the fold itself is pinned to PHI_MAX, which is known to the last bit.
    """
    target = G_MAX * (1.0 - u * u)
    lo = np.zeros_like(u)
    hi = np.full_like(u, PHI_MAX)
    for _ in range(64):  # 2.3 / 2**64 is far below one ulp
        mid = 0.5 * (lo + hi)
        below = g(mid) < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return np.where(u == 0.0, PHI_MAX, 0.5 * (lo + hi))


def _chebyshev_coefficients(degree: int) -> FloatArray:
    """Coefficients of the degree-``degree`` Chebyshev interpolant of phi(u) on u in [0, 1].

    Chebyshev-Lobatto nodes (the extrema, which include both ends) make the interpolant exact at
    u = 0 (phi = PHI_MAX) and u = 1 (phi = 0). The end at the fold matters: there g' -> 0, Newton
    cannot improve the value, and the interpolant alone has to be right.
    """
    nodes = np.cos(np.pi * np.arange(degree + 1) / degree)  # on [-1, 1], both ends included
    u = 0.5 * (nodes + 1.0)  # on [0, 1]
    return np.asarray(np.polynomial.chebyshev.chebfit(nodes, _phi_of_u_by_bisection(u), degree), dtype=np.float64)


def _power_coefficients(degree: int) -> tuple[float, ...]:
    """The interpolant as a polynomial in u, highest power first (for Horner's rule).

    Evaluating in the power basis costs half of Clenshaw's operations; it is safe here because the
    coefficients are small (their absolute sum is about 14, so rounding adds a few 1e-15 rad, which the
    Newton step removes) and, at the fold u = 0, the value is the constant term alone: PHI_MAX.
    """
    series = np.polynomial.chebyshev.Chebyshev(_chebyshev_coefficients(degree), domain=[0.0, 1.0])
    coefficients = series.convert(kind=np.polynomial.Polynomial, domain=[0.0, 1.0], window=[0.0, 1.0]).coef
    coefficients[0] = PHI_MAX  # what the Lobatto interpolant is at u = 0, without the conversion's rounding
    return tuple(float(c) for c in coefficients[::-1])


_HORNER: Final = _power_coefficients(_CHEB_DEGREE)
assert len(_HORNER) == 13, "g_inverse_scalar writes out Horner's rule for degree 12"


def g_inverse(s: ArrayLike, *, saturate: bool = False) -> FloatArray:
    """Eq. (5b): the bending angle phi in [0, PHI_MAX] (rad) with ``(1 - cos phi) / phi = s``.

    Vectorised, fixed cost: a degree-12 polynomial interpolant of phi(u), u = sqrt(1 - s / G_MAX), at
    Chebyshev-Lobatto nodes (about 3e-9 rad on its own, exact at both ends; evaluated by Horner's rule),
    then one Newton step on g(phi) = s; for s < 1e-3
    the inverted Taylor series instead, so that tiny bends keep their relative accuracy.

    Accuracy (tests/test_module_kinematics.py, against a 50-digit oracle): within a small multiple of
    the conditioning limit ``eps * s / g'(phi)`` everywhere, i.e. a few ulp for phi up to about 2,
    better than 1e-12 rad for phi <= PHI_MAX - 1e-3 (g' >= 3e-4, a tip more than about 40 nm inside
    the rim for L = 0.24 m), and no better than about 1e-9 rad in the last 1e-6 rad before PHI_MAX.
    That loss is the problem's, not the solver's: g' -> 0 at the fold, so one rounding of s moves the
    exact solution by ulp(s) / g'(phi).

    ``s > G_MAX`` is unreachable: :class:`UnreachableError` unless ``saturate``, which returns PHI_MAX
    for those entries. ``s < 0`` or NaN is always a ``ValueError``.
    """
    ratio = np.asarray(s, dtype=np.float64)
    if np.any(~(ratio >= 0.0)):
        raise ValueError(f"g_inverse: s must be >= 0 and not NaN, got {ratio[~(ratio >= 0.0)].ravel()[:3]}")
    if not saturate and np.any(ratio > G_MAX):
        raise UnreachableError(
            f"target {float(np.max(ratio)):.6g} L off the module axis; the workspace ends at {G_MAX:.6f} L"
        )
    ratio = np.minimum(ratio, G_MAX)
    u = np.sqrt(1.0 - ratio / G_MAX)
    phi = np.full_like(u, _HORNER[0])
    for c in _HORNER[1:]:  # Horner's rule, in place
        phi *= u
        phi += c
    for _ in range(_NEWTON_STEPS):
        # Newton on g(phi) = s with g = h sinc(h)^2 and g' = cos(h) sinc(h) - sinc(h)^2 / 2, h = phi / 2,
        # from one sin/cos pair. h is kept away from 0 (those entries take the series below). The step
        # is skipped where g is flat (within ~3e-7 rad of PHI_MAX): there the interpolant, exact at the
        # fold, is already as good as the data allow.
        h = np.maximum(0.5 * phi, 0.25 * _SERIES_LIMIT)
        sinc_h = np.sin(h) / h
        slope = np.cos(h) * sinc_h - 0.5 * sinc_h * sinc_h
        safe = slope > _NEWTON_MIN_SLOPE
        phi -= np.where(safe, (h * sinc_h * sinc_h - ratio) / np.where(safe, slope, 1.0), 0.0)
    s2 = ratio * ratio
    phi = np.where(ratio < _SERIES_LIMIT, 2.0 * ratio * (1.0 + s2 * (1.0 / 3.0 + s2 * (13.0 / 45.0))), phi)
    result: FloatArray = np.clip(phi, 0.0, PHI_MAX)
    return result


def tip_inverse(x: ArrayLike, y: ArrayLike, length: float, *, saturate: bool = False) -> tuple[FloatArray, FloatArray]:
    """Eq. (5): ``(theta, phi)`` (rad) that put the tip over ``(x, y)`` (m) in the module's base frame.

    (5a) ``theta = atan2(y, x)`` (0 on the axis); (5b) phi from :func:`g_inverse`. The tip's z follows
    from eq. (4c): a module of fixed length reaches a surface, not a volume.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    theta = np.arctan2(ya, xa)
    phi = g_inverse(np.hypot(xa, ya) / length, saturate=saturate)
    return theta, phi


# ---------------------------------------------------------------------------------------------------
# scalar versions for the control path (same mathematics; see the module docstring)


def g_scalar(phi: float) -> float:
    """:func:`g` for one float."""
    h = 0.5 * phi
    if h == 0.0:
        return 0.0
    sinc_h = math.sin(h) / h
    return h * sinc_h * sinc_h


def g_inverse_scalar(s: float, *, saturate: bool = False) -> float:
    """:func:`g_inverse` for one float: same algorithm, no NumPy overhead."""
    if not s >= 0.0:
        raise ValueError(f"g_inverse: s must be >= 0 and not NaN, got {s!r}")
    if s > G_MAX:
        if not saturate:
            raise UnreachableError(f"target {s:.6g} L off the module axis; the workspace ends at {G_MAX:.6f} L")
        s = G_MAX
    if s < _SERIES_LIMIT:
        s2 = s * s
        return 2.0 * s * (1.0 + s2 * (1.0 / 3.0 + s2 * (13.0 / 45.0)))
    u = math.sqrt(1.0 - s / G_MAX)
    # Horner's rule written out (a loop costs twice as much in CPython; this is the control path)
    c12, c11, c10, c9, c8, c7, c6, c5, c4, c3, c2, c1, c0 = _HORNER
    phi = c12 * u + c11
    phi = ((((phi * u + c10) * u + c9) * u + c8) * u + c7) * u + c6
    phi = (((((phi * u + c5) * u + c4) * u + c3) * u + c2) * u + c1) * u + c0
    # one Newton step, as in g_inverse
    h = 0.5 * phi
    sinc_h = math.sin(h) / h
    slope = math.cos(h) * sinc_h - 0.5 * sinc_h * sinc_h  # g'(phi) = sinc(phi) - sinc(phi/2)^2 / 2
    if slope > _NEWTON_MIN_SLOPE:
        phi -= (h * sinc_h * sinc_h - s) / slope
    return PHI_MAX if phi > PHI_MAX else (phi if phi > 0.0 else 0.0)


def pma_lengths_scalar(theta: float, phi: float, radius: float) -> tuple[float, float, float]:
    """:func:`pma_lengths` for one module, as a tuple ``(l1, l2, l3)`` in m."""
    amplitude = -radius * phi
    # cos(2pi/3 - t) and cos(4pi/3 - t) from cos t, sin t: one sin/cos pair instead of two cosines.
    c, s = math.cos(theta), math.sin(theta)
    l2 = amplitude * (-0.5 * c + 0.5 * _SQRT3 * s)
    l3 = amplitude * (-0.5 * c - 0.5 * _SQRT3 * s)
    return -(l2 + l3), l2, l3
