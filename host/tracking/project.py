"""Launcher of tracking stage 2, projection (kernels/tracking/project.cl).

Reference: host/reference/tracking/project.py. Test: tests/tracking/test_project.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class TrackProject(StageLauncher):
    kernel_name = "track_project"
    args = ("n_blk", "T", "cam")
    inputs = ("ch_read_to_project",)
    outputs = ("ch_project_to_interp", "ch_project_to_residual")
