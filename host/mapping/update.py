"""The per-update kernel argument (map_update in kernels/mapping/types.h), built on the host.

Geometry is computed in float64 and rounded once to float32, so kernels and references read the
very same numbers. ``T_kf_to_ref`` maps keyframe points into the reference camera (the inverse
of the reference frame's pose relative to the keyframe, facts 7.1).
"""
from __future__ import annotations

import numpy as np

from .types import MAP_UPDATE


def make_update(camera, T_kf_to_ref, *, tracking_residual: float = 0.0, ref_id: float = 1.0,
                frames_tracked: int = 0, frames_mapped: int = 0, observe: bool = True,
                fill: bool = True, regularize: bool = True, remove_occlusions: bool = False,
                use_tracking_flags: bool = False, reactivated: bool = False,
                affine: tuple[float, float] = (1.0, 0.0)) -> np.void:
    """A map_update struct for ``camera`` (level 0) and the pose ``T_kf_to_ref``.

    ``T_kf_to_ref`` is an SE3 (``.R``, ``.t``) or a 4x4 matrix. ``affine``: the reference frame's
    brightness (a, b) against the keyframe from tracking (docs/photometric.md); the epipolar
    stage maps the keyframe samples through it before the SSD ((1, 0): LSD-SLAM's match).
    """
    if hasattr(T_kf_to_ref, "R"):
        R, t = np.asarray(T_kf_to_ref.R, np.float64), np.asarray(T_kf_to_ref.t, np.float64)
    else:
        M = np.asarray(T_kf_to_ref, np.float64)
        R, t = M[:3, :3], M[:3, 3]
    K = np.array([[camera.fx, 0, camera.cx], [0, camera.fy, camera.cy], [0, 0, 1]], np.float64)
    KR, Kt = K @ R, K @ t
    c = -R.T @ t  # the reference camera centre in the keyframe
    u = np.zeros((), MAP_UPDATE)
    u["fx"], u["fy"], u["cx"], u["cy"] = camera.fx, camera.fy, camera.cx, camera.cy
    u["fxi"], u["fyi"] = 1.0 / camera.fx, 1.0 / camera.fy
    u["cxi"], u["cyi"] = -camera.cx / camera.fx, -camera.cy / camera.fy
    for i in range(3):
        for j in range(3):
            u[f"r{i}{j}"] = R[i, j]
            u[f"kr{i}{j}"] = KR[i, j]
        u[f"t{i}"] = t[i]
        u[f"kt{i}"] = Kt[i]
        u[f"c{i}"] = c[i]
    u["tracking_residual"] = tracking_residual
    u["ref_id"] = ref_id
    u["frames_tracked"] = frames_tracked
    u["frames_mapped"] = frames_mapped
    u["aff_a"], u["aff_b"] = affine
    u["width"], u["height"] = camera.width, camera.height
    u["observe"], u["fill"], u["regularize"] = int(observe), int(fill), int(regularize)
    u["remove_occlusions"] = int(remove_occlusions)
    u["use_tracking_flags"] = int(use_tracking_flags)
    u["reactivated"] = int(reactivated)
    return u[()]
