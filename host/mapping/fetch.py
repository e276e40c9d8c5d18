"""Launcher of the mapping fast part's cache request handler (kernels/mapping/fetch.cl).

Sample positions in, the 2x2 reference-frame window of each sample and its fraction out (float,
or Q8.8 pixels and Q0.8 weights with MAP_FIXED_POINT); the end group is forwarded.
``ref_cache`` is the reference frame as ``map_cache_t`` (float32, or uint16 = round(v * 256)).
Reference: host/reference/mapping/fetch.py. Test: tests/mapping/test_fetch.py.
"""
from __future__ import annotations

from ..stage import StageLauncher


class MapFetch(StageLauncher):
    kernel_name = "map_fetch"
    args = ("u", "bands", "ref_cache")
    inputs = ("ch_generate_to_fetch",)
    outputs = ("ch_fetch_to_subpixel",)
