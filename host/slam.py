"""Tracking and mapping together: the monocular LSD-SLAM loop (facts 10, 14), sequential model.

Pose sources (``pose_source``):

* ``track`` (the full monocular mode): the first frame becomes keyframe 0 with random inverse
  depth (facts 8.7); every later frame is tracked on the keyframe's mapped depth; new keyframes
  are made by propagation with scale normalisation to mean inverse depth 1 (facts 8.4), so the
  trajectory has the arbitrary scale of the first keyframe (evaluate with Sim(3) alignment).
* ``groundtruth``: the sequence's ground-truth poses replace tracking (world = first camera), which
  isolates mapping from tracking. The first keyframe starts EMPTY (no random hypotheses, which only
  exist to bootstrap tracking), so every estimate comes from stereo. One pass of the tracking core at the true pose still provides
  refPixelWasGood and the point usage for the keyframe score. No scale normalisation: the map
  stays metric (inverse depth in 1/m).

The mapping thread model (facts 10) is kept as a queue of tracked frames; each mapping iteration
either changes the keyframe (when a change is pending) or updates the keyframe with ONE reference
frame, the oldest queued one whose tracking parent is the current keyframe. This module runs it
sequentially (LSD-SLAM's dataset mode with hz = 0: the tracker waits until the queue is empty),
which is deterministic; :class:`MappingQueue` holds the state a mapping thread would consume.

Tracking loss: divergence always, a bad track after the first 5 keyframes (facts 4.7). LSD-SLAM
would start its relocaliser; here the frame keeps the last pose and is not mapped, and tracking
continues from that pose on the next frame.
"""
from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from . import constants as C
from .depthmap import DepthMap, KeyframeState, TrackedFrame, tracking_flags_grid
from .errors import InputError
from .lie import SE3, Sim3
from .mapping.pipeline import MapUpdateResult
from .opencl import Runtime
from .pyramid import FramePyramid
from .system import keyframe_score, keyframe_threshold
from .tracker import DeviceEvaluator, SE3Tracker
from .tracking.pipeline import TrackingPipeline


class MappingQueue:
    """Tracked frames waiting for the mapping thread (facts 10)."""

    def __init__(self):
        self.frames: deque[TrackedFrame] = deque()

    def push(self, frame: TrackedFrame, kf_mapped: int) -> bool:
        """Queue ``frame`` unless the queue is full (< 50 entries, or < 100 while the keyframe
        has fewer than 10 mapping updates)."""
        limit = 100 if kf_mapped < 10 else 50
        if len(self.frames) >= limit:
            return False
        self.frames.append(frame)
        return True

    def pop_for(self, keyframe_id: int) -> TrackedFrame | None:
        """Drop frames tracked on another keyframe; return the oldest remaining one."""
        while self.frames and self.frames[0].parent_id != keyframe_id:
            self.frames.popleft()
        return self.frames.popleft() if self.frames else None

    def __len__(self) -> int:
        return len(self.frames)


@dataclass
class MapRecord:
    """One mapping iteration (a keyframe update or a keyframe change)."""

    kind: str                       #: "init", "update", "keyframe", "finalize", "skipped"
    keyframe_id: int
    frame_index: int
    ms: float
    stats: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return asdict(self)


@dataclass
class FinishedKeyframe:
    id: int
    frame_index: int
    timestamp: float
    pose: Sim3
    idepth: np.ndarray = field(repr=False)
    var: np.ndarray = field(repr=False)
    image: np.ndarray = field(repr=False)
    depth_gt: np.ndarray | None = field(default=None, repr=False)
    updates: int = 0


