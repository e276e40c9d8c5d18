"""Launcher of Sim(3) stage 5, residuals and Sim(3) weights (kernels/sim3/residual.cl).

Reference: host/reference/sim3/residual.py. Test: tests/sim3/test_residual.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Residual(StageLauncher):
    kernel_name = "sim3_residual"
    args = ("n_blk", "T", "Q", "cam")
    inputs = ("ch_read_to_residual", "ch_project_to_residual", "ch_interp_to_residual",
              "ch_depth_to_residual")
    outputs = ("ch_residual_to_accumulate",)
