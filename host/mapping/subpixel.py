"""Launcher of the mapping fast part's sub-pixel interpolation (kernels/mapping/subpixel.cl).

2x2 windows in, bilinear sample values out (equal to map_interp_cache bit for bit); the end group
is forwarded. Reference: host/reference/mapping/subpixel.py. Test: tests/mapping/test_subpixel.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapSubpixel(StageLauncher):
    kernel_name = "map_subpixel"
    args = ("u", "bands")
    inputs = ("ch_fetch_to_subpixel",)
    outputs = ("ch_subpixel_to_lpu",)
