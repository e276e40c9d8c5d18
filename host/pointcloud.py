"""The semi-dense map as a point cloud: every keyframe's final inverse depth back-projected into
world coordinates, written as a binary PLY (``map.ply``) that MeshLab and Open3D open.

Which points (LSD-SLAM's viewer filter)
---------------------------------------
The facts sheet does not cover the viewer; the thresholds below are the defaults of
``lsd_slam_viewer`` (its dynamic-reconfigure file ``LSDSLAMViewerParams.cfg``: scaledDepthVarTH =
10^-3, absDepthVarTH = 10^-1, minNearSupport = 7) and its point filter
(``KeyFrameDisplay::refreshPC`` / ``flushPC``), restated. For a keyframe pixel (x, y) not on the
image border, with inverse depth ρ > 0, variance σ² and depth d = 1/ρ:

* ``σ² d⁴ <= scaled_var_th`` -- σ² d⁴ is, to first order, the variance of the *depth* (dd/dρ =
  -1/ρ²), in the keyframe's own units: at most (3 % of a unit depth)²;
* ``σ² d⁴ s² <= abs_var_th`` with s the keyframe pose's scale -- the same in world units;
* at least ``min_near_support`` of the 3x3 pixels around it (itself included) have ρ_n > 0 and
  ``(ρ_n - ρ)² < 2 σ²`` -- removes isolated outliers.

The viewer also hides the first ``cutFirstNKf = 5`` keyframes (left-overs of the random
initialisation); here that is ``skip_first`` and defaults to 0, because a map export should not
drop keyframes silently (a caller that initialised randomly may pass 5).

A point is ``cam_to_world.act(d · K^-1 (x, y, 1))`` with the keyframe's level-0 camera, and its
colour the keyframe's grey value at (x, y) (rounded, clipped to 0..255) in red, green and blue.

File format
-----------
Binary little-endian PLY 1.0, one ``vertex`` element of ``float x, y, z`` and ``uchar red,
green, blue`` (15 bytes per vertex, no padding), keyframes in the given order and pixels in
row-major order within each; written to a temporary name and renamed (:mod:`lsdflow.io`).
"""
from __future__ import annotations

import os
from typing import Iterable

import numpy as np

from .io import atomic_path
from .lie import Sim3

#: lsd_slam_viewer's scaledDepthVarTH (10^-3): bound on σ² d⁴ in keyframe units.
SCALED_DEPTH_VAR_TH = 1e-3
#: lsd_slam_viewer's absDepthVarTH (10^-1): bound on σ² d⁴ s² in world units.
ABS_DEPTH_VAR_TH = 1e-1
#: lsd_slam_viewer's minNearSupport: supporting pixels needed in the 3x3 window (itself included).
MIN_NEAR_SUPPORT = 7

#: The vertex record of the PLY file.
PLY_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                       ("red", "u1"), ("green", "u1"), ("blue", "u1")])


def _field(kf, names: tuple[str, ...], what: str):
    for n in names:
        value = getattr(kf, n, None)
        if value is not None:
            return value
    raise ValueError(f"keyframe {getattr(kf, 'id', '?')} has no {what} "
                     f"(looked for attribute {' / '.join(names)})")


