"""End-to-end tests of the LM tracking loop (host/tracker.py) on synthetic renders.

Set-up: the keyframe is rendered at the world origin (the identity) and gets its exact rendered
depth (``TrackingReference.from_depth``); a frame is rendered from a known camera-to-world pose
``T_wc`` (3 cm and 2 degrees away). With the keyframe at the identity, the keyframe -> frame
transform the tracker estimates is ``T_true = T_wc^-1``. The error of an estimate is
``log(T_true^-1 T_est)`` (translation first, metres and radians).

Bounds (POSE_BOUNDS, per offset and variant): about 1.4x the error measured on PoCL, 0.42 mm /
0.0035 deg for the generic offset and 0.12 mm / 0.0005 deg for the one along the optical axis
(the remaining error comes from 8-bit rounding and anti-aliasing of the renders and from stopping
at level 1, a 320x240 image). The runs are deterministic: the margin is for regressions, so an
estimate 1.5x worse fails. The NumPy reference evaluator differs from the device by 7e-7 m /
2e-7 rad (float32 banked sums on the device, float64 in the reference); it is held to 1.5x that
per offset (REF_BOUNDS), far below a pixel (1e-6 m is 3e-4 px at level 1).

Images are 640x480: the synthetic textures are sized for that resolution.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow import constants as C
from lsdflow import synth
from lsdflow.lie import SE3, so3_exp
from lsdflow.opencl import Runtime
from lsdflow.pyramid import FramePyramid, TrackingReference
from lsdflow.tracker import (DeviceEvaluator, ReferenceEvaluator, SE3Tracker, TrackerSettings,
                          TrackOutcome)
from lsdflow.tracking.pipeline import TrackingPipeline, TrackResult

#: (offset, variant) -> (translation bound m, rotation bound deg) of a recovered pose, ~1.4x
#: the measured error (see module docstring)
POSE_BOUNDS = {
    # measured 0.418 mm, 0.00346 deg on 2026-12-17 (AMD EPYC, PoCL 3.0)
    ("generic", "dataflow"): (0.59e-3, 0.0049),
    ("generic", "fused"): (0.59e-3, 0.0049),  # measured the same as dataflow
    # measured 0.397 mm, 0.00354 deg on 2026-12-17 (AMD EPYC, PoCL 3.0)
    ("generic", "dataflow_float_frame"): (0.56e-3, 0.0050),
    # measured 0.119 mm, 0.00048 deg on 2026-12-17 (AMD EPYC, PoCL 3.0)
    ("along_optical_axis", "dataflow"): (0.17e-3, 0.0007),
    ("along_optical_axis", "fused"): (0.17e-3, 0.0007),  # measured the same as dataflow
    # measured 0.123 mm, 0.00058 deg on 2026-12-17 (AMD EPYC, PoCL 3.0)
    ("along_optical_axis", "dataflow_float_frame"): (0.17e-3, 0.0008),
}
#: device vs NumPy reference evaluator, offset -> (|translation| m, |rotation| rad), 1.5x the
#: measured difference: generic 6.7e-7 m, 1.8e-7 rad; along the axis 1.9e-7 m, 3.6e-8 rad
#: on 2026-12-17 (AMD EPYC, PoCL 3.0)
REF_BOUNDS = {"generic": (1.0e-6, 2.7e-7), "along_optical_axis": (3.0e-7, 5.5e-8)}

#: rotation axis and translation directions of the test offsets (unit vectors below)
ROT_AXIS = (0.3, 1.0, -0.4)
OFFSETS = {"generic": (1.0, -0.6, 0.5), "along_optical_axis": (0.1, 0.05, 1.0)}
VARIANTS = {"dataflow": {"TRACK_VARIANT": "dataflow"},
            "fused": {"TRACK_VARIANT": "fused"},
            "dataflow_float_frame": {"TRACK_VARIANT": "dataflow", "TRACK_FIXED_POINT": 0}}


def offset_pose(direction, cm: float = 3.0, deg: float = 2.0) -> SE3:
    """Camera-to-world pose |t| = cm, rotation angle = deg about ROT_AXIS."""
    d = np.asarray(direction, float)
    a = np.asarray(ROT_AXIS, float)
    return SE3(so3_exp(a / np.linalg.norm(a) * np.deg2rad(deg)), d / np.linalg.norm(d) * cm / 100.0)


def pose_error(T_true: SE3, T_est: SE3) -> tuple[float, float]:
    """(translation error in m, rotation error in degrees) of log(T_true^-1 T_est)."""
    e = (T_true.inverse() @ T_est).log()
    return float(np.linalg.norm(e[:3])), float(np.rad2deg(np.linalg.norm(e[3:])))


def to_u8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


class RecordingEvaluator:
    """Wraps an evaluator and keeps (level, R, t, result) of every evaluation, in order."""

    def __init__(self, inner):
        self.inner = inner
        self.log: list[tuple[int, np.ndarray, np.ndarray, TrackResult]] = []

    def evaluate(self, level, R, t, affine=(1.0, 0.0)):
        res = self.inner.evaluate(level, R, t, affine)
        self.log.append((level, np.array(R), np.array(t), res))
        return res

    def good_flags(self, level):
        return self.inner.good_flags(level)

    def level_size(self, level):
        return self.inner.level_size(level)


# ---------------------------------------------------------------------------------- fixtures ----
@pytest.fixture(scope="module")
def rt() -> Runtime:
    return Runtime()


@pytest.fixture(scope="module")
def scene():
    return synth.make_scene(0)


@pytest.fixture(scope="module")
def camera():
    return synth.default_camera(640, 480)


@pytest.fixture(scope="module")
def keyframe_render(scene, camera):
    image, depth = synth.render(scene, np.eye(4), camera)
    return to_u8(image), depth


@pytest.fixture(scope="module")
def frame_images(scene, camera) -> dict[str, tuple[SE3, np.ndarray]]:
    """name -> (camera-to-world pose, 8-bit image) of the offset frames."""
    out = {}
    for name, direction in OFFSETS.items():
        T_wc = offset_pose(direction)
        out[name] = (T_wc, to_u8(synth.render_image(scene, T_wc.matrix(), camera)))
    return out


@pytest.fixture(scope="module")
def pipelines(rt) -> dict[str, TrackingPipeline]:
    return {name: TrackingPipeline(rt, params) for name, params in VARIANTS.items()}


@pytest.fixture(scope="module")
def keyframe(rt, camera, keyframe_render, pipelines):
    """(pyramid, TrackingReference) of the identity keyframe (same layout for every variant)."""
    image, depth = keyframe_render
    p = pipelines["dataflow"]
    pyramid = FramePyramid(rt, camera).load(image)
    return pyramid, TrackingReference.from_depth(rt, pyramid, depth, p.compute_units, p.unroll)


def frame_pyramid(rt, camera, image) -> FramePyramid:
    return FramePyramid(rt, camera).load(image)


def track(pipeline, reference, frame, T_init=None, settings=None) -> TrackOutcome:
    return SE3Tracker(settings).track(DeviceEvaluator(pipeline, reference, frame),
                                      SE3() if T_init is None else T_init)


# ------------------------------------------------------------------------------- accuracy ----
@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("offset", list(OFFSETS))
def test_device_tracking_recovers_the_known_offset(rt, camera, keyframe, frame_images, pipelines,
                                                   variant, offset):
    T_wc, image = frame_images[offset]
    out = track(pipelines[variant], keyframe[1], frame_pyramid(rt, camera, image))
    assert not out.diverged and out.good
    T_true = T_wc.inverse()  # keyframe at the identity: keyframe -> frame = (frame c2w)^-1
    trans, rot = pose_error(T_true, out.T)
    max_trans, max_rot = POSE_BOUNDS[offset, variant]
    assert trans < max_trans and rot < max_rot, f"{trans * 1e3:.3f} mm, {rot:.5f} deg"
    # the start (identity) is 50-180 and 400-2800 times outside these bounds: the loop moved
    start_trans, start_rot = pose_error(T_true, SE3())
    assert start_trans > 0.029 and start_rot == pytest.approx(2.0)


@pytest.mark.parametrize("offset", list(OFFSETS))
def test_reference_evaluator_recovers_the_same_pose_as_the_device(rt, camera, keyframe,
                                                                   frame_images, pipelines, offset):
    pipe = pipelines["dataflow"]
    _, image = frame_images[offset]
    frame = frame_pyramid(rt, camera, image)
    dev = track(pipe, keyframe[1], frame)
    host = SE3Tracker().track(ReferenceEvaluator.from_device(keyframe[1], frame, pipe.fixed_point), SE3())
    assert not host.diverged and host.good
    e = (dev.T.inverse() @ host.T).log()
    max_trans, max_rot = REF_BOUNDS[offset]
    assert np.linalg.norm(e[:3]) < max_trans and np.linalg.norm(e[3:]) < max_rot, e
    assert host.good_count == pytest.approx(dev.good_count, rel=1e-3)


def test_identity_frame_converges_immediately_with_zero_error(rt, camera, keyframe, pipelines):
    pyramid, reference = keyframe
    frame = frame_pyramid(rt, camera, pyramid.host_image(0))  # the keyframe image itself
    ev = RecordingEvaluator(DeviceEvaluator(pipelines["dataflow"], reference, frame))
    out = SE3Tracker().track(ev, SE3())
    assert not out.diverged and out.good
    trans, rot = pose_error(SE3(), out.T)
    # measured exactly 0 on 2026-12-17 (AMD EPYC, PoCL 3.0): no step is accepted, the start stays
    assert trans == 0.0 and rot == 0.0
    # every level ends after its first outer iteration (no step improves a ~zero error)
    assert out.iterations == {4: 0, 3: 1, 2: 1, 1: 1}
    # grey levels^2, residuals ~0: measured 3.5e-4 on 2026-12-17 (AMD EPYC, PoCL 3.0)
    assert max(r.error for _, _, _, r in ev.log) < 5e-4
    # measured 99.36 % good (0.64 % out of bounds) on 2026-12-17 (AMD EPYC, PoCL 3.0)
    assert out.good_count > 0.991 * reference.level(1).n and out.bad_count == 0


# ---------------------------------------------------------------------------------- failure ----
def test_blank_frame_is_reported_lost_without_raising(rt, camera, keyframe, pipelines):
    blank = frame_pyramid(rt, camera, np.full((480, 640), 128, np.uint8))
    out = track(pipelines["dataflow"], keyframe[1], blank)
    assert out.diverged or not out.good
    assert np.all(np.isfinite(out.T.matrix()))


def test_wildly_wrong_initial_pose_diverges_without_raising(rt, camera, keyframe, frame_images,
                                                            pipelines):
    """Turned 90 degrees away: no keyframe point lands in the frame, so level 4 diverges."""
    _, image = frame_images["generic"]
    T_init = SE3(so3_exp([0.0, np.pi / 2, 0.0]), [0.0, 0.0, 0.0])
    out = track(pipelines["dataflow"], keyframe[1], frame_pyramid(rt, camera, image), T_init)
    assert out.diverged and not out.good
    assert np.array_equal(out.T.matrix(), T_init.matrix())  # a lost track returns the start pose
    assert out.good_flags is None


# ---------------------------------------------------------------------------- loop control ----
def test_iterations_respect_the_per_level_limits(rt, camera, keyframe, frame_images, pipelines):
    _, image = frame_images["generic"]
    out = track(pipelines["dataflow"], keyframe[1], frame_pyramid(rt, camera, image))
    assert sorted(out.iterations) == [1, 2, 3, 4]
    assert out.iterations[4] == 0 and out.evaluations[4] == 1  # level 4: evaluated, never stepped
    for level, its in out.iterations.items():
        assert its <= C.MAX_ITS_PER_LEVEL[level]
        assert out.evaluations[level] >= its + 1  # the level's first evaluation plus one per try


def test_custom_iteration_limits_are_enforced(rt, camera, keyframe, frame_images, pipelines):
    """One outer iteration per level: the 3 cm offset needs more, so each level uses exactly 1."""
    _, image = frame_images["generic"]
    settings = TrackerSettings(max_its=(5, 1, 1, 1, 0))
    out = track(pipelines["dataflow"], keyframe[1], frame_pyramid(rt, camera, image),
                settings=settings)
    assert out.iterations == {4: 0, 3: 1, 2: 1, 1: 1}


def test_good_and_bad_counts_come_from_the_last_evaluation(rt, camera, keyframe, pipelines):
    """On the identity frame the last evaluation is a rejected step (its pose is not the result),
    and still the outcome's counts, usage and per-keypoint flags are that evaluation's."""
    pyramid, reference = keyframe
    frame = frame_pyramid(rt, camera, pyramid.host_image(0))
    ev = RecordingEvaluator(DeviceEvaluator(pipelines["dataflow"], reference, frame))
    out = SE3Tracker().track(ev, SE3())
    level, R, t, last = ev.log[-1]
    assert level == C.SE3_TRACKING_MIN_LEVEL
    assert not (np.array_equal(R, out.T.R) and np.array_equal(t, out.T.t)), "last step was accepted"
    assert (out.good_count, out.bad_count, out.n_in) == (last.good, last.bad, last.n_in)
    assert out.usage == last.usage
    assert out.good_flags.shape == (reference.level(1).n,)
    assert np.count_nonzero(out.good_flags) == last.good


# ------------------------------------------------------------------------ brightness model ----
#: the frame's exposure against the keyframe: grey = GAIN * render + OFFSET (then 8 bits)
GAIN, OFFSET = 1.3, -14.0


def test_affine_model_tracks_a_frame_with_an_exposure_change(rt, camera, keyframe, pipelines,
                                                             scene):
    """The generic offset rendered with 30 % more gain and 14 grey levels less offset: without the
    model the estimate is several times worse; with it the pose is recovered within 2x the
    bounds of the unchanged frame, and a K + b matches the true exposure at mid-grey. The fitted
    gain itself is attenuated towards 1 (measured 1.155 for 1.3): 5 % of the frame clips at 255,
    and the frame's bilinear interpolation at sub-pixel positions lowers its contrast at the
    edges where the keypoints are (docs/photometric.md)."""
    T_wc = offset_pose(OFFSETS["generic"])
    bright = to_u8(GAIN * synth.render_image(scene, T_wc.matrix(), camera) + OFFSET)
    frame = frame_pyramid(rt, camera, bright)
    T_true = T_wc.inverse()
    pipe = pipelines["dataflow"]
    plain = track(pipe, keyframe[1], frame)
    ev = RecordingEvaluator(DeviceEvaluator(pipe, keyframe[1], frame))
    with_model = SE3Tracker(TrackerSettings(affine=True)).track(ev, SE3())
    assert not with_model.diverged and with_model.good
    trans, rot = pose_error(T_true, with_model.T)
    max_trans, max_rot = POSE_BOUNDS["generic", "dataflow"]
    assert trans < 2 * max_trans and rot < 2 * max_rot, f"{trans * 1e3:.3f} mm, {rot:.5f} deg"
    a, b = with_model.affine
    assert 1.1 < a <= GAIN and abs((a * 128 + b) - (GAIN * 128 + OFFSET)) < 3.0, (a, b)
    plain_trans, plain_rot = (pose_error(T_true, plain.T) if not plain.diverged else (1.0, 90.0))
    assert plain_trans > 5 * trans, (plain_trans, trans)
    assert plain.affine == (1.0, 0.0)
    # the alternation: one refit pass per level at most
    assert sum(with_model.evaluations.values()) <= sum(plain.evaluations.values()) + 4 + 20


def test_affine_model_off_is_bit_identical_to_the_plain_tracker(rt, camera, keyframe,
                                                                frame_images, pipelines):
    """TrackerSettings(affine=False) (the default) runs exactly LSD-SLAM's loop: same passes,
    same pose bits. On the unchanged frame the model fits a lower contrast (the interpolation's,
    measured a = 0.935, b = 8.4: the same grey at mid-grey) and costs a little accuracy: measured 0.496 mm,
    0.0052 deg against 0.418 mm, 0.0035 deg without it (2026-12-17, AMD EPYC, PoCL 3.0); held to
    1.5x the plain bounds."""
    _, image = frame_images["generic"]
    frame = frame_pyramid(rt, camera, image)
    pipe = pipelines["dataflow"]
    a = track(pipe, keyframe[1], frame)
    b = track(pipe, keyframe[1], frame, settings=TrackerSettings(affine=False))
    assert np.array_equal(a.T.matrix(), b.T.matrix()) and a.evaluations == b.evaluations
    on = track(pipe, keyframe[1], frame, settings=TrackerSettings(affine=True))
    T_true = frame_images["generic"][0].inverse()
    trans, rot = pose_error(T_true, on.T)
    max_trans, max_rot = POSE_BOUNDS["generic", "dataflow"]
    assert trans < 1.5 * max_trans and rot < 1.5 * max_rot, f"{trans * 1e3:.3f} mm, {rot:.5f} deg"
    assert 0.9 < on.affine[0] <= 1.0 and abs(on.affine[0] * 128 + on.affine[1] - 128) < 1.5, \
        on.affine


# ------------------------------------------------------------- end to end, jittered render ----
#: frames of the jittered render (320x240, xyz motion, exposure jitter 0.2, seed 1)
JITTER_FRAMES = 16
#: mode -> bound of ATE(mode) / ATE(off): measured 18.93 mm off, gain 12.21 mm (0.64),
#: gain-offset 7.73 mm (0.41) on 2026-12-17 (AMD EPYC, PoCL 3.0)
JITTER_RATIO = {"gain": 0.8, "gain-offset": 0.5}


@pytest.fixture(scope="module")
def jittered(tmp_path_factory):
    from lsdflow.datasets import open_sequence

    path = synth.render_sequence(tmp_path_factory.mktemp("jitter") / "xyz", frames=JITTER_FRAMES,
                                 motion="xyz", seed=1, width=320, height=240,
                                 exposure_jitter=0.2)
    return open_sequence(path)


def _vo_ate(rt, seq, affine) -> float:
    from lsdflow.evaluate import evaluate_trajectory
    from lsdflow.system import build_system

    system = build_system(rt, seq.camera, pose_source="track", backend=False, affine=affine)
    for i in range(len(seq)):
        system.process(seq[i])
    system.close()
    recs = system.records
    assert not any(r.lost for r in recs)
    stamps = np.array([r.timestamp for r in recs])
    poses = np.array([[*r.scaled_pose.t, *r.scaled_pose.to_se3().to_tum()[3:]] for r in recs])
    return float(evaluate_trajectory(stamps, poses, stamps, seq.groundtruth_for(stamps),
                                     align="sim3")["ate_rmse"])


def test_affine_model_lowers_the_error_on_a_jittered_render(rt, jittered):
    """Monocular VO (tracking, mapping with the stereo match, keyframes) on a render whose every
    frame has its own gain exp(N(0, 0.2)) and offset N(0, 0.8): both models lower the ATE
    (JITTER_RATIO; a model that did nothing would give a ratio of 1)."""
    off = _vo_ate(rt, jittered, "off")
    for mode, ratio in JITTER_RATIO.items():
        on = _vo_ate(rt, jittered, mode)
        assert on < ratio * off, f"ATE with {mode} {on * 1e3:.2f} mm, without {off * 1e3:.2f} mm"
