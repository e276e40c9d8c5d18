"""Reference of kernels/mapping/regularize.cl: regularise / smooth (facts 8.2).

Every pixel depends only on the input (pre-regularise) map, so the 5x5 window is evaluated for
all pixels at once with shifted arrays (window.py); the float sums run over the window in the
kernel's order (dx = -2..2 OUTER, dy = -2..2 inner), one masked float32 addition per cell.
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping import codes as K
from .integrate import unzero
from .window import inner_range, window_cells

f32 = np.float32


def regularized_range(h: int, w: int) -> np.ndarray:
    """(H, W) bool: the pixels regularisation may change, 2 <= x < w - 2 and 2 <= y < h - 2."""
    return inner_range(h, w, 2)


def regularize_sums(px: np.ndarray) -> dict[str, np.ndarray]:
    """The window sums of every pixel: sum, val_sum, sum_ivar (float32), n_occ, n_not (int)."""
    hyp = px["h"]
    h, w = hyp.shape
    c_idepth, c_var = hyp["idepth"], hyp["var"]
    acc = {k: np.zeros((h, w), f32) for k in ("sum", "val_sum", "sum_ivar")}
    n_occ = np.zeros((h, w), np.int32)
    n_not = np.zeros((h, w), np.int32)
    with np.errstate(all="ignore"):
        for s in window_cells(hyp, rows_outer=False):
            diff = s.idepth - c_idepth
            outlier = (diff * diff) > (s.var + c_var)
            inlier = s.valid & ~outlier
            n_occ += s.valid & outlier & (s.idepth > c_idepth)
            n_not += inlier
            validity = s.validity.astype(f32)
            acc["val_sum"] = np.where(inlier, acc["val_sum"] + validity, acc["val_sum"])
            dist = f32(s.dx * s.dx + s.dy * s.dy) * f32(C.REG_DIST_VAR)
            ivar = f32(1) / (s.var + dist)
            acc["sum"] = np.where(inlier, acc["sum"] + s.idepth * ivar, acc["sum"])
            acc["sum_ivar"] = np.where(inlier, acc["sum_ivar"] + ivar, acc["sum_ivar"])
    acc["n_occ"], acc["n_not"] = n_occ, n_not
    return acc


def map_regularize(px: np.ndarray, u) -> np.ndarray:
    """(H, W) map_px and the update's map_update -> (H, W) map_px regularised."""
    out = px.copy()
    if not u["regularize"]:
        return out
    hyp = px["h"]
    h, w = hyp.shape
    s = regularize_sums(px)
    centre = regularized_range(h, w) & (hyp["valid"] != 0)
    removed = centre & (s["val_sum"] < f32(C.VAL_SUM_MIN_FOR_KEEP))
    kept = centre & ~removed
    occluded = kept & bool(u["remove_occlusions"]) & (s["n_occ"] > s["n_not"])
    smoothed = kept & ~occluded
    with np.errstate(all="ignore"):
        sidepth = unzero(s["sum"] / s["sum_ivar"])
        svar = f32(1) / s["sum_ivar"]
    o = out["h"]
    o["valid"] = np.where(removed | occluded, 0, o["valid"])
    o["blacklisted"] = o["blacklisted"] - removed
    o["opcode"] = (o["opcode"] | np.where(removed, K.OP_REG_REMOVED, 0)
                   | np.where(occluded, K.OP_OCCLUDED, 0))
    o["sidepth"] = np.where(smoothed, sidepth, o["sidepth"])
    o["svar"] = np.where(smoothed, svar, o["svar"])
    return out
