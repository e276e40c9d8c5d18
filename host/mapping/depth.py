"""Launcher of the mapping stage that turns matches into depth observations (kernels/mapping/depth.cl).

Blocks of the bypass channel in (every pixel of the band's rows at depth 1) and one match per
MAP_CODE_SCAN lane, in lane order; one map_obs block per input block out.
Reference: host/reference/mapping/depth.py. Test: tests/mapping/test_depth.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapDepth(StageLauncher):
    kernel_name = "map_depth"
    args = ("u", "bands")
    inputs = ("ch_epipolar_to_depth", "ch_lpu_to_depth")
    outputs = ("ch_depth_to_integrate",)
