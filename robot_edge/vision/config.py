"""Configuration of the vision pipeline: the ``[vision]`` table of the robot's TOML file.

Defaults are the paper's (Sec. V-C, V-D: block matching with a block size of 21, 60 mm baseline, 2 mm lens)
where it gives values, and otherwise OpenCV's usual values with the reason in the field's comment.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from common.config import ConfigError, check_int, check_range, dataclass_from_mapping
from common.mapcodec import MAX_DOWNSAMPLE, SCALES, Codec
from robot_edge.vision.calibration import NOMINAL_SENSOR_WIDTH_MM, PAPER_BASELINE_M, PAPER_FOCAL_MM

MATCHERS: Final = ("bm", "sgbm", "bm_dense")
"""``vision.matcher`` values: the paper's block matcher, semi-global matching, block matching with holes
filled (coarse-scale matches, then row-wise fill between valid neighbours)."""
SGBM_MODES: Final = {"sgbm": 0, "hh": 1, "3way": 2, "hh4": 3}
"""``vision.sgbm_mode`` -> cv2.STEREO_SGBM_MODE_* value (SGBM = 0, HH = 1, SGBM_3WAY = 2, HH4 = 3)."""


@dataclass(frozen=True)
class VisionConfig:
    """The ``[vision]`` table. Every field is a key of that table."""

    enabled: bool = True
    """Run the vision worker at all."""
    calibration: str | None = None
    """Path of the stereo calibration file (docs/vision.md; written by ``tetra calibrate`` or the simulation).
    None or a missing file: the nominal camera of the paper, with a warning in the status."""
    matcher: str = "bm"
    """One of :data:`MATCHERS`. "bm" is the paper's (Sec. V-D)."""
    block_size: int = 21
    """px, odd. StereoBM block size: 21, "found to be the best" (Sec. V-D)."""
    num_disparities: int = 64
    """Disparities searched, a multiple of 16. 64 px at f = 178 px, B = 60 mm reaches down to 0.17 m."""
    min_disparity: int = 0
    """px. Smallest disparity searched (0: objects at infinity)."""
    texture_threshold: int = 10
    """StereoBM: minimum texture (sum of |x-derivative| over the block) for a match; OpenCV's default."""
    uniqueness_ratio: int = 15
    """%. Margin by which the best match must beat the second best (OpenCV's default for StereoBM). It halves the
    wrong matches on the synthetic scenes (1.8 % of pixels instead of 4.1 %) and costs about a third of StereoBM's
    time; 0 switches it off (docs/benchmarks.md)."""
    prefilter_cap: int = 31
    """Clip of the pre-filtered image (OpenCV's default for BM; also used by SGBM)."""
    speckle_window_size: int = 50
    """px. Largest connected blob of similar disparity treated as noise and invalidated (0: off).
    Speckles would otherwise look like small near obstacles."""
    speckle_range: int = 2
    """px. Disparity variation within a blob for the speckle filter (OpenCV: 1 or 2 is good)."""
    disp12_max_diff: int = 1
    """px. Largest left-right consistency difference (-1: check off). Rejects occlusion mismatches."""
    sgbm_block_size: int = 5
    """px, odd. StereoSGBM block size (SGBM works with small blocks; 3-7 is usual)."""
    sgbm_mode: str = "3way"
    """One of :data:`SGBM_MODES`. "3way" is the fastest of OpenCV's SGBM variants."""
    dense_max_gap: int = 80
    """px. bm_dense: longest run of invalid pixels in a row that is filled from its two valid ends."""
    window: tuple[float, float, float, float] = (0.25, 0.75, 0.15, 0.85)
    """Forward window for the nearest obstacle, as fractions of the eye image: (x0, x1, y0, y1)."""
    nearest_min_pixels: int = 150
    """px. The nearest obstacle is the nearest distance at or within which at least this many window pixels
    lie, so that a few wrong matches never raise a false alarm (150 px is a 12x12 blob)."""
    codec: str = "zstd"
    """Map codec, a :class:`common.mapcodec.Codec` name in lower case. zstd at quarter-pixel scale is the
    smallest that encodes and decodes well under 1 ms on the robot PC (bench/bench_codec.py, docs/benchmarks.md);
    "rvl_zstd" is the smallest at the exact 1/16 px scale."""
    map_scale: int = 4
    """Disparity resolution of the published map, codes per px (16, 8, 4, 2, 1). 16 carries OpenCV's 1/16 px
    exactly; 4 (quarter pixel, finer than block matching's real precision) makes maps about 3x smaller
    (about 6 kB instead of 18 kB at 320x240), which the <= 16 kB per map budget needs."""
    downsample: int = 1
    """Map downsampling factor for thin links (1: full resolution; each k x k block keeps its nearest value)."""
    zstd_level: int = 1
    """zstd level of the map codec (1 is fastest; higher levels gain little on disparity maps)."""
    match_bands: int = 2
    """StereoBM (``bm``, ``bm_dense``) in this many horizontal bands computed on parallel threads, each also
    remapping its own rows (1: one call on the whole image). The map is identical to one call (tested). On the
    2-core robot PC two bands take the pipeline from 7.8 to 6.4 ms per frame and leave the control loop's
    timing as it was; when another process already fills the second core they cost about 10 % instead
    (docs/benchmarks.md), so a robot PC with one free core less sets 1."""
    num_threads: int = 1
    """cv2.setNumThreads for the whole process when the worker starts: 0 or 1 run OpenCV sequentially, -1
    restores OpenCV's default (all cores). 1 leaves the robot PC's other core to the control loop; StereoBM at
    320x240 gains little from a second thread anyway (docs/benchmarks.md)."""
    read_timeout: float = 0.5
    """s. How long the worker waits for a frame before it reports the camera as stalled and waits again."""
    nominal_baseline_m: float = PAPER_BASELINE_M
    """m. Baseline assumed without a calibration file (Sec. V-C: 60 mm)."""
    nominal_focal_mm: float = PAPER_FOCAL_MM
    """mm. Focal length assumed without a calibration file (Sec. V-C: 2 mm)."""
    nominal_sensor_width_mm: float = NOMINAL_SENSOR_WIDTH_MM
    """mm. Sensor width that turns the nominal focal length into pixels (not in the paper; see
    :data:`robot_edge.vision.calibration.NOMINAL_SENSOR_WIDTH_MM`)."""

    def __post_init__(self) -> None:
        if self.matcher not in MATCHERS:
            raise ConfigError(f"vision.matcher = {self.matcher!r}: allowed values are {', '.join(MATCHERS)}")
        if self.sgbm_mode not in SGBM_MODES:
            raise ConfigError(f"vision.sgbm_mode = {self.sgbm_mode!r}: allowed values are {', '.join(SGBM_MODES)}")
        for key in ("enabled",):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"vision.{key} = {getattr(self, key)!r}: expected true or false")
        if self.calibration is not None and not isinstance(self.calibration, str):
            raise ConfigError(f"vision.calibration = {self.calibration!r}: expected a path string")
        check_int("vision.block_size", self.block_size, 5, 255)
        if self.block_size % 2 == 0:
            raise ConfigError(f"vision.block_size = {self.block_size}: must be odd")
        check_int("vision.sgbm_block_size", self.sgbm_block_size, 1, 31)
        if self.sgbm_block_size % 2 == 0:
            raise ConfigError(f"vision.sgbm_block_size = {self.sgbm_block_size}: must be odd")
        check_int("vision.num_disparities", self.num_disparities, 16, 1024)
        if self.num_disparities % 16:
            raise ConfigError(f"vision.num_disparities = {self.num_disparities}: must be a multiple of 16")
        check_int("vision.min_disparity", self.min_disparity, -256, 256)
        check_int("vision.texture_threshold", self.texture_threshold, 0, 10000)
        check_int("vision.uniqueness_ratio", self.uniqueness_ratio, 0, 100)
        check_int("vision.prefilter_cap", self.prefilter_cap, 1, 63)
        check_int("vision.speckle_window_size", self.speckle_window_size, 0, 10000)
        check_int("vision.speckle_range", self.speckle_range, 0, 64)
        check_int("vision.disp12_max_diff", self.disp12_max_diff, -1, 64)
        check_int("vision.dense_max_gap", self.dense_max_gap, 1, 4096)
        check_int("vision.nearest_min_pixels", self.nearest_min_pixels, 1, 1_000_000)
        check_int("vision.downsample", self.downsample, 1, MAX_DOWNSAMPLE)
        check_int("vision.zstd_level", self.zstd_level, 1, 22)
        if self.map_scale not in SCALES:
            raise ConfigError(f"vision.map_scale = {self.map_scale!r}: allowed values are {SCALES}")
        check_int("vision.num_threads", self.num_threads, -1, 64)
        check_int("vision.match_bands", self.match_bands, 1, 16)
        if not isinstance(self.window, tuple) or len(self.window) != 4:
            raise ConfigError(f"vision.window = {self.window!r}: expected [x0, x1, y0, y1] fractions")
        for v in self.window:
            check_range("vision.window", v, 0.0, 1.0)
        x0, x1, y0, y1 = self.window
        if not (x0 < x1 and y0 < y1):
            raise ConfigError(f"vision.window = {list(self.window)}: need x0 < x1 and y0 < y1")
        try:
            Codec[self.codec.upper()]
        except (KeyError, AttributeError):
            names = ", ".join(c.name.lower() for c in Codec)
            raise ConfigError(f"vision.codec = {self.codec!r}: allowed values are {names}") from None
        check_range("vision.read_timeout", self.read_timeout, 0.0, 60.0, lo_open=True)
        check_range("vision.nominal_baseline_m", self.nominal_baseline_m, 0.0, 10.0, lo_open=True)
        check_range("vision.nominal_focal_mm", self.nominal_focal_mm, 0.0, 1000.0, lo_open=True)
        check_range("vision.nominal_sensor_width_mm", self.nominal_sensor_width_mm, 0.0, 1000.0, lo_open=True)

    @property
    def codec_id(self) -> Codec:
        """The :class:`Codec` named by :attr:`codec`."""
        return Codec[self.codec.upper()]

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None) -> VisionConfig:
        """Build from the parsed ``[vision]`` table; unknown keys are errors (a typo never falls back)."""
        if data is None:
            return cls()
        return dataclass_from_mapping(cls, data, "vision.")


