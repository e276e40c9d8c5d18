"""Timestamp association: the project's one rule for pairing two lists of timestamps.

Used for colour and depth frames (:class:`~lsdflow.datasets.tum.TumRgbdSequence`), for the
ground-truth pose of each frame (``groundtruth_for``) and for an estimate against ground truth
(:mod:`lsdflow.evaluate`).

The rule, as the TUM benchmark's ``associate.py``: every pair ``(a[i], b[j])`` with
``|a[i] - b[j]| <= max_dt`` is a candidate; candidates are taken in order of increasing time
difference (ties: the lower index into ``a``, then into ``b``), and a candidate is kept when
neither of its stamps is used yet. So the pairing is one-to-one, closest pairs first, and a
stamp whose closest partner is taken by a closer stamp gets its next closest free one within
``max_dt``, or none.

Edge rule: a pair exactly ``max_dt`` apart IS associated (``<=``; TUM's script uses ``<``, which
differs only for differences that equal ``max_dt`` to the last bit).
"""
from __future__ import annotations

import math

import numpy as np

from lsdflow.errors import ParamError

#: The default largest time difference of an associated pair (seconds), as TUM's associate.py.
MAX_DT = 0.02


def associate(stamps_a: np.ndarray, stamps_b: np.ndarray, max_dt: float = MAX_DT) -> np.ndarray:
    """Pair the stamps of two lists by the module's rule.

    Returns an int64 array (K, 2) of index pairs ``(index_a, index_b)`` sorted by ``index_a``.
    Neither list needs to be sorted. ParamError for a ``max_dt`` that is not finite and >= 0.
    """
    if not (max_dt >= 0 and math.isfinite(max_dt)):
        raise ParamError(f"associate: max_dt must be a finite number >= 0, got {max_dt}")
    a = np.asarray(stamps_a, dtype=np.float64).reshape(-1)
    b = np.asarray(stamps_b, dtype=np.float64).reshape(-1)
    if a.size == 0 or b.size == 0:
        return np.zeros((0, 2), dtype=np.int64)

    # candidates: for every a, the b within [a - max_dt, a + max_dt] (a window of the sorted b)
    order_b = np.argsort(b, kind="stable")
    b_sorted = b[order_b]
    lo = np.searchsorted(b_sorted, a - max_dt, side="left")
    hi = np.searchsorted(b_sorted, a + max_dt, side="right")
    counts = hi - lo
    total = int(counts.sum())
    if total == 0:
        return np.zeros((0, 2), dtype=np.int64)
    ia = np.repeat(np.arange(a.size), counts)
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    ib = order_b[np.arange(total) - starts + np.repeat(lo, counts)]
    diff = np.abs(a[ia] - b[ib])
    keep = diff <= max_dt  # the window's ends are a -+ max_dt rounded; the rule is on |a - b|
    ia, ib, diff = ia[keep], ib[keep], diff[keep]

    used_a = np.zeros(a.size, dtype=bool)
    used_b = np.zeros(b.size, dtype=bool)
    pairs: list[tuple[int, int]] = []
    for k in np.lexsort((ib, ia, diff)):
        i, j = int(ia[k]), int(ib[k])
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            pairs.append((i, j))
    pairs.sort()
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def partners(stamps_a: np.ndarray, stamps_b: np.ndarray, max_dt: float = MAX_DT) -> np.ndarray:
    """:func:`associate` as a lookup: ``out[i]`` is the index into ``stamps_b`` paired with
    ``stamps_a[i]``, or -1 where ``stamps_a[i]`` has no partner (int64, one entry per a)."""
    pairs = associate(stamps_a, stamps_b, max_dt)
    out = np.full(np.asarray(stamps_a).size, -1, dtype=np.int64)
    out[pairs[:, 0]] = pairs[:, 1]
    return out


def poses_at(stamps: np.ndarray, gt_stamps: np.ndarray, gt_poses: np.ndarray,
             max_dt: float = MAX_DT) -> np.ndarray:
    """The ground-truth pose (``gt_poses`` rows, one per ``gt_stamps`` entry) associated with
    each of ``stamps`` by :func:`partners`: ``(N, 7)``, NaN rows where none is within
    ``max_dt``."""
    q = np.asarray(stamps, dtype=np.float64).reshape(-1)
    out = np.full((q.size, 7), np.nan)
    match = partners(q, gt_stamps, max_dt)
    ok = match >= 0
    out[ok] = gt_poses[match[ok]]
    return out
