"""map_subpixel alone (kernels/mapping/subpixel.cl) against host/reference/mapping/subpixel.py,
and fetch + subpixel against map_interp_cache (kernels/mapping/common.h).

Input per compute unit: the windows that map_fetch produces (reference) for the sample groups of
the realistic scan jobs of its rows, padding lanes and the end group included. The float path is
LSD-SLAM's formula and the fixed-point path an exact integer pass then float32, in the same order
on both sides: values agree bit for bit. tests/kernels/map_fast_probe.cl fuses the stage
functions (all five fast/depth stage files included with LSD_FUNCTIONS_ONLY, as a fused kernel
does) and checks that map_fetch_group + map_subpixel_group give map_interp_cache's value bit for
bit, in float and in Q8.8.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.resources import kernel_dir
from lsdflow.mapping.subpixel import MapSubpixel
from lsdflow.mapping.types import fast_dtypes
from lsdflow.reference.mapping.fetch import map_fetch
from lsdflow.reference.mapping.subpixel import map_interp_cache, map_subpixel

KERNEL_DIR = kernel_dir()

from .conftest import to_q88
from ._fast import (assert_same, bands_buffer, fast_chain, image_buffer, mapping_defines, pack,
                    rows_of_band, run_stage, scan_jobs)

f32 = np.float32
PROBE = Path(__file__).resolve().parent.parent / "kernels" / "map_fast_probe.cl"


def ref_cache(pair, fixed_point: int) -> np.ndarray:
    return to_q88(pair.ref_image) if fixed_point else np.ascontiguousarray(pair.ref_image, f32)


@pytest.fixture(scope="module")
def scans(pair, update):
    return scan_jobs(pair, update, pair.kf_image, fraction=0.1)


def _run(runtime, pair, update, windows, cu, fast_unroll, fixed_point):
    program = runtime.program("mapping/subpixel.cl", mapping_defines(
        fast_unroll=fast_unroll, compute_units=cu, fixed_point=fixed_point))
    args = {"u": update, "bands": bands_buffer(runtime, pair.kf_image.shape[0], cu)}
    out = run_stage(runtime, MapSubpixel, program, cu, 8, fast_unroll, fixed_point,
                    {"ch_fetch_to_subpixel": windows}, args,
                    {"ch_subpixel_to_lpu": [len(w) for w in windows]})
    return out["ch_subpixel_to_lpu"]


@pytest.mark.parametrize("fixed_point", [0, 1])
#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("fast_unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_subpixel_matches_reference(runtime, pair, update, scans, fast_unroll, cu, fixed_point):
    cache = ref_cache(pair, fixed_point)
    chains = [fast_chain(scans.jobs[i], cache, fast_unroll)
              for i in rows_of_band(scans.y, pair.kf_image.shape[0], cu)]
    got = _run(runtime, pair, update, [c["ch_fetch_to_subpixel"] for c in chains], cu,
               fast_unroll, fixed_point)
    for c in range(cu):
        assert_same(got[c], chains[c]["ch_subpixel_to_lpu"], f"cu {c} ch_subpixel_to_lpu")


@pytest.mark.parametrize("fixed_point", [0, 1])
def test_subpixel_at_pixel_centres_returns_the_pixel(runtime, pair, update, fixed_point):
    """Known answer: with zero fractions the value is p00 (exactly, also in Q8.8: p00 * 2^-8)."""
    cache = ref_cache(pair, fixed_point)
    rng = np.random.default_rng(5)
    xs = rng.integers(0, cache.shape[1] - 1, 16).astype(f32)
    ys = rng.integers(0, cache.shape[0] - 1, 16).astype(f32)
    win = map_fetch(cache, np.stack([xs, ys], axis=1))
    win["valid"][-8:] = -1
    dt = fast_dtypes(8, bool(fixed_point))
    got = _run(runtime, pair, update, [pack({f: win[f] for f in win.dtype.names},
                                            dt["map_window"], 8)], 1, 8, fixed_point)
    np.testing.assert_array_equal(got[0]["value"].reshape(-1),
                                  pair.ref_image[ys.astype(int), xs.astype(int)])
    np.testing.assert_array_equal(got[0]["valid"][1], [-1] * 8)


def test_subpixel_float_formula_is_lsd_slams_weighted_sum():
    """Reference known answer on one window: the four weights (1-dx)(1-dy), dx(1-dy), (1-dx)dy,
    dx dy with dx = 0.25, dy = 0.5 (exact in binary) applied to p00, p01, p10, p11."""
    win = np.zeros(1, fast_dtypes(1, False)["map_window"])
    win["p00"], win["p01"], win["p10"], win["p11"] = 10, 20, 30, 40
    win["fx"], win["fy"] = 0.25, 0.5
    expected = 0.375 * 10 + 0.125 * 20 + 0.375 * 30 + 0.125 * 40
    assert map_subpixel(win)[0] == f32(expected)


# ------------------------------------------------------------------ fused: fetch + subpixel ----
def _probe_positions(width: int, height: int, count: int, seed: int = 9
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Random positions over the whole allowed range plus integers and fraction edges."""
    rng = np.random.default_rng(seed)
    xs = rng.uniform(0, width - 1, count).astype(f32)
    ys = rng.uniform(0, height - 1, count).astype(f32)
    edges = np.array([0.0, 1 / 256, 0.5, 255 / 256, 0.9999, 1 / 512, 1e-7, 0.125], f32)
    xs[:8], ys[:8] = f32(50) + edges, f32(60)
    xs[8:16], ys[8:16] = f32(70.5), f32(80) + edges
    xs[16:24] = rng.integers(0, width - 1, 8)
    ys[16:24] = rng.integers(0, height - 1, 8)
    xs[24], ys[24] = np.nextafter(f32(width - 1), f32(0)), np.nextafter(f32(height - 1), f32(0))
    return xs, ys


@pytest.mark.parametrize("fast_unroll", [1, 8])
@pytest.mark.parametrize("fixed_point", [0, 1])
def test_fetch_then_subpixel_equals_map_interp_cache(runtime, pair, fixed_point, fast_unroll):
    cache = ref_cache(pair, fixed_point)
    h, w = cache.shape
    xs, ys = _probe_positions(w, h, 4096)
    defines = mapping_defines(fast_unroll=fast_unroll, fixed_point=fixed_point)
    options = [f"-I{KERNEL_DIR}", "-w"] + [f"-D{k}={v}" for k, v in sorted(defines.items())]
    program = cl.Program(runtime.context, PROBE.read_text()).build(options=options)
    mf = cl.mem_flags
    direct = np.zeros(len(xs), f32)
    staged = np.zeros(len(xs), f32)
    d_buf = cl.Buffer(runtime.context, mf.WRITE_ONLY, direct.nbytes)
    s_buf = cl.Buffer(runtime.context, mf.WRITE_ONLY, staged.nbytes)
    program.map_probe_interp(runtime.queue, (1,), (1,), image_buffer(runtime, cache), np.int32(w),
                             image_buffer(runtime, xs), image_buffer(runtime, ys),
                             np.int32(len(xs)), d_buf, s_buf)
    cl.enqueue_copy(runtime.queue, direct, d_buf)
    cl.enqueue_copy(runtime.queue, staged, s_buf, is_blocking=True)
    np.testing.assert_array_equal(staged.view(np.uint32), direct.view(np.uint32))
    np.testing.assert_array_equal(direct.view(np.uint32),
                                  map_interp_cache(cache, xs, ys).view(np.uint32))
