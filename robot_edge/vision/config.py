"""Configuration of the vision pipeline: the ``[vision]`` table of the robot's TOML file.

Defaults are the paper's (Sec. V-C, V-D: block matching with a block size of 21, 60 mm baseline, 2 mm lens)
where it gives values, and otherwise OpenCV's usual values with the reason in the field's comment.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Final, Literal

from common.config import ConfigError, Section, between, decode
from common.mapcodec import MAX_DOWNSAMPLE, MAX_OBSTACLES, Codec
from robot_edge.vision.calibration import NOMINAL_SENSOR_WIDTH_MM, PAPER_BASELINE_M, PAPER_FOCAL_MM

Matcher = Literal["bm", "sgbm", "bm_dense"]
"""The accepted spellings; "bm_dense" only to be refused by name (it was removed)."""
MATCHERS: Final = ("bm", "sgbm")
"""``vision.matcher`` values: the paper's block matcher, semi-global matching. (``bm_dense``, block matching with
its holes filled, was removed: SGBM is denser and has fewer wrong matches; docs/vision.md.)"""
SgbmMode = Literal["sgbm", "hh", "3way", "hh4"]
SGBM_MODES: Final = {"sgbm": 0, "hh": 1, "3way": 2, "hh4": 3}
"""``vision.sgbm_mode`` -> cv2.STEREO_SGBM_MODE_* value (SGBM = 0, HH = 1, SGBM_3WAY = 2, HH4 = 3)."""


Fraction = Annotated[float, between(0.0, 1.0)]

if TYPE_CHECKING:
    CodecName = str
else:
    CodecName = Literal[tuple(c.name.lower() for c in Codec)]
"""``vision.codec`` values: the :class:`common.mapcodec.Codec` names in lower case."""


class VisionConfig(Section, frozen=True):
    """The ``[vision]`` table. Every field is a key of that table."""

    SECTION: ClassVar[str] = "vision"

    enabled: bool = True
    """Run the vision worker at all."""
    calibration: str | None = None
    """Path of the stereo calibration file (docs/vision.md; written by ``tetra calibrate`` or the simulation).
    None or a missing file: the nominal camera of the paper, with a warning in the status."""
    matcher: Matcher = "bm"
    """One of :data:`MATCHERS`. "bm" is the paper's (Sec. V-D)."""
    block_size: Annotated[int, between(5, 255, "px")] = 21
    """px, odd. StereoBM block size: 21, "found to be the best" (Sec. V-D)."""
    num_disparities: Annotated[int, between(16, 1024, "px")] = 64
    """Disparities searched, a multiple of 16. 64 px at f = 178 px, B = 60 mm reaches down to 0.17 m."""
    min_disparity: Annotated[int, between(-256, 256, "px")] = 0
    """px. Smallest disparity searched (0: objects at infinity)."""
    texture_threshold: Annotated[int, between(0, 10000)] = 10
    """StereoBM: minimum texture (sum of |x-derivative| over the block) for a match; OpenCV's default."""
    uniqueness_ratio: Annotated[int, between(0, 100, "%")] = 15
    """%. Margin by which the best match must beat the second best (OpenCV's default for StereoBM). It halves the
    wrong matches on the synthetic scenes (1.8 % of pixels instead of 4.1 %) and costs about a third of StereoBM's
    time; 0 switches it off (docs/benchmarks.md)."""
    prefilter_cap: Annotated[int, between(1, 63)] = 31
    """Clip of the pre-filtered image (OpenCV's default for BM; also used by SGBM)."""
    speckle_window_size: Annotated[int, between(0, 10000, "px")] = 50
    """px. Largest connected blob of similar disparity treated as noise and invalidated (0: off).
    Speckles would otherwise look like small near obstacles."""
    speckle_range: Annotated[int, between(0, 64, "px")] = 2
    """px. Disparity variation within a blob for the speckle filter (OpenCV: 1 or 2 is good)."""
    disp12_max_diff: Annotated[int, between(-1, 64, "px")] = 1
    """px. Largest left-right consistency difference (-1: check off). Rejects occlusion mismatches."""
    sgbm_block_size: Annotated[int, between(1, 31, "px")] = 5
    """px, odd. StereoSGBM block size (SGBM works with small blocks; 3-7 is usual)."""
    sgbm_mode: SgbmMode = "3way"
    """One of :data:`SGBM_MODES`. "3way" is the fastest of OpenCV's SGBM variants."""
    window: tuple[Fraction, Fraction, Fraction, Fraction] = (0.25, 0.75, 0.15, 0.85)
    """Forward window for the nearest obstacle, as fractions of the eye image: (x0, x1, y0, y1)."""
    nearest_min_pixels: Annotated[int, between(1, 1_000_000, "px")] = 150
    """px. The nearest obstacle is the nearest distance at or within which at least this many window pixels
    lie, so that a few wrong matches never raise a false alarm (150 px is a 12x12 blob)."""
    codec: CodecName = "zstd"
    """Map codec, a :class:`common.mapcodec.Codec` name in lower case. zstd at quarter-pixel scale is the
    smallest that encodes and decodes well under 1 ms on the robot PC (bench/bench_codec.py, docs/benchmarks.md);
    "rvl_zstd" is the smallest at the exact 1/16 px scale."""
    map_scale: Literal[16, 8, 4, 2, 1] = 4
    """Disparity resolution of the published map, codes per px (16, 8, 4, 2, 1). 16 carries OpenCV's 1/16 px
    exactly; 4 (quarter pixel, finer than block matching's real precision) makes maps about 3x smaller
    (about 6 kB instead of 18 kB at 320x240), which the <= 16 kB per map budget needs."""
    downsample: Annotated[int, between(1, MAX_DOWNSAMPLE)] = 1
    """Map downsampling factor for thin links (1: full resolution; each k x k block keeps its nearest value)."""
    zstd_level: Annotated[int, between(1, 22)] = 1
    """zstd level of the map codec (1 is fastest; higher levels gain little on disparity maps)."""
    match_bands: Annotated[int, between(1, 16)] = 2
    """StereoBM (``bm``) in this many horizontal bands computed on parallel threads, each also
    remapping its own rows (1: one call on the whole image). The map is identical to one call (tested). On the
    2-core robot PC two bands take the pipeline from 7.8 to 6.4 ms per frame and leave the control loop's
    timing as it was; when another process already fills the second core they cost about 10 % instead
    (docs/benchmarks.md), so a robot PC with one free core less sets 1."""
    num_threads: Annotated[int, between(-1, 64)] = 1
    """cv2.setNumThreads for the whole process when the worker starts: 0 or 1 run OpenCV sequentially, -1
    restores OpenCV's default (all cores). 1 leaves the robot PC's other core to the control loop; StereoBM at
    320x240 gains little from a second thread anyway (docs/benchmarks.md)."""
    floor_removal: bool = True
    """Find the floor and report only what stands above it (robot_edge/vision/floor.py); false: the nearest
    surface in ``window``, floor included (the paper's behaviour)."""
    obstacle_min_height_m: Annotated[float, between(0.0, 2.0, "m", lo_open=True)] = 0.04
    """m. A surface counts as an obstacle when it stands higher than this above the floor. 4 cm: the floor's
    measured height scatters by about 1 cm within 1.5 m on the simulated carpet, and the robot steps over less."""
    obstacle_min_range_m: Annotated[float, between(0.0, 20.0, "m")] = 0.3
    """m. Nearer than this ground distance the camera sees the robot itself (Limb2's tip reaches 0.23 m ahead of
    the hub; at rest the nearest floor in view is 0.38 m ahead), never an obstacle."""
    obstacle_max_range_m: Annotated[float, between(0.0, 20.0, "m", lo_open=True)] = 1.5
    """m. Obstacles are looked for within this ground distance (beyond it a 1 px disparity error is several cm
    of height)."""
    obstacle_min_pixels: Annotated[int, between(4, 1_000_000, "px")] = 120
    """px (of the eye image). Smallest connected region that is an obstacle (smaller ones are matching noise)."""
    obstacles_published: Annotated[int, between(0, MAX_OBSTACLES)] = 4
    """How many of the nearest obstacles each map carries (at most 8)."""
    corridor_half_width_m: Annotated[float, between(0.0, 5.0, "m", lo_open=True)] = 0.22
    """m. Half the width of the robot's path: the ground limbs' tips span 0.39 m plus their 40 mm diameter."""
    ledge_drop_m: Annotated[float, between(0.0, 5.0, "m", lo_open=True)] = 0.05
    """m. Seen this far below the floor, the floor ahead has ended (a ledge, Fig. 9)."""
    ledge_lookahead_m: Annotated[float, between(0.0, 20.0, "m", lo_open=True)] = 1.0
    """m. How far ahead along the direction of travel a ledge is looked for."""
    floor_fit: bool = True
    """Correct the floor predicted from the camera's pose by a plane fitted to the map's floor pixels."""
    floor_max_correction_deg: Annotated[float, between(0.0, 45.0, "deg")] = 10.0
    """deg. A fitted floor tilted more than this from the predicted one is refused (a wall is not the floor)."""
    camera_tilt_deg: Annotated[float, between(-90.0, 90.0, "deg")] = 10.0
    """deg. Pitch of the camera's axis below the plane normal to Limb1's axis (the simulated mount's)."""
    camera_mount_height_m: Annotated[float, between(-1.0, 1.0, "m")] = 0.025
    """m. Camera centre beyond Limb1's tip along the limb's axis (the simulated mount's)."""
    read_timeout: Annotated[float, between(0.0, 60.0, "s", lo_open=True)] = 0.5
    """s. How long the worker waits for a frame before it reports the camera as stalled and waits again."""
    nominal_baseline_m: Annotated[float, between(0.0, 10.0, "m", lo_open=True)] = PAPER_BASELINE_M
    """m. Baseline assumed without a calibration file (Sec. V-C: 60 mm)."""
    nominal_focal_mm: Annotated[float, between(0.0, 1000.0, "mm", lo_open=True)] = PAPER_FOCAL_MM
    """mm. Focal length assumed without a calibration file (Sec. V-C: 2 mm)."""
    nominal_sensor_width_mm: Annotated[float, between(0.0, 1000.0, "mm", lo_open=True)] = NOMINAL_SENSOR_WIDTH_MM
    """mm. Sensor width that turns the nominal focal length into pixels (not in the paper; see
    :data:`robot_edge.vision.calibration.NOMINAL_SENSOR_WIDTH_MM`)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.matcher == "bm_dense":
            raise ConfigError('vision.matcher = "bm_dense" was removed (it doubled the wrong matches on real '
                              'texture): use "sgbm" for a denser map')  # fmt: skip
        for key in ("block_size", "sgbm_block_size"):
            if getattr(self, key) % 2 == 0:
                raise ConfigError(f"vision.{key} = {getattr(self, key)}: must be odd")
        if self.num_disparities % 16:
            raise ConfigError(f"vision.num_disparities = {self.num_disparities}: must be a multiple of 16")
        x0, x1, y0, y1 = self.window
        if not (x0 < x1 and y0 < y1):
            raise ConfigError(f"vision.window = {list(self.window)}: need x0 < x1 and y0 < y1")
        if not self.obstacle_min_range_m < self.obstacle_max_range_m:
            raise ConfigError(f"vision.obstacle_min_range_m = {self.obstacle_min_range_m}: must be below "
                              f"obstacle_max_range_m = {self.obstacle_max_range_m}")  # fmt: skip

    @property
    def codec_id(self) -> Codec:
        """The :class:`Codec` named by :attr:`codec`."""
        return Codec[self.codec.upper()]

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> VisionConfig:  # type: ignore[override]
        """Build from the parsed ``[vision]`` table; unknown keys are errors (a typo never falls back)."""
        if data is None:
            return cls()
        return decode(cls, data, where="vision")
