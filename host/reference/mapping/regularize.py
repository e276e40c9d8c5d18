"""Reference of kernels/mapping/regularize.cl: regularise / smooth (facts 8.2).

Every pixel depends only on the input (pre-regularise) map, so the 5x5 window is evaluated for
all pixels at once with shifted arrays; the float sums run over the window in the kernel's order
(dx = -2..2 OUTER, dy = -2..2 inner), one masked float32 addition per cell.
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping import codes as K
from .fill import window
from .integrate import unzero

f32 = np.float32


def regularized_range(h: int, w: int) -> np.ndarray:
    """(H, W) bool: the pixels regularisation may change, 2 <= x < w - 2 and 2 <= y < h - 2."""
    y, x = np.mgrid[0:h, 0:w]
    return (x >= 2) & (x < w - 2) & (y >= 2) & (y < h - 2)


def regularize_sums(px: np.ndarray) -> dict[str, np.ndarray]:
    """The window sums of every pixel: sum, val_sum, sum_ivar (float32), n_occ, n_not (int)."""
    hyp = px["h"]
    h, w = hyp.shape
    valid = hyp["valid"] != 0
    c_idepth, c_var = hyp["idepth"], hyp["var"]
    acc = {k: np.zeros((h, w), f32) for k in ("sum", "val_sum", "sum_ivar")}
    n_occ = np.zeros((h, w), np.int32)
    n_not = np.zeros((h, w), np.int32)
    with np.errstate(all="ignore"):
        for dx in range(-2, 3):
            for dy in range(-2, 3):
                m = window(valid, dy, dx, False)
                s_idepth = window(hyp["idepth"], dy, dx)
                s_var = window(hyp["var"], dy, dx, f32(1))
                diff = s_idepth - c_idepth
                outlier = (diff * diff) > (s_var + c_var)
                inlier = m & ~outlier
                n_occ += m & outlier & (s_idepth > c_idepth)
                n_not += inlier
                validity = window(hyp["validity"], dy, dx).astype(f32)
                acc["val_sum"] = np.where(inlier, acc["val_sum"] + validity, acc["val_sum"])
                dist = f32(dx * dx + dy * dy) * f32(C.REG_DIST_VAR)
                ivar = f32(1) / (s_var + dist)
                acc["sum"] = np.where(inlier, acc["sum"] + s_idepth * ivar, acc["sum"])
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
