"""Readable NumPy references of the tracking stages, same inputs and outputs as the kernels.

Each module mirrors one kernel file (read, project, interp, residual, accumulate) and works on
the same structured arrays that flow through the channels (host/tracking/types.py). Per-point
arithmetic is float32 in the kernel's operation order, so that decisions (in bounds, good) agree
exactly; sums are accumulated in float64 (the "exact" answer the banked float kernel is held to).

:func:`evaluate` composes them: the whole pipeline for one pose.
"""
from __future__ import annotations

import numpy as np

from .accumulate import track_accumulate
from .interp import track_interp
from .project import track_project
from .read import track_read
from .residual import track_residual


def evaluate(kp_xyzd: np.ndarray, kp_iv: np.ndarray, frame: np.ndarray, R: np.ndarray,
             t: np.ndarray, camera, fixed_point: bool,
             affine: tuple[float, float] = (1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """All five stages for keypoints (n,4)/(n,2), a frame (H,W), pose keyframe -> frame and the
    frame's brightness (a, b) against the keyframe.

    Returns (sums (37,) float64 as the kernel's result layout, flags (n,) uint8).
    """
    points, attrs = track_read(kp_xyzd, kp_iv)
    uv, warped = track_project(points, R, t, camera)
    samples = track_interp(frame, uv, fixed_point)
    terms = track_residual(attrs, warped, samples, R, t, camera, affine)
    return track_accumulate(terms)


__all__ = ["evaluate", "track_read", "track_project", "track_interp", "track_residual",
           "track_accumulate"]
