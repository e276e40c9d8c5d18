"""System-level tests of the mapping side (host/system.py, host/mapper.py, host/depthmap.py) on a
rendered sequence.

One synthetic 640x480 'xyz' sequence (lsdflow.synth.render_sequence: exact depth and poses, the
textures are sized for 640x480) is rendered once for the module, 40 frames. On it:

* ground-truth poses (``pose_source='groundtruth'``): the first keyframe's depth, built by stereo
  alone from an empty map, converges: coverage and relative inverse-depth error
  (lsdflow.outputs.evaluate_keyframes, metric) within measured bounds, and more updates mean
  smaller errors and variances;
* monocular (``pose_source='track'``): a keyframe change happens, tracking on the propagated map
  keeps going (no frame lost, sane residuals) and the Sim(3)-aligned ATE is small; a converged
  map propagated into a new keyframe with DepthMap.create_keyframe tracks the next frame;
* MappingQueue (facts 10): push limits, pop_for drops frames of other keyframes, oldest first;
* bad input, through DepthMap.update / check_frame and through SlamSystem: NaN poses, zero
  baseline, blank and saturated reference frames, frames of the wrong size.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pyopencl as cl
import pytest

from lsdflow.datasets import open_sequence
from lsdflow.datasets.frame import Frame
from lsdflow.depthmap import DepthMap, TrackedFrame
from lsdflow.errors import InputError
from lsdflow.evaluate import evaluate_trajectory
from lsdflow.keyframes import Keyframe
from lsdflow.lie import SE3, Sim3
from lsdflow.mapper import MappingQueue
from lsdflow.opencl import Runtime
from lsdflow.outputs import evaluate_keyframes
from lsdflow.pyramid import FramePyramid
from lsdflow.synth import render_sequence
from lsdflow.system import SlamSystem, build_system
from lsdflow.tracker import DeviceEvaluator, SE3Tracker, TrackOutcome
from lsdflow.tracking.pipeline import TrackingPipeline

FRAMES = 40
#: ground-truth-pose run: frames 0..GT_FRAMES-1 on ONE keyframe (the first change of this
#: sequence comes at frame 19), evaluated after GT_EARLY updates and at the end
GT_FRAMES = 18
GT_EARLY = 5

# --- bounds (measured on PoCL, 640x480, 'xyz' seed 0; the runs are deterministic, the margins
# --- cover other devices' float rounding changing a few stereo decisions)
#: coverage of keyframe 0 after 17 updates + finalize: measured 0.569 on 2026-12-17 (AMD EPYC,
#: PoCL 3.0). Stereo from an empty map reaches only textured pixels (maxGrad >= 5): 63 % of this
#: keyframe. 0.50 (1.14x below) leaves room for a few percent of pixels to flip on another device.
GT_COVERAGE_MIN = 0.50
#: relative inverse-depth error |rho - rho_gt| / rho_gt: measured median 0.0041, p90 0.023
#: (the lead measured 0.004 / 0.024 on 30 frames). At the largest baseline of the run (13 cm,
#: frame 17) one whole pixel of disparity is ~6 % of the median inverse depth, so 0.4 % is
#: ~0.07 px of matching precision on the 8-bit renders. Bounds about 1.4x the measured values:
#: measured 0.00408 / 0.0235 on 2026-12-17 (AMD EPYC, PoCL 3.0).
GT_REL_MEDIAN_MAX = 0.0058
GT_REL_P90_MAX = 0.033
#: monocular ATE after Sim(3) alignment, 40 frames: measured 6.5 mm RMSE (the lead measured
#: 6.2 mm on 60 frames) over a trajectory spanning 11 x 8 x 9 cm; the first keyframe starts
#: from random depth. Measured 6.55 mm on 2026-12-17 (AMD EPYC, PoCL 3.0); 9.2 mm is 1.4x.
TRACK_ATE_MAX_M = 0.0092
#: initialTrackedResidual (Huber-weighted squared photometric error per used point, grey
#: levels^2): measured 1.2 .. 2.7, median 1.42 (2.7 on the first frame tracked on the propagated
#: keyframe). For scale, on keyframe 0 of the ground-truth run frame 5 gives 1.29 at its true
#: pose, 2.52 with the pose shifted 7 mm (about a pixel at level 0) and 4.26 shifted 15 mm.
#: Measured median 1.419, max 2.697 on 2026-12-17 (AMD EPYC, PoCL 3.0): bounds 1.41x, 1.30x.
TRACK_RESIDUAL_MEDIAN_MAX = 2.0
TRACK_RESIDUAL_MAX = 3.5
#: share of good points (good / (good + bad)) per tracked frame: measured >= 0.9711 on 2026-12-17
#: (AMD EPYC, PoCL 3.0), i.e. <= 2.89 % bad; the bound allows 1.4x that, 4 % bad
TRACK_GOOD_SHARE_MIN = 0.96
#: tracking frame 30 on keyframe 24, whose depth was propagated from the ground-truth-pose map
#: of keyframe 0: measured 0.617 mm translation and 0.0096 degree rotation error for a 56 mm
#: motion on 2026-12-17 (AMD EPYC, PoCL 3.0). Bounds 0.9 mm / 0.0135 degree (1.46x, 1.41x).
#: Measured failures for scale: propagating with the inverse of the keyframe-to-keyframe pose
#: misses by 36 mm, not moving the depth at all by 29 mm, a map 20 % too near by 10 mm.
PROPAGATED_TRACK_T_MAX_M = 0.0009
PROPAGATED_TRACK_R_MAX_DEG = 0.0135


# ------------------------------------------------------------------------------- fixtures ----
@pytest.fixture(scope="module")
def runtime() -> Runtime:
    return Runtime()


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    path = render_sequence(tmp_path_factory.mktemp("slam") / "xyz40", frames=FRAMES, motion="xyz")
    return open_sequence(path)


@pytest.fixture(scope="module")
def gt_poses(seq) -> np.ndarray:
    """(N, 4, 4) camera-to-world with world = the first camera."""
    tum = seq.groundtruth_for(seq.timestamps)
    M = np.array([SE3.from_tum(*row).matrix() for row in tum])
    return np.linalg.inv(M[0]) @ M


def relative(gt_poses, frame: int, keyframe: int) -> SE3:
    """The pose of ``frame`` relative to ``keyframe`` (frame-to-keyframe), ground truth."""
    return SE3.from_matrix(np.linalg.inv(gt_poses[keyframe]) @ gt_poses[frame])


def snapshot(system: SlamSystem) -> Keyframe:
    """The current keyframe's tracking depth as a finished Keyframe (for evaluate_keyframes)."""
    kf = system.keyframe
    idepth, var = system.depth.host_depth()
    return Keyframe(kf.id, kf.frame_index, kf.timestamp, kf.pose, idepth=idepth, var=var,
                    image=kf.image, depth_gt=kf.depth_gt,
                    frames_mapped_total=kf.frames_mapped_total, finished=True)


