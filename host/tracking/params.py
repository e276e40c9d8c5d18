"""The tracking pipeline's parameter table (mirrors kernels/tracking/params.h)."""
from __future__ import annotations

from ..params import Param, ParamTable


def _banks_multiple_of_unroll(v: dict) -> str | None:
    if v["TRACK_BANKS"] % v["TRACK_UNROLL"]:
        return (f"TRACK_BANKS ({v['TRACK_BANKS']}) must be a multiple of TRACK_UNROLL "
                f"({v['TRACK_UNROLL']})")
    return None


TRACKING_PARAMS = ParamTable("tracking", [
    Param("TRACK_BANKS", 16, (1, 2, 4, 8, 16, 32, 64),
          "partial-sum banks per accumulated quantity (hides the adder latency); a multiple of"
          " TRACK_UNROLL"),
    Param("TRACK_UNROLL", 16, (1, 2, 4, 8, 16),
          "keypoints per loop iteration in every stage, as vector lanes"),
    Param("TRACK_FIXED_POINT", 1, (0, 1), "frame cache in Q8.8 fixed point (1) or float (0)"),
    Param("TRACK_CU", 2, tuple(range(1, 9)),
          "parallel pipelines (compute units), each taking a partition of the keypoints"),
    Param("TRACK_GATHER", 0, (0, 1),
          "how the 4x4 windows are read: a lane loop into private arrays (0), or per-lane pixel "
          "loads built into vectors (1; for CPUs where the loop's reloads stall, e.g. AMD Zen 3)"),
    Param("TRACK_VARIANT", "dataflow", ("dataflow", "fused"),
          "five stage kernels joined by channels, or the same stage functions fused in one kernel",
          kind="host"),
], constraints=[_banks_multiple_of_unroll])
