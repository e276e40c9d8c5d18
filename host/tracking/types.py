"""NumPy mirrors of the tracking channel elements (kernels/tracking/types.h).

Channel elements are blocks of ``unroll`` keypoints (one per vector lane, structure of vectors);
:func:`block_dtypes` gives the block dtypes for an unroll factor and :func:`to_blocks` /
:func:`from_blocks` convert between per-point arrays (what the references use) and blocks.
The per-point dtypes below are the same structs with one lane.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

FLAG_IN_BOUNDS = 1
FLAG_GOOD = 2

_FIELDS = {
    "track_point": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("idepth", "f4")],
    "track_attr": [("intensity", "f4"), ("var", "f4"), ("idepth", "f4")],
    "track_uv": [("u", "f4"), ("v", "f4"), ("valid", "i4")],
    "track_warped": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("usage", "f4")],
    "track_sample": [("intensity", "f4"), ("gx", "f4"), ("gy", "f4"), ("valid", "i4")],
    "track_term": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("gx", "f4"), ("gy", "f4"),
                   ("r", "f4"), ("w", "f4"), ("usage", "f4"), ("flags", "i4")],
}

TRACK_POINT = np.dtype(_FIELDS["track_point"])
TRACK_ATTR = np.dtype(_FIELDS["track_attr"])
TRACK_UV = np.dtype(_FIELDS["track_uv"])
TRACK_WARPED = np.dtype(_FIELDS["track_warped"])
TRACK_SAMPLE = np.dtype(_FIELDS["track_sample"])
TRACK_TERM = np.dtype(_FIELDS["track_term"])
POINT_DTYPES = {"track_point": TRACK_POINT, "track_attr": TRACK_ATTR, "track_uv": TRACK_UV,
                "track_warped": TRACK_WARPED, "track_sample": TRACK_SAMPLE, "track_term": TRACK_TERM}


@lru_cache(maxsize=None)
def block_dtypes(unroll: int) -> dict[str, np.dtype]:
    """The channel element dtypes for ``unroll`` lanes: every field becomes an (unroll,) array."""
    if unroll == 1:
        return dict(POINT_DTYPES)
    return {name: np.dtype([(f, t, (unroll,)) for f, t in fields]) for name, fields in _FIELDS.items()}


def to_blocks(points: np.ndarray, unroll: int) -> np.ndarray:
    """Per-point structured array -> blocks of ``unroll`` (padded with zeros)."""
    name = next(k for k, v in POINT_DTYPES.items() if v == points.dtype)
    bdt = block_dtypes(unroll)[name]
    nblk = -(-len(points) // unroll)
    out = np.zeros(nblk, bdt)
    for f in points.dtype.names:
        lanes = np.zeros(nblk * unroll, points.dtype[f])
        lanes[:len(points)] = points[f]
        out[f] = lanes.reshape(nblk, unroll) if unroll > 1 else lanes
    return out


def from_blocks(blocks: np.ndarray, name: str, unroll: int) -> np.ndarray:
    """Blocks of ``unroll`` lanes -> per-point structured array (all lanes, padding included)."""
    pdt = POINT_DTYPES[name]
    out = np.zeros(len(blocks) * unroll, pdt)
    for f in pdt.names:
        out[f] = np.asarray(blocks[f]).reshape(-1)
    return out


#: number of sums per compute unit in the result buffer (kernels/tracking/params.h TRACK_NSUM)
NSUM = 32
#: indices of the upper triangle of A in the order the kernel accumulates them
TRIU = [(i, j) for i in range(6) for j in range(i, 6)]
