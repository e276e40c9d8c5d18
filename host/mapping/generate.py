"""Launcher of the mapping fast part's scan-point generator (kernels/mapping/generate.cl).

One job in, the job forwarded to the LPU and its n + 4 sample positions out in groups of
MAP_FAST_UNROLL; end markers: the job with n == 0 in, the end group (valid -1) and the end job out.
Reference: host/reference/mapping/generate.py. Test: tests/mapping/test_generate.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapGenerate(StageLauncher):
    kernel_name = "map_generate"
    args = ("u", "bands")
    inputs = ("ch_epipolar_to_generate",)
    outputs = ("ch_generate_to_fetch", "ch_generate_to_lpu")
