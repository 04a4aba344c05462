"""Stereo calibration: the file format, the real chessboard pairs, the coverage scoring, the command."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from robot_edge.vision.calibrate import (
    SHORT_VIEWS_EXIT,
    CalibrationFailed,
    CoverageTracker,
    board_points,
    calibrate_folder,
    collect_live,
    corner_spacing,
    detect_corners,
    find_corners,
    main,
    subpix_window,
    view_parameters,
)
from robot_edge.vision.calibration import CalibrationError, StereoCalibration, write_ros_camera_info
from robot_edge.vision.stereo import Rectifier
from tests.support import SHARED_DATA, require_data

DATA = SHARED_DATA / "stereo-chessboard"
BOARD = (9, 6)


@pytest.fixture(scope="module")
def chessboard_pairs() -> Path:
    """The real chessboard pairs; skipped without ../shared/data, failed in CI (tests/support.require_data)."""
    return require_data(DATA / "left01.jpg").parent


needs_data = pytest.mark.usefixtures("chessboard_pairs")


@pytest.fixture(scope="module")
def real_report(chessboard_pairs: Path):
    return calibrate_folder(chessboard_pairs, BOARD, 0.025)


# -- file format -------------------------------------------------------------------------------------------


def test_ideal_pair_has_the_textbook_geometry():
    c = StereoCalibration.ideal(320, 240, 200.0, 0.06)
    assert c.focal_px == 200.0 and c.baseline_m == pytest.approx(0.06)
    # Q maps (x, y, d, 1) to a point at depth Z = f B / d
    x, y, d = 100.0, 50.0, 8.0
    X, Y, Z, W = c.Q @ np.array([x, y, d, 1.0])
    assert pytest.approx(200.0 * 0.06 / d) == Z / W
    assert pytest.approx((x - 159.5) * (Z / W) / 200.0) == X / W
    # the point projects back to (x, y) in the left camera and to (x - d, y) in the right
    p = np.array([X / W, Y / W, Z / W, 1.0])
    pl, pr = c.P1 @ p, c.P2 @ p
    assert pl[:2] / pl[2] == pytest.approx([x, y]) and pr[:2] / pr[2] == pytest.approx([x - d, y])


def test_nominal_is_the_papers_camera():
    c = StereoCalibration.nominal(320, 240)
    assert c.baseline_m == pytest.approx(0.060)
    assert c.focal_px == pytest.approx(2.0 / 3.6 * 320)
    assert c.source == "nominal"


def test_save_load_round_trip(tmp_path):
    c = StereoCalibration.ideal(320, 240, 180.0, 0.06)
    path = tmp_path / "sub" / "cal.yaml"
    c.save(path)
    text = path.read_text()
    assert text.startswith("%YAML") and "tetra-stereo-calibration" in text and "!!opencv-matrix" in text
    back = StereoCalibration.load(path)
    for name in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        assert np.array_equal(getattr(back, name), getattr(c, name)), name
    assert (back.image_width, back.image_height, back.source, back.created) == (320, 240, "ideal", c.created)
    assert not list(tmp_path.glob("sub/*.tmp*"))  # written atomically


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**32 - 1),
    n_dist=st.sampled_from([4, 5, 8, 14]),
    size=st.sampled_from([(320, 240), (640, 480), (1280, 720)]),
)
def test_any_valid_calibration_survives_the_file_exactly(tmp_path, seed, n_dist, size):
    rng = np.random.default_rng(seed)
    f = rng.uniform(100, 1500)
    cx, cy = rng.uniform(0, size[0]), rng.uniform(0, size[1])
    k = np.array([[f, 0, cx], [0, f * rng.uniform(0.98, 1.02), cy], [0, 0, 1]])
    rot, _ = cv2.Rodrigues(rng.normal(0, 0.05, 3))
    baseline = rng.uniform(0.01, 0.5)
    t = np.array([[-baseline], [rng.normal(0, 1e-3)], [rng.normal(0, 1e-3)]])
    d = rng.normal(0, 0.1, (1, n_dist))
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(k, d, k, d, size, rot, t)
    assume(all(np.all(np.isfinite(m)) for m in (r1, r2, p1, p2, q)))  # random thin-prism terms can break it
    c = StereoCalibration(image_width=size[0], image_height=size[1], K1=k, D1=d, K2=k, D2=d, R=rot, T=t, R1=r1,
                          R2=r2, P1=p1, P2=p2, Q=q, rms=float(rng.uniform(0, 1)),
                          views=int(rng.integers(0, 50)))  # fmt: skip
    path = tmp_path / f"cal{seed}.yaml"
    c.save(path)
    back = StereoCalibration.load(path)
    for name in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        assert np.array_equal(getattr(back, name), getattr(c, name)), name
    assert back.rms == c.rms and back.views == c.views
    assert back.baseline_m == pytest.approx(float(np.linalg.norm(t)), rel=1e-9)  # rectified: |T|, R does not stretch it


def test_save_needs_a_yaml_name(tmp_path):
    with pytest.raises(CalibrationError, match="yaml"):
        StereoCalibration.ideal(32, 24, 10.0, 0.06).save(tmp_path / "cal.txt")


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(320, 240, 180.0, 0.06).save(path)
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("format: tetra-stereo-calibration", "format: something-else", "format"),
        ("format_version: 1", "format_version: 7", "format_version"),
        ("image_width: 320", "image_widht: 320", "image_width"),
        ("image_height: 240", "image_height: 3", "image size"),
        ("K1: !!opencv-matrix", "K1_old: !!opencv-matrix", "K1"),
    ],
)
def test_bad_files_are_refused_with_the_reason(tmp_path, old, new, match):
    with pytest.raises(CalibrationError, match=match):
        StereoCalibration.load(_edit(tmp_path, old, new))


def test_non_finite_and_wrong_handed_calibrations_are_refused():
    c = StereoCalibration.ideal(320, 240, 180.0, 0.06)
    p2 = c.P2.copy()
    p2[0, 3] = -p2[0, 3]  # a negative baseline: left and right swapped
    with pytest.raises(CalibrationError, match="baseline"):
        StereoCalibration(**{**_fields(c), "P2": p2})
    k = c.K1.copy()
    k[0, 0] = math.nan
    with pytest.raises(CalibrationError, match="non-finite"):
        StereoCalibration(**{**_fields(c), "K1": k})
    with pytest.raises(CalibrationError, match="3x3"):
        StereoCalibration(**{**_fields(c), "R": np.eye(2)})


def _fields(c: StereoCalibration) -> dict:
    import dataclasses

    return {f.name: getattr(c, f.name) for f in dataclasses.fields(c)}


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(CalibrationError, match="no such"):
        StereoCalibration.load(tmp_path / "absent.yaml")
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("this: [is not: {valid")
    with pytest.raises(CalibrationError):
        StereoCalibration.load(garbage)


def _saved(tmp_path: Path) -> tuple[Path, str]:
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(320, 240, 178.0, 0.06).save(path)
    return path, path.read_text()


def test_the_file_is_opencv_filestorage_both_ways(tmp_path):
    """Our writer's file reads in OpenCV; a file OpenCV's FileStorage writes reads in our parser."""
    path, text = _saved(tmp_path)
    assert text.startswith("%YAML:1.0\n---\n")
    c = StereoCalibration.load(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        assert fs.getNode("format").string() == "tetra-stereo-calibration"
        assert np.array_equal(fs.getNode("P2").mat(), c.P2) and math.isnan(fs.getNode("rms").real())
    finally:
        fs.release()
    theirs = tmp_path / "opencv.yaml"
    fs = cv2.FileStorage(str(theirs), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    for key in ("format", "format_version", "source", "created", "image_width", "image_height"):
        fs.write(key, getattr(c, key) if key != "format" else "tetra-stereo-calibration") if key != "format_version" \
            else fs.write(key, 1)  # fmt: skip
    for key in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        fs.write(key, getattr(c, key))
    fs.write("rms", math.nan)
    fs.release()
    back = StereoCalibration.load(theirs)
    assert np.array_equal(back.Q, c.Q) and back.created == c.created and math.isnan(back.rms)


def test_every_truncation_and_corruption_names_the_file_and_the_key(tmp_path):
    """Cut the file at every byte, and damage single bytes: it loads, or the error names the file and where.
    Never another exception (OpenCV's own parser aborted the process on one of these: a matrix key damaged)."""
    _, text = _saved(tmp_path)
    bad = tmp_path / "bad.yaml"
    rng = np.random.default_rng(3)
    cases = [text[:n] for n in range(len(text))]
    cases += [
        text[:k] + c + text[k + 1 :]
        for k, c in zip(rng.integers(0, len(text), 400), rng.choice(list('x0:-[]{}\n .9e!%"'), 400), strict=True)
    ]
    cases.append(text.replace("   cols: 3", "   co!s: 3", 1))  # the file that made OpenCV abort
    refused = 0
    for case in cases:
        bad.write_text(case)
        try:
            StereoCalibration.load(bad)
        except CalibrationError as exc:
            refused += 1
            message = str(exc)
            assert message.startswith(f"{bad}: "), message
            assert (
                "key '" in message
                or "line " in message
                or message.split(": ", 1)[1][:2]
                in ("K1", "K2", "D1", "D2", "R:", "R1", "R2", "T:", "P1", "P2", "Q:", "im", "ba")
            ), message
    assert refused > len(text)  # each truncation but the whole-line ones loses a required key or value
    with pytest.raises(CalibrationError, match=r"bad.yaml: line 11, key 'K1': bad matrix line 'co!s: 3'"):
        bad.write_text(cases[-1])
        StereoCalibration.load(bad)


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("focal_px: 178.", "focal_px: 180.", "key 'focal_px' is 180.0, but P1/P2 give 178.0: inconsistent"),
        ("baseline_m: 0.06", "baseline_m: 0.07", "key 'baseline_m'"),
        ("data: [ 1.0, 0.0, 0.0, -159.5", "data: [ 1.0, 0.0, 0.0, -100.5", r"Q: Q\[0,3\]"),
        (
            "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.0",
            "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 2.0",
            "R: not a rotation",
        ),
        ("image_width: 320", "image_width: 100", "K1: principal point"),
        ("image_width: 320", 'image_width: "320"', "key 'image_width' must be an integer"),
        ("K1: !!opencv-matrix", "K1: 3", "key 'K1': unexpected indented line 'rows: 3' \\(no !!opencv-matrix"),
        (
            "K1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
            "   data: [ 178.0, 0.0, 159.5, 0.0, 178.0, 119.5, 0.0, 0.0, 1.0 ]",
            "K1: 3",
            "key 'K1' must be an !!opencv-matrix, got 3",
        ),
        ("   rows: 3\n   cols: 3", "   rows: 2\n   cols: 3", "matrix has 9 values, rows x cols = 6"),
        ("source:", "source: x\nsource:", "key 'source': given twice"),
        ("%YAML:1.0", "%YAML:9.9", "unknown YAML directive"),
    ],
)
def test_inconsistent_files_are_refused_naming_the_key(tmp_path, old, new, match):
    path, text = _saved(tmp_path)
    assert old in text, old
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(CalibrationError, match=match):
        StereoCalibration.load(path)


