"""The worlds the simulated robot crawls in, as MJCF fragments.

- ``carpet``: a flat floor with a random, high-contrast carpet texture (block matching needs texture).
- ``obstacle_course``: the paper's teleoperation course (Fig. 10, Fig. 11): three textured obstacles on the
  carpet and a gap between two walls narrower than the robot's footprint.
- ``ledge``: an elevated floor with an edge to fall from onto the carpet below (the topple test, Fig. 9).
- ``rough``: uneven carpet, smooth random bumps (the uneven ground Sec. IV-D names as what tips a fast crawl).

Every world spawns the robot with its {O_R} X axis along the world's +X. Environment geoms are in collision
group 2 (``contype=2, conaffinity=1``) and the robot's in group 1, so the robot touches the world but never
itself (limb-limb contacts would need a model of the soft shells that this simulation does not have).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np

from robot_edge.sim.config import WORLD_NAMES, SimConfig

ENV_COLLISION: Final = 'class="env" contype="2" conaffinity="1"'
"""Default class (its friction is the configured ground friction) and collision bits of every environment
geom (the robot's are contype=1, conaffinity=2)."""

_ASSETS: Final = """
    <texture name="carpet" type="2d" builtin="flat" rgb1="0.40 0.34 0.28" mark="random" random="0.45"
             markrgb="0.85 0.80 0.70" width="1024" height="1024"/>
    <material name="carpet" texture="carpet" texrepeat="0.5 0.5" texuniform="true" reflectance="0"/>
    <texture name="crate" type="2d" builtin="flat" rgb1="0.70 0.50 0.22" mark="random" random="0.4"
             markrgb="0.15 0.08 0.02" width="512" height="512"/>
    <material name="crate" texture="crate" texrepeat="1 1" texuniform="true"/>
    <texture name="wall" type="2d" builtin="flat" rgb1="0.45 0.52 0.65" mark="random" random="0.4"
             markrgb="0.95 0.95 1.0" width="512" height="512"/>
    <material name="wall" texture="wall" texrepeat="1 1" texuniform="true"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.80" rgb2="0.15 0.15 0.20"
             width="256" height="256"/>
"""
"""Random-dot textures (about 2 mm dots on the floor, 2 mm on obstacles): block matching needs texture,
and unlike a checkerboard a random pattern has no period for the matcher to alias on."""


@dataclass(frozen=True)
class World:
    """One world: its MJCF fragments and where the robot starts."""

    name: str
    assets: str
    """MJCF put inside ``<asset>``."""
    bodies: str
    """MJCF put inside ``<worldbody>`` (lights, floors, obstacles)."""
    spawn_xy: tuple[float, float]
    """m. Where the robot's centre starts, in world coordinates."""
    floor_height: float
    """m. Height of the surface the robot starts on."""
    description: str


def _floor(extra: str = "", z: float = 0.0) -> str:
    """Lights, the carpet plane at height ``z`` (m) and ``extra`` geoms."""
    return (
        '    <light name="sun" pos="0 0 4" dir="0.2 0.1 -1" directional="true" diffuse="0.8 0.8 0.8" '
        'castshadow="false"/>\n'
        '    <light name="fill" pos="0 0 3" dir="0 0 -1" directional="true" diffuse="0.3 0.3 0.3" '
        'castshadow="false"/>\n'
        f'    <geom name="floor" type="plane" size="20 20 0.1" pos="0 0 {z:.6f}" material="carpet" {ENV_COLLISION}/>\n'
        + extra
    )


def _box(name: str, pos: tuple[float, float, float], half: tuple[float, float, float], material: str) -> str:
    p = " ".join(f"{v:.4f}" for v in pos)
    s = " ".join(f"{v:.4f}" for v in half)
    return f'    <geom name="{name}" type="box" pos="{p}" size="{s}" material="{material}" {ENV_COLLISION}/>\n'


def carpet() -> World:
    """A flat carpeted floor."""
    return World("carpet", _ASSETS, _floor(), (0.0, 0.0), 0.0, "flat carpet")


def obstacle_course(gap_width: float = 0.30) -> World:
    """Three obstacles and a gap narrower than the robot (Fig. 10, Fig. 11).

    The robot's ground-limb tips span about 0.39 m side to side (Limb3 to Limb4) plus their 40 mm
    diameter; ``gap_width`` (m, default 0.30) between the two walls ahead is narrower, so the robot must
    squeeze through with its limbs deforming, as in Fig. 10.
    """
    wall_half_len, wall_half_thick, wall_half_h = 0.15, 0.05, 0.08
    gap_x = 0.9
    y_off = gap_width / 2.0 + wall_half_thick
    extra = (
        _box("obstacle1", (0.55, 0.45, 0.10), (0.10, 0.10, 0.10), "crate")
        + _box("obstacle2", (1.40, -0.45, 0.12), (0.12, 0.12, 0.12), "crate")
        + _box("obstacle3", (1.75, 0.35, 0.08), (0.08, 0.15, 0.08), "crate")
        + _box("gap_left", (gap_x, y_off, wall_half_h), (wall_half_len, wall_half_thick, wall_half_h), "wall")
        + _box("gap_right", (gap_x, -y_off, wall_half_h), (wall_half_len, wall_half_thick, wall_half_h), "wall")
    )
    return World(
        "obstacle_course",
        _ASSETS,
        _floor(extra),
        (0.0, 0.0),
        0.0,
        f"three obstacles and a {gap_width * 1000:.0f} mm gap at x = {gap_x} m",
    )


def ledge(height: float = 0.25, edge_x: float = 0.16) -> World:
    """An elevated floor ``height`` m high whose edge is ``edge_x`` m ahead of the robot's centre (Fig. 9).

    The platform spans x in [-1.5, edge_x]; the carpet below continues beyond the edge. With the default
    the robot starts at the brink: Limb2 (0.23 m long in plan) reaches out over the edge and rests on it,
    the centre of mass is still 160 mm behind it, and a few gait cycles forward take it over.
    """
    half_len = (edge_x + 1.5) / 2.0
    extra = _box("platform", (edge_x - half_len, 0.0, height / 2.0), (half_len, 1.0, height / 2.0), "crate")
    return World("ledge", _ASSETS, _floor(extra), (0.0, 0.0), height, f"{height * 1000:.0f} mm ledge at x = {edge_x} m")


ROUGH_HALF_SIZE: Final = 1.5
"""m. The rough world's terrain spans x, y in [-1.5, 1.5] around the spawn point: room for minutes of crawling at
the robot's 5-50 mm/s, and every sample is a triangle pair the software renderer draws for each camera frame."""
ROUGH_GRID: Final = 151
"""Heightfield samples per side: a 20 mm grid, fine enough for the 40 mm limbs and the bumps' 80 mm scale."""
ROUGH_FLAT_RADIUS: Final = (0.15, 0.40)
"""m. The terrain is flat at the start level within the first radius of the spawn point and reaches its full
height at the second, so the robot starts standing level."""


def rough_elevation(height: float, seed: int, correlation: float = 0.08) -> np.ndarray:
    """Heights (m) of the rough world on its ``ROUGH_GRID`` square grid, rows along +Y, relative to the start.

    White noise low-passed by a Gaussian of ``correlation`` m (bumps about that wide), scaled to span
    ``height`` m peak to peak about the start level (so +-height/2), and faded to 0 near the spawn point.
    Reproducible from ``seed``.
    """
    n, half = ROUGH_GRID, ROUGH_HALF_SIZE
    noise = np.random.default_rng(seed).standard_normal((n, n))
    k = np.fft.fftfreq(n, d=2.0 * half / (n - 1))  # cycles per metre
    kx, ky = np.meshgrid(k, k)
    smooth = np.real(np.fft.ifft2(np.fft.fft2(noise) * np.exp(-((math.pi * correlation) ** 2) * (kx**2 + ky**2))))
    smooth -= 0.5 * (smooth.max() + smooth.min())
    smooth *= height / (smooth.max() - smooth.min())
    x = np.linspace(-half, half, n)
    r = np.hypot(*np.meshgrid(x, x))
    inner, outer = ROUGH_FLAT_RADIUS
    fade = np.clip((r - inner) / (outer - inner), 0.0, 1.0)
    out: np.ndarray = smooth * fade * fade * (3.0 - 2.0 * fade)  # smoothstep: no kink at the flat patch's rim
    return out


def rough(height: float = 0.03, seed: int = 0) -> World:
    """Uneven carpet: smooth random bumps ``height`` m peak to peak, about 80 mm across (Sec. IV-D).

    A MuJoCo heightfield over 3 m x 3 m centred on the spawn point, flat where the robot starts. The flat
    carpet plane lies just under the terrain's lowest point, so beyond the terrain's edge (1.5 m out) the floor
    steps down by about ``height / 2``.
    """
    if not (math.isfinite(height) and 0.0 < height <= 0.2):
        raise ValueError(f"rough world: height = {height!r} m, expected 0 < height <= 0.2")
    z = rough_elevation(height, seed)
    low = float(z.min())
    span = float(z.max()) - low
    # MuJoCo scales the (normalised) samples to [0, size_z] and lifts them by the geom's z: size_z = span and
    # pos z = low put every sample back at its height relative to the start level. The elevation attribute
    # lists its rows from +Y to -Y, hence the flip.
    samples = " ".join(f"{v:.5f}" for v in np.flipud((z - low) / span).ravel())
    half = ROUGH_HALF_SIZE
    assets = _ASSETS + (
        f'    <hfield name="bumps" nrow="{ROUGH_GRID}" ncol="{ROUGH_GRID}" size="{half} {half} {span:.6f} 0.02" '
        f'elevation="{samples}"/>\n'
    )
    terrain = (
        f'    <geom name="terrain" type="hfield" hfield="bumps" pos="0 0 {low:.6f}" material="carpet" '
        f"{ENV_COLLISION}/>\n"
    )
    return World(
        "rough",
        assets,
        _floor(terrain, z=low - 0.001),
        (0.0, 0.0),
        0.0,
        f"uneven carpet, bumps {height * 1000:.0f} mm peak to peak (seed {seed})",
    )


def build_world(name: str, config: SimConfig | None = None) -> World:
    """The world called ``name`` (one of :data:`robot_edge.sim.config.WORLD_NAMES`).

    ``config`` supplies the rough world's ``terrain_height`` and ``terrain_seed`` (defaults otherwise).
    """
    cfg = config if config is not None else SimConfig()
    builders: dict[str, Callable[[], World]] = {
        "carpet": carpet,
        "obstacle_course": obstacle_course,
        "ledge": ledge,
        "rough": lambda: rough(cfg.terrain_height, cfg.terrain_seed),
    }
    if name not in builders:
        raise ValueError(f"unknown world {name!r}; known worlds: {', '.join(WORLD_NAMES)}")
    return builders[name]()
