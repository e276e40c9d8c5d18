"""Launcher of mapping stage 3.11, regularise (kernels/mapping/regularize.cl), a 5x5 window stage.

Reference: host/reference/mapping/regularize.py. Test: tests/mapping/test_regularize.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapRegularize(StageLauncher):
    kernel_name = "map_regularize"
    args = ("u", "bands")
    inputs = ("ch_fill_to_regularize",)
    outputs = ("ch_regularize_to_pack",)
