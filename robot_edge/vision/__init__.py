"""Stereo vision on the edge: calibration, rectification, disparity, depth, nearest obstacle (Sec. V-C, V-D)."""
