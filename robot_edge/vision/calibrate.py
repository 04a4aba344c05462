"""``tetra calibrate``: stereo calibration from chessboard views (Sec. V-D: "a standard checkerboard method").

The procedure is that of OpenCV's samples/cpp/stereo_calib.cpp: find the chessboard's inner corners in both
eyes (``findChessboardCorners`` with adaptive threshold and normalisation), refine them to sub-pixel accuracy
(``cornerSubPix``, in a window sized from the measured corner spacing: :func:`subpix_window`), calibrate
each lens (``calibrateCamera``: camera matrix and distortion), then the pair (``stereoCalibrate``, starting
from those intrinsics: R, T, E, F), then the rectification (``stereoRectify``: R1, R2, P1, P2, Q). It reports the
RMS reprojection errors and two epipolar errors: the
sample's (distance of each corner to the epipolar line of its partner, from F) and the one that matters to
block matching (the row difference |y_left - y_right| of corresponding corners after rectification).

Two sources of views:

- ``--pairs DIR``: a folder of left/right image pairs (``left01.jpg`` + ``right01.jpg``, ...), each eye
  its own image, or ``--merged`` for side-by-side frames.
- ``--live``: frames from a camera (``--device`` for the USB camera, ``--replay`` for a recorded folder or
  video). Like ROS camera_calibration, every view with the board in both eyes is scored on X, Y, size and
  skew coverage; a view too close to one already taken is refused; progress bars show how much of each range
  is covered, and the calibration runs once every range is covered (or enough views were taken).

The result is one calibration file (OpenCV FileStorage YAML, documented in docs/vision.md and in
:mod:`robot_edge.vision.calibration`) that the edge loads through ``vision.calibration``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import cv2
import numpy as np
from numpy.typing import NDArray

from robot_edge.vision.calibration import StereoCalibration, write_ros_camera_info

Corners = NDArray[np.float32]
"""(N, 1, 2) float32 corner positions, as OpenCV returns them."""

SUBPIX_WINDOW_FRACTION = 0.3
"""cornerSubPix half-window as a fraction of the smallest distance between neighbouring corners. OpenCV takes
winSize as a half size, so the search window spans 0.6 of the spacing: two neighbours' windows never overlap
and none reaches another corner's gradients. stereo_calib.cpp's fixed 11 (a 23x23 px window) spans two
corners at 320x240 (about 10-15 px apart), which gave a stereo RMS of 1.9 px on the shared pairs; ROS
camera_calibration uses half the spacing, 0.3 gives the lowest RMS at both 640x480 and 320x240 there
(docs/vision.md)."""
SUBPIX_WINDOW_MIN = 2
"""Smallest cornerSubPix half-window (px)."""
SUBPIX_WINDOW_MAX = 11
"""Largest cornerSubPix half-window (px): stereo_calib.cpp's, for boards that fill a large image."""
BORDER_PX = 8
"""px. A board with a corner this close to the image edge is refused (ROS camera_calibration's BORDER): its
corners cannot be refined inside the image and are often the wrong ones."""
MAX_BOARD_SPEED = 0.005
"""Live mode: largest mean corner motion since the previous frame, as a fraction of the image width per frame
(0.5 % of the width: 1.6 px at 320 px). A moving board is blurred and, with a rolling shutter or two eyes not
exposed at the same instant, its two views disagree; ROS camera_calibration's ``max_chessboard_speed``."""
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 0.01)
"""cornerSubPix stop: 30 iterations or 0.01 px (stereo_calib.cpp)."""
STEREO_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-5)
"""stereoCalibrate stop: 100 iterations or 1e-5 (stereo_calib.cpp)."""

PARAM_NAMES = ("X", "Y", "Size", "Skew")
PARAM_RANGES = (0.7, 0.7, 0.4, 0.5)
"""How much spread of each parameter counts as full coverage (ROS camera_calibration's param_ranges)."""
DUPLICATE_DISTANCE = 0.2
"""A view whose parameters are within this Manhattan distance of a taken one is refused (ROS: 0.2)."""


