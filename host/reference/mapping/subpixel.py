"""Reference of kernels/mapping/subpixel.cl: bilinear interpolation of each 2x2 window.

float windows: LSD-SLAM's formula, dxdy = fx fy,
    value = dxdy p11 + (dy - dxdy) p10 + (dx - dxdy) p01 + (((1 - dx) - dy) + dxdy) p00
(sums left to right); int (Q8.8) windows: an exact integer horizontal pass with the Q0.8
weights, then ((256 - ay) h0 + ay h1) * 2^-24 in float32. Both equal map_interp_cache in
kernels/mapping/common.h, which :func:`map_interp_cache` composes from fetch and subpixel.
"""
from __future__ import annotations

import numpy as np

from .fetch import map_fetch

f32 = np.float32


def map_subpixel(windows: np.ndarray) -> np.ndarray:
    """(S,) map_window (one lane, float or int pixels) -> (S,) float32 sample values."""
    if windows.dtype["p00"].kind == "i":
        ax = windows["fx"].astype(np.int64)
        ay = windows["fy"].astype(np.int64)
        h0 = (256 - ax) * windows["p00"] + ax * windows["p01"]  # exact: < 2^24
        h1 = (256 - ax) * windows["p10"] + ax * windows["p11"]
        return ((256 - ay).astype(f32) * h0.astype(f32) + ay.astype(f32) * h1.astype(f32)) \
            * f32(1.0 / 16777216.0)
    dx = windows["fx"].astype(f32)
    dy = windows["fy"].astype(f32)
    dxdy = dx * dy
    return (dxdy * windows["p11"] + (dy - dxdy) * windows["p10"] + (dx - dxdy) * windows["p01"]
            + (((f32(1) - dx) - dy) + dxdy) * windows["p00"]).astype(f32)


def map_interp_cache(cache: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """map_interp_cache of kernels/mapping/common.h at float32 positions (x, y) (same shapes)."""
    x = np.asarray(x, f32)
    y = np.asarray(y, f32)
    pos = np.stack([x.reshape(-1), y.reshape(-1)], axis=1)
    return map_subpixel(map_fetch(cache, pos)).reshape(x.shape)
