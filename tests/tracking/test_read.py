"""Stage 1 alone (kernels/tracking/read.cl) against host/reference/tracking/read.py.

The keypoints go to the device in the blocked layout of ``LevelKeypoints.upload``; the kernel's
two output channels are drained by the host. Reading is a pure copy, so every lane (padding
included, NaN and inf coordinates included) must come out bit for bit (tests/bitexact.py).
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.reference.tracking import track_read
from lsdflow.tracking.pipeline import LevelKeypoints
from lsdflow.tracking.read import TrackRead

from .conftest import assert_fields, pad_slots, run_stage, tracking_defines


def _run_read(runtime, keypoints, unroll, cu):
    xyzd, iv = keypoints
    program = runtime.program("tracking/pipeline.cl", tracking_defines(unroll, cu))
    kps = LevelKeypoints.upload(runtime.context, 1, xyzd, iv, np.arange(len(xyzd)), cu, unroll)
    out = run_stage(runtime, TrackRead, program, cu, unroll, kps.n_blk, {},
                    {"kp_xyzd": kps.xyzd, "kp_iv": kps.iv})
    px, pv, n_blk = pad_slots(xyzd, iv, cu, unroll)
    assert n_blk == kps.n_blk
    return out, track_read(px, pv)


@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 16])
def test_read_points_are_copied_exactly(runtime, keypoints, unroll, cu):
    out, (points, _) = _run_read(runtime, keypoints, unroll, cu)
    assert_fields(out["ch_read_to_project"], points, "ch_read_to_project")


@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 16])
def test_read_attributes_are_copied_exactly(runtime, keypoints, unroll, cu):
    out, (_, attrs) = _run_read(runtime, keypoints, unroll, cu)
    assert_fields(out["ch_read_to_residual"], attrs, "ch_read_to_residual")


def test_read_pads_the_last_blocks_with_idepth_zero(runtime, keypoints):
    """2019 keypoints in 2 x 64 blocks of 16: the 29 slots past the end are padding lanes."""
    out, _ = _run_read(runtime, keypoints, 16, 2)
    n = len(keypoints[0])
    tail = out["ch_read_to_project"][n:]
    assert len(tail) == 2 * 64 * 16 - n
    assert np.all(tail["idepth"] == 0.0)
