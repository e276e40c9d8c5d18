"""Launcher of mapping stage 3.12, pack and output (kernels/mapping/pack.cl), the pipeline's sink.

Memory arguments (cl.Buffer): ``records_out`` (W*H map_record), ``depth_idepth`` and
``depth_var`` (W*H float, the tracking depth), ``stats`` (MAP_CU * MAP_STATS int, written),
``fstats`` (H * MAP_FSTATS float per output row, written) and ``heat`` (W*H int, incremented
where a pixel was scanned). Compute unit c writes only the rows of its band (and its own stats
slots).

Reference: host/reference/mapping/pack.py. Test: tests/mapping/test_pack.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapPack(StageLauncher):
    kernel_name = "map_pack"
    args = ("u", "bands", "records_out", "depth_idepth", "depth_var", "stats", "fstats", "heat")
    inputs = ("ch_regularize_to_pack",)
