"""Sim(3) stage 2, projection with scale (kernels/sim3/project.cl), alone against its NumPy
reference (host/reference/sim3/project.py), BYTE FOR BYTE on PoCL, the host standing in for the
neighbouring stages; inputs are the reference chain's channel contents for every slot, at a
scalar and a wide design point (conftest.case)."""
from __future__ import annotations

import numpy as np

from lsdflow.cltypes import camera_arg, pose_arg
from lsdflow.sim3.project import Sim3Project

from .conftest import check_case_outputs, run_case_stage


def test_project_with_scale(runtime, case, scene):
    out = run_case_stage(runtime, case, Sim3Project, {"T": pose_arg(case["sR"], case["t"]),
                                                      "cam": camera_arg(scene.camera)})
    check_case_outputs(out, case, Sim3Project)
    uv = out["ch_project_to_interp"]
    assert 0 < np.count_nonzero(uv["valid"]) < len(uv)
