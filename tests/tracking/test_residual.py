"""Stage 4 alone (kernels/tracking/residual.cl) against host/reference/tracking/residual.py.

Inputs: the reference read, project and interp outputs for every slot, fed to the three input
channels. Every field (flags, r, the weights, the scaled gradients, the warped point, the two
intensities of the brightness fit) must agree bit for bit (same float32 operations in the same
order, FP_CONTRACT OFF), with the identity brightness model (a, b) = (1, 0) and with a gain and
offset; and (1, 0) gives LSD-SLAM's residual I_keyframe - I_frame bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.cltypes import camera_arg, pose_arg
from lsdflow.tracking.residual import TrackResidual

from .conftest import (assert_fields, frame_pixels, pad_slots, reference_chain,
                       run_stage, small_motion, tracking_defines)

INPUTS = ("ch_read_to_residual", "ch_project_to_residual", "ch_interp_to_residual")


#: a gain and offset that no float32 shortcut could reproduce (a != 1, b != 0)
AFFINE = (1.1734, -6.8125)


def _chain(camera, frame, keypoints, unroll, cu, affine=(1.0, 0.0)):
    px, pv, n_blk = pad_slots(*keypoints, cu, unroll)
    R, t = small_motion()
    return reference_chain(px, pv, frame_pixels(frame, True), R, t, camera, True, affine), n_blk


@pytest.mark.parametrize("affine", [(1.0, 0.0), AFFINE], ids=["identity", "gain-offset"])
@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 16])
def test_residual_matches_reference(runtime, camera, frame, keypoints, unroll, cu, affine):
    ref, n_blk = _chain(camera, frame, keypoints, unroll, cu, affine)
    R, t = small_motion()
    program = runtime.program("tracking/pipeline.cl", tracking_defines(unroll, cu))
    out = run_stage(runtime, TrackResidual, program, cu, unroll, n_blk,
                    {name: ref[name] for name in INPUTS},
                    {"T": pose_arg(R, t), "cam": camera_arg(camera),
                     "aff_a": np.float32(affine[0]), "aff_b": np.float32(affine[1])})
    expected = ref["ch_residual_to_accumulate"]
    assert_fields(out["ch_residual_to_accumulate"], expected, "ch_residual_to_accumulate")


def test_identity_brightness_model_is_lsd_slams_residual_bit_for_bit(camera, frame, keypoints):
    """(a, b) = (1, 0): r is I_keyframe - I_frame with the same bits, so every decision and
    weight downstream is LSD-SLAM's; a gain and offset change r (and, through it, w)."""
    ref, _ = _chain(camera, frame, keypoints, 16, 2)
    attrs, samples = ref["ch_read_to_residual"], ref["ch_interp_to_residual"]
    terms = ref["ch_residual_to_accumulate"]
    inb = samples["valid"] != 0
    plain = (attrs["intensity"] - samples["intensity"])[inb]
    assert_fields(terms["r"][inb], plain, "r with (1, 0) vs I_keyframe - I_frame")
    assert np.array_equal(terms["iref"][inb], attrs["intensity"][inb])
    assert np.array_equal(terms["inew"][inb], samples["intensity"][inb])
    moved, _ = _chain(camera, frame, keypoints, 16, 2, AFFINE)
    r_aff = moved["ch_residual_to_accumulate"]["r"][inb]
    expected = (np.float32(AFFINE[0]) * attrs["intensity"][inb] + np.float32(AFFINE[1])
                - samples["intensity"][inb])
    assert_fields(r_aff, expected, "r with a gain and offset")
    assert np.count_nonzero(r_aff != plain) > 0.9 * inb.sum()


def test_residual_inputs_cover_good_bad_and_both_huber_branches(camera, frame, keypoints):
    ref, _ = _chain(camera, frame, keypoints, 16, 2)
    terms = ref["ch_residual_to_accumulate"]
    flags = terms["flags"]
    assert np.count_nonzero(flags == 3) > 1000, "good points"
    assert np.count_nonzero(flags == 1) > 50, "in-bounds points that fail the good test"
    assert np.count_nonzero(flags == 0) > 0, "out-of-bounds points"
    inb = flags != 0
    # w = w_h w_p with w_p = 1 / (16 + var drdd^2) <= 1/16; the Huber branch makes w_h < 1
    wp_max = 1.0 / 16.0
    e = np.abs(terms["r"][inb]) * np.sqrt(terms["w"][inb])
    assert np.any(e > 1.6) and np.any(e < 1.4), "residuals on both sides of the Huber threshold"
    assert np.all(terms["w"][inb] <= wp_max) and np.all(terms["w"][inb] > 0)
    assert np.all(terms["r"][~inb] == 0) and np.all(terms["w"][~inb] == 0)