class MonocularSystem:
    """See the module docstring."""

    def __init__(self, rt: Runtime, camera, tracking_params: Mapping[str, Any] | None = None,
                 mapping_params: Mapping[str, Any] | None = None, pose_source: str = "track",
                 groundtruth: np.ndarray | None = None, seed: int = 0):
        if pose_source not in ("track", "groundtruth"):
            raise ValueError(f"pose_source must be 'track' or 'groundtruth', not {pose_source!r}")
        if pose_source == "groundtruth" and groundtruth is None:
            raise ValueError("pose_source 'groundtruth' needs the ground-truth poses")
        self.rt = rt
        self.camera = camera
        self.pose_source = pose_source
        self.seed = seed
        self.tracking = TrackingPipeline(rt, tracking_params)
        self.tracker = SE3Tracker()
        self.depth = DepthMap(rt, camera, mapping_params)
        self.queue = MappingQueue()
        self.keyframe: KeyframeState | None = None
        self.reference = None
        self.finished: list[FinishedKeyframe] = []
        self.records = []          #: FrameRecord per frame (lsdflow.system.FrameRecord)
        self.map_records: list[MapRecord] = []
        self._gt = groundtruth     #: (N, 4, 4) camera-to-world per frame (world = first camera)
        self._last_frame_to_kf = SE3()
        self._pending_keyframe = False
        self._frame_of_kf: TrackedFrame | None = None

    # --- helpers ------------------------------------------------------------------------------
    def _pyramid(self, frame) -> FramePyramid:
        return FramePyramid(self.rt, frame.camera, fixed_point=True).load(frame.image)

    def _refresh_reference(self) -> None:
        self.reference = self.depth.tracking_reference(self.tracking.compute_units, self.tracking.unroll)

    def _finish(self, kf: KeyframeState) -> None:
        t0 = time.perf_counter()
        res = self.depth.finalize()
        idepth, var = self.depth.host_depth()
        self.map_records.append(MapRecord("finalize", kf.id, kf.frame_index,
                                          (time.perf_counter() - t0) * 1e3, res.summary()))
        self.finished.append(FinishedKeyframe(kf.id, kf.frame_index, kf.timestamp, kf.pose, idepth, var,
                                              kf.image, kf.depth_gt, kf.frames_mapped_total))

    def _new_keyframe_state(self, frame, pyramid: FramePyramid, pose: Sim3) -> KeyframeState:
        kf_id = 0 if self.keyframe is None else self.keyframe.id + 1
        return KeyframeState(kf_id, frame.index, frame.timestamp, pyramid, pose,
                             depth_gt=frame.depth, image=np.asarray(frame.image, np.float32))

    # --- mapping iterations -------------------------------------------------------------------
    def _map_iteration(self) -> None:
        """One iteration of the mapping thread (facts 10)."""
        kf = self.keyframe
        if self._pending_keyframe and self._frame_of_kf is not None:
            frame = self._frame_of_kf
            t0 = time.perf_counter()
            self._finish(kf)
            pose_new = kf.pose @ Sim3.from_se3(frame.frame_to_kf)
            new = KeyframeState(kf.id + 1, frame.index, frame.timestamp, frame.pyramid, pose_new,
                                depth_gt=frame.depth_gt, image=frame.image)
            scale, passes = self.depth.create_keyframe(new, frame.frame_to_kf, frame.tracking_flags,
                                                       normalize_scale=self.pose_source == "track")
            if scale != 1.0:
                new.pose = kf.pose @ Sim3.from_se3(frame.frame_to_kf, scale)
            self.keyframe = new
            self._refresh_reference()
            self._last_frame_to_kf = SE3()
            self._pending_keyframe = False
            self._frame_of_kf = None
            self.queue.frames.clear()
            st = passes[-1].summary()
            st["scale"] = scale
            self.map_records.append(MapRecord("keyframe", new.id, frame.index,
                                              (time.perf_counter() - t0) * 1e3, st))
            return
        frame = self.queue.pop_for(kf.id)
        if frame is None:
            return
        try:
            res: MapUpdateResult = self.depth.update(frame)
        except InputError as exc:  # an unusable reference frame: skip it, say why, keep the map
            print(f"lsdflow: warning: {exc}", file=sys.stderr)
            self.map_records.append(MapRecord("skipped", kf.id, frame.index, 0.0, {"reason": str(exc)}))
            return
        self._refresh_reference()
        self.map_records.append(MapRecord("update", kf.id, frame.index, res.ms, res.summary()))

    # --- one frame ----------------------------------------------------------------------------
    def process(self, frame):
        from .system import FrameRecord

        t0 = time.perf_counter()
        pyramid = self._pyramid(frame)
        self.rt.queue.finish()  # pyramid time is the pyramid's, not charged to tracking or mapping
        pyr_ms = (time.perf_counter() - t0) * 1e3
        if self.keyframe is None:
            pose = Sim3.from_se3(SE3.from_matrix(self._gt[frame.index])) if self._gt is not None else Sim3()
            kf = self._new_keyframe_state(frame, pyramid, pose)
            self.keyframe = kf
            t1 = time.perf_counter()
            if self.pose_source == "groundtruth":
                self.depth.init_empty(kf)
            else:
                self.depth.init_random(kf, self.seed)
            self._refresh_reference()
            self.map_records.append(MapRecord("init", kf.id, frame.index, (time.perf_counter() - t1) * 1e3,
                                              self.depth.last_result.summary()))
            rec = FrameRecord(frame.index, frame.timestamp, pose.to_se3(), kf.id, new_keyframe=True,
                              pyramid_ms=pyr_ms, keypoints=self.reference.level(1).n)
            rec.scaled_pose = pose
            self.records.append(rec)
            return rec

        kf = self.keyframe
        ref = self.reference
        if self.pose_source == "groundtruth":
            T_w_frame = SE3.from_matrix(self._gt[frame.index])
            frame_to_kf = kf.pose.to_se3().inverse() @ T_w_frame
            T = frame_to_kf.inverse()
            t1 = time.perf_counter()
            res = self.tracking.evaluate(ref.level(1), pyramid.tracking_frame(1, self.tracking.fixed_point),
                                         pyramid.cameras[1], T.R, T.t)
            flags = DeviceEvaluator(self.tracking, ref, pyramid).good_flags(1)
            track_ms = (time.perf_counter() - t1) * 1e3
            good, lost = True, False
            usage = res.usage
            # initialTrackedResidual at the true pose; 0 while the map has no points yet
            residual = res.error / res.usage if (res.usage > 0 and np.isfinite(res.error)) else 0.0
            rec = FrameRecord(frame.index, frame.timestamp, SE3(), kf.id, track_ms=track_ms, pyramid_ms=pyr_ms,
                              iterations={1: 0}, evaluations={1: 1}, good=res.good, bad=res.bad,
                              n_in=res.n_in, keypoints=ref.level(1).n, usage=usage)
        else:
            out = self.tracker.track(DeviceEvaluator(self.tracking, ref, pyramid), self._last_frame_to_kf.inverse())
            lost = out.diverged or (len(self.finished) + 1 > C.INITIALIZATION_PHASE_COUNT and not out.good)
            good, frame_to_kf, flags = out.good, out.frame_to_keyframe, out.good_flags
            usage, residual = out.usage, out.initial_tracked_residual
            rec = FrameRecord(frame.index, frame.timestamp, SE3(), kf.id, lost=lost, track_ms=out.time_ms,
                              pyramid_ms=pyr_ms, iterations=out.iterations, evaluations=out.evaluations,
                              good=out.good_count, bad=out.bad_count, n_in=out.n_in,
                              keypoints=ref.level(1).n, usage=usage)
        if lost:
            prev = self.records[-1]
            rec.pose, rec.scaled_pose = prev.pose, prev.scaled_pose
            self.records.append(rec)
            return rec

        scaled = kf.pose @ Sim3.from_se3(frame_to_kf)
        rec.scaled_pose = scaled
        rec.pose = scaled.to_se3()
        if good:
            kf.frames_tracked += 1
        self._last_frame_to_kf = frame_to_kf
        rec.kf_score = keyframe_score(frame_to_kf, ref.mean_idepth, usage)
        if (not self._pending_keyframe and kf.frames_mapped_total > C.MIN_NUM_MAPPED
                and rec.kf_score > keyframe_threshold(len(self.finished))):
            self._pending_keyframe = True
        tracked = TrackedFrame(frame.index, frame.timestamp, pyramid, frame_to_kf, kf.id,
                               tracking_flags_grid(ref, flags), float(residual),
                               depth_gt=frame.depth, image=np.asarray(frame.image, np.float32))
        if self._pending_keyframe:
            self._frame_of_kf = tracked     # the LATEST tracked frame becomes the keyframe
            rec.new_keyframe = True
            rec.keyframe_id = kf.id + 1
        else:
            self.queue.push(tracked, kf.frames_mapped)
        while self._pending_keyframe or len(self.queue):
            self._map_iteration()
        self.records.append(rec)
        return rec

    def close(self) -> None:
        """Finalise the current keyframe (end of the sequence)."""
        if self.keyframe is not None and (not self.finished or self.finished[-1].id != self.keyframe.id):
            self._finish(self.keyframe)


