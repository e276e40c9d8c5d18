"""Launcher of Sim(3) stage 2, projection with scale (kernels/sim3/project.cl).

Reference: host/reference/sim3/project.py. Test: tests/sim3/test_project.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Project(StageLauncher):
    kernel_name = "sim3_project"
    args = ("n_blk", "T", "cam")
    inputs = ("ch_read_to_project",)
    outputs = ("ch_project_to_interp", "ch_project_to_depth", "ch_project_to_residual")
