"""Launcher of the fused tracking variant (kernels/tracking/fused.cl): the five stage functions in
one kernel. Reference: the composition in host/reference/tracking/__init__.py.
Test: tests/tracking/test_pipeline.py (dataflow and fused against each other and the reference).
"""
from __future__ import annotations

from ..stage import StageLauncher


class TrackFused(StageLauncher):
    kernel_name = "track_fused"
    args = ("kp_xyzd", "kp_iv", "n_blk", "T", "cam", "aff_a", "aff_b", "frame", "result", "flags")