class CalibrationFailed(RuntimeError):
    """Too few usable views, or OpenCV could not calibrate them."""


# -- corners ---------------------------------------------------------------------------------------------


def corner_spacing(corners: Corners, board: tuple[int, int]) -> float:
    """px. The smallest distance between neighbouring corners of a board (along its rows and its columns)."""
    cols, rows = board
    pts = corners.reshape(rows, cols, 2).astype(np.float64)
    along = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    across = np.linalg.norm(np.diff(pts, axis=0), axis=2)
    return float(min(along.min(), across.min()))


def subpix_window(spacing: float) -> int:
    """cornerSubPix half-window (px) for corners ``spacing`` px apart (:data:`SUBPIX_WINDOW_FRACTION`)."""
    k = round(SUBPIX_WINDOW_FRACTION * spacing) if math.isfinite(spacing) else SUBPIX_WINDOW_MIN
    return int(min(SUBPIX_WINDOW_MAX, max(SUBPIX_WINDOW_MIN, k)))


def detect_corners(image: NDArray[np.uint8], board: tuple[int, int]) -> tuple[Corners | None, str]:
    """Sub-pixel inner corners of a ``board`` = (columns, rows) chessboard in a grey or BGR image, and "" ; or
    None and the reason the view is unusable ("board not found", "board touches the image border")."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(grey, board, flags=flags)
    if not found:
        return None, "board not found"
    pts = np.asarray(corners, np.float32).reshape(-1, 1, 2)  # OpenCV 4 and 5 differ in shape
    height, width = grey.shape[:2]
    x, y = pts[:, 0, 0], pts[:, 0, 1]
    margin = min(x.min(), y.min(), width - 1 - x.max(), height - 1 - y.max())
    if margin < BORDER_PX:
        return None, f"board within {BORDER_PX} px of the image border"
    k = subpix_window(corner_spacing(pts, board))
    refined = cv2.cornerSubPix(grey, pts, (k, k), (-1, -1), SUBPIX_CRITERIA)
    result: Corners = np.asarray(refined, np.float32).reshape(-1, 1, 2)
    return result, ""


def find_corners(image: NDArray[np.uint8], board: tuple[int, int]) -> Corners | None:
    """Sub-pixel inner corners of a ``board`` = (columns, rows) chessboard, or None (see :func:`detect_corners`)."""
    return detect_corners(image, board)[0]


def same_order(left: Corners, right: Corners) -> Corners:
    """``right`` in the order of ``left``: findChessboardCorners may list a board's corners from either end
    (the board turned by 180 degrees looks the same), and the two eyes of a stereo pair see corresponding
    corners on nearly the same rows, so the right eye's list is reversed when that matches the rows better."""
    dy = np.abs(left[:, 0, 1] - right[:, 0, 1]).mean()
    flipped = right[::-1]
    if np.abs(left[:, 0, 1] - flipped[:, 0, 1]).mean() < dy:
        return np.ascontiguousarray(flipped)
    return right


def board_speed(corners: Corners, previous: Corners | None, width: int) -> float:
    """Mean corner motion since the previous frame's corners, as a fraction of the image width (inf if there
    is no previous frame, so a board must be seen still in two consecutive frames)."""
    if previous is None or previous.shape != corners.shape:
        return math.inf
    motion = np.linalg.norm(corners.reshape(-1, 2) - previous.reshape(-1, 2), axis=1)
    return float(np.mean(motion)) / width