@dataclass
class GtRun:
    system: SlamSystem
    early: Keyframe          #: keyframe 0 after GT_EARLY updates
    final: Keyframe          #: keyframe 0 after GT_FRAMES - 1 updates and finalize


@pytest.fixture(scope="module")
def gt_run(runtime, seq, gt_poses) -> GtRun:
    system = build_system(runtime, seq.camera, pose_source="groundtruth", groundtruth=gt_poses)
    early = None
    for i in range(GT_FRAMES):
        system.process(seq[i])
        if i == GT_EARLY:
            early = snapshot(system)
    system.close()
    assert len(system.finished) == 1, "one keyframe over the ground-truth run"
    return GtRun(system, early, system.finished[0])


class RecordingTracker(SE3Tracker):
    """SE3Tracker that keeps every outcome (the system only records a summary per frame)."""

    def __init__(self):
        super().__init__()
        self.outcomes: list[TrackOutcome] = []

    def track(self, ev, T_init):
        out = super().track(ev, T_init)
        self.outcomes.append(out)
        return out


@pytest.fixture(scope="module")
def track_run(runtime, seq) -> SlamSystem:
    system = build_system(runtime, seq.camera, pose_source="track", backend=False)  # VO: the
    # mapper's own poses (the back end's optimisation would move them; tests/test_backend_*.py)
    system.tracker = RecordingTracker()
    for i in range(FRAMES):
        system.process(seq[i])
    system.close()
    return system


