"""The whole tracking core: dataflow (five stage kernels + emulated channels) and fused variants.

Every parameter setting is held to the NumPy reference (lsdflow.reference.tracking.evaluate):
per-keypoint flags exactly; each compute unit's 37 float32 sums bit for bit to
conftest.banked_sums (the reference chain's terms added in the kernel's fixed bank/lane order),
and the host's float64 total of them bit for bit; and the total within the float32 summation
bound of conftest.sum_tolerance of the exact float64 reference sums (by design the one
tolerance: float32 sums against the exact answer). The two variants run the same stage functions in the same order, so
they must agree bit for bit. Also: independence of TRACK_CU, determinism, re-binding of the pose
and of a second keypoint set, and the TrackResult normalisation.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.lie import so3_exp
from lsdflow.reference.tracking import evaluate
from lsdflow.tracking.pipeline import LevelKeypoints, TrackingPipeline, TrackResult
from lsdflow.tracking.types import NSUM, TRIU

from bitexact import assert_bitexact

from .conftest import (SUM_NAMES, assert_exact, assert_sums_close, banked_sums, frame_buffer,
                       frame_pixels, make_keypoints, pad_slots, reference_chain, small_motion, sum_scales, sum_tolerance)

#: (TRACK_CU, TRACK_UNROLL, TRACK_BANKS, TRACK_FIXED_POINT, TRACK_GATHER): scalar, small and
#: wide vectors, one and two lane-bank sets, one and two compute units, both frame caches, both
#: window reads
SETTINGS = [(1, 1, 1, 0, 0), (2, 4, 8, 1, 1), (1, 16, 16, 1, 0), (2, 16, 32, 0, 1),
            (2, 8, 8, 1, 0), (1, 16, 16, 1, 1)]
VARIANTS = ["dataflow", "fused"]


def _params(setting, variant="dataflow") -> dict:
    cu, unroll, banks, fp, gather = setting
    return {"TRACK_CU": cu, "TRACK_UNROLL": unroll, "TRACK_BANKS": banks,
            "TRACK_FIXED_POINT": fp, "TRACK_GATHER": gather, "TRACK_VARIANT": variant}


def _upload(runtime, pipe: TrackingPipeline, xyzd, iv) -> LevelKeypoints:
    return LevelKeypoints.upload(runtime.context, 1, xyzd, iv, np.arange(len(xyzd)),
                                 pipe.compute_units, pipe.unroll)


def _run(runtime, params, camera, frame, keypoints, R, t, affine=(1.0, 0.0)):
    """A fresh pipeline evaluated once: (pipeline, TrackResult, flags)."""
    pipe = TrackingPipeline(runtime, params)
    kps = _upload(runtime, pipe, *keypoints)
    res = pipe.evaluate(kps, frame_buffer(runtime, frame_pixels(frame, pipe.fixed_point)),
                        camera, R, t, affine)
    return pipe, res, pipe.last_flags()


def _check_against_reference(res: TrackResult, flags, pipe, camera, frame, keypoints, R, t,
                             what: str, result_host: np.ndarray | None = None,
                             affine=(1.0, 0.0)) -> None:
    """``result_host``: the per-CU sums of this evaluation (default: the pipeline's last)."""
    xyzd, iv = keypoints
    pixels = frame_pixels(frame, pipe.fixed_point)
    sums, ref_flags = evaluate(xyzd, iv, pixels, R, t, camera, pipe.fixed_point, affine)
    assert_exact(flags, ref_flags, f"{what}: flags")
    terms = reference_chain(xyzd, iv, pixels, R, t, camera, pipe.fixed_point, affine)[
        "ch_residual_to_accumulate"]
    tol = sum_tolerance(sum_scales(terms), pipe.blocks_per_cu(len(xyzd)), pipe.unroll)
    assert_sums_close(res.sums, sums, tol, what)
    assert res.n_ref == len(xyzd)
    # bit for bit: every slot's terms (padding included) added in the kernel's order
    cu, unroll = pipe.compute_units, pipe.unroll
    px, pv, n_blk = pad_slots(xyzd, iv, cu, unroll)
    slot_terms = reference_chain(px, pv, pixels, R, t, camera, pipe.fixed_point, affine)[
        "ch_residual_to_accumulate"]
    per_cu = banked_sums(slot_terms, cu, n_blk, unroll, int(pipe.params["TRACK_BANKS"]))
    got = pipe.result_host if result_host is None else result_host
    assert_bitexact(got.reshape(cu, NSUM), per_cu, f"{what}: per-CU sums",
                    where=lambda i: f"CU {i // NSUM} sum {SUM_NAMES[i % NSUM]}")
    total = per_cu[0].astype(np.float64)
    for c in range(1, cu):
        total = total + per_cu[c].astype(np.float64)
    assert_bitexact(np.asarray(res.sums, np.float64), total, f"{what}: host total",
                    where=lambda i: SUM_NAMES[i])


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("setting", SETTINGS, ids=lambda s: "cu%d-u%d-b%d-fp%d-g%d" % s)
def test_pipeline_matches_reference(runtime, camera, frame, keypoints, setting, variant):
    R, t = small_motion()
    pipe, res, flags = _run(runtime, _params(setting, variant), camera, frame, keypoints, R, t)
    _check_against_reference(res, flags, pipe, camera, frame, keypoints, R, t, variant)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("setting", [SETTINGS[1], SETTINGS[3]],
                         ids=lambda s: "cu%d-u%d-b%d-fp%d-g%d" % s)
def test_pipeline_with_a_brightness_model_matches_reference(runtime, camera, frame, keypoints,
                                                            setting, variant):
    """(a, b) != (1, 0) as runtime arguments: the same holds (flags, per-CU sums bit for bit,
    the brightness fit's sums included); and re-binding (a, b) on one pipeline changes the
    result, and going back to (1, 0) repeats the identity model's bits."""
    R, t = small_motion()
    affine = (0.9137, 5.625)
    pipe, res, flags = _run(runtime, _params(setting, variant), camera, frame, keypoints, R, t,
                            affine)
    _check_against_reference(res, flags, pipe, camera, frame, keypoints, R, t,
                             f"{variant} a, b = {affine}", affine=affine)
    kps = _upload(runtime, pipe, *keypoints)
    fb = frame_buffer(runtime, frame_pixels(frame, pipe.fixed_point))
    plain = pipe.evaluate(kps, fb, camera, R, t)
    _, fresh, _ = _run(runtime, _params(setting, variant), camera, frame, keypoints, R, t)
    assert_bitexact(plain.sums, fresh.sums, "(1, 0) after (a, b) vs a fresh pipeline")
    assert plain.error != res.error


@pytest.mark.parametrize("setting", SETTINGS, ids=lambda s: "cu%d-u%d-b%d-fp%d-g%d" % s)
def test_dataflow_and_fused_are_bit_identical(runtime, camera, frame, keypoints, setting):
    R, t = small_motion()
    df, res_df, flags_df = _run(runtime, _params(setting, "dataflow"), camera, frame, keypoints,
                                R, t)
    fu, res_fu, flags_fu = _run(runtime, _params(setting, "fused"), camera, frame, keypoints,
                                R, t)
    assert_bitexact(fu.result_host, df.result_host, "per-compute-unit sums, fused vs dataflow")
    assert_exact(flags_fu, flags_df, "flags, fused vs dataflow")


@pytest.mark.parametrize("variant", VARIANTS)
def test_results_do_not_depend_on_compute_units(runtime, camera, frame, keypoints, variant):
    """Two compute units partition the keypoints differently from one: the same flags and the
    same sums up to the float32 rounding of each (the sum of both bounds)."""
    R, t = small_motion()
    results = {}
    for cu in (1, 2):
        pipe, res, flags = _run(runtime, _params((cu, 16, 16, 1, 0), variant), camera, frame,
                                keypoints, R, t)
        results[cu] = (pipe, res, flags)
    assert_exact(results[2][2], results[1][2], "flags, 2 vs 1 compute units")
    xyzd, iv = keypoints
    terms = reference_chain(xyzd, iv, frame_pixels(frame, True), R, t, camera, True)[
        "ch_residual_to_accumulate"]
    scales = sum_scales(terms)
    tol = sum(sum_tolerance(scales, p.blocks_per_cu(len(xyzd)), p.unroll)
              for p, _, _ in results.values())
    assert_sums_close(results[2][1].sums, results[1][1].sums, tol, "2 vs 1 compute units")


@pytest.mark.parametrize("variant", VARIANTS)
def test_evaluating_twice_gives_identical_results(runtime, camera, frame, keypoints, variant):
    R, t = small_motion()
    pipe = TrackingPipeline(runtime, _params((2, 16, 32, 1, 0), variant))
    kps = _upload(runtime, pipe, *keypoints)
    fb = frame_buffer(runtime, frame_pixels(frame, True))
    first = pipe.evaluate(kps, fb, camera, R, t)
    flags_first = pipe.last_flags()
    second = pipe.evaluate(kps, fb, camera, R, t)
    assert_bitexact(second.sums, first.sums, "sums of the second evaluation")
    assert_exact(pipe.last_flags(), flags_first, "flags of the second evaluation")


@pytest.mark.parametrize("variant", VARIANTS)
def test_changing_only_the_pose_rebinds_it(runtime, camera, frame, keypoints, variant):
    """Pose A, then B, then A again on one pipeline: B matches the reference and a fresh
    pipeline bit for bit, and the second A repeats the first."""
    params = _params((2, 16, 32, 1, 0), variant)
    pose_a = small_motion()
    pose_b = (so3_exp([-0.02, 0.01, 0.03]).astype(np.float32),
              np.array([-0.04, 0.02, -0.05], np.float32))
    pipe = TrackingPipeline(runtime, params)
    kps = _upload(runtime, pipe, *keypoints)
    fb = frame_buffer(runtime, frame_pixels(frame, True))
    res_a = pipe.evaluate(kps, fb, camera, *pose_a)
    res_b = pipe.evaluate(kps, fb, camera, *pose_b)
    flags_b = pipe.last_flags()
    host_b = pipe.result_host.copy()
    res_a2 = pipe.evaluate(kps, fb, camera, *pose_a)
    _check_against_reference(res_b, flags_b, pipe, camera, frame, keypoints, *pose_b, "pose B",
                             host_b)
    _, fresh_b, _ = _run(runtime, params, camera, frame, keypoints, *pose_b)
    assert_bitexact(res_b.sums, fresh_b.sums, "pose B, re-bound vs fresh pipeline")
    assert_bitexact(res_a2.sums, res_a.sums, "pose A evaluated again")


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_second_keypoint_set_of_another_size_works(runtime, camera, frame, keypoints,
                                                     variant):
    """A larger set (the FIFOs and flags grow) and then a smaller one, on one pipeline."""
    R, t = small_motion()
    pipe = TrackingPipeline(runtime, _params((2, 8, 8, 1, 0), variant))
    fb = frame_buffer(runtime, frame_pixels(frame, True))
    larger = make_keypoints(camera, frame, 5000, seed=12)
    smaller = (keypoints[0][:700], keypoints[1][:700])
    for name, kp in (("first", keypoints), ("larger", larger), ("smaller", smaller)):
        kps = _upload(runtime, pipe, *kp)
        res = pipe.evaluate(kps, fb, camera, R, t)
        flags = pipe.last_flags()
        assert len(flags) == len(kp[0])
        _check_against_reference(res, flags, pipe, camera, frame, kp, R, t, f"{name} set")


def test_keypoints_laid_out_for_other_settings_are_rejected(runtime, camera, frame, keypoints):
    pipe = TrackingPipeline(runtime, _params((2, 16, 32, 1, 0)))
    kps = LevelKeypoints.upload(runtime.context, 1, *keypoints, np.arange(len(keypoints[0])),
                                1, 16)
    with pytest.raises(ValueError, match="compute-unit/unroll"):
        pipe.evaluate(kps, frame_buffer(runtime, frame_pixels(frame, True)), camera,
                      *small_motion())


def _synthetic_sums(n_in: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    sums = rng.uniform(-10.0, 10.0, NSUM)
    sums[27], sums[28] = 123.0, 37.5
    bad = min(7, n_in)
    sums[29], sums[30], sums[31] = n_in, n_in - bad, bad
    return sums


def test_track_result_normalises_by_in_bounds_and_reference_counts():
    sums = _synthetic_sums(40)
    res = TrackResult.from_sums(sums, n_ref=50)
    for k, (i, j) in enumerate(TRIU):
        assert res.A[i, j] == res.A[j, i] == sums[k] / 40
    np.testing.assert_array_equal(res.b, -sums[21:27] / 40)
    assert res.error == 123.0 / 40
    assert res.usage == 37.5 / 50
    assert (res.n_in, res.good, res.bad, res.n_ref) == (40, 33, 7, 50)


def test_track_result_without_in_bounds_points_has_infinite_error():
    sums = _synthetic_sums(0)
    sums[28] = 0.0
    res = TrackResult.from_sums(sums, n_ref=50)
    assert res.error == float("inf") and res.n_in == 0
    assert np.all(res.A == 0) and np.all(res.b == 0)
    assert res.usage == 0.0
    assert TrackResult.from_sums(sums, n_ref=0).usage == 0.0
