"""The mapping pipeline's parameter table (mirrors kernels/mapping/params.h)."""
from __future__ import annotations

from ..params import Param, ParamTable

MAPPING_PARAMS = ParamTable("mapping", [
    Param("MAP_UNROLL", 8, (1, 2, 4, 8, 16),
          "slow part: pixels per iteration (vector lanes); the image width must be a multiple"),
    Param("MAP_FAST_UNROLL", 8, (1, 2, 4, 8, 16),
          "fast part: scan samples per iteration (vector lanes)"),
    Param("MAP_FIXED_POINT", 0, (0, 1),
          "keyframe and reference-frame caches in Q8.8 with fixed-point interpolation (1) or float (0)"),
    Param("MAP_CU", 2, tuple(range(1, 9)),
          "parallel pipelines (compute units), each a band of image rows"),
    Param("MAP_MAX_WIDTH", 640, tuple(range(64, 2049, 16)),
          "row-buffer length in pixels: the widest image the build supports"),
    Param("MAP_GATHER", 0, (0, 1),
          "how the lanes' 2x2 windows are read: a lane loop the compiler may turn into hardware "
          "gathers (0), or per-lane loads built into vectors (1; for targets with slow gathers, "
          "e.g. AMD Zen 3)"),
    Param("MAP_VARIANT", "dataflow", ("dataflow", "fused"),
          "the stage kernels joined by channels, or the same stage functions fused in one kernel",
          kind="host"),
])