def test_show_and_the_edge_report_a_corrupt_file_by_name_and_key(tmp_path, capsys):
    from robot_edge.vision.pipeline import VisionWorker

    path, text = _saved(tmp_path)
    path.write_text(text[: text.index("P2:") + 30])  # truncated inside P2
    assert main(["--show", str(path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"tetra calibrate: {path}: ") and "key 'P2'" in err and "Traceback" not in err

    class NoCamera:
        def calibration(self):
            return None

    worker = VisionWorker(NoCamera(), {"calibration": str(path)}, lambda _m: None)  # type: ignore[arg-type]
    status = worker.status()
    assert any(str(path) in w and "key 'P2'" in w for w in status["warnings"]), status["warnings"]
    assert status["calibration"] == "nominal"


def test_scaled_calibration_projects_like_a_resized_image():
    c = StereoCalibration.ideal(640, 480, 520.0, 0.08)
    s = c.scaled(320, 240)
    assert s.focal_px == pytest.approx(260.0) and s.baseline_m == pytest.approx(0.08)
    point = np.array([0.1, -0.05, 1.3, 1.0])
    for full, half in ((c.P1, s.P1), (c.P2, s.P2)):
        u, v, w = full @ point
        uh, vh, wh = half @ point
        # resizing by 1/2 maps pixel centre x to (x + 0.5) / 2 - 0.5
        assert uh / wh == pytest.approx((u / w + 0.5) / 2 - 0.5) and vh / wh == pytest.approx((v / w + 0.5) / 2 - 0.5)
    # and Q still reprojects a half-size disparity to the same depth
    x, y, d = 100.0, 60.0, 10.0
    _, _, Z, W = s.Q @ np.array([x, y, d, 1.0])
    assert pytest.approx(s.focal_px * s.baseline_m / d) == Z / W
    assert c.scaled(640, 480) is c
    with pytest.raises(CalibrationError, match="aspect"):
        c.scaled(320, 200)


def test_ros_camera_info_export(tmp_path):
    c = StereoCalibration.ideal(320, 240, 180.0, 0.06)
    left, right = write_ros_camera_info(c, tmp_path, "cam")
    text = right.read_text()
    for key in ("image_width: 320", "camera_name: cam_right", "distortion_model: plumb_bob", "projection_matrix:"):
        assert key in text
    data = text.split("projection_matrix:")[1].split("data: [")[1].split("]")[0]
    assert float(data.split(",")[3]) == pytest.approx(-180.0 * 0.06)
    assert left.name == "cam_left.yaml"


# -- the real chessboard pairs -------------------------------------------------------------------------------


@needs_data
def test_real_pairs_calibrate_below_the_rms_bound(real_report, tmp_path):
    r = real_report
    assert r.views == 9 and not r.skipped
    assert r.rms_stereo < 0.6  # the data's README: about 0.45, above 0.6 something is wrong
    assert r.rms_left < 0.6 and r.rms_right < 0.6
    assert r.rectified_row_error < 0.3 and r.epipolar_error < 0.3
    c = r.calibration
    # square size 25 mm: the pair's baseline comes out in metres (OpenCV's sample pairs: about 3.3 squares)
    assert 0.07 < c.baseline_m < 0.10
    c.save(tmp_path / "cal.yaml")
    back = StereoCalibration.load(tmp_path / "cal.yaml")
    assert np.allclose(back.P2, c.P2) and back.rms == pytest.approx(r.rms_stereo)


@needs_data
def test_rectified_images_have_corners_on_the_same_rows(real_report):
    """Independent check of the rectification: remap the real images, find the corners again."""
    rect = Rectifier(real_report.calibration)
    assert not rect.identity
    diffs = []
    for i in (1, 4, 7):
        left = cv2.imread(str(DATA / f"left0{i}.jpg"), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(DATA / f"right0{i}.jpg"), cv2.IMREAD_GRAYSCALE)
        rl, rr = rect.rectify(left, right)
        cl, cr = find_corners(rl, BOARD), find_corners(rr, BOARD)
        assert cl is not None and cr is not None
        diffs.append(np.abs(cl[:, 0, 1] - cr[:, 0, 1]))
        # and the left corner is to the right of its partner: positive disparity
        assert np.all(cl[:, 0, 0] > cr[:, 0, 0])
    assert float(np.mean(np.concatenate(diffs))) < 0.5


# -- coverage scoring (with images, no camera) ---------------------------------------------------------------


def board_image(width: int, height: int, homography: np.ndarray, square: int = 20) -> np.ndarray:
    """A 9x6-inner-corner chessboard (10x7 squares) drawn through ``homography`` onto a grey background."""
    cols, rows = BOARD[0] + 1, BOARD[1] + 1
    flat = np.full(((rows + 2) * square, (cols + 2) * square), 255, np.uint8)
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                flat[(r + 1) * square : (r + 2) * square, (c + 1) * square : (c + 2) * square] = 0
    return cv2.warpPerspective(flat, homography, (width, height), borderValue=180)


def placed(x: float, y: float, scale: float, tilt: float = 0.0, shear: float = 0.0) -> np.ndarray:
    """Homography that puts the flat board at (x, y) px, scaled and sheared, with a perspective tilt about its
    vertical axis."""
    h = np.array([[scale, shear * scale, x], [0, scale, y], [0, 0, 1.0]])
    if tilt:
        h = h @ np.array([[1, 0, 0], [0, 1, 0], [tilt, 0, 1.0]])
    return h


def test_view_parameters_follow_the_board():
    size = (640, 480)
    corners = {}
    for name, h in {"left": placed(20, 150, 1.0), "right": placed(380, 150, 1.0), "low": placed(200, 300, 1.0),
                    "big": placed(60, 40, 2.2), "tilted": placed(200, 150, 1.0, tilt=0.002)}.items():  # fmt: skip
        c = find_corners(board_image(*size, h), BOARD)
        assert c is not None, name
        corners[name] = view_parameters(c, BOARD, size)
    x, y, s, k = 0, 1, 2, 3
    assert corners["right"][x] > corners["left"][x] + 0.3
    assert corners["low"][y] > corners["left"][y] + 0.3
    assert corners["big"][s] > 2 * corners["left"][s]
    assert corners["left"][k] < 0.02 and corners["tilted"][k] > 0.1
    assert all(0.0 <= v <= 1.0 for p in corners.values() for v in p)


def test_tracker_refuses_near_duplicates_and_measures_coverage():
    size = (640, 480)
    tracker = CoverageTracker(BOARD, size)
    first = find_corners(board_image(*size, placed(30, 30, 1.0)), BOARD)
    nudged = find_corners(board_image(*size, placed(34, 31, 1.0)), BOARD)
    assert tracker.consider(first)
    assert not tracker.consider(first)  # the same view again
    assert not tracker.consider(nudged)  # a few pixels off is still the same view
    assert tracker.progress()[0] == 0.0 and not tracker.good_enough(min_views=1)
    views = [placed(x, y, s, t) for x, y, s, t in [
        (400, 30, 1.0, 0), (30, 300, 1.0, 0), (400, 300, 1.0, 0), (150, 100, 2.3, 0), (200, 150, 1.0, 0.0025),
        (60, 120, 1.0, -0.0012), (10, 10, 2.0, 0.0), (300, 200, 1.5, 0.0015),
    ]] + [placed(100, 150, 1.0, shear=0.4)]  # fmt: skip
    for h in views:
        c = find_corners(board_image(*size, h), BOARD)
        assert c is not None
        tracker.consider(c)
    progress = tracker.progress()
    assert progress[0] == 1.0 and progress[1] == 1.0  # X and Y fully covered
    assert progress[2] > 0.8 and progress[3] > 0.5
    assert "X    [####################] 100%" in tracker.bars()


@needs_data
def test_real_views_are_all_distinct_but_repeats_are_refused():
    tracker = CoverageTracker(BOARD, (640, 480))
    taken = 0
    for i in range(1, 10):
        c = find_corners(cv2.imread(str(DATA / f"left0{i}.jpg"), cv2.IMREAD_GRAYSCALE), BOARD)
        taken += tracker.consider(c)
    assert taken >= 6
    again = find_corners(cv2.imread(str(DATA / "left03.jpg"), cv2.IMREAD_GRAYSCALE), BOARD)
    assert not tracker.consider(again)


# -- the command -------------------------------------------------------------------------------------------


@needs_data
def test_command_from_pairs(tmp_path, capsys):
    out = tmp_path / "cal.yaml"
    assert main(["--pairs", str(DATA), "--square", "0.025", "-o", str(out), "--ros-dir", str(tmp_path / "ros")]) == 0
    text = capsys.readouterr().out
    assert "stereo" in text and "epipolar" in text and "rectified row error" in text
    cal = StereoCalibration.load(out)
    assert cal.views == 9 and cal.rms < 0.6 and (tmp_path / "ros" / "tetra_left.yaml").is_file()


@needs_data
@pytest.mark.slow
def test_command_live_from_a_replayed_folder(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(1, 10):
        left = cv2.imread(str(DATA / f"left0{i}.jpg"), cv2.IMREAD_GRAYSCALE)
        right = cv2.imread(str(DATA / f"right0{i}.jpg"), cv2.IMREAD_GRAYSCALE)
        merged = np.hstack([left, right])
        cv2.imwrite(str(frames / f"frame{i:02d}a.png"), merged)
        cv2.imwrite(str(frames / f"frame{i:02d}b.png"), merged)  # every view twice: the repeat is refused
    out = tmp_path / "cal.yaml"
    args = ["--live", "--replay", str(frames), "--min-views", "20", "--views-dir", str(tmp_path / "views"),
            "-o", str(out)]  # fmt: skip
    # nine views cannot reach --min-views 20: refused with the reason, nothing written
    assert main(args) == SHORT_VIEWS_EXIT
    captured = capsys.readouterr()
    assert "fewer than --min-views 20" in captured.err and "not written" in captured.err and not out.exists()
    assert main([*args, "--force"]) == 0
    captured = capsys.readouterr()
    text = captured.out
    assert "views, fewer than --min-views 20; coverage incomplete" in captured.err and "--force" in captured.err
    # a view's first frame has no previous one to show the board still; its second is taken (or refused as
    # too close to an earlier view)
    assert "board moving (not still since the previous frame): 9" in text
    cal = StereoCalibration.load(out)
    assert 6 <= cal.views <= 9 and cal.rms < 0.6
    assert len(list((tmp_path / "views").glob("left*.png"))) == cal.views


def test_command_show(tmp_path, capsys):
    path = tmp_path / "cal.yaml"
    StereoCalibration.ideal(320, 240, 178.0, 0.06).save(path)
    assert main(["--show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ideal calibration" in out and "178.00 px" in out and "60.00 mm" in out
    assert main(["--show", str(tmp_path / "missing.yaml")]) == 1
    assert "no such calibration file" in capsys.readouterr().err


@needs_data
@pytest.mark.slow
def test_command_live_from_the_robot_files_camera_table(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(1, 10):
        pair = [cv2.imread(str(DATA / f"{side}0{i}.jpg"), cv2.IMREAD_GRAYSCALE) for side in ("left", "right")]
        for repeat in "ab":  # held still for two frames: the board-speed check passes
            cv2.imwrite(str(frames / f"f{i}{repeat}.png"), np.hstack(pair))
    robot = tmp_path / "robot.toml"
    robot.write_text(f'[camera]\ndriver = "replay"\npath = "{frames}"\nrealtime = false\n')
    out = tmp_path / "cal.yaml"
    assert main(["--live", "--config", str(robot), "--min-views", "20", "--force", "-o", str(out)]) == 0
    assert StereoCalibration.load(out).rms < 0.6
    (tmp_path / "bad.toml").write_text("[robot]\n")
    assert main(["--live", "--config", str(tmp_path / "bad.toml")]) == 1
    assert "no [camera] table" in capsys.readouterr().err


def test_command_usage_errors(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--pairs", str(tmp_path), "--board", "nine"])
    assert exc.value.code == 2
    assert main(["--pairs", str(tmp_path), "--square", "-1"]) == 2
    assert main(["--pairs", str(tmp_path), "-o", str(tmp_path / "x.json")]) == 2
    assert main(["--pairs", str(tmp_path), "-o", str(tmp_path / "x.yaml")]) == 1  # empty folder
    assert "no left/right image pairs" in capsys.readouterr().err


def test_board_points_are_in_metres():
    pts = board_points(BOARD, 0.025)
    assert pts.shape == (54, 3) and pts[1, 0] == pytest.approx(0.025) and pts[9, 1] == pytest.approx(0.025)


def test_tetra_cli_dispatches_calibrate(capsys):
    from tetra.cli import main as tetra_main

    with pytest.raises(SystemExit) as exc:
        tetra_main(["calibrate", "--help"])
    assert exc.value.code == 0 and "--pairs" in capsys.readouterr().out


# -- the robot's own eye size: the refinement window from the corner spacing ------------------------------------


def _real_views(scale: float) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for i in range(1, 10):
        pair = [cv2.imread(str(DATA / f"{side}0{i}.jpg"), cv2.IMREAD_GRAYSCALE) for side in ("left", "right")]
        if scale != 1.0:
            pair = [cv2.resize(im, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) for im in pair]
        out.append((pair[0], pair[1]))
    return out


def _plain_opencv_rms(views: list[tuple[np.ndarray, np.ndarray]], half_window) -> float:
    """Stereo RMS of plain OpenCV (stereo_calib.cpp's calls) with cornerSubPix's half window given per board
    by ``half_window(spacing)``: the reference the tool is held to."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    lefts, rights = [], []
    for left, right in views:
        found = [cv2.findChessboardCorners(im, BOARD, flags=flags) for im in (left, right)]
        if not (found[0][0] and found[1][0]):
            continue
        refined = []
        for im, (_, c) in zip((left, right), found, strict=True):
            pts = c.reshape(BOARD[1], BOARD[0], 2)
            spacing = min(np.linalg.norm(np.diff(pts, axis=1), axis=2).min(),
                          np.linalg.norm(np.diff(pts, axis=0), axis=2).min())  # fmt: skip
            k = half_window(spacing)
            criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)
            refined.append(cv2.cornerSubPix(im, c.copy(), (k, k), (-1, -1), criteria).reshape(-1, 1, 2))
        lefts.append(refined[0])
        rights.append(refined[1])
    size = (views[0][0].shape[1], views[0][0].shape[0])
    obj = [board_points(BOARD, 0.025)] * len(lefts)
    _, k1, d1, _, _ = cv2.calibrateCamera(obj, lefts, size, None, None)
    _, k2, d2, _, _ = cv2.calibrateCamera(obj, rights, size, None, None)
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5)
    rms = cv2.stereoCalibrate(obj, lefts, rights, k1, d1, k2, d2, size, flags=cv2.CALIB_USE_INTRINSIC_GUESS,
                              criteria=criteria)[0]  # fmt: skip
    return float(rms)


def _ros_half_window(spacing: float) -> int:
    return math.ceil(0.5 * spacing)  # ROS camera_calibration: half the smallest corner distance


def _write_pairs(folder: Path, views) -> Path:
    folder.mkdir()
    for i, (left, right) in enumerate(views, 1):
        cv2.imwrite(str(folder / f"left{i:02d}.png"), left)
        cv2.imwrite(str(folder / f"right{i:02d}.png"), right)
    return folder


@needs_data
@pytest.mark.slow
@pytest.mark.parametrize("scale", [1.0, 0.5], ids=["640x480", "320x240"])
def test_real_pairs_at_both_eye_sizes_match_plain_opencv_with_a_correct_window(tmp_path, scale):
    views = _real_views(scale)
    report = calibrate_folder(_write_pairs(tmp_path / "pairs", views), BOARD, 0.025)
    assert report.calibration.image_size == (views[0][0].shape[1], views[0][0].shape[0])
    # the better of the two usual windows: ROS camera_calibration's (half the spacing), stereo_calib.cpp's 11
    reference = min(_plain_opencv_rms(views, _ros_half_window), _plain_opencv_rms(views, lambda _spacing: 11))
    assert report.rms_stereo <= 1.2 * reference, (report.rms_stereo, reference)
    assert report.rms_stereo < 0.5 and report.rectified_row_error < 0.3, report.text()
    # the old fixed 11x11 (23x23 px) window spans neighbouring corners at 320x240: far worse there
    if scale == 0.5:
        assert _plain_opencv_rms(views, lambda _spacing: 11) > 3 * report.rms_stereo


def test_refinement_window_follows_the_corner_spacing():
    assert subpix_window(10.0) == 3 and subpix_window(30.0) == 9  # 0.3 of the spacing
    assert subpix_window(100.0) == 11 and subpix_window(2.0) == 2 and subpix_window(math.nan) == 2
    small = board_image(320, 240, placed(40, 40, 0.6))  # 12 px squares
    c, why = detect_corners(small, BOARD)
    assert c is not None and why == ""
    assert corner_spacing(c, BOARD) == pytest.approx(12.0, abs=0.3)


def test_boards_at_the_image_border_are_refused_with_the_reason(monkeypatch):
    # a chessboard is only found with a quiet zone around it, so the 8 px rule is exercised with a wider border
    monkeypatch.setattr("robot_edge.vision.calibrate.BORDER_PX", 15)
    size = (320, 240)
    c, why = detect_corners(board_image(*size, placed(-5, 40, 0.6)), BOARD)  # first corner 18.5 px from the edge
    assert c is not None and why == ""
    c, why = detect_corners(board_image(*size, placed(-10, 40, 0.6)), BOARD)  # 13.5 px
    assert c is None and why == "board within 15 px of the image border"
    c, why = detect_corners(np.full((240, 320), 128, np.uint8), BOARD)
    assert c is None and why == "board not found"


def test_no_usable_pair_names_every_pair_and_its_reason(tmp_path, monkeypatch):
    monkeypatch.setattr("robot_edge.vision.calibrate.BORDER_PX", 15)
    blank = np.full((240, 320), 128, np.uint8)
    board = board_image(320, 240, placed(40, 40, 0.6))
    edge = board_image(320, 240, placed(-10, 40, 0.6))
    _write_pairs(tmp_path / "pairs", [(blank, blank), (board, blank), (edge, board)])
    with pytest.raises(CalibrationFailed) as exc:
        calibrate_folder(tmp_path / "pairs", BOARD, 0.025)
    text = str(exc.value)
    assert "left01.png (board not found in the left eye)" in text
    assert "left02.png (board not found in the right eye)" in text
    assert "left03.png (board within 15 px of the image border in the left eye)" in text


class _Stills:
    """A fake camera: the given merged frames in order, then the end of the source."""

    def __init__(self, frames):
        self.frames = list(frames)
        self.sequence = 0

    def read(self, timeout):
        from robot_edge.camera.base import Frame

        if not self.frames:
            return None
        image = self.frames.pop(0)
        self.sequence += 1
        return Frame(image, 0.0, self.sequence, 0)

    def status(self):
        return {"ended": not self.frames}


def test_live_refuses_a_moving_board_and_keeps_a_still_one():
    size = (320, 240)

    def merged(x: float) -> np.ndarray:
        im = board_image(*size, placed(x, 40, 0.6))
        return np.hstack([im, im])

    # a board sliding 6 px per frame (2 % of the width) is never taken; held still for two frames it is
    moving = [merged(40 + 6 * i) for i in range(6)]
    views = collect_live(_Stills(moving), BOARD, min_views=1, out=open("/dev/null", "w"))  # noqa: SIM115
    assert not views.lefts and views.refused == {"board moving (not still since the previous frame)": 6}
    assert views.stopped == "the source ended"
    views = collect_live(_Stills([merged(40), merged(40.5)]), BOARD, min_views=1, out=open("/dev/null", "w"))  # noqa: SIM115
    assert len(views.lefts) == 1
    assert "fewer than" not in views.shortfall(1) and "coverage incomplete" in views.shortfall(1)
    # with the check off the first sliding frame is taken
    views = collect_live(_Stills(moving[:1]), BOARD, min_views=1, max_speed=0, out=open("/dev/null", "w"))  # noqa: SIM115
    assert len(views.lefts) == 1
