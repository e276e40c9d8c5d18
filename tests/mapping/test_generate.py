"""map_generate alone (kernels/mapping/generate.cl) against host/reference/mapping/generate.py.

Input per compute unit: the realistic scan jobs (tests/mapping/_fast.py scan_jobs) of the pixels
in its rows at depth 1, plus crafted ones (1 step, MAP_MAX_STEPS steps, steps of every sign),
then the end job. Expected: the jobs forwarded unchanged then the end job, and the reference
positions packed as the stage packs them (a new group per job, padding lanes at (px, py) with
valid 0, the end group). Positions are px + (float)(j - 2) * sx in float32 on both sides, so
they agree bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.errors import ChannelError
from lsdflow.mapping.codes import MAX_STEPS
from lsdflow.mapping.generate import MapGenerate
from lsdflow.mapping.types import MAP_JOB, fast_dtypes
from lsdflow.reference.mapping.generate import map_generate

from ._fast import (assert_same, bands_buffer, lane_layout, mapping_defines, pack,
                    rows_of_band, run_stage, scan_jobs, with_end_job)

f32 = np.float32


def crafted_jobs() -> np.ndarray:
    """Jobs of 1, 2, 3, 4, 5, 12 and MAP_MAX_STEPS steps, in the four step directions."""
    n = np.array([1, 2, 3, 4, 5, 12, MAX_STEPS, 1, MAX_STEPS, 7])
    jobs = np.zeros(len(n), MAP_JOB)
    jobs["n"] = n
    jobs["px"] = np.linspace(40.3, 200.7, len(n))
    jobs["py"] = np.linspace(50.1, 180.9, len(n))
    angle = np.linspace(0.1, 2 * np.pi, len(n), endpoint=False)
    jobs["sx"], jobs["sy"] = np.cos(angle), np.sin(angle)
    jobs["k"] = np.arange(5, dtype=f32) * 10
    return jobs


@pytest.fixture(scope="module")
def jobs_and_rows(pair, update):
    """(jobs, pixel rows): realistic jobs, then the crafted ones spread over the image rows."""
    scans = scan_jobs(pair, update, pair.kf_image, fraction=0.1)
    crafted = crafted_jobs()
    rows = np.linspace(0, pair.kf_image.shape[0] - 1, len(crafted)).astype(np.int64)
    return np.concatenate([scans.jobs, crafted]), np.concatenate([scans.y, rows])


def expected_points(jobs: np.ndarray, fast_unroll: int) -> np.ndarray:
    positions, offsets = map_generate(jobs)
    lanes = lane_layout(jobs, positions, offsets, fast_unroll)
    return pack({"x": lanes.x, "y": lanes.y, "valid": lanes.valid},
                fast_dtypes(fast_unroll, False)["map_points"], fast_unroll)


def _run(runtime, pair, update, feeds, cu, fast_unroll, expected_counts):
    program = runtime.program("mapping/generate.cl",
                              mapping_defines(fast_unroll=fast_unroll, compute_units=cu))
    args = {"u": update, "bands": bands_buffer(runtime, pair.kf_image.shape[0], cu)}
    return run_stage(runtime, MapGenerate, program, cu, 8, fast_unroll, 0,
                     {"ch_epipolar_to_generate": feeds}, args, expected_counts)


#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("fast_unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_generate_matches_reference(runtime, pair, update, jobs_and_rows, fast_unroll, cu):
    jobs, rows = jobs_and_rows
    per_cu = [jobs[i] for i in rows_of_band(rows, pair.kf_image.shape[0], cu)]
    points = [expected_points(j, fast_unroll) for j in per_cu]
    forwarded = [with_end_job(j) for j in per_cu]
    out = _run(runtime, pair, update, forwarded, cu, fast_unroll,
               {"ch_generate_to_fetch": [len(p) for p in points],
                "ch_generate_to_lpu": [len(f) for f in forwarded]})
    for c in range(cu):
        assert_same(out["ch_generate_to_fetch"][c], points[c], f"cu {c} ch_generate_to_fetch")
        assert_same(out["ch_generate_to_lpu"][c], forwarded[c], f"cu {c} ch_generate_to_lpu")


def test_generate_starts_each_job_in_a_new_group_and_pads_at_the_start(runtime, pair, update):
    """Known answer, 8 lanes: a job of n steps has n + 4 samples; jobs of 1 and 5 steps take one
    and two groups, the rest of the last group is (px, py) with valid 0, then the end group."""
    jobs = crafted_jobs()[[0, 4]]                                # n = 1 and n = 5
    out = _run(runtime, pair, update, [with_end_job(jobs)], 1, 8,
               {"ch_generate_to_fetch": [4], "ch_generate_to_lpu": [3]})
    g = out["ch_generate_to_fetch"][0]
    assert len(g) == 4
    np.testing.assert_array_equal(g["valid"][0], [1] * 5 + [0] * 3)
    np.testing.assert_array_equal(g["valid"][1], [1] * 8)
    np.testing.assert_array_equal(g["valid"][2], [1] + [0] * 7)
    np.testing.assert_array_equal(g["valid"][3], [-1] * 8)
    j0, j1 = jobs[0], jobs[1]
    np.testing.assert_array_equal(g["x"][0, 2], j0["px"])         # sample 2 is the scan start
    np.testing.assert_array_equal(g["x"][0, 5:], [j0["px"]] * 3)  # padding at (px, py)
    np.testing.assert_array_equal(g["y"][2, 1:], [j1["py"]] * 7)
    np.testing.assert_array_equal(g["x"][2, 0], j1["px"] + f32(6) * j1["sx"])  # sample 8: step 6
    np.testing.assert_array_equal(g["x"][3], [8.0] * 8)


def test_generate_positions_are_computed_from_the_index_not_accumulated():
    """Reference known answer: sample j is px + (float)(j - 2) * sx, one rounding per term."""
    jobs = np.zeros(1, MAP_JOB)
    jobs["px"], jobs["py"], jobs["sx"], jobs["sy"], jobs["n"] = 100.1, 20.2, 0.1, -0.3, MAX_STEPS
    pos, offsets = map_generate(jobs)
    t = np.arange(-2, MAX_STEPS + 2).astype(f32)
    np.testing.assert_array_equal(offsets, [0, MAX_STEPS + 4])
    np.testing.assert_array_equal(pos[:, 0], f32(100.1) + t * f32(0.1))
    np.testing.assert_array_equal(pos[:, 1], f32(20.2) + t * f32(-0.3))


def test_generate_without_end_job_stops_at_the_band_limit_and_is_reported(runtime, pair, update):
    """A job stream that lacks its end job makes the stage read past what was written (on
    hardware it would wait forever); in emulation the loop bound stops it and Fifos.check
    reports the underflow instead of hanging."""
    jobs = crafted_jobs()[:2]
    with pytest.raises(ChannelError, match="underflow"):
        _run(runtime, pair, update, [jobs], 1, 8,
             {"ch_generate_to_fetch": [8], "ch_generate_to_lpu": [3]})
