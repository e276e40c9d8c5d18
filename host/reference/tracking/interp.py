"""Reference of kernels/tracking/interp.cl: 4x4 window, on-the-fly gradients, bilinear."""
from __future__ import annotations

import numpy as np

from ...tracking.types import TRACK_SAMPLE

f32 = np.float32


def track_interp(frame: np.ndarray, uv: np.ndarray, fixed_point: bool) -> np.ndarray:
    """Frame (H,W) (uint16 Q8.8 if ``fixed_point`` else float32) and TRACK_UV -> TRACK_SAMPLE.

    Window rows y0-1..y0+2, columns x0-1..x0+2 around (x0, y0) = floor(u, v). The gradients of the
    four centre pixels are half central differences; I, dx, dy are interpolated bilinearly.
    Fixed point: Q0.8 weights (fraction truncated), exact integer horizontal pass, vertical pass
    and scaling in float32.
    """
    u, v = uv["u"].astype(f32), uv["v"].astype(f32)
    x0 = np.floor(u).astype(np.int64)
    y0 = np.floor(v).astype(np.int64)
    fx = (u - x0.astype(f32)).astype(f32)
    fy = (v - y0.astype(f32)).astype(f32)

    def px(dy: int, dx: int) -> np.ndarray:  # window element (row y0 + dy, column x0 + dx)
        return frame[y0 + dy, x0 + dx]

    out = np.zeros(len(uv), TRACK_SAMPLE)
    if fixed_point:
        P = {(r, c): px(r - 1, c - 1).astype(np.int64) for r in range(4) for c in range(4)}
        ax = (fx * f32(256)).astype(np.int64)  # truncation, as (int) in C
        ay = (fy * f32(256)).astype(np.int64)
        bx, by = 256 - ax, 256 - ay
        i0 = bx * P[1, 1] + ax * P[1, 2]
        i1 = bx * P[2, 1] + ax * P[2, 2]
        gx0 = bx * (P[1, 2] - P[1, 0]) + ax * (P[1, 3] - P[1, 1])
        gx1 = bx * (P[2, 2] - P[2, 0]) + ax * (P[2, 3] - P[2, 1])
        gy0 = bx * (P[2, 1] - P[0, 1]) + ax * (P[2, 2] - P[0, 2])
        gy1 = bx * (P[3, 1] - P[1, 1]) + ax * (P[3, 2] - P[1, 2])
        fby, fay = by.astype(f32), ay.astype(f32)  # vertical pass in float (values < 2^24 exact)
        out["intensity"] = (fby * i0.astype(f32) + fay * i1.astype(f32)) * f32(1.0 / 16777216.0)
        out["gx"] = (fby * gx0.astype(f32) + fay * gx1.astype(f32)) * f32(0.5 / 16777216.0)
        out["gy"] = (fby * gy0.astype(f32) + fay * gy1.astype(f32)) * f32(0.5 / 16777216.0)
    else:
        P = {(r, c): px(r - 1, c - 1).astype(f32) for r in range(4) for c in range(4)}
        h = f32(0.5)
        bx, by = f32(1) - fx, f32(1) - fy
        i0 = bx * P[1, 1] + fx * P[1, 2]
        i1 = bx * P[2, 1] + fx * P[2, 2]
        gx0 = bx * (h * (P[1, 2] - P[1, 0])) + fx * (h * (P[1, 3] - P[1, 1]))
        gx1 = bx * (h * (P[2, 2] - P[2, 0])) + fx * (h * (P[2, 3] - P[2, 1]))
        gy0 = bx * (h * (P[2, 1] - P[0, 1])) + fx * (h * (P[2, 2] - P[0, 2]))
        gy1 = bx * (h * (P[3, 1] - P[1, 1])) + fx * (h * (P[3, 2] - P[1, 2]))
        out["intensity"] = by * i0 + fy * i1
        out["gx"] = by * gx0 + fy * gx1
        out["gy"] = by * gy0 + fy * gy1
    out["valid"] = uv["valid"]
    return out
