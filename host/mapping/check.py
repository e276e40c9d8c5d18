"""Launcher of mapping stage 3.2, keypoint and gradient check (kernels/mapping/check.cl).

``tracking_flags`` must be a valid buffer even when ``u.use_tracking_flags`` is 0 (it is then
never read; one byte is enough). Reference: host/reference/mapping/check.py.
Test: tests/mapping/test_check.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapCheck(StageLauncher):
    kernel_name = "map_check"
    args = ("u", "bands", "tracking_flags")
    inputs = ("ch_unpack_to_check",)
    outputs = ("ch_check_to_epipolar",)
