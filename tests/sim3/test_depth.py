"""Sim(3) stage 4, target inverse-depth fetch (kernels/sim3/depth.cl), alone against its NumPy
reference (host/reference/sim3/depth.py), BYTE FOR BYTE on PoCL, the host standing in for the
neighbouring stages; inputs are the reference chain's channel contents for every slot, at a
scalar and a wide design point (conftest.case)."""
from __future__ import annotations

import numpy as np

from lsdflow.sim3.depth import Sim3Depth

from .conftest import check_case_outputs, device_buffer, run_case_stage


def test_depth_fetch(runtime, case, scene):
    out = run_case_stage(runtime, case, Sim3Depth,
                         {"tgt_idepth": device_buffer(runtime, scene.tgt_idepth),
                          "tgt_var": device_buffer(runtime, scene.tgt_var),
                          "width": np.int32(scene.camera.width)})
    check_case_outputs(out, case, Sim3Depth)
    d = out["ch_depth_to_residual"]
    assert np.count_nonzero(d["valid"]) > 300 and np.count_nonzero(d["var"] < 0) > 100
