"""Launcher of the fused Sim(3) variant (kernels/sim3/fused.cl): the six stage functions in one
kernel. Reference: the composition in host/reference/sim3/__init__.py.
Test: tests/sim3/test_pipeline.py (dataflow and fused against each other and the reference).
"""
from __future__ import annotations

from ..stage import StageLauncher


class Sim3Fused(StageLauncher):
    kernel_name = "sim3_fused"
    args = ("n_blk", "kp_xyzd", "kp_iv", "kp_grad", "T", "Q", "cam", "frame", "tgt_idepth",
            "tgt_var", "result", "flags")
