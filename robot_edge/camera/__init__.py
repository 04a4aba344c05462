"""Stereo camera drivers behind one interface (:mod:`robot_edge.camera.base`).

Drivers: ``opencv`` (a USB side-by-side stereo camera through cv2.VideoCapture), ``replay`` (a video file or
a folder of images), ``sim`` (the MuJoCo simulation, in :mod:`robot_edge.sim.camera`). Build one with
:func:`open_camera`; driver modules are imported only when chosen.
"""

from robot_edge.camera.base import MERGED_HEIGHT, MERGED_WIDTH, Camera, CameraError, Frame, split_stereo
from robot_edge.camera.factory import open_camera

__all__ = ["MERGED_HEIGHT", "MERGED_WIDTH", "Camera", "CameraError", "Frame", "open_camera", "split_stereo"]
