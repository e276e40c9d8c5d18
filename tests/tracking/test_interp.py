"""Stage 3 alone (kernels/tracking/interp.cl) against host/reference/tracking/interp.py.

Input: the reference projection of every slot (invalid lanes at the safe address (2, 2)) and
the frame cache in Q8.8 (TRACK_FIXED_POINT = 1) or float (0). Both paths are float32 (the
fixed-point one after an exact integer horizontal pass), in the same operation order as the
reference, so samples and gradients agree bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.reference.tracking import track_interp, track_project, track_read
from lsdflow.tracking.interp import TrackInterp
from lsdflow.tracking.types import TRACK_UV

from .conftest import (assert_fields, frame_buffer, frame_pixels, pad_slots,
                       run_stage, small_motion, tracking_defines)


def _run_interp(runtime, camera, pixels, uv, fixed_point, unroll, cu, n_blk, gather=0):
    program = runtime.program("tracking/pipeline.cl",
                              tracking_defines(unroll, cu, fixed_point=fixed_point, gather=gather))
    out = run_stage(runtime, TrackInterp, program, cu, unroll, n_blk,
                    {"ch_project_to_interp": uv},
                    {"frame": frame_buffer(runtime, pixels), "width": np.int32(camera.width)})
    return out["ch_interp_to_residual"]


@pytest.mark.parametrize("gather", [0, 1], ids=["loop", "lanes"])
@pytest.mark.parametrize("fixed_point", [0, 1])
@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 8, 16])
def test_interp_matches_reference(runtime, camera, frame, keypoints, unroll, cu, fixed_point,
                                  gather):
    """Both ways of reading the 4x4 windows (TRACK_GATHER 0 / 1) on every lane count."""
    px, pv, n_blk = pad_slots(*keypoints, cu, unroll)
    points, _ = track_read(px, pv)
    uv, _ = track_project(points, *small_motion(), camera)
    pixels = frame_pixels(frame, fixed_point)
    got = _run_interp(runtime, camera, pixels, uv, fixed_point, unroll, cu, n_blk, gather)
    assert_fields(got, track_interp(pixels, uv, bool(fixed_point)), "ch_interp_to_residual")


def _extreme_positions(camera) -> np.ndarray:
    """Valid positions at the edges of the allowed window and at awkward fractions."""
    w, h = camera.width, camera.height
    lo = np.nextafter(np.float32(1), np.float32(2))
    hi_u = np.nextafter(np.float32(w - 2), np.float32(0))
    hi_v = np.nextafter(np.float32(h - 2), np.float32(0))
    fractions = np.array([0.0, 1 / 256, 0.5, 255 / 256, 0.999999, 1 / 512], np.float32)
    u = [lo, hi_u, lo, hi_u] + list(np.float32(100) + fractions) + [np.float32(37.25)] * 6
    v = [lo, lo, hi_v, hi_v] + [np.float32(50.5)] * 6 + list(np.float32(200) + fractions)
    uv = np.zeros(len(u), TRACK_UV)
    uv["u"], uv["v"], uv["valid"] = u, v, 1
    return uv


@pytest.mark.parametrize("gather", [0, 1], ids=["loop", "lanes"])
@pytest.mark.parametrize("fixed_point", [0, 1])
def test_interp_at_window_extremes_and_fraction_edges(runtime, camera, frame, fixed_point, gather):
    """1 < u < w-2 keeps the 4x4 window inside the image even at the extremes; Q0.8 weights
    truncate the fraction (1/512 -> 0, 255/256 -> 255)."""
    uv = _extreme_positions(camera)
    unroll, cu = 4, 1
    n_blk = -(-len(uv) // unroll)
    slots = np.zeros(n_blk * unroll, TRACK_UV)
    slots["u"], slots["v"] = 2.0, 2.0
    slots[:len(uv)] = uv
    pixels = frame_pixels(frame, fixed_point)
    got = _run_interp(runtime, camera, pixels, slots, fixed_point, unroll, cu, n_blk, gather)
    assert_fields(got, track_interp(pixels, slots, bool(fixed_point)), "extreme samples")


@pytest.mark.parametrize("gather", [0, 1], ids=["loop", "lanes"])
@pytest.mark.parametrize("fixed_point", [0, 1])
def test_interp_at_a_pixel_centre_returns_the_pixel_and_its_half_differences(
        runtime, camera, frame, fixed_point, gather):
    """Known answer: at integer (x, y) the sample is I(x, y) and (I(x+1,y) - I(x-1,y)) / 2 etc."""
    rng = np.random.default_rng(3)
    n = 64
    xs = rng.integers(2, camera.width - 2, n)
    ys = rng.integers(2, camera.height - 2, n)
    uv = np.zeros(n, TRACK_UV)
    uv["u"], uv["v"], uv["valid"] = xs, ys, 1
    got = _run_interp(runtime, camera, frame_pixels(frame, fixed_point), uv, fixed_point, 16, 1,
                      n // 16, gather)
    f = frame.astype(np.float64)
    np.testing.assert_array_equal(got["intensity"], f[ys, xs])
    np.testing.assert_array_equal(got["gx"], 0.5 * (f[ys, xs + 1] - f[ys, xs - 1]))
    np.testing.assert_array_equal(got["gy"], 0.5 * (f[ys + 1, xs] - f[ys - 1, xs]))
