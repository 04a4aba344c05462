"""Disparity and depth on synthetic pairs with known disparity, hole filling, nearest obstacle."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from common.config import ConfigError
from robot_edge.vision.calibration import StereoCalibration
from robot_edge.vision.config import VisionConfig
from robot_edge.vision.depth import ForwardWindow, disparity_to_depth, nearest_obstacle
from robot_edge.vision.stereo import DisparityMatcher, Rectifier, to_grey
from robot_edge.vision.synthetic import obstacle_scene
from tests.support import SHARED_DATA, require_data


@pytest.fixture(scope="module")
def scene():
    return obstacle_scene(seed=11)


@pytest.fixture(scope="module")
def plain_scene():
    return obstacle_scene(seed=12, plain_box=True)


def accuracy(disparity: np.ndarray, scene, config: VisionConfig, region: np.ndarray | None = None):
    """(valid fraction, fraction within 1 px, median |error| px) over visible pixels the matcher can reach."""
    reach = np.zeros_like(scene.visible)
    reach[:, config.num_disparities + config.block_size // 2 :] = True
    mask = scene.visible & reach if region is None else region
    valid = disparity >= 0
    err = np.abs(disparity / 16.0 - scene.disparity)
    ok = valid & mask
    return valid[mask].mean(), (err[ok] <= 1.0).mean(), float(np.median(err[ok]))


@pytest.mark.parametrize(
    ("matcher", "min_valid", "min_within"),
    [("bm", 0.8, 0.98), ("sgbm", 0.9, 0.98)],
)
def test_matchers_recover_the_known_disparity(scene, matcher, min_valid, min_within):
    config = VisionConfig(matcher=matcher)
    d = DisparityMatcher(config).compute(scene.left, scene.right)
    assert d.dtype == np.int16 and d.shape == scene.left.shape
    valid, within, median = accuracy(d, scene, config)
    assert valid >= min_valid and within >= min_within and median < 0.25


def test_block_size_21_is_what_the_paper_uses():
    assert VisionConfig().block_size == 21 and VisionConfig().matcher == "bm"


def test_sgbm_is_denser_and_more_often_right_than_bm_on_the_synthetic_pairs():
    """Why the hole-filling mode was removed: SGBM beats it on both counts (measured: density 0.83 vs 0.71,
    wrong by > 2 px 0.7 % vs 2.1 %), and SGBM stays; the removed name is refused with the reason."""
    from robot_edge.vision.synthetic import obstacle_scene

    totals = {m: [0, 0, 0] for m in ("bm", "sgbm")}
    for seed in range(4):
        sc = obstacle_scene(seed=seed, plain_box=seed % 2 == 0)
        for m in totals:
            d = DisparityMatcher(VisionConfig(matcher=m, match_bands=1)).compute(sc.left, sc.right) / 16.0
            valid = (d >= 0) & sc.visible
            totals[m][0] += int(valid.sum())
            totals[m][1] += int((valid & (np.abs(d - sc.disparity) > 2)).sum())
            totals[m][2] += int(sc.visible.sum())
    density = {m: v / n for m, (v, _b, n) in totals.items()}
    bad = {m: b / v for m, (v, b, _n) in totals.items()}
    assert density["sgbm"] > density["bm"] + 0.1 and bad["sgbm"] < bad["bm"]
    with pytest.raises(ConfigError, match="removed"):
        VisionConfig(matcher="bm_dense")


def test_matcher_refuses_mismatched_images(scene):
    with pytest.raises(ValueError, match="grey"):
        DisparityMatcher(VisionConfig()).compute(scene.left, scene.right[:, :-2])


def test_to_grey_accepts_grey_and_bgr(scene):
    bgr = scene.merged(bgr=True)
    assert to_grey(bgr).shape == bgr.shape[:2]
    assert to_grey(scene.left) is scene.left


def test_ideal_rectifier_is_identity_and_checks_sizes(scene):
    rect = Rectifier(StereoCalibration.ideal(320, 240, 178.0, 0.06))
    assert rect.identity
    left, right = rect.rectify(scene.left, scene.right)
    assert left is scene.left and right is scene.right
    with pytest.raises(ValueError, match="calibration"):
        rect.rectify(scene.left[:, :100], scene.right[:, :100])


def test_depth_is_f_b_over_d():
    d = np.array([[160, 320, -16, 0]], np.int16)
    z = disparity_to_depth(d, 178.0, 0.06)
    assert z[0, 0] == pytest.approx(178 * 0.06 / 10) and z[0, 1] == pytest.approx(178 * 0.06 / 20)
    assert np.isnan(z[0, 2]) and np.isnan(z[0, 3])


def test_nearest_obstacle_on_a_synthetic_scene(scene):
    config = VisionConfig()
    d = DisparityMatcher(config).compute(scene.left, scene.right)
    near = nearest_obstacle(d, 178.0, 0.06, ForwardWindow(*config.window), config.nearest_min_pixels)
    assert near is not None
    # the big box (x 120-210, y 70-170) at 32 px is the nearest thing in the forward window
    assert near.distance_m == pytest.approx(178.0 * 0.06 / 32.0, rel=0.03)
    assert 120 <= near.x <= 210 and 70 <= near.y <= 170


def test_nearest_obstacle_ignores_specks_and_empty_windows():
    d = np.full((240, 320), 16 * 8, np.int16)
    d[100:104, 150:154] = 16 * 60  # 16 wrong matches: far fewer than min_pixels
    near = nearest_obstacle(d, 178.0, 0.06, ForwardWindow(), 150)
    assert near is not None and near.distance_m == pytest.approx(178 * 0.06 / 8)
    assert nearest_obstacle(np.full((240, 320), -16, np.int16), 178.0, 0.06, ForwardWindow(), 150) is None


@settings(max_examples=80, deadline=None)
@given(
    d=arrays(np.int16, (30, 40), elements=st.integers(-16, 64 * 16)),
    min_pixels=st.integers(1, 200),
)
def test_nearest_obstacle_matches_a_sorting_oracle(d, min_pixels):
    window = ForwardWindow(0.25, 0.75, 0.2, 0.8)
    rows, cols = window.slices(*d.shape)
    values = np.sort(d[rows, cols][d[rows, cols] > 0])[::-1]
    near = nearest_obstacle(d, 100.0, 0.05, window, min_pixels)
    if values.size < min_pixels:
        assert near is None
    else:
        assert near is not None
        kth = values[min_pixels - 1]
        assert near.distance_m == pytest.approx(100.0 * 0.05 * 16 / kth)
        # the position: median column and row of the window pixels at or nearer than that distance
        ys, xs = np.nonzero(d[rows, cols] >= kth)
        assert near.x == float(np.median(xs)) + cols.start and near.y == float(np.median(ys)) + rows.start


def test_config_validation_names_the_key():
    cases = [({"block_size": 20}, "odd"), ({"num_disparities": 50}, "multiple of 16"), ({"matcher": "fast"}, "matcher"),
             ({"window": [0.5, 0.4, 0, 1]}, "x0 < x1"), ({"codec": "jpeg"}, "codec"), ({"map_scale": 3}, "map_scale"),
             ({"blocksize": 21}, "unknown")]  # fmt: skip
    for bad, match in cases:
        with pytest.raises(ConfigError, match=match):
            VisionConfig.from_mapping(bad)
    assert VisionConfig.from_mapping({"window": [0.1, 0.9, 0.1, 0.9]}).window == (0.1, 0.9, 0.1, 0.9)


DATA = SHARED_DATA / "stereo-chessboard"


def test_block_matching_on_the_real_rectified_pairs_agrees_with_the_corners():
    """Independent oracle on real images: after rectification, a chessboard corner's disparity is
    x_left - x_right of the corner found in each eye; StereoBM's map must agree at those pixels."""
    import cv2

    from robot_edge.vision.calibrate import calibrate_folder, find_corners, same_order

    require_data(DATA / "left01.jpg")
    calibration = calibrate_folder(DATA, (9, 6), 0.025).calibration.scaled(320, 240)
    rectifier = Rectifier(calibration)
    # these pairs are close-ups with disparities up to about 100 px at 320 px: search 112
    matcher = DisparityMatcher(VisionConfig(num_disparities=112))  # two bands, the default
    one_call = DisparityMatcher(VisionConfig(num_disparities=112, match_bands=1))
    errors, valid = [], []
    for i in range(1, 10):
        raw = [cv2.resize(cv2.imread(str(DATA / f"{side}0{i}.jpg"), cv2.IMREAD_GRAYSCALE), (320, 240),
                          interpolation=cv2.INTER_AREA) for side in ("left", "right")]  # fmt: skip
        left, right = rectifier.rectify(*raw)
        # the banded matcher, rectifying band by band from the raw images, gives one call's map exactly
        assert np.array_equal(matcher.compute_rectified(rectifier, *raw), one_call.compute(left, right))
        cl, cr = find_corners(left, (9, 6)), find_corners(right, (9, 6))
        if cl is None or cr is None:  # the rectified (cropped) image can cut a board or bring it to the border
            continue
        cr = same_order(cl, cr)  # either eye may list the corners from the other end
        truth = cl[:, 0, 0] - cr[:, 0, 0]
        assert truth.max() < 112
        d = matcher.compute(left, right)
        at = d[np.round(cl[:, 0, 1]).astype(int), np.round(cl[:, 0, 0]).astype(int)]
        ok = at >= 0
        valid.append(ok)
        errors.append(np.abs(at[ok] / 16.0 - truth[ok]))
    matcher.close()
    assert len(errors) >= 7
    err = np.concatenate(errors)
    assert np.concatenate(valid).mean() > 0.6
    assert (err <= 1.0).mean() > 0.85 and np.median(err) < 0.35


