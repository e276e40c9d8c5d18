"""Launcher of the fused mapping variant (kernels/mapping/fused.cl): all twelve stage functions
in one kernel per compute unit. Reference: host/reference/mapping/__init__.py ``update``.
Test: tests/mapping/test_pipeline.py (dataflow and fused against each other and the reference).
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapFused(StageLauncher):
    kernel_name = "map_fused"
    args = ("u", "bands", "records", "kf_image", "tracking_flags", "kf_cache", "ref_cache",
            "records_out", "depth_idepth", "depth_var", "stats", "fstats", "heat")
