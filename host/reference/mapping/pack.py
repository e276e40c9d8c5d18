"""Reference of kernels/mapping/pack.cl: records, tracking depth (facts 8.9), statistics, heat.

``stats`` are per compute unit, as the kernel writes them: pass the pipeline's ``bands``
(host/mapping/layout.py) to get one row per band; the default is one band holding the whole
image. The integer counts of the bands add up to the whole-image counts. ``fstats`` are per image
row and do not depend on the bands: float32 sums with +0.0 for the pixels that do not
contribute, added as the kernel's banked accumulator adds them: bank k sums the pixels x = k,
k + 16, ... in order (``np.add.accumulate`` is sequential), then the 16 banks are added in order.
"""
from __future__ import annotations

import numpy as np

from ...mapping import codes as K
from ...mapping.layout import band_rows
from ...mapping.types import hyp_to_records

f32 = np.float32
MIN_SIDEPTH = f32(-0.05)


def tracking_depth(px: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(idepth, var, set) of setDepth: (sidepth, svar) where valid and sidepth >= -0.05, else -1."""
    hyp = px["h"]
    depth_set = (hyp["valid"] != 0) & (hyp["sidepth"] >= MIN_SIDEPTH)
    return (np.where(depth_set, hyp["sidepth"], f32(-1)).astype(f32),
            np.where(depth_set, hyp["svar"], f32(-1)).astype(f32), depth_set)


def pixel_stats(px: np.ndarray) -> np.ndarray:
    """(MAP_STATS,) int64 counts over all pixels of ``px`` (any shape)."""
    hyp = px["h"]
    op = hyp["opcode"].reshape(-1)
    valid = hyp["valid"].reshape(-1) != 0
    _, _, depth_set = tracking_depth(px)
    out = np.zeros(K.STATS, np.int64)
    outcome = op & K.OP_OUTCOME_MASK
    out[K.STAT_OUTCOME:K.STAT_OUTCOME + K.OP_OUTCOMES] = np.bincount(
        outcome[outcome < K.OP_OUTCOMES], minlength=K.OP_OUTCOMES)
    out[K.STAT_FILLED] = np.count_nonzero(op & K.OP_FILLED)
    out[K.STAT_REG_REMOVED] = np.count_nonzero(op & K.OP_REG_REMOVED)
    out[K.STAT_OCCLUDED] = np.count_nonzero(op & K.OP_OCCLUDED)
    out[K.STAT_VALID] = np.count_nonzero(valid)
    out[K.STAT_DEPTH_SET] = np.count_nonzero(depth_set)
    steps = np.clip(px["steps"].reshape(-1), 0, K.MAX_STEPS)
    out[K.STAT_STEPS:K.STAT_STEPS + K.MAX_STEPS + 1] = np.bincount(steps, minlength=K.MAX_STEPS + 1)
    return out


def sequential_sum(values: np.ndarray) -> np.float32:
    """float32 sum of ``values`` in order, one rounding per addition, starting from +0.0."""
    v = np.concatenate([np.zeros(1, f32), np.asarray(values, f32).reshape(-1)])
    return np.add.accumulate(v, dtype=f32)[-1]


BANKS = 16  # MAP_PACK_BANKS


def banked_sum(row: np.ndarray) -> np.float32:
    """float32 sum of one row as the kernel forms it: 16 sequential bank sums, then the banks."""
    row = np.asarray(row, f32)
    banks = np.array([sequential_sum(row[k::BANKS]) for k in range(BANKS)], f32)
    return sequential_sum(banks)


def map_pack(px: np.ndarray, u, bands: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """(H, W) map_px at the end of an update -> the pack stage's outputs.

    Returns ``records`` (H, W) MAP_RECORD, ``depth_idepth`` and ``depth_var`` (H, W) float32,
    ``stats`` (bands, MAP_STATS) int64, ``fstats`` (H, MAP_FSTATS) float32 and ``scanned``
    (H, W) int32 (1 where steps > 0: the heat-map increment).
    """
    h = px.shape[0]
    if bands is None:
        bands = np.array([0, h], np.int32)
    n_cu = len(bands) // 2
    idepth, var, depth_set = tracking_depth(px)
    valid = px["h"]["valid"] != 0
    sidepth = px["h"]["sidepth"]
    stats = np.zeros((n_cu, K.STATS), np.int64)
    for c in range(n_cu):
        r0, r1 = band_rows(bands, c, 3, h)
        stats[c] = pixel_stats(px[r0:r1])
    fstats = np.zeros((h, K.FSTATS), f32)
    for y in range(h):
        fstats[y, K.FSTAT_SIDEPTH_VALID] = banked_sum(np.where(valid[y], sidepth[y], f32(0)))
        fstats[y, K.FSTAT_SIDEPTH_SET] = banked_sum(np.where(depth_set[y], sidepth[y], f32(0)))
    return {"records": hyp_to_records(px["h"]), "depth_idepth": idepth, "depth_var": var,
            "stats": stats, "fstats": fstats, "scanned": (px["steps"] > 0).astype(np.int32)}
