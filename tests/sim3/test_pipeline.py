"""The whole Sim(3) alignment core, dataflow (six stage kernels + emulated channels) and fused,
held to the NumPy reference (lsdflow.reference.sim3.evaluate) BYTE FOR BYTE on PoCL: the
per-compute-unit sums as the kernel writes them (the reference reproduces the banked float32
accumulation) and the per-keypoint flags, at the design points of conftest.SETTINGS. Also the
float64 exact sums within the float32 summation bound, determinism and re-binding.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.reference.sim3 import chain, evaluate, sim3_accumulate_exact
from lsdflow.sim3.pipeline import Sim3Keypoints, Sim3Pipeline, Sim3Result, Sim3Target
from lsdflow.sim3.types import N_D, N_P, NSUM

from .conftest import (SETTINGS, assert_bytes_equal, device_buffer, estimate, frame_pixels,
                       kernel_args, padded_keypoints, params_of, setting_id)

VARIANTS = ["dataflow", "fused"]


def _target(runtime, scene, fixed_point: bool) -> Sim3Target:
    return Sim3Target(device_buffer(runtime, frame_pixels(scene.tgt_image, fixed_point)),
                      device_buffer(runtime, scene.tgt_idepth),
                      device_buffer(runtime, scene.tgt_var), scene.camera)


def _run(runtime, params, scene, R, t, s):
    pipe = Sim3Pipeline(runtime, params)
    kps = Sim3Keypoints.upload(runtime.context, 1, scene.xyzd, scene.iv, scene.grad,
                               pipe.compute_units, pipe.unroll)
    res = pipe.evaluate(kps, _target(runtime, scene, pipe.fixed_point), R, t, s)
    return pipe, res, pipe.last_flags()


def _reference(scene, pipe, R, t, s):
    xyzd, iv, grad, _ = padded_keypoints(scene, pipe.compute_units, pipe.unroll)
    sR, t32, Q = kernel_args(R, t, s)
    return evaluate(xyzd, iv, grad, frame_pixels(scene.tgt_image, pipe.fixed_point),
                    scene.tgt_idepth, scene.tgt_var, sR, t32, Q, scene.camera, pipe.fixed_point,
                    pipe.compute_units, pipe.unroll, pipe.banks)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("setting", SETTINGS, ids=setting_id)
def test_pipeline_is_bit_exact_to_the_reference(runtime, scene, setting, variant):
    R, t, s = estimate()
    pipe, res, flags = _run(runtime, params_of(setting, variant), scene, R, t, s)
    sums, ref_flags = _reference(scene, pipe, R, t, s)
    assert_bytes_equal(pipe.result_host.reshape(pipe.compute_units, NSUM), sums,
                       f"{variant} per-compute-unit sums")
    assert_bytes_equal(flags, ref_flags[:len(scene.xyzd)], f"{variant} flags")
    expected = Sim3Result.from_sums(sums.astype(np.float64).sum(axis=0), len(scene.xyzd))
    assert_bytes_equal(res.sums, expected.sums, "host sums")


def test_inputs_exercise_depth_and_no_depth_points_and_every_flag(runtime, scene):
    pipe, res, flags = _run(runtime, params_of(SETTINGS[2]), scene, *estimate())
    assert 1000 < res.n_in < len(scene.xyzd)
    assert 300 < res.n_depth < res.n_in, "points with and without a target depth"
    assert res.good > 500 and res.bad > 50
    assert set(np.unique(flags)) == {0, 1, 3, 5, 7}


def test_float32_sums_are_within_the_summation_bound_of_the_exact_sums(runtime, scene):
    """The banked float32 sums against float64 ones: rounding chains of at most
    n_blk + unroll additions plus 4 roundings per summand, times the sum of |summands|."""
    pipe, res, _ = _run(runtime, params_of(SETTINGS[2]), scene, *estimate())
    xyzd, iv, grad, n_blk = padded_keypoints(scene, pipe.compute_units, pipe.unroll)
    sR, t32, Q = kernel_args(*estimate())
    terms = chain(xyzd, iv, grad, frame_pixels(scene.tgt_image, True), scene.tgt_idepth,
                  scene.tgt_var, sR, t32, Q, scene.camera, True)["ch_residual_to_accumulate"]
    exact = sim3_accumulate_exact(terms)
    abs_terms = terms.copy()
    for f in ("x", "y", "gx", "gy", "rp", "rd"):
        abs_terms[f] = np.abs(terms[f])
    scale = sim3_accumulate_exact(abs_terms)
    scale = np.maximum(scale, np.abs(exact))
    tol = (n_blk + pipe.unroll + 4) * 2.0 ** -24 * scale
    assert np.all(np.abs(res.sums - exact) <= tol + 1e-30), np.abs(res.sums - exact) / (tol + 1e-30)
    assert res.sums[N_P] == exact[N_P] and res.sums[N_D] == exact[N_D]


@pytest.mark.parametrize("variant", VARIANTS)
def test_rebinding_the_estimate_and_evaluating_twice(runtime, scene, variant):
    """Estimate A, B, A on one pipeline: the second A repeats the first bit for bit and B
    equals a fresh pipeline's B."""
    params = params_of(SETTINGS[1], variant)
    a, b = estimate(1.07), estimate(0.93)
    pipe = Sim3Pipeline(runtime, params)
    kps = Sim3Keypoints.upload(runtime.context, 1, scene.xyzd, scene.iv, scene.grad,
                               pipe.compute_units, pipe.unroll)
    target = _target(runtime, scene, pipe.fixed_point)
    first = pipe.evaluate(kps, target, *a)
    second = pipe.evaluate(kps, target, *b)
    third = pipe.evaluate(kps, target, *a)
    assert_bytes_equal(third.sums, first.sums, "estimate A again")
    _, fresh, _ = _run(runtime, params, scene, *b)
    assert_bytes_equal(second.sums, fresh.sums, "estimate B, re-bound vs fresh")
    assert not np.array_equal(first.sums, second.sums)


def test_result_normalises_by_both_residual_counts():
    rng = np.random.default_rng(1)
    sums = rng.uniform(-5, 5, NSUM)
    sums[N_P], sums[N_D] = 30, 10
    sums[35], sums[36] = 12.0, 4.0
    res = Sim3Result.from_sums(sums, n_ref=80)
    assert res.error == 16.0 / 40 and res.mean_photometric == 12.0 / 30 and res.mean_depth == 0.4
    np.testing.assert_array_equal(res.A * 40, res.information)
    np.testing.assert_array_equal(res.b, -sums[28:35] / 40)
    assert np.array_equal(res.information, res.information.T)
