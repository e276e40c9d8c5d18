"""Sim(3) stage 1, keypoint read (kernels/sim3/read.cl), alone against its NumPy reference
(host/reference/sim3/read.py), BYTE FOR BYTE on PoCL, the host standing in for the neighbouring
stages; inputs are the reference chain's channel contents for every slot, at a scalar and a wide
design point (conftest.case)."""
from __future__ import annotations

from lsdflow.reduction import to_block_layout
from lsdflow.sim3.read import Sim3Read

from .conftest import check_case_outputs, device_buffer, run_case_stage


def test_read(runtime, case):
    u = case["unroll"]
    bufs = {k: device_buffer(runtime, to_block_layout(case[k], len(case[k]), u))
            for k in ("xyzd", "iv", "grad")}
    out = run_case_stage(runtime, case, Sim3Read, {"kp_xyzd": bufs["xyzd"], "kp_iv": bufs["iv"],
                                                   "kp_grad": bufs["grad"]})
    check_case_outputs(out, case, Sim3Read)
