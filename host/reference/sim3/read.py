"""Reference of kernels/sim3/read.cl: the tracking keypoint read plus the keyframe gradient."""
from __future__ import annotations

import numpy as np

from ...sim3.types import SIM3_ATTR
from ..tracking.read import track_read


def sim3_read(kp_xyzd: np.ndarray, kp_iv: np.ndarray, kp_grad: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """(n,4) (x, y, z, idepth), (n,2) (intensity, var), (n,2) (gx, gy) -> TRACK_POINT, SIM3_ATTR."""
    points, tattr = track_read(kp_xyzd, kp_iv)
    grad = np.asarray(kp_grad, np.float32).reshape(-1, 2)
    attrs = np.zeros(len(points), SIM3_ATTR)
    for f in ("intensity", "var", "idepth"):
        attrs[f] = tattr[f]
    attrs["gx"], attrs["gy"] = grad.T
    return points, attrs
