"""Reference of kernels/tracking/project.cl: warp keyframe points into the frame and project."""
from __future__ import annotations

import numpy as np

from ...tracking.types import TRACK_UV, TRACK_WARPED

f32 = np.float32


def track_project(points: np.ndarray, R: np.ndarray, t: np.ndarray, camera
                  ) -> tuple[np.ndarray, np.ndarray]:
    """TRACK_POINT array, pose keyframe -> frame (R, t), level camera -> (TRACK_UV, TRACK_WARPED).

    Valid iff not padding (idepth != 0) and 1 < u < w-2, 1 < v < h-2 (NaN fails). Invalid points
    get the safe address (2, 2), zero position (z = 1) and zero usage.
    """
    R = np.asarray(R, f32)
    t = np.asarray(t, f32)
    px, py, pz = points["x"], points["y"], points["z"]
    with np.errstate(all="ignore"):
        x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
        y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
        z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
        u = f32(camera.fx) * (x / z) + f32(camera.cx)
        v = f32(camera.fy) * (y / z) + f32(camera.cy)
        valid = ((points["idepth"] != 0) & (u > 1) & (v > 1)
                 & (u < f32(camera.width - 2)) & (v < f32(camera.height - 2)))
        usage = np.minimum(f32(1), pz / z)
    uv = np.zeros(len(points), TRACK_UV)
    uv["u"] = np.where(valid, u, f32(2))
    uv["v"] = np.where(valid, v, f32(2))
    uv["valid"] = valid
    warped = np.zeros(len(points), TRACK_WARPED)
    warped["x"] = np.where(valid, x, f32(0))
    warped["y"] = np.where(valid, y, f32(0))
    warped["z"] = np.where(valid, z, f32(1))
    warped["usage"] = np.where(valid, usage, f32(0))
    return uv, warped
