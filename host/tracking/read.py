"""Launcher of tracking stage 1, keypoint read (kernels/tracking/read.cl).

Reference: host/reference/tracking/read.py. Test: tests/tracking/test_read.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class TrackRead(StageLauncher):
    kernel_name = "track_read"
    args = ("kp_xyzd", "kp_iv", "n_blk")
    outputs = ("ch_read_to_project", "ch_read_to_residual")
