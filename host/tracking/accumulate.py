"""Launcher of tracking stage 5, linear-system accumulation (kernels/tracking/accumulate.cl).

Reference: host/reference/tracking/accumulate.py. Test: tests/tracking/test_accumulate.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class TrackAccumulate(StageLauncher):
    kernel_name = "track_accumulate"
    args = ("n_blk", "result", "flags")
    inputs = ("ch_residual_to_accumulate",)
