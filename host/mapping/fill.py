"""Launcher of mapping stage 3.10, fill holes (kernels/mapping/fill.cl), a 5x5 window stage.

Reference: host/reference/mapping/fill.py. Test: tests/mapping/test_fill.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapFill(StageLauncher):
    kernel_name = "map_fill"
    args = ("u", "bands")
    inputs = ("ch_integrate_to_fill",)
    outputs = ("ch_fill_to_regularize",)
