"""Launcher of mapping stage 3.3, epipolar line and 5-point unit (kernels/mapping/epipolar.cl).

``kf_cache`` is the keyframe image as float32, or as Q8.8 uint16 when MAP_FIXED_POINT = 1.
Reference: host/reference/mapping/epipolar.py. Test: tests/mapping/test_epipolar.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapEpipolar(StageLauncher):
    kernel_name = "map_epipolar"
    args = ("u", "bands", "kf_cache")
    inputs = ("ch_check_to_epipolar",)
    outputs = ("ch_epipolar_to_generate", "ch_epipolar_to_depth")
