"""Rectification and disparity (Sec. V-D): maps computed once, StereoBM / StereoSGBM per frame.

As in OpenCV's samples/cpp/stereo_calib.cpp, :class:`Rectifier` calls ``initUndistortRectifyMap`` once per
image size and only ``remap`` runs per frame.
:class:`DisparityMatcher` wraps the matchers; every mode returns OpenCV's fixed-point CV_16S disparity of the
left image (16 per pixel, invalid pixels below ``16 * min_disparity``), which is what the map codec carries.
"""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from typing import Final

import cv2
import numpy as np
from numpy.typing import NDArray

from robot_edge.vision.calibration import StereoCalibration
from robot_edge.vision.config import SGBM_MODES, VisionConfig

Image = NDArray[np.uint8]
Disparity = NDArray[np.int16]

DISPARITY_SCALE: Final = 16
"""OpenCV's fixed-point disparity has 4 fractional bits: stored value = 16 x disparity in px."""


def to_grey(image: Image) -> Image:
    """A uint8 grey image from a grey or BGR one (the matchers work on one channel)."""
    if image.ndim == 2:
        return image
    if image.shape[2] == 1:
        return image[:, :, 0]
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


class Rectifier:
    """Undistort and rectify both eyes with maps computed once from a :class:`StereoCalibration`.

    An ideal calibration (no distortion, identity rectification, as the simulation and the nominal camera
    have) needs no remapping: :attr:`identity` is then true and :meth:`rectify` returns its inputs.
    """

    def __init__(self, calibration: StereoCalibration) -> None:
        self.calibration = calibration
        c = calibration
        self.identity = bool(
            not np.any(c.D1)
            and not np.any(c.D2)
            and np.allclose(c.R1, np.eye(3))
            and np.allclose(c.R2, np.eye(3))
            and np.allclose(c.P1[:, :3], c.K1)
            and np.allclose(c.P2[:, :3], c.K2)
        )
        self._maps: tuple[tuple[NDArray[np.float32], NDArray[np.float32]], ...] = ()
        if not self.identity:
            size = c.image_size
            # Float maps: with the OpenCV 5 wheel used here, remap with CV_32FC1 maps takes 0.38 ms per 320x240
            # eye against 0.48 ms with the fixed-point CV_16SC2 maps stereo_calib.cpp uses (same bilinear result
            # to within OpenCV's 1/32 px interpolation table).
            self._maps = tuple(
                cv2.initUndistortRectifyMap(k, d, r, p, size, cv2.CV_32FC1)
                for k, d, r, p in ((c.K1, c.D1, c.R1, c.P1), (c.K2, c.D2, c.R2, c.P2))
            )

    def _check_size(self, left: Image, right: Image) -> None:
        expected = (self.calibration.image_height, self.calibration.image_width)
        if left.shape[:2] != expected or right.shape[:2] != expected:
            raise ValueError(f"eye images {left.shape[:2]} / {right.shape[:2]} do not match the calibration {expected}")

    def rectify(self, left: Image, right: Image) -> tuple[Image, Image]:
        """Rectified (left, right); both must be of the calibration's size (ValueError otherwise)."""
        self._check_size(left, right)
        if self.identity:
            return left, right
        (m1l, m2l), (m1r, m2r) = self._maps
        return (
            cv2.remap(left, m1l, m2l, cv2.INTER_LINEAR),
            cv2.remap(right, m1r, m2r, cv2.INTER_LINEAR),
        )

    def rectify_left(self, image: Image) -> Image:
        """The left eye rectified alone, grey or colour (the camera feed, robot_edge/vision/image_feed.py)."""
        if image.shape[:2] != (self.calibration.image_height, self.calibration.image_width):
            raise ValueError(f"eye image {image.shape[:2]} does not match the calibration")
        if self.identity:
            return image
        m1, m2 = self._maps[0]
        return cv2.remap(image, m1, m2, cv2.INTER_LINEAR)

    def rectify_rows(self, left: Image, right: Image, first: int, end: int) -> tuple[Image, Image]:
        """Rows ``first:end`` of the rectified pair, from the whole raw eye images (remap is per output pixel,
        so these are exactly the same rows of :meth:`rectify`'s result)."""
        self._check_size(left, right)
        if self.identity:
            return np.ascontiguousarray(left[first:end]), np.ascontiguousarray(right[first:end])
        (m1l, m2l), (m1r, m2r) = self._maps
        return (
            cv2.remap(left, m1l[first:end], m2l[first:end], cv2.INTER_LINEAR),
            cv2.remap(right, m1r[first:end], m2r[first:end], cv2.INTER_LINEAR),
        )


