"""The mapping depth source: keyframe depth from the mapping core, as LSD-SLAM's mapping thread.

:class:`MappedDepth` is the ``mapping`` depth source of :class:`lsdflow.system.SlamSystem`. It
owns the keyframe's device map (:class:`lsdflow.depthmap.DepthMap`) and the queue of tracked
frames a mapping thread would consume (facts 10); each mapping iteration either changes the
keyframe (when the system asks for one) or updates the keyframe with ONE reference frame, the
oldest queued one whose tracking parent is the current keyframe. It runs sequentially (LSD-SLAM's
dataset mode with hz = 0: the tracker waits until the queue is empty), which is deterministic.

* The first keyframe: random inverse depth (facts 8.7) when the poses come from tracking (the
  random hypotheses bootstrap it); EMPTY when the poses are metric (ground truth), so every
  estimate comes from stereo.
* A keyframe change propagates the depth into the new keyframe (facts 8.3-8.4); with tracked
  poses the new depth is normalised to mean inverse depth 1 and the factor becomes the scale of
  the new keyframe's Sim(3) pose (the trajectory has the arbitrary scale of the first keyframe);
  with metric poses there is no normalisation (inverse depth in 1/m).
* A finished keyframe (changed away from, or the last one at :meth:`close`) is finalised
  (facts 8.5); its inverse depth and variance are read back into its
  :class:`lsdflow.keyframes.Keyframe`; a keyframe changed away from releases its device pyramid
  and tracking reference (the current one keeps them, also after :meth:`MappedDepth.close`).

Every mapping iteration is a :class:`MapRecord` in ``map_records`` (``stats.json``).
"""
from __future__ import annotations

import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from .depthmap import DepthMap, TrackedFrame, UpdateObserver, tracking_flags_grid
from .errors import InputError
from .keyframes import Keyframe
from .lie import Sim3
from .mapping.pipeline import MapUpdateResult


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


