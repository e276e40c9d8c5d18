"""Launcher of tracking stage 4, residual and weights (kernels/tracking/residual.cl).

Reference: host/reference/tracking/residual.py. Test: tests/tracking/test_residual.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class TrackResidual(StageLauncher):
    kernel_name = "track_residual"
    args = ("n_blk", "T", "cam", "aff_a", "aff_b")
    inputs = ("ch_read_to_residual", "ch_project_to_residual", "ch_interp_to_residual")
    outputs = ("ch_residual_to_accumulate",)
