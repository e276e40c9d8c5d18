"""Stage 3.3 alone (kernels/mapping/epipolar.cl) against host/reference/mapping/epipolar.py.

The host writes each compute unit's depth-1 rows of map_checked blocks and drains its two
outputs: the map_epl blocks (same rows) and the job stream (one job per CODE_SCAN pixel of those
rows in row-major order, then one all-zero end job). Codes must agree exactly and the job stream
bit for bit (every field; n exactly); the epl floats bit for bit too (the same float32
operations in the same order, FP_CONTRACT OFF). The keyframe samples go through map_interp_cache, so MAP_FIXED_POINT is a
parameter too (float cache, or Q8.8).

Inputs (each a map_checked image, an update and a keyframe image):

* realistic: the conftest's rendered pair and mapped state through the reference unpack/check;
* crafted on a 96 x 64 noise image, random actions, gradients and hypotheses with special
  values (sidepth 22 > the 20 cap, svar 0, svar -1, sidepth +-40 and +-5000), under
  "side" (lateral baseline), "forward" (the epipole in the image, near end behind the camera),
  "behind" (a 90-degree turn: points at infinity on the reference image plane), "nan" (NaN
  camera centre) and "huge" (a 1e30 translation term: infinite segment length);
* "pure_x" (sideways translation only) for known answers about the segments.

Which branch each pixel took comes from the reference's trace; a test asserts that every
cause of every code (and cropped, padded, slid segments) is hit by the inputs the kernel runs.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from lsdflow.camera import Camera
from lsdflow.lie import so3_exp
from lsdflow.mapping.codes import (ACT_CREATE, ACT_PASS, ACT_SKIP_GRAD, ACT_UPDATE, CODE_ARITH,
                                CODE_EPL, CODE_NONE, CODE_OOB, CODE_SCAN)
from lsdflow.mapping.epipolar import MapEpipolar
from lsdflow.mapping.layout import DEPTH_OBSERVE, bands
from lsdflow.mapping.types import MAP_JOB, POINT
from lsdflow.mapping.update import make_update
from lsdflow.reference.mapping import epipolar as ref
from lsdflow.reference.mapping.check import map_check
from lsdflow.reference.mapping.unpack import map_unpack

from ._front import (assert_fields, cu_blocks, cu_rows, device_buffer, pixel_namer, run_stage,
                     stage_program, unblock)
from .conftest import to_q88, tracking_flags, update_for

CW, CH = 96, 64
CAMERA = Camera(CW, CH, 80.0, 80.0, 47.5, 31.5)

#: the causes each input must hit (a subset of what it hits)
EXPECTED = {
    "realistic": {ref.CAUSE_NONE, ref.CAUSE_SCAN, ref.EPL_GRAD, ref.EPL_ANGLE, ref.OOB_FAR_BORDER,
                  ref.OOB_CLOSE_OUT, ref.OOB_CLOSE_SHORT},
    "side": {ref.OOB_SAMPLES, ref.OOB_LAMBDA, ref.OOB_MAX_LT_MIN, ref.ARITH_NAN,
             ref.ARITH_LENGTH, ref.CAUSE_SCAN},
    "forward": {ref.EPL_SHORT, ref.OOB_CLOSE_SHORT, ref.CAUSE_SCAN},
    "behind": {ref.OOB_FAR_BEHIND},
    "nan": {ref.EPL_NAN},
    "huge": {ref.ARITH_LENGTH},
}
SCENARIOS = list(EXPECTED)
#: by construction unreachable with finite positions: a segment is at most 30 px + 2 steps
UNREACHABLE = {ref.ARITH_STEPS}


# ------------------------------------------------------------------------------- inputs ----
def crafted_image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.standard_normal((CH, CW)).astype(np.float32), (0, 0), 1.5)
    return np.clip(np.rint(128 + noise / noise.std() * 50), 0, 255).astype(np.float32)


def crafted_checked(seed: int = 0) -> np.ndarray:
    """Random CREATE / UPDATE / skip pixels inside the 3-px border (PASS outside), raw
    gradients N(0, 30^2), hypotheses: mostly sidepth U(0.2, 2), svar U(1e-4, 0.05); 1/8 each
    sidepth 22 with tiny svar (min above the cap 20), svar 0 (empty interval), sidepth +-40
    (lambda out of range), sidepth +-5000 (samples out of bounds), svar -1 (NaN interval)."""
    rng = np.random.default_rng(seed)
    c = np.zeros((CH, CW), POINT["map_checked"])
    ys, xs = np.mgrid[0:CH, 0:CW]
    inner = (xs >= 3) & (xs < CW - 3) & (ys >= 3) & (ys < CH - 3)
    act = rng.choice([ACT_CREATE, ACT_UPDATE, ACT_UPDATE, ACT_SKIP_GRAD], (CH, CW))
    c["action"] = np.where(inner, act, ACT_PASS)
    c["gx"] = rng.normal(0, 30, (CH, CW))
    c["gy"] = rng.normal(0, 30, (CH, CW))
    kind = rng.integers(0, 8, (CH, CW))
    sidepth = rng.uniform(0.2, 2.0, (CH, CW))
    svar = rng.uniform(1e-4, 0.05, (CH, CW))
    sidepth[kind == 1], svar[kind == 1] = 22.0, 1e-4
    svar[kind == 2] = 0.0
    sidepth[kind == 3] = rng.choice([-40.0, 40.0], int(np.sum(kind == 3)))
    sidepth[kind == 4] = rng.choice([-5000.0, 5000.0], int(np.sum(kind == 4)))
    svar[kind == 5] = -1.0
    c["h"]["valid"] = c["action"] == ACT_UPDATE
    c["h"]["idepth"], c["h"]["var"] = sidepth, np.abs(svar)
    c["h"]["sidepth"], c["h"]["svar"] = sidepth, svar
    c["maxgrad"] = rng.uniform(5, 40, (CH, CW))
    return c


def ref_pose(centre, rotvec=(0.0, 0.0, 0.0)) -> np.ndarray:
    """T_kf_to_ref of a reference camera at ``centre`` (keyframe coordinates) rotated by R:
    p_ref = R^T (p - centre)."""
    R = so3_exp(rotvec)
    M = np.eye(4)
    M[:3, :3] = R.T
    M[:3, 3] = -R.T @ np.asarray(centre, np.float64)
    return M


def crafted_update(name: str) -> np.void:
    if name == "side":
        return make_update(CAMERA, ref_pose((0.08, 0.01, 0.005), (0.01, -0.02, 0.01)))
    if name == "forward":
        return make_update(CAMERA, ref_pose((0.01, 0.005, 0.1)))
    if name == "behind":
        M = np.eye(4)
        M[:3, :3] = so3_exp((0.0, np.pi / 2, 0.0))
        M[:3, 3] = (0.0, 0.0, 0.9)
        return make_update(CAMERA, M)
    if name == "pure_x":
        return make_update(CAMERA, ref_pose((0.05, 0.0, 0.0)))
    u = make_update(CAMERA, ref_pose((0.08, 0.01, 0.005)))
    if name == "nan":
        u["c0"] = np.nan
    elif name == "huge":
        u["kt0"] = 1e30
    else:
        raise KeyError(name)
    return u


@pytest.fixture(scope="module")
def inputs(pair, state):
    """name -> (checked (H, W), u, keyframe image float32)."""
    out = {}
    u = update_for(pair, use_tracking_flags=True)
    out["realistic"] = (map_check(map_unpack(state, pair.kf_image), u, tracking_flags(pair)), u,
                        pair.kf_image)
    checked, img = crafted_checked(), crafted_image()
    for name in SCENARIOS[1:] + ["pure_x"]:
        out[name] = (checked, crafted_update(name), img)
    return out


@pytest.fixture(scope="module")
def traces(inputs):
    return {name: ref.map_epipolar_trace(*v) for name, v in inputs.items()}


# --------------------------------------------------------------------------------- runs ----
def run_epipolar(runtime, checked, u, img, unroll, cu, fixed_point, gather=0):
    """(epl per CU as per-pixel arrays, jobs per CU including the end job)."""
    h, w = checked.shape
    program = stage_program(runtime, "epipolar", unroll, cu, fixed_point, gather)
    blocks = cu_blocks(checked, cu, DEPTH_OBSERVE, unroll)
    n_blk = max(len(b) for b in blocks)
    cache = to_q88(img) if fixed_point else np.ascontiguousarray(img, np.float32)
    out = run_stage(runtime, MapEpipolar, program, cu, unroll, {"ch_check_to_epipolar": blocks},
                    {"u": u, "bands": device_buffer(runtime, bands(h, cu)),
                     "kf_cache": device_buffer(runtime, cache)},
                    {"ch_check_to_epipolar": n_blk, "ch_epipolar_to_depth": n_blk,
                     "ch_epipolar_to_generate": n_blk * unroll + 1},
                    fixed_point=bool(fixed_point))
    epl = [unblock(b, "map_epl", unroll) for b in out["ch_epipolar_to_depth"]]
    return epl, out["ch_epipolar_to_generate"]


def reference_per_cu(checked, u, img, cu, fixed_point):
    """(epl rows, jobs of those rows in order) per compute unit, from the reference."""
    h, w = checked.shape
    cache = to_q88(img) if fixed_point else np.ascontiguousarray(img, np.float32)
    epl, jobs = ref.map_epipolar(checked, u, cache)
    job_rows = np.flatnonzero(epl["code"].reshape(-1) == CODE_SCAN) // w
    return [(epl[r0:r1].reshape(-1), jobs[(job_rows >= r0) & (job_rows < r1)])
            for r0, r1 in cu_rows(h, cu, DEPTH_OBSERVE)]


def job_namer(jobs_ref_pixels):
    return lambda i: (f"job {int(i)}" if i >= len(jobs_ref_pixels)
                      else f"job {int(i)} (pixel {jobs_ref_pixels[int(i)]})")


# -------------------------------------------------------------------------------- tests ----
@pytest.mark.parametrize("name", SCENARIOS)
@pytest.mark.parametrize("fixed_point, gather", [(0, 0), (1, 0), (0, 1), (1, 1)],
                         ids=["float-loop", "fixed-loop", "float-lanes", "fixed-lanes"])
@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 8, 16])
def test_epipolar_matches_reference_per_compute_unit(runtime, inputs, name, unroll, cu,
                                                     fixed_point, gather):
    """The keyframe samples K go through map_interp_cache_v: both window reads (MAP_GATHER)."""
    checked, u, img = inputs[name]
    h, w = checked.shape
    got_epl, got_jobs = run_epipolar(runtime, checked, u, img, unroll, cu, fixed_point, gather)
    expected = reference_per_cu(checked, u, img, cu, fixed_point)
    for c, ((r0, r1), (epl, jobs)) in enumerate(zip(cu_rows(h, cu, DEPTH_OBSERVE), expected)):
        where = f"{name}: CU {c} rows [{r0}, {r1})"
        assert_fields(got_epl[c], epl, f"{where} epl", pixel_namer(r0, w))
        scan = np.flatnonzero(epl["code"] == CODE_SCAN)
        pixels = [f"y={r0 + int(i) // w}, x={int(i) % w}" for i in scan]
        stream = np.concatenate([jobs, np.zeros(1, MAP_JOB)])
        assert_fields(got_jobs[c], stream, f"{where} jobs", job_namer(pixels))


@pytest.mark.parametrize("name", SCENARIOS)
def test_epipolar_input_hits_its_causes(traces, name):
    _, _, trace = traces[name]
    missing = EXPECTED[name] - set(np.unique(trace["cause"]).tolist())
    assert not missing, f"{name}: no pixel ended with cause(s) {sorted(missing)}"


def test_epipolar_inputs_hit_every_cause_and_segment_kind(traces):
    causes = set()
    kinds = {"cropped": 0, "padded": 0, "slid": 0, "close_moved": 0}
    for name in SCENARIOS:
        _, _, trace = traces[name]
        causes |= set(np.unique(trace["cause"]).tolist())
        scan = trace["cause"] == ref.CAUSE_SCAN
        for k in kinds:
            kinds[k] += int(np.count_nonzero(trace[k] & scan))
    assert set(ref.CAUSE_CODE) - causes == UNREACHABLE
    assert all(v > 0 for v in kinds.values()), kinds
    codes = {ref.CAUSE_CODE[c] for c in causes}
    assert {CODE_NONE, CODE_EPL, CODE_OOB, CODE_ARITH, CODE_SCAN} <= codes


def test_epipolar_end_job_follows_the_last_block(runtime, inputs):
    checked, u, img = inputs["side"]
    _, jobs = run_epipolar(runtime, checked, u, img, 8, 2, 0)
    for stream in jobs:
        assert stream[-1].tobytes() == bytes(MAP_JOB.itemsize)
        assert np.all(stream["n"][:-1] >= 1)


def test_epipolar_pure_sideways_motion_scans_rows(runtime, inputs, traces):
    """Translation along +x only: every segment lies on the pixel's row (sy == 0) and runs
    towards -x (nearer points move left), one pixel per step; a cropped segment has 32 or 33
    steps, a padded one 5 or 6."""
    checked, u, img = inputs["pure_x"]
    epl, jobs = run_epipolar(runtime, checked, u, img, 8, 1, 0)
    epl, jobs = epl[0], jobs[0][:-1]
    scan = epl["code"] == CODE_SCAN
    assert scan.sum() == len(jobs) > 100
    assert np.all(jobs["sy"] == 0) and np.all(jobs["sx"] < 0)
    np.testing.assert_allclose(jobs["sx"], -1.0, rtol=1e-6)
    trace = traces["pure_x"][2].reshape(-1)[scan]
    assert set(jobs["n"][trace["cropped"]].tolist()) <= {32, 33}
    assert set(jobs["n"][trace["padded"]].tolist()) <= {5, 6}
    assert np.all(epl["epy"][scan] == 0) and np.all(epl["epx"][scan] == -1.0)


# ------------------------------------------------------------------- brightness model ----
def _with_affine(u: np.void, a: float, b: float) -> np.void:
    u = u.copy()
    u["aff_a"], u["aff_b"] = a, b
    return u


@pytest.mark.parametrize("name", ["realistic", "side"])
@pytest.mark.parametrize("unroll, cu, fixed_point", [(8, 2, 1), (16, 1, 0)])
def test_epipolar_with_a_brightness_model_matches_reference(runtime, inputs, name, unroll, cu,
                                                            fixed_point):
    """(a, b) != (1, 0): the job samples are a K + b, bit for bit as the reference; every other
    field (codes, segments, grad_along) is the identity model's."""
    checked, u, img = inputs[name]
    ua = _with_affine(u, 1.1875, -7.3)
    h, w = checked.shape
    got_epl, got_jobs = run_epipolar(runtime, checked, ua, img, unroll, cu, fixed_point)
    expected = reference_per_cu(checked, ua, img, cu, fixed_point)
    plain = reference_per_cu(checked, u, img, cu, fixed_point)
    a, b = np.float32(1.1875), np.float32(-7.3)
    for c, ((r0, r1), (epl, jobs), (epl1, jobs1)) in enumerate(
            zip(cu_rows(h, cu, DEPTH_OBSERVE), expected, plain)):
        where = f"{name}: CU {c} rows [{r0}, {r1})"
        assert_fields(got_epl[c], epl, f"{where} epl", pixel_namer(r0, w))
        assert_fields(epl, epl1, f"{where} epl, model vs identity", pixel_namer(r0, w))
        stream = np.concatenate([jobs, np.zeros(1, MAP_JOB)])
        assert_fields(got_jobs[c], stream, f"{where} jobs", job_namer([]))
        assert len(jobs) == len(jobs1) > 0
        np.testing.assert_array_equal(jobs["k"], a * jobs1["k"] + b)
        for f in ("px", "py", "sx", "sy", "n"):
            np.testing.assert_array_equal(jobs[f], jobs1[f])


def test_identity_brightness_model_leaves_the_samples_bit_for_bit(inputs):
    """make_update's default (1, 0): the jobs' centre sample K_0 is the keyframe cache at the
    pixel itself, untouched (as before the model existed); with (a, b) it is a K_0 + b."""
    checked, u, img = inputs["realistic"]
    assert (float(u["aff_a"]), float(u["aff_b"])) == (1.0, 0.0)
    cache = np.ascontiguousarray(img, np.float32)
    epl, jobs = ref.map_epipolar(checked, u, cache)
    ys, xs = np.divmod(np.flatnonzero(epl["code"].reshape(-1) == CODE_SCAN), checked.shape[1])
    assert len(jobs) == len(xs) > 100
    np.testing.assert_array_equal(jobs["k"][:, 2], cache[ys, xs])
    _, jobs_a = ref.map_epipolar(checked, _with_affine(u, 0.75, 12.5), cache)
    np.testing.assert_array_equal(jobs_a["k"][:, 2], np.float32(0.75) * cache[ys, xs] + np.float32(12.5))