# --------------------------------------------------------------- ground-truth-pose mapping ----
def test_groundtruth_pose_depth_converges(gt_run):
    ev = evaluate_keyframes([gt_run.final], metric=True)["keyframes"][0]
    assert ev["mapping_updates"] == GT_FRAMES - 1
    assert ev["coverage"] > GT_COVERAGE_MIN, ev
    assert ev["rel_err_median"] < GT_REL_MEDIAN_MAX, ev
    assert ev["rel_err_p90"] < GT_REL_P90_MAX, ev


def test_groundtruth_run_maps_every_frame_on_one_keyframe(gt_run):
    kinds = [m.kind for m in gt_run.system.map_records]
    assert kinds == ["init"] + ["update"] * (GT_FRAMES - 1) + ["finalize"]
    assert all(m.stats["successes"] > 0 for m in gt_run.system.map_records if m.kind == "update")
    assert all(not r.lost and r.keyframe_id == 0 for r in gt_run.system.records)


def test_more_updates_reduce_depth_error_and_variance(gt_run):
    early = evaluate_keyframes([gt_run.early], metric=True)["keyframes"][0]
    final = evaluate_keyframes([gt_run.final], metric=True)["keyframes"][0]
    # measured on 2026-12-17 (AMD EPYC, PoCL 3.0): median 2.02 % -> 0.408 % (x 0.202), p90
    # 10.1 % -> 2.35 % (x 0.233), median variance 2.18e-3 -> 1.08e-4 (x 0.0495); bounds 1.4x
    assert final["rel_err_median"] < 0.28 * early["rel_err_median"], (early, final)
    assert final["rel_err_p90"] < 0.33 * early["rel_err_p90"], (early, final)
    assert np.nanmedian(gt_run.final.var) < 0.07 * np.nanmedian(gt_run.early.var)


# ------------------------------------------------------------------------ monocular SLAM ----
def _first_change(system: SlamSystem) -> int:
    changes = [r.index for r in system.records[1:] if r.new_keyframe]
    assert changes, "no keyframe change in the run"
    return changes[0]


def test_monocular_run_changes_keyframe_and_keeps_tracking(track_run):
    change = _first_change(track_run)
    kinds = [(m.kind, m.keyframe_id) for m in track_run.map_records]
    assert ("keyframe", 1) in kinds
    after = [r for r in track_run.records if r.index >= change]
    assert len(after) >= 10, "enough frames tracked after the change"
    assert not [r.index for r in after if r.lost], "frames lost after the keyframe change"
    assert all(r.keyframe_id >= 1 for r in after[1:])
    outcomes = track_run.tracker.outcomes
    assert len(outcomes) == FRAMES - 1, "every frame after the first was tracked once"
    for r, out in zip(track_run.records[1:], outcomes):
        share = out.good_count / max(out.good_count + out.bad_count, 1)
        assert out.good and share > TRACK_GOOD_SHARE_MIN, f"frame {r.index}: good share {share:.3f}"
        res = out.initial_tracked_residual
        assert np.isfinite(res) and 0 < res < TRACK_RESIDUAL_MAX, f"frame {r.index}: residual {res}"
    median = float(np.median([o.initial_tracked_residual for o in outcomes]))
    assert median < TRACK_RESIDUAL_MEDIAN_MAX, f"median residual {median:.2f}"


def test_monocular_trajectory_is_accurate_after_sim3_alignment(track_run, seq):
    stamps = np.array([r.timestamp for r in track_run.records])
    poses = np.array([[*r.scaled_pose.t, *r.scaled_pose.to_se3().to_tum()[3:]]
                      for r in track_run.records])
    gt = seq.groundtruth_for(stamps)
    tr = evaluate_trajectory(stamps, poses, stamps, gt, align="sim3")
    assert tr["n_gt_matched"] == FRAMES
    assert tr["ate_rmse"] < TRACK_ATE_MAX_M, f"ATE RMSE {tr['ate_rmse'] * 1e3:.2f} mm"


def test_keyframe_change_scale_goes_into_the_new_keyframes_pose(track_run):
    """Facts 8.4 steps 6-7: the normalisation factor f becomes the scale of the new keyframe's
    Sim(3) pose relative to the old one (keyframe 0 has scale 1)."""
    change = [m for m in track_run.map_records if m.kind == "keyframe"][0]
    # measured 174806 valid after the change on 2026-12-17 (AMD EPYC, PoCL 3.0): bound 1.4x below
    assert change.stats["valid_after"] > 125000
    kf0, kf1 = track_run.finished[0], track_run.finished[1]
    assert kf0.pose.scale == 1.0 and kf1.id == change.keyframe_id == 1
    assert kf1.pose.scale == pytest.approx(change.stats["scale"], rel=1e-12)
    assert change.stats["scale"] != 1.0


