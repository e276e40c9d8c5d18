"""Readable NumPy references of the mapping stages, and :func:`update`, their composition.

Each module mirrors one kernel file of kernels/mapping/ with the same inputs and outputs, on
whole-image per-pixel structured arrays (host/mapping/types.py POINT) instead of row bands and
blocks; jobs and matches are compact arrays in row-major pixel order. Per-pixel arithmetic is
float32 in the kernels' operation order, so decisions agree exactly and values bit for bit.
"""
from __future__ import annotations

import numpy as np

from .check import map_check
from .depth import map_depth
from .epipolar import map_epipolar
from .fetch import map_fetch
from .fill import map_fill
from .generate import map_generate
from .integrate import map_integrate
from .lpu import map_lpu
from .pack import map_pack
from .regularize import map_regularize
from .subpixel import map_subpixel
from .unpack import map_unpack


def update(records: np.ndarray, kf_image: np.ndarray, kf_cache: np.ndarray, ref_cache: np.ndarray,
           tracking_flags: np.ndarray | None, u: np.void, bands: np.ndarray | None = None) -> dict:
    """One keyframe update through every stage (observe, fill holes, regularise, pack).

    records: (H, W) MAP_RECORD; kf_image: (H, W) float32; kf_cache / ref_cache: (H, W) float32 or
    Q8.8 uint16; tracking_flags: (H/2, W/2) uint8 or None; u: map_update. Returns map_pack's
    dictionary (records, depth_idepth, depth_var, stats per band, fstats per row, scanned) plus
    ``jobs``.
    """
    unpacked = map_unpack(records, kf_image)
    checked = map_check(unpacked, u, tracking_flags if u["use_tracking_flags"] else None)
    epl, jobs = map_epipolar(checked, u, kf_cache)
    if len(jobs):
        positions, offsets = map_generate(jobs)
        values = map_subpixel(map_fetch(ref_cache, positions))
        matches = map_lpu(jobs, values, offsets)
    else:
        from ...mapping.types import MAP_MATCH

        matches = np.zeros(0, MAP_MATCH)
    obs = map_depth(epl, matches, u)
    px = map_integrate(obs, u)
    px = map_fill(px, u)
    px = map_regularize(px, u)
    out = map_pack(px, u, bands)
    out["jobs"] = jobs
    return out


__all__ = ["update", "map_unpack", "map_check", "map_epipolar", "map_generate", "map_fetch",
           "map_subpixel", "map_lpu", "map_depth", "map_integrate", "map_fill", "map_regularize",
           "map_pack"]