class MappedDepth:
    """The ``mapping`` depth source (see the module docstring)."""

    name = "mapping"
    maps = True                     #: keyframe depth is estimated (mapping outputs are written)
    #: the frame record of a keyframe change keeps the keypoints it was tracked on
    new_keyframe_keypoints_in_record = False

    def __init__(self, mapping_params: Mapping[str, Any] | None = None, seed: int = 0,
                 observer: UpdateObserver | None = None):
        self.mapping_params = mapping_params
        self.seed = seed
        self.observer = observer
        self.depth: DepthMap | None = None
        self.queue = MappingQueue()
        self.map_records: list[MapRecord] = []
        self.keyframe: Keyframe | None = None
        self._frame_of_kf: TrackedFrame | None = None
        self.finished_queue: list[Keyframe] = []    #: finished keyframes for the back end
        self.next_id = lambda: 0 if self.keyframe is None else self.keyframe.id + 1

    # --- set-up -------------------------------------------------------------------------------
    def bind(self, rt, camera, tracking, metric_poses: bool) -> None:
        """Make the device map (called once by the system)."""
        self.rt = rt
        self.tracking = tracking
        self.metric = metric_poses
        self.depth = DepthMap(rt, camera, self.mapping_params, observer=self.observer)

    @property
    def pyramid_fixed_point(self) -> bool:
        return True  # the mapping core reads the fixed-point level-0 cache

    def _refresh_reference(self) -> None:
        self.keyframe.reference = self.depth.tracking_reference(self.tracking.compute_units,
                                                                self.tracking.unroll)

    def _finish(self, kf: Keyframe) -> None:
        t0 = time.perf_counter()
        res = self.depth.finalize()
        kf.idepth, kf.var = self.depth.host_depth()
        kf.finished = True
        self.finished_queue.append(kf)
        self.map_records.append(MapRecord("finalize", kf.id, kf.frame_index,
                                          (time.perf_counter() - t0) * 1e3, res.summary()))

    # --- the depth source's steps -------------------------------------------------------------
    def mapped_updates(self, kf: Keyframe) -> int:
        """Mapping updates on ``kf`` (numMappedOnThisTotal), for the keyframe policy."""
        return kf.frames_mapped_total

    def first_keyframe(self, frame, pyramid, pose: Sim3) -> Keyframe:
        kf = Keyframe(0, frame.index, frame.timestamp, pose, pyramid,
                      image=np.asarray(frame.image, np.float32), depth_gt=frame.depth)
        self.keyframe = kf
        t1 = time.perf_counter()
        if self.metric:
            self.depth.init_empty(kf)
        else:
            self.depth.init_random(kf, self.seed)
        self._refresh_reference()
        self.map_records.append(MapRecord("init", kf.id, frame.index, (time.perf_counter() - t1) * 1e3,
                                          self.depth.last_result.summary()))
        return kf

    def on_lost(self, frame, pyramid, pose: Sim3) -> Keyframe | None:
        """A lost frame is not mapped (LSD-SLAM would relocalise)."""
        return None

    def on_tracked(self, frame, pyramid, kf: Keyframe, est, pose: Sim3,
                   make_keyframe: bool) -> Keyframe | None:
        """Hand the tracked frame (``est``: its lsdflow.system.PoseEstimate on ``kf``) to the
        mapping thread and run it until the queue is empty; with ``make_keyframe`` the frame
        becomes the next keyframe. Its pose is ``pose`` (the frame's, camera-to-world) as the
        mapping iteration composes it, with the propagation's scale. Returns the new keyframe,
        if any."""
        tracked = TrackedFrame(frame.index, frame.timestamp, pyramid, est.frame_to_kf, kf.id,
                               tracking_flags_grid(kf.reference, est.good_flags), float(est.residual),
                               depth_gt=frame.depth, image=np.asarray(frame.image, np.float32))
        if make_keyframe:
            self._frame_of_kf = tracked     # the LATEST tracked frame becomes the keyframe
        elif not getattr(self, "skip_mapping", False):
            self.queue.push(tracked, kf.frames_mapped)
        new = None
        while self._frame_of_kf is not None or len(self.queue):
            new = self._map_iteration() or new
        return new

    def reactivate(self, current: Keyframe, kf: Keyframe) -> None:
        """Re-activate the finished keyframe ``kf`` (facts 8.6 setFromExistingKF): ``current`` is
        finalised; ``kf``'s final inverse depth is loaded back into the device map.

        Deviation: LSD-SLAM reloads the full hypotheses (variance, validity, blacklist); here the
        map is re-initialised from the stored inverse depth (the ground-truth-initialisation
        variance of facts 8.7), which the next updates refine."""
        if current is not None and not current.finished:
            self._finish(current)
        if current is not None:
            current.reference = None
        self._frame_of_kf = None
        self.queue.frames.clear()
        t0 = time.perf_counter()
        self.keyframe = kf
        ok = np.isfinite(kf.idepth) & (kf.idepth > 0) & np.isfinite(kf.var)
        depth = np.where(ok, 1.0 / np.where(ok, kf.idepth, 1.0), 0.0).astype(np.float32)
        self.depth.init_from_depth(kf, depth)
        kf.finished = False
        kf.frames_mapped = 0
        kf.frames_tracked = 0
        self._refresh_reference()
        self.map_records.append(MapRecord("reactivate", kf.id, kf.frame_index,
                                          (time.perf_counter() - t0) * 1e3,
                                          self.depth.last_result.summary()))

    def close(self) -> None:
        """Finalise the current keyframe (end of the sequence)."""
        if self.keyframe is not None and not self.keyframe.finished:
            self._finish(self.keyframe)

    # --- mapping iterations -------------------------------------------------------------------
    def _map_iteration(self) -> Keyframe | None:
        """One iteration of the mapping thread (facts 10); returns the new keyframe of a change."""
        kf = self.keyframe
        if self._frame_of_kf is not None:
            frame = self._frame_of_kf
            t0 = time.perf_counter()
            self._finish(kf)
            pose_new = kf.pose @ Sim3.from_se3(frame.frame_to_kf)
            new = Keyframe(self.next_id(), frame.index, frame.timestamp, pose_new, frame.pyramid,
                           image=frame.image, depth_gt=frame.depth_gt, parent_id=kf.id)
            scale, passes = self.depth.create_keyframe(new, frame.frame_to_kf, frame.tracking_flags,
                                                       normalize_scale=not self.metric)
            if scale != 1.0:
                new.pose = kf.pose @ Sim3.from_se3(frame.frame_to_kf, scale)
            kf.reference = None             # the old keyframe keeps its pyramid and host data
            self.keyframe = new
            self._refresh_reference()
            self._frame_of_kf = None
            self.queue.frames.clear()
            st = passes[-1].summary()
            st["scale"] = scale
            self.map_records.append(MapRecord("keyframe", new.id, frame.index,
                                              (time.perf_counter() - t0) * 1e3, st))
            return new
        frame = self.queue.pop_for(kf.id)
        if frame is None:
            return None
        try:
            res: MapUpdateResult = self.depth.update(frame)
        except InputError as exc:  # an unusable reference frame: skip it, say why, keep the map
            print(f"lsdflow: warning: {exc}", file=sys.stderr)
            self.map_records.append(MapRecord("skipped", kf.id, frame.index, 0.0, {"reason": str(exc)}))
            return None
        self._refresh_reference()
        self.map_records.append(MapRecord("update", kf.id, frame.index, res.ms, res.summary()))
        return None