def test_propagated_map_tracks_the_next_frame(runtime, seq, gt_poses, gt_run):
    """Keyframe 0's ground-truth-pose map, propagated into frame 24 (metric, no normalisation):
    frame 30 tracked on it from the identity is within millimetres of the truth."""
    new_index, frame_index = 24, 30
    dm = DepthMap(runtime, seq.camera)
    old = gt_run.system.keyframe
    dm.keyframe = old
    cl.enqueue_copy(runtime.queue, dm.current, gt_run.system.depth.host_records(), is_blocking=True)
    f = seq[new_index]
    pyramid = FramePyramid(runtime, f.camera, fixed_point=True).load(f.image)
    pose = Sim3.from_se3(SE3.from_matrix(gt_poses[new_index]))
    new = Keyframe(1, new_index, f.timestamp, pose, pyramid)
    scale, _ = dm.create_keyframe(new, relative(gt_poses, new_index, 0), None,
                                  normalize_scale=False)
    assert scale == 1.0
    idepth, _ = dm.host_depth()
    # measured 0.517 on 2026-12-17 (AMD EPYC, PoCL 3.0): bound 1.3x below
    assert np.isfinite(idepth).mean() > 0.4, "most of the converged map survives propagation"
    tracking = TrackingPipeline(runtime)
    reference = dm.tracking_reference(tracking.compute_units, tracking.unroll)
    g = seq[frame_index]
    frame = FramePyramid(runtime, g.camera, fixed_point=True).load(g.image)
    out = SE3Tracker().track(DeviceEvaluator(tracking, reference, frame), SE3())
    assert not out.diverged and out.good
    true = relative(gt_poses, frame_index, new_index)
    err = true.inverse() @ out.frame_to_keyframe
    assert np.linalg.norm(true.t) > 0.04, "a real motion"
    assert np.linalg.norm(err.t) < PROPAGATED_TRACK_T_MAX_M, f"translation error {err.t}"
    assert np.degrees(np.linalg.norm(err.log()[3:])) < PROPAGATED_TRACK_R_MAX_DEG


# -------------------------------------------------------------------------- mapping queue ----
def _tracked(index: int, parent: int) -> TrackedFrame:
    return TrackedFrame(index, float(index), None, SE3(), parent, None, 0.0)


@pytest.mark.parametrize("kf_mapped, limit", [(0, 100), (9, 100), (10, 50), (25, 50)])
def test_queue_push_limit_depends_on_the_keyframes_updates(kf_mapped, limit):
    q = MappingQueue()
    assert all(q.push(_tracked(i, 0), kf_mapped) for i in range(limit))
    assert not q.push(_tracked(limit, 0), kf_mapped), "queue full"
    assert len(q) == limit and q.frames[-1].index == limit - 1


def test_queue_limit_drops_when_the_keyframe_gets_its_tenth_update():
    q = MappingQueue()
    for i in range(60):
        q.push(_tracked(i, 0), 3)
    assert not q.push(_tracked(60, 0), 10), "60 queued >= 50 once the keyframe has 10 updates"
    assert q.push(_tracked(60, 0), 9)


def test_queue_pop_for_returns_the_oldest_frame_of_the_keyframe():
    q = MappingQueue()
    for i, parent in enumerate([1, 1, 2, 2, 2]):
        q.push(_tracked(i, parent), 0)
    assert q.pop_for(2).index == 2, "frames of keyframe 1 dropped, oldest of keyframe 2 first"
    assert [f.index for f in q.frames] == [3, 4]
    assert q.pop_for(2).index == 3 and q.pop_for(2).index == 4
    assert q.pop_for(2) is None and len(q) == 0


def test_queue_pop_for_drops_every_frame_of_other_keyframes():
    q = MappingQueue()
    for i, parent in enumerate([0, 0, 1]):
        q.push(_tracked(i, parent), 0)
    assert q.pop_for(5) is None and len(q) == 0


