"""Reference of kernels/sim3/accumulate.cl: the two Jacobian rows and the 7x7 system's sums.

Two forms:

* :func:`sim3_accumulate`: the kernel's arithmetic reproduced exactly: every summand formed in
  float32 in the kernel's order, each bank a float32 recursive sum of its blocks in block order
  (lane l of block i in bank (i mod lane_banks, l)), the banks of a lane added in bank order and
  the lanes in lane order. It gives the kernel's per-compute-unit result bit for bit.
* :func:`sim3_accumulate_exact`: the same sums over in-bounds points in float64 with no banks:
  the "exact" answer, for known-answer tests and for bounding the float32 error.
"""
from __future__ import annotations

import numpy as np

from ...sim3.types import (BAD, ERR_D, ERR_P, FLAG_DEPTH, FLAG_GOOD, FLAG_IN_BOUNDS, G0, GOOD,
                           N_D, N_P, NSUM, TRIU, USAGE)

f32 = np.float32


def sim3_jacobians(terms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 7) photometric and (n, 7) depth Jacobian rows (facts 5), float32, unmasked."""
    with np.errstate(all="ignore"):
        iz = f32(1) / terms["z"]
        nx, ny = terms["x"] * iz, terms["y"] * iz
        gx, gy = terms["gx"], terms["gy"]
        zero = np.zeros_like(iz)
        Jp = np.stack([gx * iz, gy * iz, -(nx * gx + ny * gy) * iz,
                       -(nx * ny) * gx - (f32(1) + ny * ny) * gy,
                       (f32(1) + nx * nx) * gx + (nx * ny) * gy,
                       -ny * gx + nx * gy, zero], axis=1)
        Jd = np.stack([zero, zero, iz * iz, ny * iz, -nx * iz, zero, iz], axis=1)
    return Jp, Jd


def _summands(terms: np.ndarray) -> np.ndarray:
    """(n, NSUM) float32: what each point adds to each sum, formed as the kernel forms it."""
    inb = (terms["flags"] & FLAG_IN_BOUNDS) != 0
    good = (terms["flags"] & FLAG_GOOD) != 0
    dep = (terms["flags"] & FLAG_DEPTH) != 0
    Jp, Jd = sim3_jacobians(terms)
    Jp = np.where(inb[:, None], Jp, f32(0))
    Jd = np.where(dep[:, None], Jd, f32(0))
    wp, wd, rp, rd = terms["wp"], terms["wd"], terms["rp"], terms["rd"]
    out = np.zeros((len(terms), NSUM), f32)
    with np.errstate(all="ignore"):
        for k, (i, j) in enumerate(TRIU):
            out[:, k] = (wp * Jp[:, i]) * Jp[:, j] + (wd * Jd[:, i]) * Jd[:, j]
        wrp, wrd = wp * rp, wd * rd
        for i in range(7):
            out[:, G0 + i] = wrp * Jp[:, i] + wrd * Jd[:, i]
        out[:, ERR_P] = wrp * rp
        out[:, ERR_D] = wrd * rd
    out[:, USAGE] = terms["usage"]
    out[:, N_P] = inb
    out[:, N_D] = dep
    out[:, GOOD] = inb & good
    out[:, BAD] = inb & ~good
    return out


def sim3_accumulate(terms: np.ndarray, compute_units: int, unroll: int, banks: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """SIM3_TERM for all CU * n_blk * unroll slots -> (per-compute-unit sums (CU, NSUM) float32,
    bit for bit the kernel's result buffer; flags (slots,) uint8)."""
    if banks % unroll:
        raise ValueError("banks must be a multiple of unroll")
    lane_banks = banks // unroll
    per_cu = len(terms) // compute_units
    if per_cu * compute_units != len(terms) or per_cu % unroll:
        raise ValueError("terms must fill CU * n_blk * unroll slots")
    n_blk = per_cu // unroll
    summ = _summands(terms).reshape(compute_units, n_blk, unroll, NSUM)
    result = np.zeros((compute_units, NSUM), f32)
    zero = np.zeros((1, unroll, NSUM), f32)
    for c in range(compute_units):
        s = None
        for b in range(lane_banks):
            part = np.concatenate([zero, summ[c, b::lane_banks]])  # the bank starts at 0.0f
            acc = np.cumsum(part, axis=0, dtype=f32)[-1]            # sequential, block order
            s = acc if s is None else (s + acc).astype(f32)
        total = s[0].copy()
        for lane in range(1, unroll):
            total = (total + s[lane]).astype(f32)
        result[c] = total
    return result, terms["flags"].astype(np.uint8)


def sim3_accumulate_exact(terms: np.ndarray) -> np.ndarray:
    """(NSUM,) float64 sums over the points (no banks, float64 products and sums)."""
    inb = (terms["flags"] & FLAG_IN_BOUNDS) != 0
    dep = (terms["flags"] & FLAG_DEPTH) != 0
    good = (terms["flags"] & FLAG_GOOD) != 0
    Jp, Jd = (J.astype(np.float64) for J in sim3_jacobians(terms))
    Jp[~inb] = 0.0
    Jd[~dep] = 0.0
    wp, wd = terms["wp"].astype(np.float64), terms["wd"].astype(np.float64)
    rp, rd = terms["rp"].astype(np.float64), terms["rd"].astype(np.float64)
    A = (Jp * wp[:, None]).T @ Jp + (Jd * wd[:, None]).T @ Jd
    sums = np.zeros(NSUM)
    for k, (i, j) in enumerate(TRIU):
        sums[k] = A[i, j]
    sums[G0:G0 + 7] = (wp * rp) @ Jp + (wd * rd) @ Jd
    sums[ERR_P] = np.sum(wp * rp * rp)
    sums[ERR_D] = np.sum(wd * rd * rd)
    sums[USAGE] = np.sum(terms["usage"][inb].astype(np.float64))
    sums[N_P] = np.count_nonzero(inb)
    sums[N_D] = np.count_nonzero(dep)
    sums[GOOD] = np.count_nonzero(inb & good)
    sums[BAD] = np.count_nonzero(inb & ~good)
    return sums
