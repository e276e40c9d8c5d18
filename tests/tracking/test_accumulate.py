"""Stage 5 alone (kernels/tracking/accumulate.cl) against host/reference/tracking/accumulate.py.

Input: the reference residual stage's terms for every slot. Output: per-compute-unit sums and
per-slot flags in memory. Flags are copied, so they agree exactly. Each compute unit's 37 sums
(the pose system's 32 and the brightness fit's 5) are held two ways:

* bit for bit to conftest.banked_sums, which replays the kernel's float32 additions in its fixed
  bank/lane order (the order is part of the design: deterministic, independent of timing);
* to the float64 reference over that unit's own slots (the exact sums, no banks): the counts
  exactly, the others within the float32 summation bound of conftest.sum_tolerance. This is the
  one tolerance of the stage, and it is by design: the reference is the exact answer, and a
  float32 sum in any order differs from it by rounding (chains of at most n_blk + TRACK_UNROLL
  additions, times the sum of |summands|).
"""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.reference.tracking import track_accumulate
from lsdflow.tracking.accumulate import TrackAccumulate
from lsdflow.tracking.types import NSUM

from bitexact import assert_bitexact

from .conftest import (assert_exact, assert_sums_close, banked_sums, frame_pixels, pad_slots,
                       SUM_NAMES, reference_chain, run_stage, small_motion, sum_scales, sum_tolerance,
                       tracking_defines)


def _run_accumulate(runtime, terms, unroll, cu, banks, n_blk):
    program = runtime.program("tracking/pipeline.cl", tracking_defines(unroll, cu, banks=banks))
    mf = cl.mem_flags
    result_host = np.full(cu * NSUM, np.nan, np.float32)
    flags_host = np.full(len(terms), 0xAA, np.uint8)
    result = cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=result_host)
    flags = cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=flags_host)
    run_stage(runtime, TrackAccumulate, program, cu, unroll, n_blk,
              {"ch_residual_to_accumulate": terms}, {"result": result, "flags": flags})
    cl.enqueue_copy(runtime.queue, result_host, result, is_blocking=True)
    cl.enqueue_copy(runtime.queue, flags_host, flags, is_blocking=True)
    return result_host.reshape(cu, NSUM), flags_host


@pytest.mark.parametrize("unroll, cu, bank_factor, affine",
                         [(u, c, b, (1.0, 0.0)) for u in (1, 4, 16) for c in (1, 2) for b in (1, 2)]
                         + [(16, 2, 2, (0.8662, 9.25)), (4, 1, 1, (1.25, -3.5))])
def test_accumulate_matches_reference(runtime, camera, frame, keypoints, unroll, cu,
                                      bank_factor, affine):
    """Every layout with the identity brightness model, two with a gain and offset (the terms'
    r and w change; the fit's five sums are held like the others)."""
    px, pv, n_blk = pad_slots(*keypoints, cu, unroll)
    ref = reference_chain(px, pv, frame_pixels(frame, True), *small_motion(), camera, True,
                          affine)
    terms = ref["ch_residual_to_accumulate"]
    sums, flags = _run_accumulate(runtime, terms, unroll, cu, bank_factor * unroll, n_blk)
    assert_exact(flags, ref["flags"], "flags")
    assert_bitexact(sums, banked_sums(terms, cu, n_blk, unroll, bank_factor * unroll),
                    "per-compute-unit sums vs the kernel-order float32 replay",
                    where=lambda i: f"CU {i // NSUM} sum {SUM_NAMES[i % NSUM]}")
    per_cu = n_blk * unroll
    for c in range(cu):
        part = terms[c * per_cu:(c + 1) * per_cu]
        expected, _ = track_accumulate(part)
        tol = sum_tolerance(sum_scales(part), n_blk, unroll)
        assert_sums_close(sums[c], expected, tol, f"compute unit {c}")


def test_accumulate_of_zero_residuals_gives_zero_gradient_and_error(runtime, camera, frame,
                                                                    keypoints):
    """Known answer: with r = 0 everywhere, g and err are exactly 0 whatever A is."""
    px, pv, n_blk = pad_slots(*keypoints, 2, 16)
    ref = reference_chain(px, pv, frame_pixels(frame, True), *small_motion(), camera, True)
    terms = ref["ch_residual_to_accumulate"].copy()
    terms["r"] = 0.0
    sums, _ = _run_accumulate(runtime, terms, 16, 2, 32, n_blk)
    assert np.all(sums[:, 21:28] == 0.0)
    assert np.all(sums[:, 0] > 0.0)  # A[0,0] = sum w Jx^2 still accumulates
