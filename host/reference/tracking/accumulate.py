"""Reference of kernels/tracking/accumulate.cl: Jacobians and the sums of the linear system."""
from __future__ import annotations

import numpy as np

from ...tracking.types import FLAG_GOOD, FLAG_IN_BOUNDS, NSUM, TRIU

f32 = np.float32


def track_jacobian(terms: np.ndarray) -> np.ndarray:
    """(n, 6) Jacobian rows of the warped intensity w.r.t. a left SE3 increment (facts 4.5)."""
    with np.errstate(all="ignore"):
        iz = f32(1) / terms["z"]
        nx, ny = terms["x"] * iz, terms["y"] * iz
        gx, gy = terms["gx"], terms["gy"]
        return np.stack([
            gx * iz,
            gy * iz,
            -(nx * gx + ny * gy) * iz,
            -(nx * ny) * gx - (f32(1) + ny * ny) * gy,
            (f32(1) + nx * nx) * gx + (nx * ny) * gy,
            -ny * gx + nx * gy,
        ], axis=1)


def track_accumulate(terms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TRACK_TERM array -> (sums (37,) float64 in the kernel's result layout, flags (n,) uint8).

    Sums are over in-bounds points only and accumulated in float64 (no banks: the exact answer).
    """
    inb = (terms["flags"] & FLAG_IN_BOUNDS) != 0
    t = terms[inb]
    J = track_jacobian(t).astype(np.float64)
    w = t["w"].astype(np.float64)
    r = t["r"].astype(np.float64)
    sums = np.zeros(NSUM)
    A = (J * w[:, None]).T @ J
    for k, (i, j) in enumerate(TRIU):
        sums[k] = A[i, j]
    sums[21:27] = (w * r) @ J
    sums[27] = np.sum(w * r * r)
    sums[28] = np.sum(t["usage"].astype(np.float64))
    sums[29] = len(t)
    good = (t["flags"] & FLAG_GOOD) != 0
    sums[30] = np.count_nonzero(good)
    sums[31] = len(t) - sums[30]
    # the affine brightness fit's sums: w, w K, w K^2, w F, w K F (host/tracking/affine.py)
    k = t["iref"].astype(np.float64)
    f = t["inew"].astype(np.float64)
    sums[32:37] = [np.sum(w), np.sum(w * k), np.sum(w * k * k), np.sum(w * f), np.sum(w * k * f)]
    return sums, terms["flags"].astype(np.uint8)
