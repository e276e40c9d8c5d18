"""Reference of kernels/mapping/unpack.cl: records and keyframe image -> map_unpacked pixels.

The 8-bit record fields are widened to int32 (blacklisted keeps its sign), the float fields are
copied, and each pixel carries its keyframe intensity. Arrays are (H, W) per-pixel structs
(:data:`lsdflow.mapping.types.POINT`); the kernel sends the same values in blocks of MAP_UNROLL.
"""
from __future__ import annotations

import numpy as np

from ...mapping.types import MAP_RECORD, POINT, records_to_hyp


def map_unpack(records: np.ndarray, kf_image: np.ndarray) -> np.ndarray:
    """(H, W) MAP_RECORD and (H, W) float32 image -> (H, W) POINT['map_unpacked']."""
    records = np.asarray(records)
    if records.dtype != MAP_RECORD:
        raise TypeError(f"records must have dtype MAP_RECORD, got {records.dtype}")
    kf_image = np.asarray(kf_image, np.float32)
    if kf_image.shape != records.shape:
        raise ValueError(f"kf_image {kf_image.shape} and records {records.shape} differ in shape")
    out = np.zeros(records.shape, POINT["map_unpacked"])
    out["h"] = records_to_hyp(records)
    out["intensity"] = kf_image
    return out
