"""Console rendering: half-block depth cells against a direct per-pixel oracle, colour scales, the
Fig. 5 stick view, pressure bars with roles, and the nearest-obstacle warning."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from rich.color import Color

from common.config import GaitConfig, JoystickConfig
from common.joystick import GaitMode
from common.remap import ORIENTATIONS
from console.input.base import StickSample
from console.widgets.depth_colours import INVALID, LEVELS, colour_table, level_depth, quantise
from console.widgets.depth_view import HALF_BLOCK, DepthImage, fit_size, layout_strips, resample_index
from console.widgets.pressure_bars import PressureBars, role_of_limb
from console.widgets.stick_view import StickView, bar, describe


def styles(table: np.ndarray) -> dict[int, object]:
    from rich.style import Style

    colours = [Color.from_rgb(*map(int, rgb)) for rgb in table]
    n = LEVELS + 1
    return {a * n + b: Style(color=colours[a], bgcolor=colours[b]) for a in range(n) for b in range(n)}


RGB = tuple[int, int, int]


def decode_cells(strips: list, table: np.ndarray) -> list[list[tuple[RGB, RGB] | None]]:
    """Back from strips to (top colour, bottom colour) per cell; None for a blank cell."""
    out = []
    for strip in strips:
        row: list = []
        for segment in strip:
            for _ in segment.text:
                if segment.text[0] == HALF_BLOCK:
                    fg = segment.style.color.get_truecolor()
                    bg = segment.style.bgcolor.get_truecolor()
                    row.append(((fg.red, fg.green, fg.blue), (bg.red, bg.green, bg.blue)))
                else:
                    row.append(None)
        out.append(row)
    return out


def test_quantise_maps_range_and_marks_invalid() -> None:
    depth = np.array([[0.0, 0.01, 1.5, 3.0, 9.0, np.nan, -1.0, np.inf]], np.float32)
    index = quantise(depth, 3.0)
    assert index[0, 1] == 0 and index[0, 3] == LEVELS - 1 and index[0, 4] == LEVELS - 1
    assert index[0, 2] == round(1.5 / 3.0 * (LEVELS - 1))
    assert all(index[0, k] == INVALID for k in (0, 5, 6, 7))
    assert level_depth(LEVELS - 1, 3.0) == pytest.approx(3.0)


def test_grey_scale_is_near_bright_and_invalid_is_outside_the_scale() -> None:
    grey = colour_table("grey").astype(int)
    luminance = grey[:LEVELS].sum(axis=1)
    assert np.all(np.diff(luminance) < 0)  # near = bright (Fig. 7)
    assert grey[INVALID].tolist() not in grey[:LEVELS].tolist()
    turbo = colour_table("turbo").astype(int)
    assert len({tuple(c) for c in turbo[:LEVELS]}) == LEVELS and turbo[0, 0] > turbo[0, 2]  # near = red end
    with pytest.raises(ValueError, match="colour map"):
        colour_table("rainbow")


@settings(max_examples=100, deadline=None)
@given(h=st.integers(1, 500), w=st.integers(1, 700), cols=st.integers(1, 200), rows=st.integers(1, 80))
def test_fit_size_fits_keeps_aspect_and_even_height(h: int, w: int, cols: int, rows: int) -> None:
    fw, fh = fit_size((h, w), cols, rows)
    assert 1 <= fw <= cols and 2 <= fh <= 2 * rows and fh % 2 == 0
    scale = min(cols / w, 2 * rows / h)
    assert fw == max(1, min(cols, int(w * scale)))  # the limiting side is filled
    ys, xs = resample_index(h, w, fw, fh)
    assert ys.min() >= 0 and ys.max() < h and xs.max() < w and np.all(np.diff(ys) >= 0)


@settings(max_examples=60, deadline=None)
@given(
    depth=hnp.arrays(np.float32, st.tuples(st.integers(2, 40), st.integers(2, 60)),
                     elements=st.one_of(st.floats(0.0625, 6.0, width=32), st.just(np.nan))),
    cols=st.integers(4, 70), rows=st.integers(2, 30), colormap=st.sampled_from(["grey", "turbo"]),
)  # fmt: skip
def test_half_block_cells_show_the_top_pixel_over_the_bottom_pixel(
    depth: np.ndarray, cols: int, rows: int, colormap: str
) -> None:
    table = colour_table(colormap)
    strips = layout_strips(depth, cols, rows, 3.0, styles(table))
    assert len(strips) == rows and all(s.cell_length == cols for s in strips)
    cells = decode_cells(strips, table)
    # oracle: scale with the same nearest-neighbour indices, colour each pixel directly
    w, h = fit_size(depth.shape, cols, rows)
    ys, xs = resample_index(depth.shape[0], depth.shape[1], w, h)
    pixels = table[quantise(depth[np.ix_(ys, xs)], 3.0)]
    top, left = (rows - h // 2) // 2, (cols - w) // 2
    for r in range(h // 2):
        for c in range(w):
            expected = (tuple(int(v) for v in pixels[2 * r, c]), tuple(int(v) for v in pixels[2 * r + 1, c]))
            assert cells[top + r][left + c] == expected
    drawn = sum(cell is not None for row in cells for cell in row)
    assert drawn == w * (h // 2)  # everything else is padding


def test_depth_image_counts_each_new_map_once() -> None:
    from console.widgets.depth_view import DepthFrame

    image = DepthImage()
    frame = DepthFrame(np.ones((24, 32), np.float32), 1.0)
    from textual.geometry import Size

    image._frame = frame
    image._layout(Size(40, 12))
    image._layout(Size(40, 12))
    assert image.frames_drawn == 1
    image._frame = DepthFrame(np.ones((24, 32), np.float32), 1.0)
    image._layout(Size(40, 12))
    assert image.frames_drawn == 2 and len(image._strips) == 12


# -- stick view ---------------------------------------------------------------------------------------
def test_bar_fills_in_eighths_and_clips() -> None:
    assert bar(0.0, 1.0, 4) == "····" and bar(1.0, 1.0, 4) == "████" and bar(2.0, 1.0, 4) == "████"
    assert bar(0.5, 1.0, 4) == "██··" and bar(1 / 32, 1.0, 4) == "▏···"
    assert bar(math.nan, 1.0, 4) == "····"


def test_stick_marker_sits_where_the_stick_is() -> None:
    view = StickView(JoystickConfig(), GaitConfig(), rows=11)
    assert view.cell_of(0.0, 0.0) == ((view.cols - 1) // 2, (view.rows - 1) // 2)
    assert view.cell_of(0.12, 0.12) == (view.cols - 1, 0)
    assert view.cell_of(-0.12, -0.12) == (0, view.rows - 1)
    view.show(StickSample(0.12, 0.12))
    lines = view.render().plain.split("\n")
    grid_row = lines[1]  # first grid row = full forward
    assert grid_row[view.cols] == "●"  # after the left border, the last column
    plain = view.render().plain
    assert "→ forward\n" in plain and "  turning right" in plain  # two lines: never wider than the column


def test_stick_view_describes_each_region_of_fig5() -> None:
    assert describe(GaitMode.FORWARD, 0.1, 0.1) == "forward"
    assert describe(GaitMode.FORWARD, 0.11, 0.05) == "forward, turning right"
    assert describe(GaitMode.BACKWARD, 0.05, 0.11) == "backward, turning left"
    view = StickView(JoystickConfig(), GaitConfig())
    view.show(StickSample(0.1, 0.0))
    assert "turn right in place" in view.render().plain
    view.show(StickSample(0.0, 0.0))
    assert "→ rest" in view.render().plain
    view.show(StickSample(0.05, 0.05, enabled=False))
    text = view.render().plain
    assert "deadman released" in text and "○" in text and "→ rest" in text  # a released deadman commands rest
    view.show(StickSample(ok=False, status="gamepad lost"))
    assert "gamepad lost" in view.render().plain


def test_stick_view_hatches_the_dead_zone_bands() -> None:
    view = StickView(JoystickConfig(), GaitConfig(), rows=11)
    lines = view.render().plain.split("\n")[1 : 1 + view.rows]
    centre_row = lines[view.rows // 2][1 : 1 + view.cols]
    centre_col = "".join(line[1 + view.cols // 2] for line in lines)
    assert set(centre_row) <= {"░", "·", "●"} and set(centre_col) <= {"░", "·", "●"}
    assert "░" in centre_row and "░" in centre_col


# -- pressures and roles --------------------------------------------------------------------------------
@pytest.mark.parametrize("orientation", ORIENTATIONS, ids=lambda o: f"o{o.index}")
def test_role_labels_follow_the_remap(orientation) -> None:  # type: ignore[no-untyped-def]
    roles = role_of_limb(orientation.roles)
    assert roles == list(orientation.role_of_limb)
    bars = PressureBars()
    bars.show([0.5] * 12, orientation.roles)
    text = bars.render().plain
    names = {1: "body/top", 2: "front", 3: "left", 4: "right"}
    for limb in range(1, 5):
        assert f"L{limb}{'→' if roles[limb - 1] != limb else ' '}{names[roles[limb - 1]]}" in text
    assert f"L{orientation.top_limb}" + ("→" if orientation.top_limb != 1 else " ") + "body/top" in text


def test_pressure_values_are_shown_per_physical_limb() -> None:
    bars = PressureBars(p_max=3.0)
    pressures = [0.1 * k for k in range(12)]
    bars.show(pressures, (1, 2, 3, 4))
    lines = bars.render().plain.split("\n")
    for limb in range(4):
        for pma in range(3):
            assert f"{pressures[3 * limb + pma]:4.2f}" in lines[limb]
    bars.show(None, (1, 2, 3, 4), stale=True)
    assert "-.--" in bars.render().plain


def test_nearest_warning_turns_on_below_the_threshold() -> None:
    from console.widgets.depth_view import NearestWarning

    warning = NearestWarning(threshold=0.3)
    warning.show(0.25)
    assert warning.has_class("-near") and "OBSTACLE 0.25 m" in warning.render()
    warning.show(0.31)
    assert not warning.has_class("-near") and "0.31 m" in warning.render()
    warning.show(None)
    assert "none in view" in warning.render()
    warning.show(None, has_map=False)
    assert "no map" in warning.render()


def test_obstacles_are_boxed_and_numbered_on_the_map_and_listed_with_distance_and_bearing() -> None:
    import math

    from rich.style import Style

    from console.widgets.depth_colours import LEVELS
    from console.widgets.depth_view import NearestWarning, ObstacleMark, fit_size, layout_strips, mark_obstacles

    depth = np.full((40, 80), 1.5, np.float32)
    styles = {k: Style() for k in range((LEVELS + 1) ** 2)}
    cols, rows = 80, 20
    strips = layout_strips(depth, cols, rows, 3.0, styles)
    near = ObstacleMark(0.42, math.radians(20), (0.25, 0.5, 0.5, 1.0))  # lower left quarter, to the left
    far = ObstacleMark(1.1, math.radians(-8), (0.75, 0.0, 0.8, 0.1))
    mark_obstacles(strips, (near, far), fit_size(depth.shape, cols, rows), cols, rows)
    text = [strip.text for strip in strips]
    assert all(len(line) == cols for line in text)
    assert text[10][20:23] == "┌1─" and text[10][39] == "┐"  # x 0.25-0.5 of 80 cells, from row 10 of 20
    assert text[19][20] == "└" and text[19][39] == "┘" and text[15][20] == "│" and text[15][39] == "│"
    assert text[0][60:62] == "┌2" and text[1][60] == "└"  # a small far box keeps its two corners
    assert text[5][30] == "▀"  # the map itself elsewhere
    warning = NearestWarning(threshold=0.3)
    warning.show(0.42, obstacles=(near, far))
    assert warning.render() == "nearest obstacle: 0.42 m · 1 0.42 m 20° left  2 1.10 m 8° right"
    warning.show(0.25, obstacles=(ObstacleMark(0.25, 0.0, (0.4, 0.4, 0.6, 0.6)),))
    assert warning.render().startswith("⚠ OBSTACLE 0.25 m AHEAD") and "1 0.25 m ahead" in warning.render()


def test_the_map_headers_obstacles_become_marks_in_fractions_of_the_full_image() -> None:
    """The edge's boxes are in px of the full-resolution left eye; a downsampled map carries fewer pixels."""
    import math

    from common.mapcodec import FLAG_FLOOR, Obstacle, decode_map, encode_map
    from console.widgets.depth_view import obstacle_marks

    box = Obstacle(
        distance_m=0.6, bearing_rad=math.radians(10), width_m=0.1, height_m=0.08, x0=80, y0=120, x1=160, y1=240
    )
    message = encode_map(
        np.zeros((240, 320), np.int16),
        sequence=3,
        capture_time=1.0,
        focal_px=200.0,
        baseline_m=0.06,
        min_disparity=0,
        num_disparities=64,
        downsample=2,
        flags=FLAG_FLOOR,
        obstacles=[box],
    )
    header, _ = decode_map(message)
    (mark,) = obstacle_marks(header)
    assert mark.distance_m == pytest.approx(0.6) and mark.bearing_rad == pytest.approx(math.radians(10))
    assert (header.width, header.height) == (160, 120)  # carried at half resolution
    assert mark.box == pytest.approx((0.25, 0.5, 0.5, 1.0))  # of 320 x 240, not of the carried 160 x 120