# ------------------------------------------------------------------------------ bad input ----
@dataclass
class MapFixture:
    dm: DepthMap
    kf: Keyframe
    gt_poses: np.ndarray
    runtime: Runtime

    def pyramid(self, image: np.ndarray, camera) -> FramePyramid:
        return FramePyramid(self.runtime, camera, fixed_point=True).load(image)


@pytest.fixture(scope="module")
def map_fixture(runtime, seq, gt_poses) -> MapFixture:
    f = seq[0]
    pyramid = FramePyramid(runtime, f.camera, fixed_point=True).load(f.image)
    kf = Keyframe(0, 0, f.timestamp, Sim3(), pyramid, image=f.image, depth_gt=f.depth)
    return MapFixture(DepthMap(runtime, seq.camera), kf, gt_poses, runtime)


@pytest.fixture
def random_map(map_fixture) -> MapFixture:
    map_fixture.dm.init_random(map_fixture.kf, seed=3)
    return map_fixture


def _frame(index: int, pyramid, frame_to_kf) -> TrackedFrame:
    return TrackedFrame(index, float(index), pyramid, frame_to_kf, 0, None, 1.5)


def assert_map_finite(dm: DepthMap) -> np.ndarray:
    """No NaN or infinity in any valid hypothesis, nor in the tracking depth; returns records."""
    rec = dm.host_records()
    valid = rec["valid"] != 0
    for f in ("idepth", "var", "sidepth", "svar"):
        bad = np.argwhere(valid & ~np.isfinite(rec[f]))
        assert bad.size == 0, \
            f"{f} not finite at {len(bad)} valid pixels, e.g. (y, x) {bad[0].tolist()}"
    d, v = dm.pipe.read_depth()
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(v)), "tracking depth not finite"
    return rec


class NanPose:
    """A pose object whose matrix is all NaN (what a diverged estimate could hand over)."""

    def matrix(self) -> np.ndarray:
        return np.full((4, 4), np.nan)


@pytest.mark.parametrize("pose", [NanPose(), np.full((4, 4), np.nan)], ids=["object", "matrix"])
def test_nan_pose_is_an_input_error_and_leaves_the_map_unchanged(random_map, seq, pose):
    dm, kf = random_map.dm, random_map.kf
    before = dm.host_records().tobytes()
    mapped = kf.frames_mapped
    ref = random_map.pyramid(seq[3].image, seq.camera)
    with pytest.raises(InputError, match="frame 7") as err:
        dm.update(_frame(7, ref, pose))
    assert "not finite" in str(err.value) and "keyframe 0" in str(err.value)
    assert dm.host_records().tobytes() == before, "records changed"
    assert kf.frames_mapped == mapped


def test_frame_of_the_wrong_size_is_an_input_error_naming_both_sizes(random_map, seq):
    dm = random_map.dm
    before = dm.host_records().tobytes()
    small_cam = seq.camera.level(1)
    small = cv2.resize(seq[3].image, (small_cam.width, small_cam.height),
                       interpolation=cv2.INTER_AREA)
    frame = _frame(8, random_map.pyramid(small, small_cam), relative(random_map.gt_poses, 3, 0))
    with pytest.raises(InputError, match="frame 8") as err:
        dm.check_frame(frame)
    assert "320x240" in str(err.value) and "640x480" in str(err.value)
    with pytest.raises(InputError, match="320x240"):
        dm.update(frame)
    assert dm.host_records().tobytes() == before


def test_tracking_flags_of_the_wrong_shape_are_an_input_error(random_map, seq):
    dm = random_map.dm
    ref = random_map.pyramid(seq[3].image, seq.camera)
    frame = TrackedFrame(9, 9.0, ref, relative(random_map.gt_poses, 3, 0), 0,
                         np.ones((10, 10), np.uint8), 1.5)
    with pytest.raises(InputError, match="frame 9.*tracking flags"):
        dm.update(frame)


def test_zero_baseline_creates_nothing_from_an_empty_map(map_fixture):
    dm, kf = map_fixture.dm, map_fixture.kf
    dm.init_empty(kf)
    res = dm.update(_frame(5, kf.pyramid, SE3()))
    o = res.outcomes
    assert o["create_epl"] > 50000, "every creation attempt stops at the epipolar check"
    assert o["created"] == 0 and res.summary()["scanned"] == 0
    rec = assert_map_finite(dm)
    assert not rec["valid"].any()


