"""The Sim(3) alignment pipeline's parameter table (mirrors kernels/sim3/params.h)."""
from __future__ import annotations

from ..params import Param, ParamTable


def _banks_multiple_of_unroll(v: dict) -> str | None:
    if v["SIM3_BANKS"] % v["SIM3_UNROLL"]:
        return (f"SIM3_BANKS ({v['SIM3_BANKS']}) must be a multiple of SIM3_UNROLL "
                f"({v['SIM3_UNROLL']})")
    return None


SIM3_PARAMS = ParamTable("sim3", [
    Param("SIM3_BANKS", 16, (1, 2, 4, 8, 16, 32, 64),
          "partial-sum banks per accumulated quantity of the 7x7 system; a multiple of"
          " SIM3_UNROLL"),
    Param("SIM3_UNROLL", 16, (1, 2, 4, 8, 16),
          "keypoints per loop iteration in every stage, as vector lanes"),
    Param("SIM3_FIXED_POINT", 1, (0, 1), "frame cache in Q8.8 fixed point (1) or float (0)"),
    Param("SIM3_CU", 2, tuple(range(1, 9)),
          "parallel pipelines (compute units), each taking a partition of the keypoints"),
    Param("SIM3_GATHER", 0, (0, 1),
          "how the 4x4 frame windows and the target depths are read: lane loops into private "
          "arrays (0), or per-lane loads built into vectors (1)"),
    Param("SIM3_VARIANT", "dataflow", ("dataflow", "fused"),
          "six stage kernels joined by channels, or the same stage functions fused in one kernel",
          kind="host"),
], constraints=[_banks_multiple_of_unroll])
