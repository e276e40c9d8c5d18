"""Sim(3) stage 5, residuals and Sim(3) weights (kernels/sim3/residual.cl), alone against its NumPy
reference (host/reference/sim3/residual.py), BYTE FOR BYTE on PoCL, the host standing in for the
neighbouring stages; inputs are the reference chain's channel contents for every slot, at a
scalar and a wide design point (conftest.case)."""
from __future__ import annotations

import numpy as np

from lsdflow.cltypes import camera_arg, pose_arg
from lsdflow.sim3.residual import Sim3Residual
from lsdflow.sim3.types import roll_arg

from .conftest import check_case_outputs, run_case_stage


def test_residual_and_weights(runtime, case, scene):
    out = run_case_stage(runtime, case, Sim3Residual, {"T": pose_arg(case["sR"], case["t"]),
                                                       "Q": roll_arg(case["Q"]),
                                                       "cam": camera_arg(scene.camera)})
    check_case_outputs(out, case, Sim3Residual)
    terms = out["ch_residual_to_accumulate"]
    dep = (terms["flags"] & 4) != 0
    assert np.all(terms["wd"][dep] > 0) and np.all(terms["wd"][~dep] == 0)
    assert np.any(terms["rd"][dep] != 0) and np.all(terms["rd"][~dep] == 0)
