"""Launcher of Sim(3) stage 4, target inverse-depth fetch (kernels/sim3/depth.cl).

Reference: host/reference/sim3/depth.py. Test: tests/sim3/test_depth.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Depth(StageLauncher):
    kernel_name = "sim3_depth"
    args = ("n_blk", "tgt_idepth", "tgt_var", "width")
    inputs = ("ch_project_to_depth",)
    outputs = ("ch_depth_to_residual",)
