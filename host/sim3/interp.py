"""Launcher of Sim(3) stage 3, frame-cache interpolation (kernels/sim3/interp.cl).

Reference: host/reference/sim3/interp.py. Test: tests/sim3/test_interp.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Interp(StageLauncher):
    kernel_name = "sim3_interp"
    args = ("n_blk", "frame", "width")
    inputs = ("ch_project_to_interp",)
    outputs = ("ch_interp_to_residual",)
