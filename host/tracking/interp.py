"""Launcher of tracking stage 3, frame-cache fetch and interpolation (kernels/tracking/interp.cl).

Reference: host/reference/tracking/interp.py. Test: tests/tracking/test_interp.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class TrackInterp(StageLauncher):
    kernel_name = "track_interp"
    args = ("n_blk", "frame", "width")
    inputs = ("ch_project_to_interp",)
    outputs = ("ch_interp_to_residual",)
