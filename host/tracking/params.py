"""The tracking pipeline's parameter table (mirrors kernels/tracking/params.h)."""
from __future__ import annotations

from ..params import ParamTable, banks_multiple_of_unroll, reduction_params

TRACKING_PARAMS = ParamTable("tracking", reduction_params(
    "TRACK",
    banks_doc="partial-sum banks per accumulated quantity (hides the adder latency)",
    gather_doc="how the 4x4 windows are read: a lane loop into private arrays (0), or per-lane "
               "pixel loads built into vectors (1; for CPUs where the loop's reloads stall, e.g. "
               "AMD Zen 3)",
    variant_doc="five stage kernels joined by channels, or the same stage functions fused in one "
                "kernel",
), constraints=[banks_multiple_of_unroll("TRACK")])
