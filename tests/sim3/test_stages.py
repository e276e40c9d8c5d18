"""Each Sim(3) stage kernel alone against its NumPy reference (host/reference/sim3/), BYTE FOR
BYTE on PoCL, the host standing in for the neighbouring stages (conftest.run_stage). Inputs are
the reference chain's channel contents for every slot (keypoints, edge cases and padding), at a
scalar and a wide design point."""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.cltypes import camera_arg, pose_arg
from lsdflow.reference.sim3 import chain, sim3_accumulate
from lsdflow.sim3.accumulate import Sim3Accumulate
from lsdflow.sim3.depth import Sim3Depth
from lsdflow.sim3.interp import Sim3Interp
from lsdflow.sim3.project import Sim3Project
from lsdflow.sim3.read import Sim3Read
from lsdflow.sim3.residual import Sim3Residual
from lsdflow.sim3.types import NSUM, roll_arg
from lsdflow.tracking.pipeline import to_block_layout

from .conftest import (assert_bytes_equal, defines_of, device_buffer, estimate, frame_pixels,
                       kernel_args, padded_keypoints, run_stage, setting_id)

#: (CU, UNROLL, BANKS, FIXED_POINT, GATHER): scalar float frame / wide fixed-point with gathers
STAGE_SETTINGS = [(1, 1, 1, 0, 0), (2, 16, 32, 1, 1)]


@pytest.fixture(scope="module", params=STAGE_SETTINGS, ids=setting_id)
def case(request, runtime, scene):
    setting = request.param
    cu, unroll, banks, fp, _ = setting
    xyzd, iv, grad, n_blk = padded_keypoints(scene, cu, unroll)
    sR, t, Q = kernel_args(*estimate())
    pixels = frame_pixels(scene.tgt_image, bool(fp))
    ref = chain(xyzd, iv, grad, pixels, scene.tgt_idepth, scene.tgt_var, sR, t, Q, scene.camera,
                bool(fp))
    program = runtime.program("sim3/pipeline.cl", defines_of(setting))
    return dict(setting=setting, cu=cu, unroll=unroll, banks=banks, n_blk=n_blk, ref=ref,
                program=program, xyzd=xyzd, iv=iv, grad=grad, pixels=pixels, sR=sR, t=t, Q=Q)


def _stage(runtime, case, launcher, args):
    inputs = {name: case["ref"][name] for name in launcher.inputs}
    return run_stage(runtime, launcher, case["program"], case["cu"], case["unroll"], case["n_blk"],
                     inputs, args)


def _check_outputs(out, case, launcher):
    for name in launcher.outputs:
        assert_bytes_equal(out[name], case["ref"][name], name)


def test_read(runtime, case):
    u = case["unroll"]
    bufs = {k: device_buffer(runtime, to_block_layout(case[k], len(case[k]), u))
            for k in ("xyzd", "iv", "grad")}
    out = _stage(runtime, case, Sim3Read, {"kp_xyzd": bufs["xyzd"], "kp_iv": bufs["iv"],
                                           "kp_grad": bufs["grad"]})
    _check_outputs(out, case, Sim3Read)


def test_project_with_scale(runtime, case, scene):
    out = _stage(runtime, case, Sim3Project, {"T": pose_arg(case["sR"], case["t"]),
                                              "cam": camera_arg(scene.camera)})
    _check_outputs(out, case, Sim3Project)
    uv = out["ch_project_to_interp"]
    assert 0 < np.count_nonzero(uv["valid"]) < len(uv)


def test_interp(runtime, case, scene):
    out = _stage(runtime, case, Sim3Interp, {"frame": device_buffer(runtime, case["pixels"]),
                                             "width": np.int32(scene.camera.width)})
    _check_outputs(out, case, Sim3Interp)


def test_depth_fetch(runtime, case, scene):
    out = _stage(runtime, case, Sim3Depth, {"tgt_idepth": device_buffer(runtime, scene.tgt_idepth),
                                            "tgt_var": device_buffer(runtime, scene.tgt_var),
                                            "width": np.int32(scene.camera.width)})
    _check_outputs(out, case, Sim3Depth)
    d = out["ch_depth_to_residual"]
    assert np.count_nonzero(d["valid"]) > 300 and np.count_nonzero(d["var"] < 0) > 100


def test_residual_and_weights(runtime, case, scene):
    out = _stage(runtime, case, Sim3Residual, {"T": pose_arg(case["sR"], case["t"]),
                                               "Q": roll_arg(case["Q"]),
                                               "cam": camera_arg(scene.camera)})
    _check_outputs(out, case, Sim3Residual)
    terms = out["ch_residual_to_accumulate"]
    dep = (terms["flags"] & 4) != 0
    assert np.all(terms["wd"][dep] > 0) and np.all(terms["wd"][~dep] == 0)
    assert np.any(terms["rd"][dep] != 0) and np.all(terms["rd"][~dep] == 0)


def test_accumulate_7x7_banks(runtime, case):
    cu, u = case["cu"], case["unroll"]
    terms = case["ref"]["ch_residual_to_accumulate"]
    mf = cl.mem_flags
    result_host = np.full(cu * NSUM, np.nan, np.float32)
    flags_host = np.full(len(terms), 0xAA, np.uint8)
    result = cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=result_host)
    flags = cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=flags_host)
    _stage(runtime, case, Sim3Accumulate, {"result": result, "flags": flags})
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
