"""Launcher of the mapping fast part's loop processing unit (kernels/mapping/lpu.cl).

Jobs and their sample groups in (each stream ended by its end marker), one match per job out
(best / second-best SSD step, the neighbours' errors and cross terms, the best position).
Reference: host/reference/mapping/lpu.py. Test: tests/mapping/test_lpu.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapLpu(StageLauncher):
    kernel_name = "map_lpu"
    args = ("u", "bands")
    inputs = ("ch_generate_to_lpu", "ch_subpixel_to_lpu")
    outputs = ("ch_lpu_to_depth",)