@pytest.mark.parametrize("height", [240, 239, 200, 121, 61])
@pytest.mark.parametrize("bands", [2, 3])
def test_banded_block_matching_is_identical_to_one_call(height: int, bands: int) -> None:
    """The parallel bands (vision.match_bands) change the speed, never a pixel of the map."""
    for seed, plain in ((21, False), (22, True)):
        scene = obstacle_scene(height=height, seed=seed, plain_box=plain)
        whole = DisparityMatcher(VisionConfig(match_bands=1))
        banded = DisparityMatcher(VisionConfig(match_bands=bands))
        try:
            expected = whole.compute(scene.left, scene.right)
            got = banded.compute(scene.left, scene.right)
            assert len(banded.band_rows(height)) == min(bands, height // 32)  # 32: twice the 16-row overlap
            assert np.array_equal(got, expected), f"{int(np.sum(got != expected))} pixels differ"
            # the contributed rows tile the image exactly
            rows = banded.band_rows(height)
            assert rows[0][2] == 0 and rows[-1][3] == height
            assert all(a[3] == b[2] for a, b in itertools.pairwise(rows))
        finally:
            banded.close()
    # after close() the next frame starts the band threads again and still gives the same map
    assert np.array_equal(banded.compute(scene.left, scene.right), expected)
    banded.close()


def test_speckle_range_is_in_pixels_for_both_matchers() -> None:
    """StereoBM passes speckleRange to filterSpeckles in its 1/16 px units, StereoSGBM scales it by 16 itself:
    vision.speckle_range (px) must mean the same for both."""
    import cv2

    scene = obstacle_scene(seed=23)
    config = VisionConfig(speckle_window_size=80, speckle_range=2, match_bands=1)
    for matcher in ("bm", "sgbm"):
        m = DisparityMatcher(config.replace(matcher=matcher))
        filtered = m.compute(scene.left, scene.right)
        raw = DisparityMatcher(config.replace(matcher=matcher, speckle_window_size=0)).compute(scene.left, scene.right)
        expected = raw.copy()
        cv2.filterSpeckles(expected, m.invalid_value, 80, 2 * 16)  # 2 px in the map's 1/16 px units
        assert np.array_equal(filtered, expected), matcher


@pytest.mark.parametrize("bands", [1, 2, 3])
def test_rectification_fused_into_the_bands_gives_the_same_map(bands: int) -> None:
    """compute_rectified (each band thread remaps its own rows) == rectify the whole pair, then match."""
    import dataclasses as dc

    scene = obstacle_scene(seed=24)
    ideal = StereoCalibration.ideal(320, 240, 178.0, 0.06)
    distorted = dc.replace(
        ideal, D1=np.array([[-0.05, 0.01, 0.0, 0.0, 0.0]]), D2=np.array([[0.04, -0.01, 0.0, 0.0, 0.0]])
    )
    reference = DisparityMatcher(VisionConfig(match_bands=1))
    matcher = DisparityMatcher(VisionConfig(match_bands=bands))
    try:
        assert matcher.fuses_rectification == (bands > 1)
        for calibration in (ideal, distorted):
            rectifier = Rectifier(calibration)
            assert rectifier.identity == (calibration is ideal)
            expected = reference.compute(*rectifier.rectify(scene.left, scene.right))
            got = matcher.compute_rectified(rectifier, scene.left, scene.right)
            assert np.array_equal(got, expected), f"{int(np.sum(got != expected))} pixels differ"
            rows = rectifier.rectify_rows(scene.left, scene.right, 50, 90)
            full = rectifier.rectify(scene.left, scene.right)
            assert all(np.array_equal(r, f[50:90]) for r, f in zip(rows, full, strict=True))
        with pytest.raises(ValueError, match="calibration"):
            matcher.compute_rectified(Rectifier(ideal), scene.left[:, :100], scene.right[:, :100])
    finally:
        matcher.close()
