"""Reference of kernels/mapping/fill.cl: fill holes (facts 8.1).

Every pixel depends only on the input (pre-fill) map, so the 5x5 window is evaluated for all
pixels at once with shifted arrays (window.py); the float sums run over the window in the
kernel's order (dy = -2..2 outer, dx = -2..2 inner), one masked float32 addition per cell.
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping import codes as K
from .integrate import unzero
from .window import inner_range, window_cells

f32 = np.float32


def filled_range(h: int, w: int) -> np.ndarray:
    """(H, W) bool: the pixels fill holes may change, 3 <= x < w - 2 and 3 <= y < h - 2."""
    return inner_range(h, w, 3)


def fill_sums(hyp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The window sums of every pixel of the map_hyp array ``hyp``: V (int32), sumD and sumW
    (float32), over the valid pixels of its window in the kernel's order."""
    vsum = np.zeros(hyp.shape, np.int32)
    sum_d = np.zeros(hyp.shape, f32)
    sum_w = np.zeros(hyp.shape, f32)
    with np.errstate(all="ignore"):
        for c in window_cells(hyp, rows_outer=True):
            vsum = vsum + np.where(c.valid, c.validity, 0).astype(np.int32)
            sum_d = np.where(c.valid, sum_d + c.idepth / c.var, sum_d)
            sum_w = np.where(c.valid, sum_w + f32(1) / c.var, sum_w)
    return vsum, sum_d, sum_w


def validity_sum(px: np.ndarray) -> np.ndarray:
    """(H, W) int32: V, the 5x5 sum of the validity of valid pixels (0 outside the image)."""
    return fill_sums(px["h"])[0]


def map_fill(px: np.ndarray, u) -> np.ndarray:
    """(H, W) map_px and the update's map_update -> (H, W) map_px with the holes filled."""
    if not u["fill"]:
        return px.copy()
    hyp = px["h"]
    vsum, sum_d, sum_w = fill_sums(hyp)
    with np.errstate(all="ignore"):
        new_idepth = unzero(sum_d / sum_w)
    candidate = (filled_range(*hyp.shape) & (hyp["valid"] == 0)
                 & (px["maxgrad"] >= f32(C.MIN_USE_GRAD)))
    fill = candidate & (((hyp["blacklisted"] >= C.MIN_BLACKLIST) & (vsum > C.VAL_SUM_MIN_FOR_CREATE))
                        | (vsum > C.VAL_SUM_MIN_FOR_UNBLACKLIST))
    out = px.copy()
    o = out["h"]
    o["valid"] = np.where(fill, 1, o["valid"])
    o["blacklisted"] = np.where(fill, 0, o["blacklisted"])
    o["validity"] = np.where(fill, 0, o["validity"])
    o["opcode"] = np.where(fill, o["opcode"] | K.OP_FILLED, o["opcode"])
    o["next_stereo"] = np.where(fill, f32(0), o["next_stereo"])
    o["idepth"] = np.where(fill, new_idepth, o["idepth"])
    o["var"] = np.where(fill, f32(C.VAR_RANDOM_INIT_INITIAL), o["var"])
    o["sidepth"] = np.where(fill, f32(-1), o["sidepth"])
    o["svar"] = np.where(fill, f32(-1), o["svar"])
    return out
