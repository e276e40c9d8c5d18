"""The Sim(3) alignment pipeline's parameter table (mirrors kernels/sim3/params.h)."""
from __future__ import annotations

from ..params import ParamTable, banks_multiple_of_unroll, reduction_params

SIM3_PARAMS = ParamTable("sim3", reduction_params(
    "SIM3",
    banks_doc="partial-sum banks per accumulated quantity of the 7x7 system",
    gather_doc="how the 4x4 frame windows and the target depths are read: lane loops into "
               "private arrays (0), or per-lane loads built into vectors (1)",
    variant_doc="six stage kernels joined by channels, or the same stage functions fused in one "
                "kernel",
), constraints=[banks_multiple_of_unroll("SIM3")])
