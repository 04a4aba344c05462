"""The ``[image]`` table of the robot's TOML file: the camera feed's rate, quality and adaptation.

Kept apart from robot_edge/vision/image_feed.py so that loading a configuration never imports OpenCV.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal, Self

from common.config import Section, between, check_int, check_range

Source = Literal["left_rectified", "left_raw", "stereo_raw"]
"""What is sent (common/imagemsg.py ``LAYOUTS``; a test keeps the two lists the same)."""
Codec = Literal["jpeg", "webp", "png"]
"""The codec (common/imagemsg.py ``CODECS``)."""


class ImageFeedConfig(Section, frozen=True):
    """The ``[image]`` table of the robot's TOML file. Defaults fit a thin field link (about 150 kB/s).

    A typed section like every other table (common/config.py): ranges and units on the fields, the checks that
    depend on another field in ``__post_init__``, an unknown key named with its table and the closest known key.
    """

    SECTION: ClassVar[str] = "image"

    enabled: bool = True
    """Publish the camera feed at all (it needs a camera and the vision worker)."""
    source: Source = "left_rectified"
    """What is sent: "left_rectified" (the left eye as the map sees it: map pixel (x, y) is image pixel (x, y)),
    "left_raw" (the left eye as captured) or "stereo_raw" (both eyes side by side, as captured)."""
    codec: Codec = "jpeg"
    """"jpeg" (the default), "webp" or "png" (lossless); measured in docs/benchmarks.md "Camera feed"."""
    quality: Annotated[int, between(0, 100)] = 50
    """JPEG/WebP quality 1-100; for PNG the zlib level 0-9. JPEG 50 keeps a 320x240 frame of the simulated world
    near 10 kB (10.4 kB median while the robot crawls through the obstacle course; docs/benchmarks.md)."""
    colour: bool = True
    """Send colour (BGR frames); false sends grey (about 25 % fewer bytes in JPEG)."""
    rate: Annotated[float, between(0.0, 120.0, "Hz", lo_open=True)] = 15.0
    """Hz. Images per second at most (the camera's own rate if lower). 15 Hz x 10 kB = 150 kB/s."""
    max_width: Annotated[int, between(0, 4096, "px")] = 0
    """px. Shrink the image to at most this width (aspect kept, INTER_AREA); 0 sends the eye's own size, else at
    least 16."""
    adaptive: bool = True
    """Lower the quality, then the rate, when consoles report losses (see the module docstring)."""
    min_quality: Annotated[int, between(1, 100)] = 25
    """Lowest quality the adaptation goes down to (at most ``quality``)."""
    quality_step: Annotated[int, between(1, 100)] = 10
    """Quality removed per step of the adaptation."""
    min_rate: Annotated[float, between(0.0, 120.0, "Hz", lo_open=True)] = 2.0
    """Hz. Lowest rate the adaptation goes down to (at most ``rate``; the rate halves per step after the
    quality)."""
    loss_high: Annotated[float, between(0.0, 1.0, lo_open=True)] = 0.10
    """Fraction of a report's images lost above which the feed steps down."""
    loss_low: Annotated[float, between(0.0, 1.0)] = 0.02
    """Fraction of a report's images lost at or below which the report counts as good (at most ``loss_high``)."""
    recover_reports: Annotated[int, between(1, 1000)] = 3
    """Good reports in a row before the feed steps back up one level."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.codec == "png":
            check_int("image.quality", self.quality, 0, 9)
        else:
            check_int("image.quality", self.quality, 1, 100)
            check_int("image.min_quality", self.min_quality, 1, self.quality)
        check_range("image.min_rate", self.min_rate, 0.0, self.rate, lo_open=True)
        if 0 < self.max_width < 16:
            check_int("image.max_width", self.max_width, 16, 4096)  # 0 (the eye's size) or at least 16 px
        check_range("image.loss_low", self.loss_low, 0.0, self.loss_high)

    @classmethod
    def from_mapping(cls, data: object) -> Self:
        """Build from the parsed ``[image]`` table (None: no table, the defaults); see :class:`Section`."""
        return cls() if data is None else super().from_mapping(data)

    def ladder(self) -> tuple[tuple[int, float], ...]:
        """The adaptation's levels, (quality, rate Hz), level 0 the configured one (see the module docstring)."""
        levels = [(self.quality, self.rate)]
        if self.codec != "png":  # PNG's level changes the CPU time, not the bytes much: only the rate adapts
            q = self.quality
            while q > self.min_quality:
                q = max(self.min_quality, q - self.quality_step)
                levels.append((q, self.rate))
        q, r = levels[-1]
        while r > self.min_rate * (1 + 1e-9):
            r = max(self.min_rate, r / 2)
            levels.append((q, r))
        return tuple(levels)
