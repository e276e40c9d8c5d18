"""Launcher of mapping stage 3.1, unpack (kernels/mapping/unpack.cl).

Reference: host/reference/mapping/unpack.py. Test: tests/mapping/test_unpack.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapUnpack(StageLauncher):
    kernel_name = "map_unpack"
    args = ("u", "bands", "records", "kf_image")
    outputs = ("ch_unpack_to_check",)