def keyframe_points(idepth: np.ndarray, var: np.ndarray, image: np.ndarray, camera,
                    cam_to_world: Sim3, scaled_var_th: float = SCALED_DEPTH_VAR_TH,
                    abs_var_th: float = ABS_DEPTH_VAR_TH,
                    min_near_support: int = MIN_NEAR_SUPPORT) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) float64 and grey values (N,) uint8 of one keyframe (see module doc).

    ``idepth``, ``var``, ``image``: (h, w) arrays of the keyframe (NaN or <= 0 means no
    estimate); ``camera``: anything with ``width, height, fx, fy, cx, cy`` of that size.
    """
    rho = np.asarray(idepth, dtype=np.float64)
    sig2 = np.asarray(var, dtype=np.float64)
    grey = np.asarray(image)
    h, w = rho.shape
    if sig2.shape != (h, w) or grey.shape != (h, w):
        raise ValueError(f"idepth {rho.shape}, var {sig2.shape} and image {grey.shape} must have "
                         "the same shape")
    if (camera.width, camera.height) != (w, h):
        raise ValueError(f"camera is {camera.width}x{camera.height}, depth map {w}x{h}")
    if not isinstance(cam_to_world, Sim3):
        raise ValueError(f"cam_to_world must be an lsdflow.lie.Sim3, got "
                         f"{type(cam_to_world).__name__}")
    with np.errstate(invalid="ignore", divide="ignore"):
        valid = rho > 0.0                                  # False for NaN
        depth = np.where(valid, 1.0 / np.where(valid, rho, 1.0), 0.0)
        d4 = depth**4
        keep = valid & (sig2 * d4 <= scaled_var_th)
        keep &= sig2 * d4 * cam_to_world.s**2 <= abs_var_th
    border = np.zeros((h, w), dtype=bool)
    border[1:-1, 1:-1] = True
    keep &= border
    if min_near_support > 1:
        support = np.zeros((h, w), dtype=np.int32)
        centre = rho[1:-1, 1:-1]
        bound = 2.0 * sig2[1:-1, 1:-1]
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                n = rho[1 + dy:h - 1 + dy, 1 + dx:w - 1 + dx]
                with np.errstate(invalid="ignore"):
                    support[1:-1, 1:-1] += (n > 0.0) & ((n - centre) ** 2 < bound)
        keep &= support >= min_near_support
    ys, xs = np.nonzero(keep)
    z = depth[ys, xs]
    cam_pts = np.stack([(xs - camera.cx) / camera.fx * z, (ys - camera.cy) / camera.fy * z, z],
                       axis=1)
    world = cam_to_world.act(cam_pts) if len(z) else np.zeros((0, 3))
    g = np.clip(np.rint(np.asarray(grey[ys, xs], dtype=np.float64)), 0, 255).astype(np.uint8)
    return world, g


def map_points(keyframes: Iterable, camera=None, skip_first: int = 0, **filters
               ) -> tuple[np.ndarray, np.ndarray]:
    """All keyframes' points, concatenated. A keyframe is any object with a camera-to-world Sim3
    (``pose`` or ``cam_to_world``), ``idepth``, ``var`` (or ``idepth_var``), ``image`` and, unless
    ``camera`` is given for all, ``camera`` (an :class:`lsdflow.keyframes.Keyframe` qualifies).
    Keyframes without a depth map (``idepth is None``) contribute nothing."""
    pts, grey = [np.zeros((0, 3))], [np.zeros(0, dtype=np.uint8)]
    for i, kf in enumerate(keyframes):
        if i < skip_first or getattr(kf, "idepth", None) is None:
            continue
        cam = camera if camera is not None else _field(kf, ("camera",), "camera")
        p, g = keyframe_points(kf.idepth, _field(kf, ("var", "idepth_var"), "variance"),
                               _field(kf, ("image",), "image"), cam,
                               _field(kf, ("pose", "cam_to_world"), "camera-to-world pose"),
                               **filters)
        pts.append(p)
        grey.append(g)
    return np.concatenate(pts), np.concatenate(grey)


def ply_bytes(points: np.ndarray, grey: np.ndarray) -> bytes:
    """A binary little-endian PLY of the points (float32) with grey colours."""
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or len(grey) != len(points):
        raise ValueError(f"points must be (N, 3) with N grey values, got {points.shape} and "
                         f"{len(grey)}")
    if not np.all(np.isfinite(points)):
        raise ValueError("point coordinates must be finite")
    rec = np.zeros(len(points), dtype=PLY_VERTEX)
    rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
    rec["red"] = rec["green"] = rec["blue"] = grey
    header = ("ply\nformat binary_little_endian 1.0\ncomment lsdflow semi-dense map (world "
              f"coordinates)\nelement vertex {len(rec)}\nproperty float x\nproperty float y\n"
              "property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
              "end_header\n")
    return header.encode("ascii") + rec.tobytes()


def write_ply(path: str | os.PathLike, keyframes: Iterable, camera=None, skip_first: int = 0,
              scaled_var_th: float = SCALED_DEPTH_VAR_TH, abs_var_th: float = ABS_DEPTH_VAR_TH,
              min_near_support: int = MIN_NEAR_SUPPORT) -> int:
    """Write ``map.ply`` atomically from the keyframes (see :func:`map_points`); returns the
    number of points written."""
    pts, grey = map_points(keyframes, camera, skip_first, scaled_var_th=scaled_var_th,
                           abs_var_th=abs_var_th, min_near_support=min_near_support)
    data = ply_bytes(pts, grey)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return len(pts)