def board_points(board: tuple[int, int], square_size: float) -> NDArray[np.float32]:
    """(N, 3) chessboard corner positions in the board's frame (m), row by row as findChessboardCorners orders them."""
    cols, rows = board
    points = np.zeros((cols * rows, 3), np.float32)
    points[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_size
    return points


# -- coverage scoring (ROS camera_calibration) ---------------------------------------------------------------


def outside_corners(corners: Corners, board: tuple[int, int]) -> NDArray[np.float64]:
    """The board's four outer corners (up-left, up-right, down-right, down-left) as a (4, 2) array."""
    cols, rows = board
    c = corners.reshape(-1, 2).astype(np.float64)
    return np.array([c[0], c[cols - 1], c[cols * rows - 1], c[cols * (rows - 1)]])


def view_parameters(corners: Corners, board: tuple[int, int], image_size: tuple[int, int]) -> tuple[float, ...]:
    """ROS camera_calibration's view parameters, each in [0, 1]: X and Y (where the board is, with the image
    shrunk by half the board's size so big boards can still vary), Size (sqrt of the board's area over the
    image's) and Skew (how far the top-right angle is from 90 degrees, doubled, capped at 1)."""
    width, height = image_size
    up_left, up_right, down_right, down_left = outside_corners(corners, board)
    a, b, c = up_right - up_left, down_right - up_right, down_left - down_right
    p, q = b + c, a + b
    area = abs(p[0] * q[1] - p[1] * q[0]) / 2.0
    ab, cb = up_left - up_right, down_right - up_right
    cos_angle = float(np.dot(ab, cb) / (np.linalg.norm(ab) * np.linalg.norm(cb)))
    skew = min(1.0, 2.0 * abs(math.pi / 2.0 - math.acos(max(-1.0, min(1.0, cos_angle)))))
    border = math.sqrt(area)
    pts = corners.reshape(-1, 2)
    p_x = min(1.0, max(0.0, (float(np.mean(pts[:, 0])) - border / 2) / max(1e-9, width - border)))
    p_y = min(1.0, max(0.0, (float(np.mean(pts[:, 1])) - border / 2) / max(1e-9, height - border)))
    p_size = math.sqrt(area / (width * height))
    return (p_x, p_y, p_size, skew)


def _manhattan(p: Sequence[float], q: Sequence[float]) -> float:
    return sum(abs(a - b) for a, b in zip(p, q, strict=True))


@dataclass
class CoverageTracker:
    """Which views to keep, and how well the kept ones cover X, Y, size and skew (ROS camera_calibration)."""

    board: tuple[int, int]
    image_size: tuple[int, int]
    params: list[tuple[float, ...]] = field(default_factory=list)

    def consider(self, corners: Corners) -> bool:
        """Score a view (left-eye corners); keep it and return True unless it nearly duplicates a kept one."""
        p = view_parameters(corners, self.board, self.image_size)
        if self.params and min(_manhattan(p, q) for q in self.params) <= DUPLICATE_DISTANCE:
            return False
        self.params.append(p)
        return True

    def progress(self) -> tuple[float, ...]:
        """Per parameter, the covered spread over its target range, in [0, 1]. Size and skew count from 0, so
        that small or flat boards alone never look like coverage (as in ROS)."""
        if not self.params:
            return (0.0,) * 4
        lo = [min(p[i] for p in self.params) for i in range(4)]
        hi = [max(p[i] for p in self.params) for i in range(4)]
        lo[2] = lo[3] = 0.0
        return tuple(min(1.0, (h - low) / r) for low, h, r in zip(lo, hi, PARAM_RANGES, strict=True))

    def good_enough(self, min_views: int = 8, plenty: int = 40) -> bool:
        """Every range covered with at least ``min_views`` views, or ``plenty`` views whatever the coverage."""
        n = len(self.params)
        return n >= plenty or (n >= min_views and all(p >= 1.0 for p in self.progress()))

    def bars(self, width: int = 20) -> str:
        """Progress bars as text: ``X [#####.....] 50%  Y ...``."""
        parts = []
        for name, p in zip(PARAM_NAMES, self.progress(), strict=True):
            filled = round(p * width)
            parts.append(f"{name:<4} [{'#' * filled}{'.' * (width - filled)}] {p * 100:3.0f}%")
        return "  ".join(parts)


# -- calibration -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CalibrationReport:
    """What a calibration achieved."""

    calibration: StereoCalibration
    rms_left: float
    rms_right: float
    rms_stereo: float
    epipolar_error: float
    """px. Mean distance of each undistorted corner to its partner's epipolar line (stereo_calib.cpp)."""
    rectified_row_error: float
    """px. Mean |y_left - y_right| of corresponding corners after rectification."""
    rectified_row_error_max: float
    """px. Largest |y_left - y_right| after rectification."""
    views: int
    skipped: list[str]

    def text(self) -> str:
        c = self.calibration
        return "\n".join([
            f"views used: {self.views}" + (f" (skipped: {', '.join(self.skipped)})" if self.skipped else ""),
            f"RMS reprojection error: left {self.rms_left:.3f} px, right {self.rms_right:.3f} px, "
            f"stereo {self.rms_stereo:.3f} px",
            f"epipolar error: {self.epipolar_error:.3f} px (corners to epipolar lines)",
            f"rectified row error: mean {self.rectified_row_error:.3f} px, max {self.rectified_row_error_max:.3f} px",
            f"rectified focal length {c.focal_px:.1f} px, baseline {c.baseline_m * 1000:.2f} mm, "
            f"image {c.image_width}x{c.image_height} per eye",
        ])  # fmt: skip


def calibrate_stereo(
    left: Sequence[Corners],
    right: Sequence[Corners],
    image_size: tuple[int, int],
    board: tuple[int, int],
    square_size: float,
    *,
    alpha: float = 0.0,
    skipped: Sequence[str] = (),
) -> CalibrationReport:
    """Calibrate a stereo pair from corresponding corner sets (one per view, left and right).

    ``image_size`` is (width, height) of one eye; ``square_size`` in metres makes T and the baseline metres.
    ``alpha`` is stereoRectify's free scaling: 0 keeps only valid pixels (no black borders, which would make
    false matches), 1 keeps every source pixel.
    """
    if len(left) != len(right):
        raise CalibrationFailed(f"{len(left)} left and {len(right)} right corner sets")
    if len(left) < 3:
        why = "".join(f"\n  {reason}" for reason in skipped)
        raise CalibrationFailed(
            f"need at least 3 views with the board in both eyes, got {len(left)}" + (f"; unusable:{why}" if why else "")
        )
    obj = [board_points(board, square_size)] * len(left)
    try:
        rms_l, k1, d1, _, _ = cv2.calibrateCamera(obj, list(left), image_size, None, None)
        rms_r, k2, d2, _, _ = cv2.calibrateCamera(obj, list(right), image_size, None, None)
        rms, k1, d1, k2, d2, r, t, _e, f = cv2.stereoCalibrate(
            obj, list(left), list(right), k1, d1, k2, d2, image_size,
            flags=cv2.CALIB_USE_INTRINSIC_GUESS, criteria=STEREO_CRITERIA,
        )  # fmt: skip
        r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
            k1, d1, k2, d2, image_size, r, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha
        )
    except cv2.error as exc:
        raise CalibrationFailed(f"OpenCV could not calibrate these views: {exc.msg.strip()}") from exc
    # the sample's epipolar check: undistorted points against the partner's epipolar line from F
    errors = []
    for cl, cr in zip(left, right, strict=True):
        ul = cv2.undistortPoints(cl, k1, d1, P=k1)
        ur = cv2.undistortPoints(cr, k2, d2, P=k2)
        lines_l = cv2.computeCorrespondEpilines(ul, 1, f).reshape(-1, 3)
        lines_r = cv2.computeCorrespondEpilines(ur, 2, f).reshape(-1, 3)
        pl, pr = ul.reshape(-1, 2), ur.reshape(-1, 2)
        errors.append(np.abs(pl[:, 0] * lines_r[:, 0] + pl[:, 1] * lines_r[:, 1] + lines_r[:, 2]))
        errors.append(np.abs(pr[:, 0] * lines_l[:, 0] + pr[:, 1] * lines_l[:, 1] + lines_l[:, 2]))
    epipolar = float(np.mean(np.concatenate(errors)))
    rows = []
    for cl, cr in zip(left, right, strict=True):
        yl = cv2.undistortPoints(cl, k1, d1, R=r1, P=p1).reshape(-1, 2)[:, 1]
        yr = cv2.undistortPoints(cr, k2, d2, R=r2, P=p2).reshape(-1, 2)[:, 1]
        rows.append(np.abs(yl - yr))
    row_err = np.concatenate(rows)
    calibration = StereoCalibration(
        image_width=int(image_size[0]), image_height=int(image_size[1]), K1=k1, D1=d1, K2=k2, D2=d2, R=r,
        T=t.reshape(3, 1), R1=r1, R2=r2, P1=p1, P2=p2, Q=q, source="chessboard", rms=float(rms),
        rms_left=float(rms_l), rms_right=float(rms_r), epipolar_error=float(np.mean(row_err)),
        board_cols=board[0], board_rows=board[1], square_size=float(square_size), views=len(left),
    )  # fmt: skip
    return CalibrationReport(
        calibration=calibration, rms_left=float(rms_l), rms_right=float(rms_r), rms_stereo=float(rms),
        epipolar_error=epipolar, rectified_row_error=float(np.mean(row_err)),
        rectified_row_error_max=float(np.max(row_err)), views=len(left), skipped=list(skipped),
    )  # fmt: skip


