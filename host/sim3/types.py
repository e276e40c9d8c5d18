"""NumPy mirrors of the Sim(3) channel elements and kernel arguments (kernels/sim3/types.h).

The pipeline reuses the tracking elements ``track_point``, ``track_uv``, ``track_warped`` and
``track_sample`` (host/tracking/types.py); its own are ``sim3_attr``, ``sim3_target`` and
``sim3_term``. :func:`block_dtypes` gives all of them for an unroll factor; :func:`to_blocks` /
:func:`from_blocks` convert between per-point arrays (what the references use) and blocks.
"""
from __future__ import annotations

import numpy as np

from ..reduction import ElementTypes, triu
from ..tracking import types as tt

FLAG_IN_BOUNDS = 1
FLAG_GOOD = 2
FLAG_DEPTH = 4

_OWN_FIELDS = {
    "sim3_attr": [("intensity", "f4"), ("var", "f4"), ("idepth", "f4"), ("gx", "f4"),
                  ("gy", "f4")],
    "sim3_target": [("idepth", "f4"), ("var", "f4"), ("valid", "i4")],
    "sim3_term": [("x", "f4"), ("y", "f4"), ("z", "f4"), ("gx", "f4"), ("gy", "f4"),
                  ("rp", "f4"), ("wp", "f4"), ("rd", "f4"), ("wd", "f4"), ("usage", "f4"),
                  ("flags", "i4")],
}
_FIELDS = {**{k: tt._FIELDS[k] for k in ("track_point", "track_uv", "track_warped",
                                          "track_sample")}, **_OWN_FIELDS}
TYPES = ElementTypes(_FIELDS)
POINT_DTYPES = TYPES.point
SIM3_ATTR = POINT_DTYPES["sim3_attr"]
SIM3_TARGET = POINT_DTYPES["sim3_target"]
SIM3_TERM = POINT_DTYPES["sim3_term"]

#: the kernel argument sim3_roll: the 2x2 roll block Q of the relative rotation, row-major
SIM3_ROLL = np.dtype([(n, np.float32) for n in ("q00", "q01", "q10", "q11")])

#: number of sums per compute unit in the result buffer (kernels/sim3/params.h SIM3_NSUM)
NSUM = 42
#: indices of the upper triangle of the 7x7 A in the order the kernel accumulates them
TRIU = triu(7)
#: positions of the other sums in the result layout
G0, ERR_P, ERR_D, USAGE, N_P, N_D, GOOD, BAD = 28, 35, 36, 37, 38, 39, 40, 41


block_dtypes = TYPES.block_dtypes
to_blocks = TYPES.to_blocks
from_blocks = TYPES.from_blocks


def roll_arg(Q: np.ndarray) -> np.void:
    """A ``sim3_roll`` by-value kernel argument from a 2x2 matrix."""
    q = np.zeros((), SIM3_ROLL)
    Q = np.asarray(Q, np.float32)
    q["q00"], q["q01"], q["q10"], q["q11"] = Q[0, 0], Q[0, 1], Q[1, 0], Q[1, 1]
    return q[()]
