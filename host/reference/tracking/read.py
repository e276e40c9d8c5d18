"""Reference of kernels/tracking/read.cl: split the stored keypoints into the two streams."""
from __future__ import annotations

import numpy as np

from ...tracking.types import TRACK_ATTR, TRACK_POINT


def track_read(kp_xyzd: np.ndarray, kp_iv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,4) (x, y, z, idepth) and (n,2) (intensity, var) -> TRACK_POINT and TRACK_ATTR arrays."""
    kp_xyzd = np.asarray(kp_xyzd, np.float32).reshape(-1, 4)
    kp_iv = np.asarray(kp_iv, np.float32).reshape(-1, 2)
    points = np.zeros(len(kp_xyzd), TRACK_POINT)
    points["x"], points["y"], points["z"], points["idepth"] = kp_xyzd.T
    attrs = np.zeros(len(kp_xyzd), TRACK_ATTR)
    attrs["intensity"], attrs["var"] = kp_iv.T
    attrs["idepth"] = kp_xyzd[:, 3]
    return points, attrs
