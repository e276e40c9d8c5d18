"""NumPy mirrors of the tracking channel elements (kernels/tracking/types.h).

Channel elements are blocks of ``unroll`` keypoints (one per vector lane, structure of vectors);
:func:`block_dtypes` gives the block dtypes for an unroll factor and :func:`to_blocks` /
:func:`from_blocks` convert between per-point arrays (what the references use) and blocks
(:class:`lsdflow.reduction.ElementTypes`). The per-point dtypes below are the same structs with
one lane.
"""
from __future__ import annotations

import numpy as np

from ..reduction import ElementTypes, triu

FLAG_IN_BOUNDS = 1
FLAG_GOOD = 2

_FIELDS = {
    "track_point": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("idepth", "f4")],
    "track_attr": [("intensity", "f4"), ("var", "f4"), ("idepth", "f4")],
    "track_uv": [("u", "f4"), ("v", "f4"), ("valid", "i4")],
    "track_warped": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("usage", "f4")],
    "track_sample": [("intensity", "f4"), ("gx", "f4"), ("gy", "f4"), ("valid", "i4")],
    "track_term": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("gx", "f4"), ("gy", "f4"),
                   ("r", "f4"), ("w", "f4"), ("usage", "f4"), ("iref", "f4"), ("inew", "f4"),
                   ("flags", "i4")],
}
TYPES = ElementTypes(_FIELDS)
POINT_DTYPES = TYPES.point
TRACK_POINT = POINT_DTYPES["track_point"]
TRACK_ATTR = POINT_DTYPES["track_attr"]
TRACK_UV = POINT_DTYPES["track_uv"]
TRACK_WARPED = POINT_DTYPES["track_warped"]
TRACK_SAMPLE = POINT_DTYPES["track_sample"]
TRACK_TERM = POINT_DTYPES["track_term"]

block_dtypes = TYPES.block_dtypes
from_blocks = TYPES.from_blocks


def to_blocks(points: np.ndarray, unroll: int) -> np.ndarray:
    """Per-point structured array -> blocks of ``unroll`` (padded with zeros); the element is
    the one whose dtype ``points`` has."""
    name = next(k for k, v in POINT_DTYPES.items() if v == points.dtype)
    return TYPES.to_blocks(points, name, unroll)


#: number of sums per compute unit in the result buffer (kernels/tracking/params.h TRACK_NSUM)
NSUM = 37
#: the five sums of the affine brightness fit in the result: sum w, w K, w K^2, w F, w K F
#: (K keyframe intensity, F frame intensity; kernels/tracking/accumulate.cl)
AFFINE_SUMS = slice(32, 37)
#: indices of the upper triangle of A in the order the kernel accumulates them
TRIU = triu(6)
