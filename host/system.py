"""The sequential SLAM loop over a camera sequence (facts 14), and its outputs.

Modes (``depth_source``):

* ``dataset``: keyframes take their inverse depth from the sequence's depth images
  (idepth = 1/depth, variance 1e-4 as LSD-SLAM's ground-truth initialisation, facts 8.7), on the
  pixels whose max-gradient reaches minUseGrad (the pixels semi-dense mapping would estimate).
  Depth is metric, so the trajectory is too.

Per frame: build the device pyramid; track against the current keyframe starting from the last
frame's pose relative to it (constant position, facts 4.2); decide on a keyframe change with the
keyframe-distance score (facts 9.1-9.2); a new keyframe is made from the latest frame.

Tracking loss (facts 4.7): divergence always; a bad track only after the initialisation phase
(5 keyframes). LSD-SLAM would start its relocaliser; in ``dataset`` mode we instead keep the
last pose for the lost frame and re-initialise a keyframe there from the frame's own depth.

Outputs (:func:`write_outputs`), written all or nothing (staged, then moved into place):
``trajectory.txt`` (TUM format, camera-to-world, one line per input frame, world = first camera),
``stats.json`` (per frame and totals), ``eval.json`` (when the sequence has ground truth),
``trajectory.png`` and ``tracking_ms.png``.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import constants as C
from .errors import InputError
from .io import staged_outputs, write_json
from .lie import SE3
from .opencl import Runtime
from .pyramid import FramePyramid, TrackingReference
from .tracker import DeviceEvaluator, SE3Tracker, TrackOutcome
from .tracking.pipeline import TrackingPipeline


@dataclass
class Keyframe:
    id: int
    frame_index: int
    timestamp: float
    pose: SE3                     #: camera-to-world
    pyramid: FramePyramid
    reference: TrackingReference
    frames_tracked: int = 0

    @property
    def keypoints(self) -> int:
        return self.reference.level(C.SE3_TRACKING_MIN_LEVEL).n


@dataclass
class FrameRecord:
    index: int
    timestamp: float
    pose: SE3 = field(repr=False)
    keyframe_id: int
    new_keyframe: bool = False
    lost: bool = False
    reinitialised: bool = False
    track_ms: float = 0.0
    pyramid_ms: float = 0.0
    iterations: dict = field(default_factory=dict)
    evaluations: dict = field(default_factory=dict)
    good: int = 0
    bad: int = 0
    n_in: int = 0
    keypoints: int = 0
    usage: float = 0.0
    kf_score: float = 0.0

    def as_json(self) -> dict:
        d = asdict(self)
        d.pop("pose")
        d["iterations"] = {str(k): v for k, v in self.iterations.items()}
        d["evaluations"] = {str(k): v for k, v in self.evaluations.items()}
        return d


def keyframe_threshold(n_finished: int) -> float:
    """minVal of facts 9.2 for N finished keyframes."""
    v = min(0.2 + n_finished * 0.8 / C.INITIALIZATION_PHASE_COUNT, 1.0)
    return v * 0.7 if n_finished < C.INITIALIZATION_PHASE_COUNT else v


def keyframe_score(frame_to_kf: SE3, mean_idepth: float, usage: float) -> float:
    """score(d^2, u) = d^2 KFDistWeight^2 + (1 - u)^2 KFUsageWeight^2 (facts 9.1)."""
    d = frame_to_kf.t * mean_idepth
    return float(d @ d) * C.KF_DIST_WEIGHT ** 2 + (1.0 - usage) ** 2 * C.KF_USAGE_WEIGHT ** 2


class DepthSourceSystem:
    """Tracking on keyframes whose depth comes from the dataset (see module docstring)."""

    def __init__(self, rt: Runtime, camera, tracking_params: Mapping[str, Any] | None = None,
                 min_grad: float = C.MIN_USE_GRAD):
        self.rt = rt
        self.camera = camera
        self.pipeline = TrackingPipeline(rt, tracking_params)
        self.tracker = SE3Tracker()
        self.min_grad = min_grad
        self.keyframe: Keyframe | None = None
        self.keyframes: list[Keyframe] = []
        self.records: list[FrameRecord] = []
        self._last_frame_to_kf = SE3()
        self._pending_keyframe = False

    # --- keyframes ----------------------------------------------------------------------------
    def _make_keyframe(self, frame, pyramid: FramePyramid, pose: SE3) -> Keyframe:
        ref = TrackingReference.from_depth(self.rt, pyramid, frame.depth, self.pipeline.compute_units,
                                           self.pipeline.unroll, min_grad=self.min_grad)
        kf = Keyframe(len(self.keyframes), frame.index, frame.timestamp, pose, pyramid, ref)
        self.keyframes.append(kf)
        self.keyframe = kf
        self._last_frame_to_kf = SE3()
        self._pending_keyframe = False
        return kf

    @staticmethod
    def _has_depth(frame) -> bool:
        return frame.depth is not None and bool(np.any(frame.depth > 0))

    # --- one frame ----------------------------------------------------------------------------
    def process(self, frame) -> FrameRecord:
        t0 = time.perf_counter()
        pyramid = FramePyramid(self.rt, frame.camera, fixed_point=self.pipeline.fixed_point)
        pyramid.load(frame.image)
        self.rt.queue.finish()  # pyramid time is the pyramid's, not charged to tracking
        pyr_ms = (time.perf_counter() - t0) * 1e3

        if self.keyframe is None:
            if not self._has_depth(frame):
                raise InputError(f"frame {frame.index} ({frame.path}) has no depth image: the "
                                 "dataset depth source needs depth for the first frame")
            kf = self._make_keyframe(frame, pyramid, SE3())
            rec = FrameRecord(frame.index, frame.timestamp, SE3(), kf.id, new_keyframe=True,
                              pyramid_ms=pyr_ms, keypoints=kf.keypoints)
            self.records.append(rec)
            return rec

        kf = self.keyframe
        T_init = self._last_frame_to_kf.inverse()  # keyframe -> frame
        out: TrackOutcome = self.tracker.track(DeviceEvaluator(self.pipeline, kf.reference, pyramid), T_init)
        lost = out.diverged or (len(self.keyframes) > C.INITIALIZATION_PHASE_COUNT and not out.good)
        rec = FrameRecord(frame.index, frame.timestamp, SE3(), kf.id, lost=lost, track_ms=out.time_ms,
                          pyramid_ms=pyr_ms, iterations=out.iterations, evaluations=out.evaluations,
                          good=out.good_count, bad=out.bad_count, n_in=out.n_in,
                          keypoints=kf.keypoints, usage=out.usage)
        if lost:
            # keep the last pose; re-initialise from this frame's own depth if it has any
            prev = self.records[-1].pose
            rec.pose = prev
            if self._has_depth(frame):
                new = self._make_keyframe(frame, pyramid, prev)
                rec.keyframe_id, rec.new_keyframe, rec.reinitialised = new.id, True, True
                rec.keypoints = new.keypoints
            self.records.append(rec)
            return rec

        frame_to_kf = out.frame_to_keyframe
        rec.pose = kf.pose @ frame_to_kf
        kf.frames_tracked += 1
        self._last_frame_to_kf = frame_to_kf
        rec.kf_score = keyframe_score(frame_to_kf, kf.reference.mean_idepth, out.usage)
        n_finished = len(self.keyframes) - 1
        # facts 9.2 evaluates only after more than MIN_NUM_MAPPED mapping updates on the keyframe;
        # with dataset depth there is no mapping, so frames tracked on it stand in for them
        if kf.frames_tracked > C.MIN_NUM_MAPPED and rec.kf_score > keyframe_threshold(n_finished):
            self._pending_keyframe = True
        if self._pending_keyframe and self._has_depth(frame):
            new = self._make_keyframe(frame, pyramid, rec.pose)
            rec.keyframe_id, rec.new_keyframe, rec.keypoints = new.id, True, new.keypoints
        self.records.append(rec)
        return rec


# --- outputs -------------------------------------------------------------------------------------
def _summary(records: list[FrameRecord], wall_s: float) -> dict:
    tracked = [r for r in records if r.evaluations]
    ms = np.array([r.track_ms for r in tracked]) if tracked else np.zeros(0)
    out = {
        "frames": len(records),
        "keyframes": len({r.keyframe_id for r in records}),
        "lost_frames": sum(r.lost for r in records),
        "reinitialisations": sum(r.reinitialised for r in records),
        "wall_s": wall_s,
        "fps": len(records) / wall_s if wall_s > 0 else 0.0,
    }
    if len(ms):
        out.update(track_ms_mean=float(ms.mean()), track_ms_median=float(np.median(ms)),
                   track_ms_p95=float(np.percentile(ms, 95)), track_ms_max=float(ms.max()),
                   evaluations_mean=float(np.mean([sum(r.evaluations.values()) for r in tracked])))
    return out


def write_outputs(out_dir: Path, records: list[FrameRecord], sequence, run_info: dict,
                  wall_s: float) -> dict:
    """Write trajectory.txt, stats.json, eval.json (with ground truth) and plots; return the summary.

    All or nothing: everything that reads input (the ground truth) is computed before the first
    file is written; the files are then written into a staging folder inside ``out_dir`` and
    moved into place only when all of them exist. A failure leaves no new file behind, and
    ``out_dir`` itself is removed again if this call created it.
    """
    from . import plots
    from .evaluate import evaluate_trajectory, transform_trajectory, write_tum_trajectory

    stamps = np.array([r.timestamp for r in records])
    poses = np.array([r.pose.to_tum() for r in records])
    summary = _summary(records, wall_s)
    result = {"summary": summary}
    ev = None
    named = {"estimate": poses[:, :3]}
    if getattr(sequence, "has_groundtruth", False):
        gt = sequence.groundtruth_for(stamps)
        ok = np.all(np.isfinite(gt), axis=1)
        if np.count_nonzero(ok) >= 2:
            ev = evaluate_trajectory(stamps, poses, stamps[ok], gt[ok], align="se3")
            ev["align"] = "se3"
            result["eval"] = ev
            R = np.array(ev["ate_alignment"])[:3, :3]
            t = np.array(ev["ate_alignment"])[:3, 3]
            named = {"estimate (SE3-aligned)": transform_trajectory(poses, R, t)[:, :3],
                     "ground truth": gt[ok][:, :3]}
    stats = {"run": run_info, "summary": summary, "frames": [r.as_json() for r in records]}

    with staged_outputs(out_dir) as stage:
        write_tum_trajectory(stage / "trajectory.txt", stamps, poses)
        plots.plot_series(stage / "tracking_ms.png", [r.index for r in records],
                          {"track_ms": [r.track_ms for r in records]},
                          "tracking time per frame (all LM iterations, levels 4..1)", "frame", "ms")
        plots.plot_trajectories(stage / "trajectory.png", named, "trajectory (top view)")
        if ev is not None:
            write_json(stage / "eval.json", ev)
        write_json(stage / "stats.json", stats)
    return result
