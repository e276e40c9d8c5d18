"""map_fetch alone (kernels/mapping/fetch.cl) against host/reference/mapping/fetch.py.

Input per compute unit: the sample groups that map_generate emits for the realistic scan jobs of
its rows (padding lanes and the end group included), and the reference frame as the cache
(float32, or Q8.8 uint16 with MAP_FIXED_POINT). Expected: the reference 2x2 window of every lane
(padding lanes and the end group at their positions) with valid copied. Pixels are copied and
the fraction is one float32 subtraction (and in fixed point a truncated * 256), so everything
agrees bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.mapping.fetch import MapFetch
from lsdflow.mapping.types import fast_dtypes
from lsdflow.reference.mapping.fetch import map_fetch

from .conftest import to_q88
from ._fast import (assert_same, bands_buffer, fast_chain, image_buffer, mapping_defines, pack,
                    rows_of_band, run_stage, scan_jobs)

f32 = np.float32


def ref_cache(pair, fixed_point: int) -> np.ndarray:
    return to_q88(pair.ref_image) if fixed_point else np.ascontiguousarray(pair.ref_image, f32)


@pytest.fixture(scope="module")
def scans(pair, update):
    return scan_jobs(pair, update, pair.kf_image, fraction=0.1)


def _run(runtime, pair, update, cache, groups, cu, fast_unroll, fixed_point, gather=0):
    program = runtime.program("mapping/fetch.cl", mapping_defines(
        fast_unroll=fast_unroll, compute_units=cu, fixed_point=fixed_point, gather=gather))
    args = {"u": update, "bands": bands_buffer(runtime, pair.kf_image.shape[0], cu),
            "ref_cache": image_buffer(runtime, cache)}
    out = run_stage(runtime, MapFetch, program, cu, 8, fast_unroll, fixed_point,
                    {"ch_generate_to_fetch": groups}, args,
                    {"ch_fetch_to_subpixel": [len(g) for g in groups]})
    return out["ch_fetch_to_subpixel"]


@pytest.mark.parametrize("fixed_point, gather", [(0, 0), (1, 0), (0, 1), (1, 1)],
                         ids=["float-loop", "fixed-loop", "float-lanes", "fixed-lanes"])
@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("fast_unroll", [1, 4, 8, 16])
def test_fetch_matches_reference(runtime, pair, update, scans, fast_unroll, cu, fixed_point,
                                 gather):
    """Both ways of reading the windows (MAP_GATHER 0 / 1) on every lane count."""
    cache = ref_cache(pair, fixed_point)
    chains = [fast_chain(scans.jobs[i], cache, fast_unroll)
              for i in rows_of_band(scans.y, pair.kf_image.shape[0], cu)]
    got = _run(runtime, pair, update, cache, [c["ch_generate_to_fetch"] for c in chains], cu,
               fast_unroll, fixed_point, gather)
    for c in range(cu):
        assert_same(got[c], chains[c]["ch_fetch_to_subpixel"], f"cu {c} ch_fetch_to_subpixel")


def _edge_positions(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions at pixel centres, at awkward fractions and at the last allowed pixel."""
    fractions = np.array([0.0, 1 / 256, 0.5, 255 / 256, 0.9999, 1 / 512, 0.25, 0.75], f32)
    corner_x = [0.0, np.nextafter(f32(width - 1), f32(0)), 0.0, 8.0, 60.5, 70.25, 3.0, 5.5]
    corner_y = [0.0, np.nextafter(f32(height - 1), f32(0)), 8.0, 0.0, 0.5, 0.125, 9.0, 2.0]
    end = np.full(8, f32(8))
    xs = np.concatenate([f32(100) + fractions, np.full(8, f32(37.0)), corner_x, end]).astype(f32)
    ys = np.concatenate([np.full(8, f32(50.5)), f32(200) + fractions, corner_y, end]).astype(f32)
    return xs, ys


@pytest.mark.parametrize("gather", [0, 1])
@pytest.mark.parametrize("fixed_point", [0, 1])
def test_fetch_at_fraction_edges_and_image_corners(runtime, pair, update, fixed_point, gather):
    """Q0.8 weights truncate (1/512 -> 0, 0.9999 -> 255); the window at (0, 0) and just
    below (w - 1, h - 1) stays inside the image; the last group is the end group."""
    cache = ref_cache(pair, fixed_point)
    h, w = cache.shape
    xs, ys = _edge_positions(w, h)
    valid = np.ones(len(xs), np.int32)
    valid[-8:] = -1                                              # the last group ends the stream
    dt = fast_dtypes(8, bool(fixed_point))
    groups = pack({"x": xs, "y": ys, "valid": valid}, dt["map_points"], 8)
    got = _run(runtime, pair, update, cache, [groups], 1, 8, fixed_point, gather)
    expected = map_fetch(cache, np.stack([xs, ys], axis=1))
    expected["valid"] = valid
    assert_same(got[0], pack({f: expected[f] for f in expected.dtype.names}, dt["map_window"], 8),
                "edge windows")
    if fixed_point:
        np.testing.assert_array_equal(expected["fx"][:8], [0, 1, 128, 255, 255, 0, 64, 192])
    else:
        np.testing.assert_array_equal(expected["p11"][17], cache[h - 1, w - 1])


def test_fetch_reads_the_four_neighbours_in_row_column_order(pair):
    """Known answer: pRC is the pixel R rows below and C columns right of (ix, iy)."""
    cache = np.arange(pair.ref_image.size, dtype=f32).reshape(pair.ref_image.shape)
    w = cache.shape[1]
    win = map_fetch(cache, np.array([[10.75, 20.25]], f32))
    assert (win["p00"][0], win["p01"][0], win["p10"][0], win["p11"][0]) == (
        20 * w + 10, 20 * w + 11, 21 * w + 10, 21 * w + 11)
    assert (win["fx"][0], win["fy"][0]) == (f32(0.75), f32(0.25))
