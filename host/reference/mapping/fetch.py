"""Reference of kernels/mapping/fetch.cl: the 2x2 cache window of each sample position.

ix = (int)x, iy = (int)y (truncation; positions are >= 0), p00 = ref(ix, iy), p01 = ref(ix + 1,
iy), p10 = ref(ix, iy + 1), p11 = ref(ix + 1, iy + 1). A float32 cache gives float pixels and
fx = x - (float)ix; a uint16 (Q8.8) cache gives int pixels and fx = (int)((x - (float)ix) * 256).
"""
from __future__ import annotations

import numpy as np

from ...mapping.types import fast_dtypes

f32 = np.float32


def is_fixed_point(cache: np.ndarray) -> bool:
    """A uint16 cache is Q8.8 (MAP_FIXED_POINT 1), a float32 one is float (0)."""
    if cache.dtype == np.uint16:
        return True
    if cache.dtype == np.float32:
        return False
    raise TypeError(f"a map cache is float32 or uint16 (Q8.8), not {cache.dtype}")


def map_fetch(ref_cache: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Cache (H, W) and positions (S, 2) float32 -> (S,) map_window (one lane), valid = 1."""
    fixed = is_fixed_point(ref_cache)
    x = np.asarray(positions[:, 0], f32)
    y = np.asarray(positions[:, 1], f32)
    ix = x.astype(np.int64)                                     # (int)x: truncation
    iy = y.astype(np.int64)
    fx = x - ix.astype(f32)
    fy = y - iy.astype(f32)
    out = np.zeros(len(x), fast_dtypes(1, fixed)["map_window"])
    out["p00"] = ref_cache[iy, ix]
    out["p01"] = ref_cache[iy, ix + 1]
    out["p10"] = ref_cache[iy + 1, ix]
    out["p11"] = ref_cache[iy + 1, ix + 1]
    if fixed:
        out["fx"] = (fx * f32(256)).astype(np.int64)            # (int): truncation
        out["fy"] = (fy * f32(256)).astype(np.int64)
    else:
        out["fx"] = fx
        out["fy"] = fy
    out["valid"] = 1
    return out