# --- outputs -------------------------------------------------------------------------------------
def _percentiles(values) -> dict:
    a = np.asarray(values, np.float64)
    if a.size == 0:
        return {}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)),
            "p99": float(np.percentile(a, 99)), "mean": float(a.mean()), "max": float(a.max())}


def evaluate_keyframes(finished: list[FinishedKeyframe], metric: bool) -> dict:
    """Depth accuracy of every finished keyframe against its depth image.

    ``metric``: the map is in metres (ground-truth poses); otherwise each keyframe's estimate is
    first scaled by the median of rho_gt / rho (monocular maps have an arbitrary scale).
    """
    from .mapping_io import depth_error_stats

    per_kf, rel_all, cov = [], [], []
    for kf in finished:
        scale = 1.0
        if not metric and kf.depth_gt is not None:
            ok = np.isfinite(kf.idepth) & (kf.depth_gt > 0) & (np.abs(kf.idepth) > 1e-6)
            if np.any(ok):
                scale = float(np.median((1.0 / kf.depth_gt[ok]) / kf.idepth[ok]))
        st = depth_error_stats(kf.idepth, kf.depth_gt, scale)
        st.update(id=kf.id, frame=kf.frame_index, timestamp=kf.timestamp, scale_applied=scale,
                  mapping_updates=kf.updates)
        per_kf.append(st)
        cov.append(st["coverage"])
        if kf.depth_gt is not None:
            est = kf.idepth * scale
            ok = np.isfinite(est) & (kf.depth_gt > 0)
            rho = 1.0 / kf.depth_gt[ok]
            rel_all.append(np.abs(est[ok] - rho) / rho)
    rel = np.concatenate(rel_all) if rel_all else np.zeros(0)
    overall = {"keyframes": len(finished), "coverage_mean": float(np.mean(cov)) if cov else 0.0,
               "evaluated_pixels": int(rel.size), "metric": metric}
    if rel.size:
        overall.update(rel_err_median=float(np.median(rel)), rel_err_p90=float(np.percentile(rel, 90)),
                       share_within_10pct=float(np.mean(rel < 0.1)))
    return {"overall": overall, "keyframes": per_kf}


