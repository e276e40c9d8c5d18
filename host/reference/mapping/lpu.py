"""Reference of kernels/mapping/lpu.cl: the exhaustive scan along the epipolar line.

For job j with n steps and samples s[0 .. n + 3] (its slice of the flat sample values), step i
has the errors e_m = s[i + m] - k[m] (m = 0..4), the SSD E_i = e4^2 + e3^2 + e2^2 + e1^2 + e0^2
and, for i >= 1, the cross term C_i = e4 e4' + ... + e0 e0' with the errors e' of step i - 1
(float32, left to right in that order). The bookkeeping is LSD-SLAM's sequential loop
(best = second = +inf; E_i < best: the best becomes the second; else E_i < second), run here
for all jobs at once, step by step, over the jobs padded to the longest scan.
"""
from __future__ import annotations

import numpy as np

from ...mapping.codes import MAX_SAMPLES, MAX_STEPS
from ...mapping.types import MAP_MATCH

f32 = np.float32


def _padded_samples(jobs: np.ndarray, values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(J, MAX_SAMPLES + 1) float32: sample m of job j at [j, m], 0 past the job's samples."""
    n = np.asarray(jobs["n"], np.int64)
    m = np.arange(MAX_SAMPLES + 1)
    inside = m[None, :] < (n + 4)[:, None]
    idx = np.where(inside, offsets[:-1, None] + m[None, :], 0)
    return np.where(inside, np.asarray(values, f32)[idx], f32(0)).astype(f32)


def scan_errors(jobs: np.ndarray, values: np.ndarray, offsets: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(E, C), each (J, MAX_STEPS) float32: E[j, i] the SSD of step i, C[j, i] its cross term
    with step i - 1 (C[:, 0] = NaN: none). Entries at i >= n are meaningless."""
    s = _padded_samples(jobs, values, offsets)
    k = np.asarray(jobs["k"], f32)
    steps = MAX_STEPS
    # e[m] (J, steps + 1): error m of steps 0 .. steps (one extra step for the cross terms)
    e = [s[:, m:m + steps + 1] - k[:, m:m + 1] for m in range(5)]
    E = e[4] * e[4] + e[3] * e[3] + e[2] * e[2] + e[1] * e[1] + e[0] * e[0]
    cur = [em[:, 1:] for em in e]
    prev = [em[:, :-1] for em in e]
    C1 = (cur[4] * prev[4] + cur[3] * prev[3] + cur[2] * prev[2] + cur[1] * prev[1]
          + cur[0] * prev[0])                                   # C of steps 1 .. steps
    C = np.concatenate([np.full((len(jobs), 1), np.nan, f32), C1[:, :steps - 1]], axis=1)
    return E[:, :steps].astype(f32), C.astype(f32)


def map_lpu(jobs: np.ndarray, values: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """MAP_JOB (J,), flat sample values (S,) and offsets (J + 1,) -> (J,) MAP_MATCH."""
    n = np.minimum(np.asarray(jobs["n"], np.int64), MAX_STEPS)
    if np.any(n < 1):
        raise ValueError("map_lpu: every job needs n >= 1 (end jobs are not part of the input)")
    E, C = scan_errors(jobs, values, offsets)
    J = len(jobs)
    best = np.full(J, np.inf, f32)
    second = np.full(J, np.inf, f32)
    i_best = np.full(J, -1, np.int64)
    i_second = np.full(J, -1, np.int64)
    with np.errstate(invalid="ignore"):
        for i in range(int(n.max(initial=0))):
            e = E[:, i]
            active = i < n
            new_best = active & (e < best)
            new_second = active & ~new_best & (e < second)
            second = np.where(new_best, best, np.where(new_second, e, second))
            i_second = np.where(new_best, i_best, np.where(new_second, i, i_second))
            best = np.where(new_best, e, best)
            i_best = np.where(new_best, i, i_best)
    rows = np.arange(J)
    has_pre = i_best >= 1
    has_post = (i_best >= 0) & (i_best < n - 1)
    lo = np.clip(i_best - 1, 0, MAX_STEPS - 1)
    at = np.clip(i_best, 0, MAX_STEPS - 1)
    hi = np.clip(i_best + 1, 0, MAX_STEPS - 1)
    out = np.zeros(J, MAP_MATCH)
    out["err_best"] = best
    out["err_second"] = second
    out["err_pre"] = np.where(has_pre, E[rows, lo], f32(-1))
    out["diff_pre"] = np.where(has_pre, C[rows, at], f32(-1))
    out["err_post"] = np.where(has_post, E[rows, hi], f32(-1))
    out["diff_post"] = np.where(has_post, C[rows, hi], f32(-1))
    ib = i_best.astype(f32)
    out["bx"] = jobs["px"] + ib * jobs["sx"]
    out["by"] = jobs["py"] + ib * jobs["sy"]
    out["i_best"] = i_best
    out["i_second"] = i_second
    out["n"] = jobs["n"]
    return out
