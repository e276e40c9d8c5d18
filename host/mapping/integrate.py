"""Launcher of mapping stage 3.9, depth integration (kernels/mapping/integrate.cl).

Reference: host/reference/mapping/integrate.py. Test: tests/mapping/test_integrate.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapIntegrate(StageLauncher):
    kernel_name = "map_integrate"
    args = ("u", "bands")
    inputs = ("ch_depth_to_integrate",)
    outputs = ("ch_integrate_to_fill",)
