"""Launcher of Sim(3) stage 6, the 7x7 banked accumulator (kernels/sim3/accumulate.cl).

Reference: host/reference/sim3/accumulate.py. Test: tests/sim3/test_accumulate.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Accumulate(StageLauncher):
    kernel_name = "sim3_accumulate"
    args = ("n_blk", "result", "flags")
    inputs = ("ch_residual_to_accumulate",)
