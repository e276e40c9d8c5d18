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


def row_buffer_width(width: int) -> int:
    """The smallest allowed MAP_MAX_WIDTH that holds rows of ``width`` pixels (a multiple of 16,
    at least 64); ParamError where no allowed value does."""
    from ..errors import ParamError

    choices = MAPPING_PARAMS.params["MAP_MAX_WIDTH"].choices
    fit = [c for c in choices if c >= width]
    if not fit:
        raise ParamError(f"image width {width} exceeds the largest MAP_MAX_WIDTH, {max(choices)}")
    return min(fit)


def fit_to_camera(values: dict, width: int, overrides=()) -> dict:
    """``values`` with MAP_MAX_WIDTH sized from the camera: raised to :func:`row_buffer_width`
    when the tuned or default row buffer is shorter than the image's rows, so no flag is needed
    for a 752- or 1241-pixel-wide image. A value the user gave (``overrides``, the
    ``--map-param`` items) is kept as it is: too short, it is the user's error to see."""
    given = any(str(item).split("=", 1)[0].strip() == "MAP_MAX_WIDTH" for item in overrides)
    if given or int(values["MAP_MAX_WIDTH"]) >= width:
        return dict(values)
    return {**values, "MAP_MAX_WIDTH": row_buffer_width(width)}
