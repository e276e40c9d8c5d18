"""map_lpu alone (kernels/mapping/lpu.cl) against host/reference/mapping/lpu.py.

Input per compute unit: the realistic scan jobs of its rows with the sample groups that the
reference fetch + subpixel produce for them (padding lanes carry the values fetched at (px, py),
as in the pipeline), then crafted jobs whose samples are chosen directly and whose padding lanes
are NaN (the LPU must never use them), then the end job and the end group. The E / C sums are the
same float32 operations in the same order on both sides (the kernel vectorises them over steps,
lane by lane), so matches agree bit for bit; the bookkeeping decisions (i_best, i_second) exactly.

Crafted error curves (known answers, checked on the reference and through the kernel): one step,
MAP_MAX_STEPS steps, best at the first step (err_pre = diff_pre = -1), best at the last step
(err_post = diff_post = -1), an adjacent second best, a non-adjacent second best, two equal
minima (the earlier wins, the later is second), a unique clear minimum, flat curves (the first
step wins, the next is second) and NaN samples (no best at all).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from lsdflow.mapping.codes import MAX_STEPS
from lsdflow.mapping.lpu import MapLpu
from lsdflow.mapping.types import MAP_JOB, fast_dtypes
from lsdflow.reference.mapping.generate import sample_offsets
from lsdflow.reference.mapping.lpu import map_lpu, scan_errors

from ._fast import (assert_same, bands_buffer, fast_chain, mapping_defines, pack, rows_of_band,
                    run_stage, scan_jobs, with_end_job)

f32 = np.float32
INF = f32(np.inf)


@dataclass
class Case:
    name: str
    samples: np.ndarray     # n + 4 sample values
    k: np.ndarray           # 5 keyframe samples
    expect: dict            # match fields with known values


def _dip(n: int, at: int, depth: float = 0.0, base: float = 10.0) -> np.ndarray:
    s = np.full(n + 4, base, f32)
    s[at:at + 5] = depth
    return s


def crafted_cases() -> list[Case]:
    rng = np.random.default_rng(21)
    zeros = np.zeros(5, f32)
    n = 10
    two_dips = _dip(30, 5)
    two_dips[20:25] = 0.0
    second_far = _dip(30, 5)
    second_far[20:25] = 1.0
    v = np.abs(np.arange(24, dtype=f32) - 12)                   # E minimal at step 10
    nan_head = _dip(n, 6)
    nan_head[1] = np.nan
    return [
        Case("one_step", rng.uniform(0, 255, 5).astype(f32), rng.uniform(0, 255, 5).astype(f32),
             {"i_best": 0, "i_second": -1, "err_second": INF, "err_pre": -1, "err_post": -1,
              "diff_pre": -1, "diff_post": -1}),
        Case("max_steps", rng.uniform(0, 255, MAX_STEPS + 4).astype(f32),
             rng.uniform(0, 255, 5).astype(f32), {"n": MAX_STEPS}),
        Case("best_first", np.arange(n + 4, dtype=f32), zeros,
             {"i_best": 0, "i_second": 1, "err_pre": -1, "diff_pre": -1}),
        Case("best_last", np.arange(n + 4, dtype=f32)[::-1].copy(), zeros,
             {"i_best": n - 1, "i_second": n - 2, "err_post": -1, "diff_post": -1}),
        Case("second_adjacent", _dip(n, 5), zeros,
             {"i_best": 5, "i_second": 4, "err_best": 0, "err_second": 100, "err_pre": 100,
              "err_post": 100}),
        Case("second_not_adjacent", second_far, zeros,
             {"i_best": 5, "i_second": 20, "err_best": 0, "err_second": 5}),
        Case("tie_of_two_minima", two_dips, zeros, {"i_best": 5, "i_second": 20, "err_second": 0}),
        Case("unique_clear_minimum", v, zeros,
             {"i_best": 10, "i_second": 9, "err_best": 10, "err_second": 15, "err_pre": 15,
              "err_post": 15}),
        Case("flat_zero", np.full(n + 4, 7, f32), np.full(5, 7, f32),
             {"i_best": 0, "i_second": 1, "err_best": 0, "err_second": 0, "err_post": 0,
              "diff_post": 0}),
        Case("flat", np.full(n + 4, 3, f32), zeros,
             {"i_best": 0, "i_second": 1, "err_best": 45, "err_second": 45}),
        Case("nan_first_steps", nan_head, zeros,  # steps 0 and 1 are NaN: never best or second
             {"i_best": 6, "i_second": 5, "err_best": 0, "err_second": 100, "err_pre": 100}),
        Case("nan_samples", np.full(n + 4, 3, f32), np.full(5, np.nan, f32),
             {"i_best": -1, "i_second": -1, "err_best": INF, "err_pre": -1, "err_post": -1,
              "diff_pre": -1, "diff_post": -1}),
    ]


def crafted_jobs(cases: list[Case]) -> tuple[np.ndarray, np.ndarray]:
    jobs = np.zeros(len(cases), MAP_JOB)
    for i, c in enumerate(cases):
        jobs[i]["px"], jobs[i]["py"] = 30.0 + 7.25 * i, 100.5 - 3.125 * i
        jobs[i]["sx"], jobs[i]["sy"] = np.cos(0.7 * i), -np.sin(0.7 * i)
        jobs[i]["k"] = c.k
        jobs[i]["n"] = len(c.samples) - 4
    return jobs, np.concatenate([c.samples for c in cases]).astype(f32)


def sample_groups(jobs: np.ndarray, values: np.ndarray, fast_unroll: int) -> np.ndarray:
    """The groups of ``values`` (flat samples of ``jobs``), padding lanes NaN with valid 0."""
    offsets = sample_offsets(jobs)
    value, valid = [], []
    for j, job in enumerate(jobs):
        count = int(job["n"]) + 4
        lanes = -(-count // fast_unroll) * fast_unroll
        v = np.full(lanes, np.nan, f32)
        v[:count] = values[offsets[j]:offsets[j + 1]]
        value.append(v)
        valid.append((np.arange(lanes) < count).astype(np.int32))
    return pack({"value": np.concatenate(value), "valid": np.concatenate(valid)},
                fast_dtypes(fast_unroll, False)["map_samples"], fast_unroll)


@pytest.fixture(scope="module")
def scans(pair, update):
    return scan_jobs(pair, update, pair.kf_image, fraction=0.15)


def _run(runtime, pair, update, jobs_per_cu, groups_per_cu, cu, fast_unroll):
    program = runtime.program("mapping/lpu.cl",
                              mapping_defines(fast_unroll=fast_unroll, compute_units=cu))
    args = {"u": update, "bands": bands_buffer(runtime, pair.kf_image.shape[0], cu)}
    out = run_stage(runtime, MapLpu, program, cu, 8, fast_unroll, 0,
                    {"ch_generate_to_lpu": [with_end_job(j) for j in jobs_per_cu],
                     "ch_subpixel_to_lpu": groups_per_cu}, args,
                    {"ch_lpu_to_depth": [len(j) for j in jobs_per_cu]})
    return out["ch_lpu_to_depth"]


@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("fast_unroll", [1, 8, 16])
def test_lpu_matches_reference(runtime, pair, update, scans, fast_unroll, cu):
    cjobs, cvalues = crafted_jobs(crafted_cases())
    cgroups = sample_groups(cjobs, cvalues, fast_unroll)
    jobs, groups, expected = [], [], []
    for idx in rows_of_band(scans.y, pair.kf_image.shape[0], cu):
        chain = fast_chain(scans.jobs[idx], pair.ref_image, fast_unroll)
        realistic = chain["ch_subpixel_to_lpu"]
        all_jobs = np.concatenate([scans.jobs[idx], cjobs])
        jobs.append(all_jobs)
        groups.append(np.concatenate([realistic[:-1], cgroups, realistic[-1:]]))  # end group last
        values = np.concatenate([chain["values"], cvalues])
        expected.append(map_lpu(all_jobs, values, sample_offsets(all_jobs)))
    got = _run(runtime, pair, update, jobs, groups, cu, fast_unroll)
    for c in range(cu):
        assert_same(got[c], expected[c], f"cu {c} ch_lpu_to_depth")


@pytest.mark.parametrize("fast_unroll", [4, 8, 16])  # 4: the sequential loop; 8, 16: the reductions
@pytest.mark.parametrize("case", crafted_cases(), ids=lambda c: c.name)
def test_lpu_crafted_error_curve_has_the_known_match(runtime, pair, update, case, fast_unroll):
    """Each crafted curve alone through the kernel: the known fields, and the reference agreeing
    with the kernel bit for bit."""
    jobs, values = crafted_jobs([case])
    got = _run(runtime, pair, update, [jobs], [np.concatenate(
        [sample_groups(jobs, values, fast_unroll), _end_group(fast_unroll)])], 1, fast_unroll)[0]
    assert_same(got, map_lpu(jobs, values, sample_offsets(jobs)), case.name)
    for field, want in case.expect.items():
        assert got[field][0] == want, f"{case.name}: {field} = {got[field][0]!r}, expected {want!r}"
    i = int(got["i_best"][0])
    assert got["bx"][0] == jobs["px"][0] + f32(i) * jobs["sx"][0]
    assert got["by"][0] == jobs["py"][0] + f32(i) * jobs["sy"][0]


def _end_group(fast_unroll: int) -> np.ndarray:
    return pack({"value": np.zeros(fast_unroll, f32), "valid": np.full(fast_unroll, -1, np.int32)},
                fast_dtypes(fast_unroll, False)["map_samples"], fast_unroll)


def test_lpu_neighbour_errors_and_cross_terms_are_those_of_the_best_step(scans, pair):
    """err_pre / err_post are E of the steps beside the best and diff_pre / diff_post the cross
    terms C_best and C_best+1; C_i is sum_m e_m(i) e_m(i - 1) (checked in float64 here)."""
    chain = fast_chain(scans.jobs, pair.ref_image, 8)
    jobs, values, offsets = scans.jobs, chain["values"], chain["offsets"]
    m = chain["ch_lpu_to_depth"]
    E, C = scan_errors(jobs, values, offsets)
    inner = np.flatnonzero((m["i_best"] > 0) & (m["i_best"] < jobs["n"] - 1))
    assert len(inner) > 1000
    ib = m["i_best"][inner]
    np.testing.assert_array_equal(m["err_pre"][inner], E[inner, ib - 1])
    np.testing.assert_array_equal(m["err_post"][inner], E[inner, ib + 1])
    np.testing.assert_array_equal(m["diff_pre"][inner], C[inner, ib])
    np.testing.assert_array_equal(m["diff_post"][inner], C[inner, ib + 1])
    j = inner[0]
    s = values[offsets[j]:offsets[j + 1]].astype(np.float64)
    e = lambda i: s[i:i + 5] - jobs["k"][j].astype(np.float64)  # noqa: E731
    i = int(ib[0])
    np.testing.assert_allclose(C[j, i], np.dot(e(i), e(i - 1)), rtol=1e-5)
    np.testing.assert_allclose(E[j, i], np.dot(e(i), e(i)), rtol=1e-5)


def test_lpu_finds_the_true_match_of_realistic_scans(scans, pair):
    """The rendered pair is noise-free: the best step is almost always the one next to the true
    match (scan_jobs puts the true match between two steps at random)."""
    m = fast_chain(scans.jobs, pair.ref_image, 8)["ch_lpu_to_depth"]
    off = np.abs(m["i_best"] - scans.true_step)
    assert np.mean(off < 1) > 0.95, f"median distance {np.median(off):.2f} steps"
    assert np.mean(m["err_best"] < 4 * 1300) > 0.97