class DisparityMatcher:
    """Left-eye disparity of a rectified grey pair, by the configured matcher.

    - ``bm``: StereoBM, block size 21 by default (the paper's choice, Sec. V-D).
    - ``sgbm``: StereoSGBM (``sgbm_mode``, 3-way by default): denser and smoother, slower.

    (A third mode, StereoBM with its holes filled, was removed: SGBM was both denser and had fewer wrong
    matches on the real and the synthetic pairs; docs/vision.md.)
    """

    def __init__(self, config: VisionConfig) -> None:
        self.config = config
        self.mode = config.matcher
        self._bm = self._make_bm(config.block_size, config.num_disparities, config.min_disparity)
        # StereoBM in horizontal bands on parallel threads (cv2 releases the GIL); one matcher per band, since
        # a StereoBM object keeps its work buffers. The speckle filter then runs once on the whole map.
        self._bands = config.match_bands if self.mode == "bm" else 1
        self._band_bm: list[cv2.StereoBM] = []
        self._pool: ThreadPoolExecutor | None = None
        if self._bands > 1:
            self._band_bm = [
                self._make_bm(config.block_size, config.num_disparities, config.min_disparity, speckle=False)
                for _ in range(self._bands)
            ]
        self._sgbm: cv2.StereoSGBM | None = None
        if self.mode == "sgbm":
            bs = config.sgbm_block_size
            self._sgbm = cv2.StereoSGBM_create(
                minDisparity=config.min_disparity,
                numDisparities=config.num_disparities,
                blockSize=bs,
                P1=8 * bs * bs,  # OpenCV's recommended smoothness penalties for one channel
                P2=32 * bs * bs,
                disp12MaxDiff=config.disp12_max_diff,
                preFilterCap=config.prefilter_cap,
                uniquenessRatio=config.uniqueness_ratio,
                speckleWindowSize=config.speckle_window_size,
                speckleRange=config.speckle_range,  # px: SGBM scales it to its 1/16 px map itself (BM does not)
                mode=SGBM_MODES[config.sgbm_mode],
            )

    def _make_bm(self, block: int, num: int, min_disparity: int, *, speckle: bool = True) -> cv2.StereoBM:
        c = self.config
        bm = cv2.StereoBM_create(numDisparities=num, blockSize=block)
        bm.setMinDisparity(min_disparity)
        bm.setPreFilterCap(c.prefilter_cap)
        bm.setTextureThreshold(c.texture_threshold)
        bm.setUniquenessRatio(c.uniqueness_ratio)
        bm.setSpeckleWindowSize(c.speckle_window_size if speckle else 0)
        # StereoBM hands speckleRange to filterSpeckles unscaled, in the 1/16 px units of its map (SGBM
        # multiplies it by 16 itself): the configured px are scaled here.
        bm.setSpeckleRange(c.speckle_range * DISPARITY_SCALE)
        bm.setDisp12MaxDiff(c.disp12_max_diff)
        return bm

    def close(self) -> None:
        """Stop the band threads (idempotent; a later :meth:`compute` starts them again)."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)

    def band_rows(self, height: int) -> list[tuple[int, int, int, int]]:
        """(first, end) rows each band computes and (first, end) rows it contributes, for an image height.

        Bands overlap by the matching block's and the pre-filter's half sizes plus a margin, so every
        contributed row sees the same neighbourhood as in one whole-image call. Each band starts on an even
        row (so every band that reaches the image bottom has the whole image's row parity): StereoBM treats
        an image's last rows according to the parity of its height, and the result would otherwise differ
        on the last valid row. tests/test_stereo.py checks the banded map is identical to one call.
        """
        c = self.config
        overlap = c.block_size // 2 + self._bm.getPreFilterSize() // 2 + 2
        overlap += overlap % 2
        n = max(1, min(self._bands, height // (2 * overlap)))
        cuts = [0] + [(height * k // n) & ~1 for k in range(1, n)] + [height]
        return [(max(0, a - overlap), min(height, b + overlap), a, b) for a, b in itertools.pairwise(cuts)]

    @property
    def fuses_rectification(self) -> bool:
        """Whether :meth:`compute_rectified` rectifies band by band on the band threads (banded ``bm``)."""
        return self._bands > 1 and self._sgbm is None

    def compute_rectified(self, rectifier: Rectifier, left: Image, right: Image) -> Disparity:
        """:meth:`compute` of the rectified pair: the same map, but with :attr:`fuses_rectification` each band
        thread remaps only its own rows (with their overlap), so rectification runs in parallel too."""
        if not self.fuses_rectification:
            return self.compute(*rectifier.rectify(left, right))
        if left.ndim != 2 or right.ndim != 2 or left.shape != right.shape:
            raise ValueError(f"need two grey images of one size, got {left.shape} and {right.shape}")
        return self._compute_bm(left, right, rectifier)

    def _compute_bm(self, left: Image, right: Image, rectifier: Rectifier | None = None) -> Disparity:
        bands = self.band_rows(left.shape[0]) if self._bands > 1 else []
        if len(bands) < 2:
            if rectifier is not None:
                left, right = rectifier.rectify(left, right)
            return self._bm.compute(left, right)  # type: ignore[no-any-return]
        pool = self._pool
        if pool is None:
            pool = self._pool = ThreadPoolExecutor(max_workers=self._bands - 1, thread_name_prefix="stereo-band")

        def band(bm: cv2.StereoBM, first: int, end: int) -> Disparity:
            if rectifier is None:
                return bm.compute(left[first:end], right[first:end])  # type: ignore[no-any-return]
            return bm.compute(*rectifier.rectify_rows(left, right, first, end))  # type: ignore[no-any-return]

        # a small image gets fewer bands than configured, so some band matchers stay unused
        futures = [
            pool.submit(band, bm, lo, hi) for bm, (lo, hi, _, _) in zip(self._band_bm[1:], bands[1:], strict=False)
        ]
        lo0, hi0, a0, b0 = bands[0]
        out = np.empty(left.shape, np.int16)
        out[a0:b0] = band(self._band_bm[0], lo0, hi0)[a0 - lo0 : b0 - lo0]
        for future, (lo, _, a, b) in zip(futures, bands[1:], strict=True):
            out[a:b] = future.result()[a - lo : b - lo]
        c = self.config
        if c.speckle_window_size > 0:  # as StereoBM does it inside compute(), on the whole map
            cv2.filterSpeckles(out, self.invalid_value, c.speckle_window_size, c.speckle_range * DISPARITY_SCALE)
        return out

    @property
    def invalid_value(self) -> int:
        """The value OpenCV writes for unmatched pixels: 16 (min_disparity - 1)."""
        return DISPARITY_SCALE * (self.config.min_disparity - 1)

    def compute(self, left: Image, right: Image) -> Disparity:
        """CV_16S disparity of ``left`` (1/16 px); invalid pixels hold :attr:`invalid_value`."""
        if left.ndim != 2 or right.ndim != 2 or left.shape != right.shape:
            raise ValueError(f"need two grey images of one size, got {left.shape} and {right.shape}")
        if self._sgbm is not None:
            disparity: Disparity = self._sgbm.compute(left, right)
            return disparity
        return self._compute_bm(left, right)
