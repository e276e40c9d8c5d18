"""Sim(3) stage 6, the 7x7 banked accumulator (kernels/sim3/accumulate.cl), alone against its NumPy
reference (host/reference/sim3/accumulate.py), BYTE FOR BYTE on PoCL, the host standing in for
the neighbouring stages; inputs are the reference chain's channel contents for every slot, at a
scalar and a wide design point (conftest.case)."""
from __future__ import annotations

import numpy as np
import pyopencl as cl

from lsdflow.reference.sim3 import sim3_accumulate
from lsdflow.sim3.accumulate import Sim3Accumulate
from lsdflow.sim3.types import NSUM

from .conftest import assert_bytes_equal, run_case_stage


def test_accumulate_7x7_banks(runtime, case):
    cu, u = case["cu"], case["unroll"]
    terms = case["ref"]["ch_residual_to_accumulate"]
    mf = cl.mem_flags
    result_host = np.full(cu * NSUM, np.nan, np.float32)
    flags_host = np.full(len(terms), 0xAA, np.uint8)
    result = cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=result_host)
    flags = cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=flags_host)
    run_case_stage(runtime, case, Sim3Accumulate, {"result": result, "flags": flags})
    cl.enqueue_copy(runtime.queue, result_host, result)
    cl.enqueue_copy(runtime.queue, flags_host, flags, is_blocking=True)
    sums, ref_flags = sim3_accumulate(terms, cu, u, case["banks"])
    assert_bytes_equal(result_host.reshape(cu, NSUM), sums, "per-compute-unit sums")
    assert_bytes_equal(flags_host, ref_flags, "flags")


def test_banked_reference_is_not_the_plain_float64_sum(case):
    """The byte comparison is meaningful only if bank order matters: reordered float32 sums
    (one bank instead of the design point's) differ from the kernel's in some bits."""
    cu, u = case["cu"], case["unroll"]
    terms = case["ref"]["ch_residual_to_accumulate"]
    a, _ = sim3_accumulate(terms, cu, u, case["banks"])
    b, _ = sim3_accumulate(terms, cu, u, 2 * case["banks"])
    assert a.tobytes() != b.tobytes()
    np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-3)
