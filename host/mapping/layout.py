"""Row bands of the mapping pipeline's compute units (mirrors map_rows in kernels/mapping/common.h).

Compute unit c produces output rows [o0, o1); a stage at window depth k (0: unpack and the
keypoint check's input; 1: the check's output and all per-pixel stages; 2: fill-holes output;
3: regularise output and pack) works on rows [max(0, o0 - 2(3 - k)), min(h, o1 + 2(3 - k))).
"""
from __future__ import annotations

import numpy as np

DEPTH_INPUT, DEPTH_OBSERVE, DEPTH_FILL, DEPTH_OUTPUT = 0, 1, 2, 3


def bands(height: int, compute_units: int) -> np.ndarray:
    """Output rows per compute unit as an int32 array [o0, o1, o0, o1, ...] (each >= 6 rows)."""
    if height < 6 * compute_units:
        raise ValueError(f"{height} rows cannot be split into {compute_units} bands of >= 6 rows")
    edges = [round(c * height / compute_units) for c in range(compute_units + 1)]
    return np.array([v for c in range(compute_units) for v in (edges[c], edges[c + 1])], np.int32)


def band_rows(band: np.ndarray, cu: int, depth: int, height: int) -> tuple[int, int]:
    o0, o1 = int(band[2 * cu]), int(band[2 * cu + 1])
    halo = 2 * (3 - depth)
    return max(0, o0 - halo), min(height, o1 + halo)


def blocks_per_cu(band: np.ndarray, compute_units: int, depth: int, height: int, width: int,
                  unroll: int) -> list[int]:
    out = []
    for c in range(compute_units):
        r0, r1 = band_rows(band, c, depth, height)
        out.append((r1 - r0) * width // unroll)
    return out


def rows_of(image: np.ndarray, r0: int, r1: int) -> np.ndarray:
    """Rows [r0, r1) of an (H, W) per-pixel array, flattened in row-major order."""
    return np.ascontiguousarray(image[r0:r1]).reshape(-1)



def sum_rows(per_row: np.ndarray) -> np.ndarray:
    """(H, n) float32 per-row sums -> (n,) float64, the rows added in order (deterministic)."""
    rows = np.asarray(per_row, np.float64).reshape(len(per_row), -1)
    if len(rows) == 0:
        return np.zeros(rows.shape[1], np.float64)
    return np.add.accumulate(rows, axis=0)[-1]  # accumulate is sequential, unlike sum