def test_zero_baseline_writes_no_nan_and_changes_no_hypothesis(random_map):
    dm, kf = random_map.dm, random_map.kf
    before = dm.host_records()
    res = dm.update(_frame(5, kf.pyramid, SE3()))
    o = res.outcomes
    assert o["created"] == 0 and o["updated"] == 0 and o["update_epl"] > 10000, o
    after = assert_map_finite(dm)
    both = (before["valid"] != 0) & (after["valid"] != 0)
    for f in ("idepth", "var"):
        assert np.array_equal(after[f][both].view(np.uint32), before[f][both].view(np.uint32)), \
            f"{f} of an existing hypothesis changed without stereo"


@pytest.mark.parametrize("value", [128, 255], ids=["blank", "saturated"])
def test_featureless_reference_frame_writes_no_nan(random_map, seq, value):
    dm = random_map.dm
    image = np.full((seq.camera.height, seq.camera.width), value, np.float32)
    frame = _frame(3, random_map.pyramid(image, seq.camera), relative(random_map.gt_poses, 3, 0))
    res = dm.update(frame)
    assert res.summary()["stereo_attempted"] > 10000, "stereo ran on the featureless frame"
    assert_map_finite(dm)
    idepth, var = dm.host_depth()
    assert np.array_equal(np.isnan(idepth), np.isnan(var)) and np.all(var[~np.isnan(var)] > 0)


def _small_frame(frame: Frame) -> Frame:
    """The frame at half size (its camera scaled accordingly): unusable for stereo."""
    cam = frame.camera.level(1)
    image = cv2.resize(frame.image, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
    return Frame(frame.index, frame.timestamp, image.astype(np.float32), cam, None, "half size")


def test_system_skips_an_unusable_reference_frame_and_continues(runtime, seq, gt_poses, capsys):
    system = build_system(runtime, seq.camera, pose_source="groundtruth", groundtruth=gt_poses)
    bad = 4
    for i in range(7):
        system.process(_small_frame(seq[i]) if i == bad else seq[i])
    err = capsys.readouterr().err
    assert f"lsdflow: warning: frame {bad}: image is 320x240, the keyframe is 640x480" in err
    kinds = [(m.kind, m.frame_index) for m in system.map_records]
    assert kinds == [("init", 0), ("update", 1), ("update", 2), ("update", 3), ("skipped", bad),
                     ("update", 5), ("update", 6)]
    skipped = system.map_records[4]
    assert "320x240" in skipped.stats["reason"]
    assert len(system.records) == 7 and not any(r.lost for r in system.records)
    assert system.keyframe.frames_mapped == 5, "the skipped frame is not counted as mapped"


# --------------------------------------------------------------------- the keyframe store ----
def test_monocular_trajectory_is_derived_from_the_keyframe_store(track_run):
    """Every frame's pose is kept relative to its keyframe: moving keyframe 1 moves exactly the
    frames on it (the records' poses too), and its finished depth is found by its id."""
    store = track_run.store
    assert [f.index for f in store.frames] == [r.index for r in track_run.records]
    assert [f.parent_id for f in store.frames] == [r.keyframe_id for r in track_run.records]
    kf1 = store.keyframe(1)
    assert kf1.frame_index == _first_change(track_run)
    assert store.frame(kf1.frame_index).pose_in_parent is None, "a keyframe's own frame"
    assert kf1.idepth is track_run.finished[1].idepth and np.isfinite(kf1.idepth).any()
    on1 = [i for i, f in enumerate(store.frames) if f.parent_id == 1]
    _, before = store.trajectory()
    old = kf1.pose
    store.set_keyframe_pose(1, Sim3(np.eye(3), [0.1, 0.0, 0.0]) @ old)
    try:
        _, after = store.trajectory()
        assert len(on1) > 5
        assert np.allclose(after[on1, :3], before[on1, :3] + [0.1, 0.0, 0.0], atol=1e-12)
        assert np.allclose(track_run.records[on1[-1]].scaled_pose.t, after[on1[-1], :3])
        others = [i for i in range(len(store.frames)) if i not in on1]
        assert np.array_equal(after[others], before[others])
    finally:
        store.set_keyframe_pose(1, old)
