"""Reference of kernels/sim3/depth.cl: the target's inverse depth at the rounded pixel."""
from __future__ import annotations

import numpy as np

from ...sim3.types import SIM3_TARGET

f32 = np.float32


def sim3_depth(tgt_idepth: np.ndarray, tgt_var: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Target inverse depth / variance (H, W) float32 and TRACK_UV -> SIM3_TARGET.

    Pixel (x, y) = ((int)(u + 0.5), (int)(v + 0.5)); valid iff in bounds and var > 0.
    """
    x = (uv["u"].astype(f32) + f32(0.5)).astype(np.int32)
    y = (uv["v"].astype(f32) + f32(0.5)).astype(np.int32)
    out = np.zeros(len(uv), SIM3_TARGET)
    out["idepth"] = tgt_idepth[y, x]
    out["var"] = tgt_var[y, x]
    out["valid"] = (uv["valid"] != 0) & (out["var"] > 0)
    return out
