"""Sim(3) stage 3, frame-cache interpolation (kernels/sim3/interp.cl), alone against its NumPy
reference (host/reference/sim3/interp.py), BYTE FOR BYTE on PoCL, the host standing in for the
neighbouring stages; inputs are the reference chain's channel contents for every slot, at a
scalar and a wide design point (conftest.case)."""
from __future__ import annotations

import numpy as np

from lsdflow.sim3.interp import Sim3Interp

from .conftest import check_case_outputs, device_buffer, run_case_stage


def test_interp(runtime, case, scene):
    out = run_case_stage(runtime, case, Sim3Interp,
                         {"frame": device_buffer(runtime, case["pixels"]),
                          "width": np.int32(scene.camera.width)})
    check_case_outputs(out, case, Sim3Interp)
