"""Known answers of the Sim(3) alignment, where the maths gives the result without a reference.

(a) Identical keyframes at the identity: zero photometric AND depth residual at every in-bounds
    point, zero gradient and error, every in-bounds point with a depth residual.
(b) Jacobian: the depth row against numerical differences of 1/z' in all seven left-increment
    directions, and the photometric row's zero sigma column (a scaling about the target camera
    centre does not move the projection).
(c) The LM over levels 4..1 (align_sim3, on rendered keyframes with their exact depths):
    * a pure scale offset is recovered: B is A's image with B's depths s times A's
      (idepth_B = idepth_A / s); the A -> B estimate is (R = I, t = 0, scale = s);
    * identical keyframes stay at the identity;
    * a second view with motion and scale: S = (R_BA, s t_BA, s);
    * the device run equals the NumPy reference evaluator's run bit for bit (the reference
      reproduces the banked float32 sums, so the LM takes the same steps);
    * keyframes that do not overlap diverge: the estimate stays the initial one, information 0.

Convention (host/sim3/align.py): p_B = s R p_A + t.
Bounds measured on PoCL: scale to 3e-6 relative for the pure offsets, 3e-4 in log-scale and
0.4 mm for motion + scale; held to 1e-4, 1e-3 and 1 mm.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow import synth
from lsdflow.camera import Camera
from lsdflow.lie import SE3, Sim3, so3_exp
from lsdflow.pyramid import FramePyramid, TrackingReference
from lsdflow.reference.sim3 import sim3_jacobians
from lsdflow.sim3.align import Sim3ReferenceEvaluator, align_sim3, pipeline_for
from lsdflow.sim3.pipeline import Sim3Keypoints, Sim3Pipeline, Sim3Target
from lsdflow.sim3.types import ERR_D, ERR_P, G0, N_D, N_P, SIM3_TERM

from .conftest import backproject, device_buffer, frame_pixels, half_gradient, textured

DYADIC_CAMERA = Camera(320, 240, 256.0, 256.0, 160.0, 120.0)
MAX_SCALE_REL_ERR = 1e-4
MAX_LOG_SCALE_ERR = 1e-3
MAX_TRANS_ERR_M = 1e-3


# ------------------------------------------------------------------------------ (a) identity --
@pytest.mark.parametrize("fixed_point", [0, 1])
@pytest.mark.parametrize("variant", ["dataflow", "fused"])
def test_identical_keyframes_at_identity_have_zero_residuals(runtime, variant, fixed_point):
    cam = DYADIC_CAMERA
    w, h = cam.width, cam.height
    rng = np.random.default_rng(4)
    image = textured(9, w, h)
    flat = rng.choice(np.arange(w + 1, w * (h - 1) - 1), 4000, replace=False)
    xs, ys = flat % w, flat // w
    keep = (xs >= 1) & (xs <= w - 2)
    xs, ys = xs[keep], ys[keep]
    idepth = rng.choice([0.25, 0.5, 1.0, 2.0, 4.0], len(xs)).astype(np.float32)
    xyzd = backproject(cam, xs, ys, idepth)
    iv = np.stack([image[ys, xs], rng.uniform(1e-3, 1e-1, len(xs))], axis=1).astype(np.float32)
    grad = half_gradient(image, xs, ys)
    tgt_idepth = np.full((h, w), -1.0, np.float32)
    tgt_var = np.full((h, w), -1.0, np.float32)
    tgt_idepth[ys, xs], tgt_var[ys, xs] = idepth, iv[:, 1]
    pipe = Sim3Pipeline(runtime, {"SIM3_VARIANT": variant, "SIM3_FIXED_POINT": fixed_point})
    kps = Sim3Keypoints.upload(runtime.context, 1, xyzd, iv, grad, pipe.compute_units, pipe.unroll)
    target = Sim3Target(device_buffer(runtime, frame_pixels(image, bool(fixed_point))),
                        device_buffer(runtime, tgt_idepth), device_buffer(runtime, tgt_var), cam)
    res = pipe.evaluate(kps, target, np.eye(3), np.zeros(3), 1.0)
    inside = (xs >= 2) & (xs <= w - 3) & (ys >= 2) & (ys <= h - 3)  # 1 < u < w-2, 1 < v < h-2
    assert res.sums[N_P] == res.sums[N_D] == np.count_nonzero(inside) > 3000
    assert np.all(res.sums[G0:G0 + 7] == 0.0)
    assert res.sums[ERR_P] == 0.0 and res.sums[ERR_D] == 0.0 and res.error == 0.0
    assert res.good == res.n_in and res.bad == 0
    assert np.all(np.diag(res.information) > 0)
    flags = pipe.last_flags()
    np.testing.assert_array_equal(flags, np.where(inside, 7, 0))


# ------------------------------------------------------------------------------ (b) Jacobian --
def test_depth_row_and_sigma_column_match_numerical_derivatives():
    rng = np.random.default_rng(8)
    n = 50
    p = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(1, 4, n)], axis=1)
    S = Sim3(so3_exp([0.05, -0.1, 0.02]), [0.1, -0.05, 0.2], 1.3)
    q = S.act(p)
    terms = np.zeros(n, SIM3_TERM)
    terms["x"], terms["y"], terms["z"] = q.T.astype(np.float32)
    terms["gx"], terms["gy"] = rng.normal(0, 100, (2, n)).astype(np.float32)
    terms["flags"] = 7
    Jp, Jd = sim3_jacobians(terms)
    eps = 1e-6
    for k in range(7):
        e = np.zeros(7)
        e[k] = eps
        plus, minus = Sim3.exp(e).act(q), Sim3.exp(-e).act(q)
        d_idepth = (1 / plus[:, 2] - 1 / minus[:, 2]) / (2 * eps)
        # r_d = 1/z' - idepth_target, so dr_d/dxi = -Jd (facts 5)
        np.testing.assert_allclose(-Jd[:, k], d_idepth, rtol=1e-4, atol=1e-5)
    e = np.zeros(7)
    e[6] = 1e-3
    moved = Sim3.exp(e).act(q)
    np.testing.assert_allclose(moved[:, :2] / moved[:, 2:], q[:, :2] / q[:, 2:], rtol=1e-12)
    assert np.all(Jp[:, 6] == 0)


# ------------------------------------------------------------------------------------ (c) LM --
@pytest.fixture(scope="module")
def world():
    scene = synth.make_scene(0)
    cam = synth.default_camera(640, 480)
    image, depth = synth.render(scene, np.eye(4), cam)
    return scene, cam, _u8(image), depth


def _u8(a):
    return np.clip(np.rint(a), 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def keyframe_a(runtime, world):
    _, cam, image, depth = world
    pyramid = FramePyramid(runtime, cam).load(image)
    return pyramid, TrackingReference.from_depth(runtime, pyramid, depth, 2, 16)


@pytest.mark.parametrize("s", [1.25, 0.8])
def test_a_pure_scale_offset_is_recovered(runtime, world, keyframe_a, s):
    _, _, _, depth = world
    pyramid, A = keyframe_a
    B = TrackingReference.from_depth(runtime, pyramid, depth * s, 2, 16)
    out = align_sim3(runtime, A, B, Sim3())
    assert not out.diverged
    assert abs(out.T.s / s - 1) < MAX_SCALE_REL_ERR
    assert np.linalg.norm(out.T.t) < 1e-4 and out.T.rotation_angle() < 1e-4
    assert out.information[0, 0] > 0 and out.information[6, 6] > 0
    assert np.allclose(out.information, out.information.T)
    assert abs(out.target_to_reference.s * s - 1) < MAX_SCALE_REL_ERR
    assert out.n_depth > 0.9 * out.n_in


def test_identical_keyframes_stay_at_the_identity(runtime, keyframe_a):
    _, A = keyframe_a
    out = align_sim3(runtime, A, A, Sim3())
    assert not out.diverged
    assert abs(out.T.s - 1) < 1e-6 and np.linalg.norm(out.T.t) < 1e-6
    assert out.residual < 1e-4


def test_motion_and_scale_are_recovered(runtime, world, keyframe_a):
    scene, cam, _, _ = world
    _, A = keyframe_a
    axis = np.array([0.3, 1.0, -0.4])
    T_wc = SE3(so3_exp(axis / np.linalg.norm(axis) * np.deg2rad(2.0)),
               np.array([1.0, -0.6, 0.5]) / np.linalg.norm([1.0, -0.6, 0.5]) * 0.03)
    image_b, depth_b = synth.render(scene, T_wc.matrix(), cam)
    s = 1.3
    B = TrackingReference.from_depth(runtime, FramePyramid(runtime, cam).load(_u8(image_b)),
                                     depth_b * s, 2, 16)
    T_ba = T_wc.inverse()
    truth = Sim3(T_ba.R, s * T_ba.t, s)
    out = align_sim3(runtime, A, B, Sim3())
    err = (truth.inverse() @ out.T).log()
    assert not out.diverged
    assert abs(err[6]) < MAX_LOG_SCALE_ERR
    assert np.linalg.norm(err[:3]) < MAX_TRANS_ERR_M and np.linalg.norm(err[3:6]) < 1e-3


def test_device_run_equals_the_reference_evaluator_run_bit_for_bit(runtime, world, keyframe_a):
    _, _, _, depth = world
    pyramid, A = keyframe_a
    B = TrackingReference.from_depth(runtime, pyramid, depth * 1.1, 2, 16)
    init = Sim3(so3_exp([0.002, -0.001, 0.001]), [0.003, 0.0, -0.002], 1.0)
    pipe = pipeline_for(runtime)
    dev = align_sim3(runtime, A, B, init, max_level=4, min_level=2, pipeline=pipe)
    ref = align_sim3(runtime, A, B, init, max_level=4, min_level=2,
                     evaluator=Sim3ReferenceEvaluator(pipe, A, B))
    assert dev.evaluations == ref.evaluations and sum(dev.evaluations.values()) > 5
    np.testing.assert_array_equal(dev.T.matrix(), ref.T.matrix())
    np.testing.assert_array_equal(dev.information, ref.information)
    assert (dev.residual, dev.usage, dev.n_in, dev.n_depth) == (ref.residual, ref.usage,
                                                                ref.n_in, ref.n_depth)


def test_keyframes_that_do_not_overlap_diverge(runtime, keyframe_a):
    _, A = keyframe_a
    init = Sim3(np.eye(3), [50.0, 0.0, 0.0], 1.0)
    out = align_sim3(runtime, A, A, init)
    assert out.diverged
    assert out.T is init and np.all(out.information == 0)


# ------------------------------------------------------------------------ the ESM roll block --
def test_roll_block_is_the_in_plane_part_of_the_rotation():
    from lsdflow.sim3.pipeline import roll_block

    th = 0.3
    np.testing.assert_allclose(roll_block(so3_exp([0, 0, th])),
                               [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]], atol=1e-12)
    np.testing.assert_allclose(roll_block(so3_exp([0.2, 0, 0])), np.eye(2), atol=1e-12)
    np.testing.assert_allclose(roll_block(so3_exp([0, -0.1, 0])), np.eye(2), atol=1e-12)
    rng = np.random.default_rng(2)
    for _ in range(5):
        Q = roll_block(so3_exp(rng.normal(0, 0.3, 3)))
        np.testing.assert_allclose(Q @ Q.T, np.eye(2), atol=1e-12)
        assert abs(np.linalg.det(Q) - 1) < 1e-12


def test_fix_scale_holds_the_initial_scale_and_still_aligns(runtime, world, keyframe_a):
    """The depth-source mode's alignment, scale held at 1: on a consistent pair the pose offset
    of the initial estimate is removed; on a pair whose depths differ by 1.25 the scale stays
    exactly 1 where the free alignment finds 1.25."""
    _, _, _, depth = world
    pyramid, A = keyframe_a
    init = Sim3(so3_exp([0.003, 0.0, -0.002]), [0.004, -0.002, 0.0], 1.0)
    out = align_sim3(runtime, A, A, init, fix_scale=True)
    assert not out.diverged and out.T.s == 1.0
    assert out.T.rotation_angle() < 1e-4 and np.linalg.norm(out.T.t) < 1e-4
    B = TrackingReference.from_depth(runtime, pyramid, depth * 1.25, 2, 16)
    held = align_sim3(runtime, A, B, init, fix_scale=True)
    assert not held.diverged and held.T.s == 1.0 and held.information[6, 6] > 0
    free = align_sim3(runtime, A, B, init)
    assert abs(free.T.s / 1.25 - 1) < MAX_SCALE_REL_ERR


def test_constraint_search_aligner_returns_frame_to_reference(runtime, world, keyframe_a):
    """host/constraints.py's contract: align(ref, frame, init frame->ref, levels) gives
    S_frame->ref: here B's depths are 1.25 x A's, so B -> A has scale 1/1.25."""
    from lsdflow.constraints import AlignResult
    from lsdflow.sim3.align import sim3_aligner

    _, _, _, depth = world
    pyramid, A = keyframe_a
    B = TrackingReference.from_depth(runtime, pyramid, depth * 1.25, 2, 16)
    align = sim3_aligner(runtime, {"a": A, "b": B})
    r = AlignResult.coerce(align("a", "b", Sim3(), (4, 3)))
    assert not r.diverged and abs(r.frame_to_ref.s * 1.25 - 1) < MAX_SCALE_REL_ERR
    assert r.information.shape == (7, 7) and r.information[6, 6] > 0
