"""Reference of kernels/mapping/window.h: the 5x5 window of the fill and regularise stages.

The kernels slide the window over row buffers; the references evaluate it for every pixel at
once with shifted whole-image arrays (:func:`shifted`), cell by cell in the kernel's order
(:func:`window_cells`), so that every float sum is formed in the same order as on the device.
Window cells outside the image read as an invalid pixel (valid 0, validity 0, idepth 0, var 1,
the kernels' padding cells); the stages' ranges keep the window inside the image where it
matters.
"""
from __future__ import annotations

from typing import Iterator, NamedTuple

import numpy as np

f32 = np.float32

#: the window's offsets, -2 .. 2 (a 5x5 window)
OFFSETS = range(-2, 3)


def shifted(a: np.ndarray, dy: int, dx: int, fill=0) -> np.ndarray:
    """a shifted so that out[y, x] = a[y + dy, x + dx], ``fill`` outside the image."""
    h, w = a.shape
    out = np.full_like(a, fill)
    ys, yd = slice(max(0, dy), min(h, h + dy)), slice(max(0, -dy), min(h, h - dy))
    xs, xd = slice(max(0, dx), min(w, w + dx)), slice(max(0, -dx), min(w, w - dx))
    out[yd, xd] = a[ys, xs]
    return out


def inner_range(h: int, w: int, first: int) -> np.ndarray:
    """(H, W) bool: the pixels a window stage may change, first <= x < w - 2, first <= y < h - 2."""
    y, x = np.mgrid[0:h, 0:w]
    return (x >= first) & (x < w - 2) & (y >= first) & (y < h - 2)


class Cell(NamedTuple):
    """One window cell of every pixel: the hypothesis fields of the pixel at (y + dy, x + dx)."""

    dy: int
    dx: int
    valid: np.ndarray     #: bool
    validity: np.ndarray  #: int
    idepth: np.ndarray    #: float32
    var: np.ndarray       #: float32


def window_cells(hyp: np.ndarray, rows_outer: bool) -> Iterator[Cell]:
    """The 25 cells of every pixel's window over the map_hyp array ``hyp`` (H, W), in the
    kernel's order: dy = -2..2 outer, dx inner if ``rows_outer`` (fill), else dx outer
    (regularise)."""
    valid = hyp["valid"] != 0
    order = ([(dy, dx) for dy in OFFSETS for dx in OFFSETS] if rows_outer
             else [(dy, dx) for dx in OFFSETS for dy in OFFSETS])
    for dy, dx in order:
        yield Cell(dy, dx, shifted(valid, dy, dx, False), shifted(hyp["validity"], dy, dx),
                   shifted(hyp["idepth"], dy, dx), shifted(hyp["var"], dy, dx, f32(1)))
