"""Launcher of Sim(3) stage 1, keypoint read (kernels/sim3/read.cl).

Reference: host/reference/sim3/read.py. Test: tests/sim3/test_read.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Read(StageLauncher):
    kernel_name = "sim3_read"
    args = ("n_blk", "kp_xyzd", "kp_iv", "kp_grad")
    outputs = ("ch_read_to_project", "ch_read_to_residual")