def split_merged(image: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Left and right halves of a side-by-side frame."""
    half = image.shape[1] // 2
    return image[:, :half], image[:, half : 2 * half]


def calibrate_folder(
    folder: Path, board: tuple[int, int], square_size: float, *, merged: bool = False, alpha: float = 0.0,
    log: TextIO | None = None,
) -> CalibrationReport:  # fmt: skip
    """Calibrate from a folder of left/right pairs (or of merged frames with ``merged``)."""
    from robot_edge.camera.replay import IMAGE_SUFFIXES, find_pairs

    if not folder.is_dir():
        raise CalibrationFailed(f"{folder} is not a folder")
    views: list[tuple[str, NDArray[np.uint8], NDArray[np.uint8]]] = []
    if merged:
        for p in sorted(q for q in folder.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES):
            image = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if image is not None:
                views.append((p.name, *split_merged(image)))
    else:
        for lp, rp in find_pairs(folder):
            left, right = cv2.imread(str(lp), cv2.IMREAD_GRAYSCALE), cv2.imread(str(rp), cv2.IMREAD_GRAYSCALE)
            if left is not None and right is not None:
                views.append((lp.name, left, right))
    if not views:
        raise CalibrationFailed(f"{folder}: no {'merged images' if merged else 'left/right image pairs'} found")
    size = (views[0][1].shape[1], views[0][1].shape[0])
    lefts, rights, skipped = [], [], []
    for name, left, right in views:
        if (left.shape[1], left.shape[0]) != size or right.shape != left.shape:
            skipped.append(
                f"{name} (size {left.shape[1]}x{left.shape[0]}, right {right.shape[1]}x{right.shape[0]}; "
                f"the first pair is {size[0]}x{size[1]})"
            )
            continue
        cl, why_left = detect_corners(left, board)
        cr, why_right = detect_corners(right, board)
        if cl is None or cr is None:
            skipped.append(f"{name} ({why_left or why_right} in the {'left' if cl is None else 'right'} eye)")
            continue
        lefts.append(cl)
        rights.append(same_order(cl, cr))
        if log is not None:
            print(f"  {name}: board found in both eyes", file=log)
    return calibrate_stereo(lefts, rights, size, board, square_size, alpha=alpha, skipped=skipped)


@dataclass
class LiveViews:
    """What :func:`collect_live` took: corner sets of both eyes, the eye size, the coverage, why frames were
    refused (reason -> count) and why taking views stopped."""

    lefts: list[Corners] = field(default_factory=list)
    rights: list[Corners] = field(default_factory=list)
    size: tuple[int, int] = (0, 0)
    tracker: CoverageTracker | None = None
    refused: dict[str, int] = field(default_factory=dict)
    stopped: str = ""

    def refuse(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1

    def shortfall(self, min_views: int) -> str:
        """Why these views are not enough for a calibration to trust ("" if they are): too few views, or a
        parameter whose range is not covered."""
        problems = []
        if len(self.lefts) < min_views:
            problems.append(f"{len(self.lefts)} views, fewer than --min-views {min_views}")
        progress = self.tracker.progress() if self.tracker is not None else (0.0,) * 4
        short = [f"{n} {p * 100:.0f}%" for n, p in zip(PARAM_NAMES, progress, strict=True) if p < 1.0]
        if short:
            problems.append("coverage incomplete (" + ", ".join(short) + ")")
        return "; ".join(problems)

    def refusals(self) -> str:
        """The refused frames per reason, as text."""
        return ", ".join(f"{reason}: {n}" for reason, n in sorted(self.refused.items(), key=lambda kv: -kv[1]))


def collect_live(
    camera: Any, board: tuple[int, int], *, min_views: int = 8, max_views: int = 40, timeout: float = 300.0,
    views_dir: Path | None = None, out: TextIO | None = None, max_speed: float = MAX_BOARD_SPEED,
) -> LiveViews:  # fmt: skip
    """Take views from a connected camera until the coverage is good enough, ``max_views`` are taken, the
    source ends or ``timeout`` s pass (Ctrl-C also ends it). A frame counts only if the board is found in both
    eyes clear of the border, has moved by at most ``max_speed`` (fraction of the width per frame; <= 0: no
    check) since the previous frame, and is not a near-duplicate of a kept view. Accepted frames are saved to
    ``views_dir`` (as leftNN.png/rightNN.png) when given."""
    out = sys.stdout if out is None else out
    views = LiveViews()
    previous: Corners | None = None
    previous_sequence: int | None = None
    deadline = time.monotonic() + timeout
    idle = 0
    views.stopped = f"--timeout {timeout:g} s reached"
    try:
        while time.monotonic() < deadline:
            if len(views.lefts) >= max_views:
                views.stopped = f"--max-views {max_views} taken"
                break
            frame = camera.read(1.0)
            if frame is None:
                idle += 1
                status = camera.status()
                if status.get("ended") or idle > 30:
                    views.stopped = "the source ended" if status.get("ended") else "no frames for 30 s"
                    break
                continue
            idle = 0
            grey = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_BGR2GRAY)
            left, right = split_merged(grey)
            views.size = (left.shape[1], left.shape[0])
            if views.tracker is None:
                views.tracker = CoverageTracker(board, views.size)
            consecutive = previous_sequence is not None and frame.sequence == previous_sequence + 1
            last = previous if consecutive else None
            previous, previous_sequence = None, frame.sequence
            cl, why = detect_corners(left, board)
            if cl is None:
                views.refuse(f"{why} (left eye)")
                continue
            previous = cl
            cr, why = detect_corners(right, board)
            if cr is None:
                views.refuse(f"{why} (right eye)")
                continue
            if max_speed > 0 and not board_speed(cl, last, views.size[0]) <= max_speed:
                views.refuse("board moving (not still since the previous frame)")
                continue
            if not views.tracker.consider(cl):
                views.refuse("too close to a view already taken")
                print(f"frame {frame.sequence}: too close to a view already taken, refused", file=out)
                continue
            views.lefts.append(cl)
            views.rights.append(same_order(cl, cr))
            if views_dir is not None:
                views_dir.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(views_dir / f"left{len(views.lefts):02d}.png"), left)
                cv2.imwrite(str(views_dir / f"right{len(views.lefts):02d}.png"), right)
            print(f"view {len(views.lefts):2d} taken  {views.tracker.bars()}", file=out)
            if views.tracker.good_enough(min_views, plenty=max_views):
                views.stopped = "coverage is good enough"
                print("coverage is good enough: calibrating", file=out)
                break
    except KeyboardInterrupt:
        views.stopped = "interrupted"
        print("interrupted: calibrating with the views taken so far", file=out)
    return views


# -- command line ----------------------------------------------------------------------------------------


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"board {text!r}: expected COLSxROWS inner corners, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise argparse.ArgumentTypeError(f"board {text!r}: need at least 2x2 inner corners")
    return cols, rows


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tetra calibrate", description=__doc__.split("\n\n")[0])
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--pairs", type=Path, metavar="DIR", help="folder of left/right chessboard image pairs")
    src.add_argument("--live", action="store_true", help="take views live from a camera (--device or --replay)")
    src.add_argument("--show", type=Path, metavar="FILE", help="check a calibration file and print what it holds")
    parser.add_argument("--merged", action="store_true", help="with --pairs: the folder holds side-by-side frames")
    parser.add_argument("--device", default="0", help="live: V4L2 index or device path of the stereo camera")
    parser.add_argument("--replay", type=Path, help="live: take frames from a recorded folder or video instead")
    parser.add_argument("--config", type=Path, metavar="ROBOT_TOML",
                        help="live: use the camera of this robot file's [camera] table, as the edge does")  # fmt: skip
    parser.add_argument("--board", type=_board, default=(9, 6), help="inner corners COLSxROWS (default 9x6)")
    parser.add_argument("--square", type=float, default=0.025, help="chessboard square side in metres (0.025)")
    parser.add_argument("--alpha", type=float, default=0.0, help="stereoRectify alpha: 0 valid pixels only .. 1 all")
    parser.add_argument("--min-views", type=int, default=8, help="live: fewest views before calibrating (8)")
    parser.add_argument("--max-views", type=int, default=40, help="live: stop taking views at this many (40)")
    parser.add_argument("--timeout", type=float, default=300.0, help="live: give up taking views after this many s")
    parser.add_argument("--views-dir", type=Path, help="live: save accepted views here (re-run later with --pairs)")
    parser.add_argument("-o", "--output", type=Path, default=Path("stereo_calibration.yaml"),
                        help="calibration file to write (OpenCV FileStorage YAML)")  # fmt: skip
    parser.add_argument("--ros-dir", type=Path, help="also write ROS camera_info YAML files (left, right) here")
    parser.add_argument("--max-rms", type=float, default=1.0,
                        help="refuse to write a calibration whose stereo RMS exceeds this (px, 1.0)")  # fmt: skip
    parser.add_argument("--max-speed", type=float, default=MAX_BOARD_SPEED,
                        help="live: refuse views whose board moved more than this fraction of the image width "
                             f"per frame ({MAX_BOARD_SPEED}; 0 switches the check off)")  # fmt: skip
    parser.add_argument("--force", action="store_true",
                        help="live: write the calibration even when the views are too few or do not cover the "
                             "image (warns instead of refusing)")  # fmt: skip
    return parser


SHORT_VIEWS_EXIT = 3
"""Exit status of a live calibration that stopped with too few views or incomplete coverage (not written)."""


def main(argv: list[str]) -> int:
    """Entry point of ``tetra calibrate``; returns 0 on success, 1 if calibration failed, 2 on bad usage, and
    :data:`SHORT_VIEWS_EXIT` when live views stopped short of ``--min-views`` or full coverage (without
    ``--force``: the file is then not written)."""
    args = build_parser().parse_args(argv)
    if args.show is not None:
        return _show(args.show)
    if not (math.isfinite(args.square) and args.square > 0):
        print(f"tetra calibrate: --square {args.square}: must be a positive length in metres", file=sys.stderr)
        return 2
    if args.output.suffix.lower() not in (".yaml", ".yml"):
        print(f"tetra calibrate: --output {args.output}: use a .yaml or .yml name", file=sys.stderr)
        return 2
    try:
        if args.pairs is not None:
            print(f"calibrating from {args.pairs} (board {args.board[0]}x{args.board[1]}, square {args.square} m)")
            report = calibrate_folder(args.pairs, args.board, args.square, merged=args.merged, alpha=args.alpha,
                                      log=sys.stdout)  # fmt: skip
            short = ""
        else:
            report, short = _live(args)
    except CalibrationFailed as exc:
        print(f"tetra calibrate: {exc}", file=sys.stderr)
        return 1
    print(report.text())
    if short:
        if not args.force:
            print(f"tetra calibrate: {short}: not written (take more views across the whole image, near and far, "
                  "tilted; or --force to write it anyway)", file=sys.stderr)  # fmt: skip
            return SHORT_VIEWS_EXIT
        print(f"tetra calibrate: warning: {short}; written anyway (--force)", file=sys.stderr)
    if not report.rms_stereo <= args.max_rms:
        print(f"tetra calibrate: stereo RMS {report.rms_stereo:.3f} px exceeds --max-rms {args.max_rms}: not written "
              "(take more, sharper views covering the whole image)", file=sys.stderr)  # fmt: skip
        return 1
    report.calibration.save(args.output)
    print(f"wrote {args.output}")
    if args.ros_dir is not None:
        for path in write_ros_camera_info(report.calibration, args.ros_dir):
            print(f"wrote {path}")
    return 0


def _show(path: Path) -> int:
    from robot_edge.vision.calibration import CalibrationError

    try:
        c = StereoCalibration.load(path)
    except CalibrationError as exc:
        print(f"tetra calibrate: {exc}", file=sys.stderr)
        return 1
    print(f"{path}: {c.source} calibration made {c.created}")
    print(f"  image {c.image_width}x{c.image_height} per eye; rectified focal length {c.focal_px:.2f} px, "
          f"baseline {c.baseline_m * 1000:.2f} mm")  # fmt: skip
    if c.views:
        print(f"  {c.views} views of a {c.board_cols}x{c.board_rows} board, squares {c.square_size * 1000:.1f} mm; "
              f"RMS left {c.rms_left:.3f}, right {c.rms_right:.3f}, stereo {c.rms:.3f} px; "
              f"rectified row error {c.epipolar_error:.3f} px")  # fmt: skip
    d = c.focal_px * c.baseline_m
    print(f"  depth at disparity 1 / 16 / 64 px: {d:.2f} / {d / 16:.3f} / {d / 64:.3f} m")
    return 0


def _camera_from_config(path: Path) -> Any:
    """The camera the robot file's ``[camera]`` table describes (through the same factory as the edge)."""
    import tomllib

    from common.config import RobotConfig
    from robot_edge.camera import open_camera

    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise CalibrationFailed(f"{path}: cannot read the robot file ({exc})") from exc
    section = data.get("camera")
    if not isinstance(section, dict):
        raise CalibrationFailed(f"{path}: no [camera] table")
    return open_camera(section, RobotConfig(), {"config_dir": str(path.parent)})


def _live(args: argparse.Namespace) -> tuple[CalibrationReport, str]:
    from robot_edge.camera.base import CameraError

    camera: Any
    try:
        if args.config is not None:
            camera = _camera_from_config(args.config)
        elif args.replay is not None:
            from robot_edge.camera.replay import ReplayCamera

            camera = ReplayCamera(args.replay, realtime=False, loop=False)
        else:
            from robot_edge.camera.opencv_camera import OpenCVCamera

            camera = OpenCVCamera(args.device)
        with camera:
            print("show the chessboard to both lenses: move it across the image, near and far, tilted")
            views = collect_live(
                camera,
                args.board,
                min_views=args.min_views,
                max_views=args.max_views,
                timeout=args.timeout,
                views_dir=args.views_dir,
                max_speed=args.max_speed,
            )
        camera_status = camera.status()
    except CameraError as exc:
        raise CalibrationFailed(str(exc)) from exc
    print(f"stopped: {views.stopped}; {len(views.lefts)} views taken"
          + (f"; frames refused: {views.refusals()}" if views.refused else ""))  # fmt: skip
    if len(views.lefts) < 3:
        why = [f"frames refused: {views.refusals()}"] if views.refused else ["no frame showed the board"]
        if camera_status.get("last_error"):
            why.append(f"the camera says: {camera_status['last_error']}")
        raise CalibrationFailed(f"only {len(views.lefts)} views taken ({views.stopped}); " + "; ".join(why))
    report = calibrate_stereo(views.lefts, views.rights, views.size, args.board, args.square, alpha=args.alpha)
    return report, views.shortfall(args.min_views)
