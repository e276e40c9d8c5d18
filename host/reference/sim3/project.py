"""Reference of kernels/sim3/project.cl: the tracking projection with the pose (s R, t)."""
from __future__ import annotations

import numpy as np

from ..tracking.project import track_project


def sim3_project(points: np.ndarray, sR: np.ndarray, t: np.ndarray, camera
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """TRACK_POINT, the Sim(3) estimate as (s R, t) (float32, as the kernel argument), camera
    -> (TRACK_UV to the interpolation, the same TRACK_UV to the depth fetch, TRACK_WARPED)."""
    uv, warped = track_project(points, sR, t, camera)
    return uv, uv.copy(), warped