def write_slam_outputs(out_dir, system: MonocularSystem, sequence, run_info: dict, wall_s: float) -> dict:
    """trajectory.txt, keyframes.txt, keyframes/, stats.json, eval.json, scan_heatmap.png, plots."""
    from . import plots
    from .evaluate import evaluate_trajectory, transform_trajectory, write_tum_trajectory
    from .io import staged_outputs, write_image, write_json
    from .mapping_io import heatmap_image, write_keyframe, write_keyframe_list
    from .system import _summary

    records = system.records
    stamps = np.array([r.timestamp for r in records])
    poses = np.array([[*r.scaled_pose.t, *r.scaled_pose.to_se3().to_tum()[3:]] for r in records])
    summary = _summary(records, wall_s)
    updates = [m for m in system.map_records if m.kind == "update"]
    summary.update({
        "pose_source": system.pose_source,
        "map_updates": len(updates),
        "map_ms": _percentiles([m.ms for m in updates]),
        "keyframe_change_ms": _percentiles([m.ms for m in system.map_records if m.kind == "keyframe"]),
        "scan_steps_mean": float(np.mean([m.stats["scan_steps_mean"] for m in updates])) if updates else 0.0,
    })
    metric = system.pose_source == "groundtruth"
    ev = {"depth": evaluate_keyframes(system.finished, metric)}
    named = {"estimate": poses[:, :3]}
    if getattr(sequence, "has_groundtruth", False) and system.pose_source == "track":
        gt = sequence.groundtruth_for(stamps)
        ok = np.all(np.isfinite(gt), axis=1)
        if np.count_nonzero(ok) >= 3:
            tr = evaluate_trajectory(stamps, poses, stamps[ok], gt[ok], align="sim3")
            tr["align"] = "sim3"
            ev["trajectory"] = tr
            A = np.array(tr["ate_alignment"])
            s = float(tr.get("ate_scale", 1.0))
            R = A[:3, :3] / s if s > 0 else A[:3, :3]
            named = {"estimate (Sim3-aligned)": transform_trajectory(poses, R, A[:3, 3], s)[:, :3],
                     "ground truth": gt[ok][:, :3]}
    heat = system.depth.pipe.read_heat()
    stats = {"run": run_info, "summary": summary, "frames": [r.as_json() for r in records],
             "map_updates": [m.as_json() for m in system.map_records]}
    with staged_outputs(out_dir) as stage:
        write_tum_trajectory(stage / "trajectory.txt", stamps, poses)
        rows = [(kf.id, kf.timestamp, np.array([*kf.pose.t, *kf.pose.to_se3().to_tum()[3:]]))
                for kf in system.finished]
        write_keyframe_list(stage / "keyframes.txt", rows)
        for kf in system.finished:
            write_keyframe(stage / "keyframes", kf.id, kf.idepth, kf.var, kf.image)
        write_image(stage / "scan_heatmap.png", heatmap_image(heat))
        plots.plot_trajectories(stage / "trajectory.png", named, "trajectory (top view)")
        plots.plot_series(stage / "tracking_ms.png", [r.index for r in records],
                          {"track_ms": [r.track_ms for r in records]}, "tracking time per frame", "frame", "ms")
        if updates:
            plots.plot_series(stage / "mapping_ms.png", [m.frame_index for m in updates],
                              {"map_ms": [m.ms for m in updates]}, "mapping time per keyframe update",
                              "frame", "ms")
        write_json(stage / "eval.json", ev)
        write_json(stage / "stats.json", stats)
    return {"summary": summary, "eval": ev}
