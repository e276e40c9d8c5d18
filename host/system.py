"""The sequential SLAM loop over a camera sequence (facts 14): one system, pluggable sources.

:class:`SlamSystem` runs every mode. What differs between the modes is two strategy objects:

* the **pose source** (``--pose-source``): :class:`TrackerPoses` (``track``: the LM tracker on
  the current keyframe, starting from the last frame's pose relative to it, constant position,
  facts 4.2) or :class:`GroundTruthPoses` (``groundtruth``: the sequence's poses, world = first
  camera; one pass of the tracking core at the true pose still provides refPixelWasGood and the
  point usage for the keyframe score). Ground-truth poses are metric;
* the **depth source** (``--depth-source``): :class:`lsdflow.mapper.MappedDepth` (``mapping``:
  the mapping core estimates the keyframe's depth, LSD-SLAM's mapping thread) or
  :class:`DatasetDepth` (``dataset``: the keyframe's inverse depth comes from the sequence's
  depth image, idepth = 1/depth with variance 1e-4 as LSD-SLAM's ground-truth initialisation,
  facts 8.7, on the pixels whose max-gradient reaches minUseGrad; metric).

The keyframe policy is one place, :class:`KeyframePolicy`: the keyframe-distance score and its
threshold (facts 9.1-9.2), asked only after more than MIN_NUM_MAPPED mapping updates on the
keyframe (with dataset depth there is no mapping: the frames tracked on it stand in for them);
tracking loss (facts 4.7): divergence always, a bad track only after the initialisation phase
(5 keyframes). A keyframe change, once due, is made from the latest frame that can be one (with
dataset depth: one with a depth image). A lost frame keeps the last pose (one pose line, flagged
lost; in the final trajectory a lost stretch between two tracked frames is interpolated between
them, :meth:`SlamSystem._fill_lost_stretches`) and is not mapped; from the next frame on the system
relocalises (facts 12): known keyframes are tried, the current one and its graph neighbours first,
at most RELOCALIZE_TRIES_PER_FRAME per frame, each from the last pose and from its own, and
tracking resumes on the one that tracks best by the facts' thresholds (an old keyframe is
re-activated with the full hypothesis state it had when it was finished, facts 8.5-8.6). In
real-time mode the search runs in its own thread (:class:`BackgroundRelocaliser`) while frames go
on being flagged lost; in lock-step mode it is part of the frame (deterministic). With dataset
depth, when none is found, a keyframe is re-initialised at the kept pose from the frame's own depth
if it has texture. When a keyframe change is due, an old keyframe near the camera that tracks it
well is re-activated instead of a new keyframe being made (facts 9.4 findRePositionCandidate; full
SE(3) tracking in place of LSD-SLAM's level-4 permaref tracking).

The back end (:mod:`lsdflow.backend`, ``system.backend``; with tracked poses): every finished
keyframe is handed to it, and the optimised keyframe poses it returns are written into the store;
a keyframe not yet in the graph (the current one) moves with its parent.

Poses live in the keyframe store (:class:`lsdflow.keyframes.KeyframeStore`, ``system.store``):
keyframes with Sim(3) poses, every frame relative to its parent keyframe; trajectories are derived
from it. The per-frame statistics are :class:`FrameRecord` (``system.records``); the outputs of
every mode are written by :func:`lsdflow.outputs.write_outputs`.
"""
from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from . import constants as C
from .errors import InputError
from .keyframes import Keyframe, KeyframeStore
from .lie import SE3, Sim3
from .mapper import MappedDepth
from .opencl import Runtime
from .pyramid import FramePyramid, TrackingReference
from .tracker import DeviceEvaluator, SE3Tracker, affine_settings
from .tracking.pipeline import TrackingPipeline


# --- the keyframe policy -------------------------------------------------------------------------
class KeyframePolicy:
    """When a frame is lost and when a new keyframe is due (facts 4.7, 9.1-9.2)."""

    @staticmethod
    def threshold(n_finished: int) -> float:
        """minVal of facts 9.2 for N finished keyframes."""
        v = min(0.2 + n_finished * 0.8 / C.INITIALIZATION_PHASE_COUNT, 1.0)
        return v * 0.7 if n_finished < C.INITIALIZATION_PHASE_COUNT else v

    @staticmethod
    def score(frame_to_kf: SE3, mean_idepth: float, usage: float) -> float:
        """score(d^2, u) = d^2 KFDistWeight^2 + (1 - u)^2 KFUsageWeight^2 (facts 9.1)."""
        d = frame_to_kf.t * mean_idepth
        return float(d @ d) * C.KF_DIST_WEIGHT ** 2 + (1.0 - usage) ** 2 * C.KF_USAGE_WEIGHT ** 2

    @staticmethod
    def lost(diverged: bool, good: bool, n_keyframes: int) -> bool:
        """Divergence always; a bad track once the map has more than the initialisation phase's
        keyframes (facts 4.7)."""
        return diverged or (n_keyframes > C.INITIALIZATION_PHASE_COUNT and not good)

    @staticmethod
    def blank(image: np.ndarray) -> bool:
        """Beyond LSD-SLAM: a frame with almost no gradient (saturated white, black, a lens cap)
        is a bad track in every phase, also during the initialisation phase when facts 4.7 only
        counts divergence: tracking it would report a pose the image cannot support (a white
        frame gave a 0.2 m false jump). Blank: fewer than MIN_GOODPERALL_PIXEL_ABSMIN (1 %) of the
        pixels of the half-resolution image have a central-difference gradient above
        MIN_USE_GRAD, not counting the edge of the undistortion's invalid border (grey 0 and its
        neighbours). Real frames have tens of percent (fr1/xyz: 37 % or more); no normal
        sequence is affected."""
        g = np.asarray(image, np.float32)[::2, ::2]
        v = g > 0
        inner = v[1:-1, 1:-1] & v[1:-1, 2:] & v[1:-1, :-2] & v[2:, 1:-1] & v[:-2, 1:-1]
        gx = np.abs(g[1:-1, 2:] - g[1:-1, :-2])
        gy = np.abs(g[2:, 1:-1] - g[:-2, 1:-1])
        textured = np.count_nonzero(inner & (np.maximum(gx, gy) > 2 * C.MIN_USE_GRAD))
        return textured < C.MIN_GOODPERALL_PIXEL_ABSMIN * g.size

    def keyframe_due(self, score: float, mapped_updates: int, n_finished: int) -> bool:
        """Facts 9.2: after more than MIN_NUM_MAPPED mapping updates on the keyframe, a score
        above the threshold for ``n_finished`` earlier keyframes asks for a new keyframe."""
        return mapped_updates > C.MIN_NUM_MAPPED and score > self.threshold(n_finished)


# --- per-frame records ---------------------------------------------------------------------------
@dataclass
class FrameRecord:
    """Statistics of one frame (``stats.json``). Its pose is the store's (:attr:`scaled_pose`)."""

    index: int
    timestamp: float
    keyframe_id: int
    new_keyframe: bool = False
    lost: bool = False
    reinitialised: bool = False
    dropped: bool = False             #: real-time mode: superseded before tracking was free
    relocalised: bool = False         #: tracking resumed on a known keyframe after a loss
    reactivated: bool = False         #: an old keyframe was re-activated (facts 9.4)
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
    affine: tuple = (1.0, 0.0)        #: tracking's brightness model (a, b) against the keyframe

    @property
    def scaled_pose(self) -> Sim3:
        """Camera-to-world, derived from the keyframe store (in the map's units)."""
        return self._store.world_pose(self.index)

    @property
    def pose(self) -> SE3:
        return self.scaled_pose.to_se3()

    def as_json(self) -> dict:
        d = asdict(self)
        d["iterations"] = {str(k): v for k, v in self.iterations.items()}
        d["evaluations"] = {str(k): v for k, v in self.evaluations.items()}
        return d


@dataclass
class PoseEstimate:
    """A pose source's answer for one frame."""

    frame_to_kf: SE3                #: the frame's pose relative to the keyframe (its units)
    diverged: bool
    good: bool                      #: trackingWasGood
    good_flags: np.ndarray | None   #: level-1 refPixelWasGood per keypoint
    usage: float                    #: pointUsage
    residual: float                 #: initialTrackedResidual
    ms: float                       #: tracking time
    iterations: dict
    evaluations: dict
    good_count: int
    bad_count: int
    n_in: int
    reference: Any = None           #: the TrackingReference it was tracked on (None: kf.reference)
    affine: tuple = (1.0, 0.0)      #: brightness against the keyframe, I ~ a I_kf + b (docs/photometric.md)


# --- pose sources --------------------------------------------------------------------------------
class TrackerPoses:
    """``track``: the LM tracker (facts 4) on the current keyframe."""

    name = "track"
    metric = False                  #: the poses have the map's arbitrary scale

    def __init__(self, tracker: SE3Tracker | None = None):
        self.tracker = tracker or SE3Tracker()
        self._affine = (None, (1.0, 0.0))  # (keyframe id, the last frame's (a, b) on it)

    def bind(self, tracking: TrackingPipeline) -> None:
        self.tracking = tracking

    def first_pose(self, frame) -> Sim3:
        return Sim3()

    def estimate(self, kf: Keyframe, pyramid: FramePyramid, frame, prior: SE3) -> PoseEstimate:
        """Track ``frame`` on ``kf`` from ``prior`` (keyframe -> frame). The brightness model
        (with the tracker's ``affine`` setting) is relative to ``kf`` and starts from the last
        frame's on the same keyframe, from (1, 0) on another (docs/photometric.md)."""
        ref = kf.reference      # one reference per frame: the mapping thread may replace it
        ev = DeviceEvaluator(self.tracking, ref, pyramid)
        settings = getattr(self.tracker, "s", None)
        if settings is not None and settings.affine:
            kf_id, ab = self._affine
            out = self.tracker.track(ev, prior, ab if kf_id == kf.id else (1.0, 0.0))
        else:   # (a tracker without the model keeps the two-argument call)
            out = self.tracker.track(ev, prior)
        if not out.diverged:
            self._affine = (kf.id, out.affine)
        return PoseEstimate(out.frame_to_keyframe, out.diverged, out.good, out.good_flags, out.usage,
                            out.initial_tracked_residual, out.time_ms, out.iterations, out.evaluations,
                            out.good_count, out.bad_count, out.n_in, ref, out.affine)


class GroundTruthPoses:
    """``groundtruth``: the sequence's poses, (N, 4, 4) camera-to-world per frame index with
    world = the first camera (:func:`lsdflow.datasets.groundtruth.groundtruth_matrices`)."""

    name = "groundtruth"
    metric = True

    def __init__(self, poses: np.ndarray):
        self.poses = poses

    def bind(self, tracking: TrackingPipeline) -> None:
        self.tracking = tracking

    def first_pose(self, frame) -> Sim3:
        return Sim3.from_se3(SE3.from_matrix(self.poses[frame.index]))

    def estimate(self, kf: Keyframe, pyramid: FramePyramid, frame, prior: SE3) -> PoseEstimate:
        T_w_frame = SE3.from_matrix(self.poses[frame.index])
        frame_to_kf = kf.pose.to_se3().inverse() @ T_w_frame
        T = frame_to_kf.inverse()
        ref = kf.reference
        t1 = time.perf_counter()
        res = self.tracking.evaluate(ref.level(1), pyramid.tracking_frame(1, self.tracking.fixed_point),
                                     pyramid.cameras[1], T.R, T.t)
        flags = DeviceEvaluator(self.tracking, ref, pyramid).good_flags(1)
        ms = (time.perf_counter() - t1) * 1e3
        # initialTrackedResidual at the true pose; 0 while the map has no points yet
        residual = res.error / res.usage if (res.usage > 0 and np.isfinite(res.error)) else 0.0
        return PoseEstimate(frame_to_kf, False, True, flags, res.usage, residual, ms, {1: 0}, {1: 1},
                            res.good, res.bad, res.n_in)


#: a keyframe needs at least this many level-1 keypoints to be tracked on (and to enter the graph)
MIN_KEYFRAME_POINTS = 100


# --- the dataset depth source --------------------------------------------------------------------
def _has_depth(frame) -> bool:
    return frame.depth is not None and bool(np.any(frame.depth > 0))


class DatasetDepth:
    """``dataset``: every keyframe's depth from its frame's depth image (see the module docstring);
    a keyframe can only be made from a frame that has one."""

    name = "dataset"
    maps = False
    #: the record of a frame made a keyframe reports the new keyframe's keypoints
    new_keyframe_keypoints_in_record = True

    def __init__(self, min_grad: float = C.MIN_USE_GRAD):
        self.min_grad = min_grad
        self.keyframe: Keyframe | None = None
        self.finished_queue: list[Keyframe] = []    #: finished keyframes for the back end
        self.next_id = lambda: 0 if self.keyframe is None else self.keyframe.id + 1

    def bind(self, rt: Runtime, camera, tracking: TrackingPipeline, metric_poses: bool) -> None:
        self.rt = rt
        self.tracking = tracking

    @property
    def pyramid_fixed_point(self) -> bool:
        return self.tracking.fixed_point

    def _make(self, kf_id: int, frame, pyramid: FramePyramid, pose: Sim3) -> Keyframe:
        ref = TrackingReference.from_depth(self.rt, pyramid, frame.depth, self.tracking.compute_units,
                                           self.tracking.unroll, min_grad=self.min_grad)
        none = ~(ref.var0_host > 0)
        kf = Keyframe(kf_id, frame.index, frame.timestamp, pose, pyramid,
                      image=np.asarray(frame.image, np.float32), depth_gt=frame.depth,
                      idepth=np.where(none, np.nan, ref.idepth0_host).astype(np.float32),
                      var=np.where(none, np.nan, ref.var0_host).astype(np.float32),
                      reference=ref, finished=True)
        kf.reference_is_final = True   # its own buffers: the back end may keep it
        self.keyframe = kf
        if ref.level(C.SE3_TRACKING_MIN_LEVEL).n >= MIN_KEYFRAME_POINTS:
            self.finished_queue.append(kf)
        return kf

    def mapped_updates(self, kf: Keyframe) -> int:
        """No mapping: the frames tracked on the keyframe stand in for its mapping updates."""
        return kf.frames_attached

    def first_keyframe(self, frame, pyramid: FramePyramid, pose: Sim3) -> Keyframe:
        if not _has_depth(frame):
            raise InputError(f"frame {frame.index} ({frame.path}) has no depth image: the "
                             "dataset depth source needs depth for the first frame")
        return self._make(0, frame, pyramid, pose)

    def on_lost(self, frame, pyramid: FramePyramid, pose: Sim3) -> Keyframe | None:
        """Re-initialise a keyframe at the lost frame's (kept) pose from its own depth, if any and
        if the frame has texture to track on (a black frame has none)."""
        if not _has_depth(frame):
            return None
        ref = TrackingReference.from_depth(self.rt, pyramid, frame.depth, self.tracking.compute_units,
                                           self.tracking.unroll, min_grad=self.min_grad)
        if ref.level(C.SE3_TRACKING_MIN_LEVEL).n < MIN_KEYFRAME_POINTS:
            return None
        return self._make(self.next_id(), frame, pyramid, pose)

    def on_tracked(self, frame, pyramid: FramePyramid, kf: Keyframe, est: PoseEstimate, pose: Sim3,
                   make_keyframe: bool) -> Keyframe | None:
        if make_keyframe and _has_depth(frame):
            return self._make(self.next_id(), frame, pyramid, pose)
        return None

    def reactivate(self, current: Keyframe, kf: Keyframe) -> None:
        """Track on the old keyframe ``kf`` again (its reference is kept)."""
        self.keyframe = kf

    def close(self) -> None:
        pass


# --- the system ----------------------------------------------------------------------------------
#: Relocalisation (facts 12): at most this many keyframes are tried per lost frame (neighbours of
#: the last keyframe first); LSD-SLAM's 6 relocaliser threads make one pass over all keyframes
#: per frame, which on 2 cores would stall tracking for long stretches.
RELOCALIZE_TRIES_PER_FRAME = 6
#: relocalizationTH (facts 9.4, 12): usage * good / (good + bad) must exceed it
RELOCALIZATION_TH = 0.7
#: facts 12.4: a relocalised frame needs good / (good + bad) >= 1 - 0.75 (1 - 0.5)
RELOCALIZE_GOOD_SHARE = 1.0 - 0.75 * (1.0 - C.MIN_GOODPERGOODBAD_PIXEL)
#: facts 9.4: |log(T_init T_tracked^-1)| below this for a re-position candidate
REPOSITION_MAX_DISCREPANCY = 0.2


def best_relocalisation(tracker: SE3Tracker, tracking: TrackingPipeline, pyramid: FramePyramid,
                        candidates) -> tuple | None:
    """Facts 12: track the frame ``pyramid`` on every candidate, a list of (keyframe, reference,
    guesses) with the guesses keyframe -> frame (SE3), in order; a track is acceptable with
    trackingWasGood, good / (good + bad) >= :data:`RELOCALIZE_GOOD_SHARE` (facts 12.4) and
    goodVal = usage * good / (good + bad) > :data:`RELOCALIZATION_TH`; of the acceptable ones the
    highest goodVal wins (facts 12.3), the earlier on a tie. Returns (keyframe, reference,
    outcome) or None."""
    best, best_val = None, RELOCALIZATION_TH
    for kf, ref, guesses in candidates:
        for T in guesses:
            out = tracker.track(DeviceEvaluator(tracking, ref, pyramid), T)
            share = out.good_count / max(out.good_count + out.bad_count, 1)
            val = out.usage * share
            if not out.diverged and out.good and share >= RELOCALIZE_GOOD_SHARE and val > best_val:
                best, best_val = (kf, ref, out), val
    return best


class BackgroundRelocaliser:
    """Real-time mode: the candidate search of relocalisation (facts 12) off the tracking path,
    as LSD-SLAM's relocaliser threads: a thread with its own command queue (and tracking
    pipeline) searches the candidates of one lost frame while the tracking thread keeps taking
    frames (flagged lost, at once) until it reports. One search at a time: ``submit`` while one
    runs is refused. Its answer is for the frame it searched; tracking resumes from that pose on
    the frame it is taking then. Lock-step runs never use it (the search there is part of the
    frame, deterministic)."""

    def __init__(self, rt: Runtime, tracking_params: Mapping[str, Any] | None,
                 tracker: SE3Tracker):
        from .backend import fork_runtime
        self.rt = fork_runtime(rt)
        self.tracking = TrackingPipeline(self.rt, tracking_params)
        self.tracker = SE3Tracker(getattr(tracker, "s", None))
        self._cv = threading.Condition()
        self._job = None            #: (frame index, pyramid, candidates) waiting for the thread
        self._busy = False
        self._result = None         #: (frame index, found or None, ms) not yet taken
        self._stop = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    @property
    def idle(self) -> bool:
        with self._cv:
            return self._job is None and not self._busy and self._result is None

    def submit(self, frame_index: int, pyramid: FramePyramid, candidates) -> bool:
        """Search ``candidates`` (see :func:`best_relocalisation`) for the frame; False when a
        search is still running or its answer has not been taken. The pyramid must be complete
        on the device (the caller's queue finished)."""
        self._raise()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="lsdflow-relocaliser",
                                            daemon=True)
            self._thread.start()
        with self._cv:
            if self._job is not None or self._busy or self._result is not None:
                return False
            self._job = (frame_index, pyramid, candidates)
            self._cv.notify_all()
            return True

    def take(self):
        """The answer of the last search, (frame index, (keyframe, reference, outcome) or None,
        ms), once; None while it runs or when nothing was asked."""
        self._raise()
        with self._cv:
            out, self._result = self._result, None
        return out

    def wait(self) -> None:
        """Block until the search in flight (if any) has answered (tests)."""
        with self._cv:
            self._cv.wait_for(lambda: (self._job is None and not self._busy)
                              or self._error is not None)
        self._raise()

    def close(self) -> None:
        if self._thread is not None:
            with self._cv:
                self._stop = True
                self._cv.notify_all()
            self._thread.join()
            self._thread = None
        self._raise()

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._job is not None or self._stop)
                if self._stop:
                    return
                job, self._job, self._busy = self._job, None, True
            try:
                t0 = time.perf_counter()
                found = best_relocalisation(self.tracker, self.tracking, job[1], job[2])
                self.rt.queue.finish()
                result = (job[0], found, (time.perf_counter() - t0) * 1e3)
            except BaseException as exc:    # surfaced in the tracking thread
                with self._cv:
                    self._error, self._busy = exc, False
                    self._cv.notify_all()
                return
            with self._cv:
                self._result, self._busy = result, False
                self._cv.notify_all()

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"the relocaliser thread failed: {err}") from err


class SlamSystem:
    """See the module docstring. ``process(frame)`` per input frame, then ``close()``.

    ``backend``: a :class:`lsdflow.backend.Backend` (pose graph, constraint search, optimisation)
    or None (visual odometry: keyframe poses fixed when made).
    """

    def __init__(self, rt: Runtime, camera, pose_source, depth_source,
                 tracking_params: Mapping[str, Any] | None = None,
                 policy: KeyframePolicy | None = None, backend=None):
        self.rt = rt
        self.camera = camera
        self.tracking = TrackingPipeline(rt, tracking_params)
        self.pose_source = pose_source
        self.depth_source = depth_source
        self.policy = policy or KeyframePolicy()
        pose_source.bind(self.tracking)
        depth_source.bind(rt, camera, self.tracking, pose_source.metric)
        self.store = KeyframeStore()
        depth_source.next_id = lambda: self.store.next_id
        self.records: list[FrameRecord] = []
        self.backend = backend
        self.relocalisations: list[dict] = []
        self.reactivations: list[dict] = []
        self._current: Keyframe | None = None
        self._last_frame_to_kf = SE3()     #: the last tracked frame's pose relative to the keyframe
        self._keyframe_due = False
        self._tracking_lost = False
        self._reloc_cursor = 0
        #: real-time mode: the candidate search in its own thread (None: part of the frame)
        self.relocaliser: BackgroundRelocaliser | None = None
        self._search_failed = True
        self._searched_blank = False    #: the frame the relocaliser searches is blank

    # --- views --------------------------------------------------------------------------------
    @property
    def keyframe(self) -> Keyframe | None:
        """The current keyframe (the one tracking runs on)."""
        return self._current

    @property
    def finished(self) -> list[Keyframe]:
        """Keyframes whose depth is final, in order of id."""
        return [kf for kf in self.store if kf.finished]

    @property
    def motion_prior(self) -> SE3:
        """Where tracking of the next frame starts: the last frame's pose, keyframe -> frame."""
        return self._last_frame_to_kf.inverse()

    @property
    def tracker(self) -> SE3Tracker:
        return self.pose_source.tracker

    @tracker.setter
    def tracker(self, tracker: SE3Tracker) -> None:
        self.pose_source.tracker = tracker

    @property
    def depth(self):
        """The mapping depth source's device map (None with dataset depth)."""
        return getattr(self.depth_source, "depth", None)

    @property
    def map_records(self) -> list:
        """The mapping iterations (empty with dataset depth)."""
        return getattr(self.depth_source, "map_records", [])

    # --- the back end -------------------------------------------------------------------------
    def _feed_backend(self) -> None:
        """Hand newly finished keyframes to the back end; apply optimised poses."""
        done = getattr(self.depth_source, "finished_queue", None)
        while done:
            kf = done.pop(0)
            if self.backend is not None:
                parent = kf.parent_id
                self.backend.add_keyframe(kf, parent, None if parent is None
                                          else self.store.keyframe(parent).pose)
        self._apply_backend_poses()

    def _apply_backend_poses(self) -> None:
        if self.backend is None:
            return
        poses = self.backend.take_poses()
        if not poses:
            return
        old = {kf.id: kf.pose for kf in self.store}
        for kf in self.store:   # ascending ids: a parent is always older than its child
            if kf.id in poses:
                self.store.set_keyframe_pose(kf.id, poses[kf.id])
            elif kf.parent_id is not None:
                p = kf.parent_id
                self.store.set_keyframe_pose(kf.id, self.store.keyframe(p).pose @ old[p].inverse()
                                             @ kf.pose)

    def _known_references(self) -> dict:
        """Tracking references of the keyframes relocalisation may use (graph keyframes' final
        references, and the current keyframe's)."""
        refs = dict(self.backend.references) if self.backend is not None else {}
        if self._current is not None and self._current.reference is not None:
            refs[self._current.id] = self._current.reference
        return refs

    def _track_on(self, kf: Keyframe, ref, pyramid, frame_world: Sim3):
        """Track the frame on keyframe ``kf``'s reference ``ref`` from the pose guess
        ``frame_world`` (camera-to-world); (outcome, frame_to_kf guess)."""
        guess = (kf.pose.inverse() @ frame_world).to_se3()
        out = self.tracker.track(DeviceEvaluator(self.tracking, ref, pyramid), guess.inverse())
        return out, guess

    def _relocalisation_candidates(self) -> list:
        """Facts 12: the candidates of one lost frame for :func:`best_relocalisation`: the current
        keyframe, then the graph keyframes nearest (in graph distance) to the current keyframe,
        or to its parent while the current one is not in the graph yet, and a rotating share of
        the rest (:data:`RELOCALIZE_TRIES_PER_FRAME` in all). Each is tried from the last pose
        and (facts 12: identity relative to the keyframe) from the keyframe's own pose."""
        refs = self._known_references()
        cur = self._current
        order = [cur.id] if cur.id in refs else []
        if self.backend is not None:
            anchor = cur.id if cur.id in self.backend.graph else cur.parent_id
            order += [k for k in self.backend.neighbours_first(anchor) if k != cur.id and k in refs]
        last_world = self.store.world_pose(self.store.last_frame)
        # the nearest half of the tries every frame; the other half rotates through the rest, so
        # a long loss visits every keyframe (LSD-SLAM: one pass over all of them per frame)
        half = RELOCALIZE_TRIES_PER_FRAME // 2
        near, rest = order[:half], order[half:]
        if rest:
            c = self._reloc_cursor % len(rest)
            rest = rest[c:] + rest[:c]
            self._reloc_cursor += RELOCALIZE_TRIES_PER_FRAME - half
        out = []
        for k in near + rest[:RELOCALIZE_TRIES_PER_FRAME - half]:
            kf = self.store.keyframe(k)
            guesses = [(kf.pose.inverse() @ w).to_se3().inverse() for w in (last_world, kf.pose)]
            out.append((kf, refs[k], guesses))
        return out

    def _relocalise(self, frame, pyramid):
        """Facts 12: try the known keyframes (:meth:`_relocalisation_candidates`) until one tracks
        well; the best acceptable one (:func:`best_relocalisation`), so a camera that comes back
        near an old keyframe resumes on that keyframe rather than on whichever other keyframe it
        also tracks on. Returns (keyframe, reference, outcome, searched frame index) or None.

        Real-time mode (:attr:`relocaliser`): the search runs in the background; this frame is
        handed to it when it is free, and the answer, when there is one, is for the frame it
        searched (an earlier one). ``self._search_failed`` tells :meth:`_lost` whether a search
        has answered that nothing tracks a frame with texture (only then may dataset depth
        re-initialise a keyframe at the kept pose: not while the answer may still be a known
        keyframe, nor because a blank frame tracked on none)."""
        if self.relocaliser is None:
            found = best_relocalisation(self.tracker, self.tracking, pyramid,
                                        self._relocalisation_candidates())
            self._search_failed = found is None
            return None if found is None else (*found, frame.index)
        answer = self.relocaliser.take()
        if answer is not None and answer[1] is not None:
            return (*answer[1], answer[0])
        self._search_failed = answer is not None and not self._searched_blank
        if self.relocaliser.submit(frame.index, pyramid, self._relocalisation_candidates()):
            self._searched_blank = self.policy.blank(frame.image)
        return None

    def _reposition_candidate(self, pyramid, frame_world: Sim3):
        """Facts 9.4 findRePositionCandidate (maxScore 1): an old keyframe near the latest frame
        that tracks it well, to re-activate instead of making a new keyframe; (kf, outcome)."""
        from .constraints import KeyframeView, euclidean_overlap

        if self.backend is None:
            return None
        views = {k: v for k, v in self.backend.views.items()
                 if k != self._current.id and v.index >= C.INITIALIZATION_PHASE_COUNT
                 and k in self.backend.references}
        if not views:
            return None
        me = KeyframeView(-1, -1, frame_world, 1.0, self.camera)
        ids = euclidean_overlap(me, list(views.values()), 1.0 / C.KF_DIST_WEIGHT ** 2, 0.75, False)
        best, best_score = None, 1.0
        for k in sorted(ids):
            kf = self.store.keyframe(k)
            ref = self.backend.references[k]
            guess = (kf.pose.inverse() @ frame_world).to_se3()
            score = self.policy.score(guess, ref.mean_idepth, 1.0)
            if not score < best_score:
                continue
            out, _ = self._track_on(kf, ref, pyramid, frame_world)
            if out.diverged or not out.good:
                continue
            tracked = out.frame_to_keyframe
            new_score = self.policy.score(tracked, ref.mean_idepth, out.usage)
            share = out.good_count / max(out.good_count + out.bad_count, 1)
            discrepancy = float(np.linalg.norm((guess @ tracked.inverse()).log()))
            if (out.usage * share > RELOCALIZATION_TH and new_score < best_score
                    and discrepancy < REPOSITION_MAX_DISCREPANCY):
                best, best_score = (kf, out), score
        return best

    def _reactivate(self, kf: Keyframe, frame_to_kf: SE3) -> None:
        """Make the old keyframe ``kf`` the current one (facts 8.6 setFromExistingKF)."""
        if kf is not self._current:
            self.depth_source.reactivate(self._current, kf)
            self._current = kf
        self._last_frame_to_kf = frame_to_kf
        self._keyframe_due = False

    # --- one frame ----------------------------------------------------------------------------
    def _record(self, rec: FrameRecord) -> FrameRecord:
        rec._store = self.store
        self.records.append(rec)
        return rec

    def _new_keyframe(self, kf: Keyframe) -> None:
        if self._current is not None and kf.parent_id is None:
            kf.parent_id = self._current.id
        self.store.add_keyframe(kf)
        self._current = kf
        self._last_frame_to_kf = SE3()
        self._keyframe_due = False

    def process(self, frame, map_frame: bool = True) -> FrameRecord:
        """Track ``frame`` (and, unless ``map_frame`` is false, map it: the real-time mode drops
        the mapping of frames it is late for; a keyframe change still happens)."""
        self.depth_source.skip_mapping = not map_frame
        try:
            rec = self._process(frame)
        finally:
            self.depth_source.skip_mapping = False
        self._feed_backend()
        return rec

    def skip(self, frame) -> FrameRecord:
        """A frame the real-time mode dropped: the last pose, flagged dropped (and lost)."""
        last = self.store.last_frame
        self.store.add_frame(frame.index, frame.timestamp, last.parent_id, last.pose_in_parent,
                             lost=True)
        return self._record(FrameRecord(frame.index, frame.timestamp, last.parent_id, lost=True,
                                        dropped=True))

    def _sync_mapping(self) -> None:
        """Real-time mode: take the keyframes the mapping thread made; tracking continues on the
        newest from the last frame's pose relative to it."""
        take = getattr(self.depth_source, "take_new_keyframes", None)
        if take is None or not getattr(self.depth_source, "threaded", False):
            return
        new = take()
        if not new:
            return
        last_world = self.store.world_pose(self.store.last_frame)
        for kf in new:
            old = self._current
            self._new_keyframe(kf)
            if old is not None and old is not kf:
                old.reference = None
        self._last_frame_to_kf = (self._current.pose.inverse() @ last_world).to_se3()

    def _process(self, frame) -> FrameRecord:
        self._sync_mapping()
        self._apply_backend_poses()
        t0 = time.perf_counter()
        # built ahead in the reader thread (lsdflow.threads), else here; finished either way: the
        # pyramid time is the pyramid's, not charged to tracking or mapping
        pyramid = FramePyramid.for_frame(self.rt, frame, self.depth_source.pyramid_fixed_point)
        pyr_ms = (time.perf_counter() - t0) * 1e3
        store = self.store

        if self._current is None:
            kf = self.depth_source.first_keyframe(frame, pyramid, self.pose_source.first_pose(frame))
            self._new_keyframe(kf)
            store.add_frame(frame.index, frame.timestamp, kf.id, None)
            return self._record(FrameRecord(frame.index, frame.timestamp, kf.id, new_keyframe=True,
                                            pyramid_ms=pyr_ms, keypoints=kf.keypoints))

        kf = self._current
        last = store.last_frame
        relocalised = False
        if self._tracking_lost and self.pose_source.name == "track":   # relocalise
            t1 = time.perf_counter()
            found = self._relocalise(frame, pyramid)
            ms = (time.perf_counter() - t1) * 1e3
            if found is None:
                rec = FrameRecord(frame.index, frame.timestamp, kf.id, lost=True, track_ms=ms,
                                  pyramid_ms=pyr_ms, keypoints=kf.keypoints)
                return self._lost(frame, pyramid, rec, last, reinit=self._search_failed)
            rkf, _, out, searched = found
            self.relocalisations.append({"frame": frame.index, "keyframe": rkf.id, "ms": ms,
                                         "searched_frame": searched})
            self._reactivate(rkf, out.frame_to_keyframe)
            if hasattr(self.pose_source, "_affine"):    # brightness from the relocalising track
                self.pose_source._affine = (rkf.id, tuple(getattr(out, "affine", (1.0, 0.0))))
            kf, relocalised = rkf, True

        est = self.pose_source.estimate(kf, pyramid, frame, self.motion_prior)
        lost = self.policy.lost(est.diverged, est.good, len(store)) or self.policy.blank(frame.image)
        rec = FrameRecord(frame.index, frame.timestamp, kf.id, lost=lost, track_ms=est.ms,
                          pyramid_ms=pyr_ms, iterations=est.iterations, evaluations=est.evaluations,
                          good=est.good_count, bad=est.bad_count, n_in=est.n_in,
                          keypoints=kf.keypoints, usage=est.usage)
        rec.relocalised = relocalised and not lost
        rec.affine = tuple(getattr(est, "affine", (1.0, 0.0)))
        if lost:
            return self._lost(frame, pyramid, rec, last)
        self._tracking_lost = False

        frame_to_kf = est.frame_to_kf
        if est.good:
            kf.frames_tracked += 1
        kf.frames_attached += 1
        self._last_frame_to_kf = frame_to_kf
        ref = est.reference if est.reference is not None else kf.reference
        rec.kf_score = self.policy.score(frame_to_kf, ref.mean_idepth, est.usage)
        if self.policy.keyframe_due(rec.kf_score, self.depth_source.mapped_updates(kf),
                                    len(store) - 1):
            self._keyframe_due = True
        pose = kf.pose @ Sim3.from_se3(frame_to_kf)
        if self._keyframe_due and self.pose_source.name == "track":
            found = self._reposition_candidate(pyramid, pose)
            if found is not None:       # re-activate an old keyframe instead of a new one
                old, out = found
                self.reactivations.append({"frame": frame.index, "keyframe": old.id,
                                           "from": kf.id})
                self._reactivate(old, out.frame_to_keyframe)
                store.add_frame(frame.index, frame.timestamp, old.id, out.frame_to_keyframe)
                rec.keyframe_id, rec.reactivated = old.id, True
                return self._record(rec)
        new = self.depth_source.on_tracked(frame, pyramid, kf, est, pose, self._keyframe_due)
        if new is not None:
            self._new_keyframe(new)
            store.add_frame(frame.index, frame.timestamp, new.id, None)
            rec.keyframe_id, rec.new_keyframe = new.id, True
            if self.depth_source.new_keyframe_keypoints_in_record:
                rec.keypoints = new.keypoints
        else:
            store.add_frame(frame.index, frame.timestamp, kf.id, frame_to_kf)
        return self._record(rec)

    def _lost(self, frame, pyramid, rec: FrameRecord, last, reinit: bool = True) -> FrameRecord:
        """A lost frame: one pose line (the last pose), flagged lost; with dataset depth and no
        relocalisation (``reinit``) a keyframe is re-initialised from the frame's own depth."""
        self._tracking_lost = True
        if hasattr(self.pose_source, "_affine"):    # a lost frame's brightness fit is no prior
            self.pose_source._affine = (None, (1.0, 0.0))
        new = (self.depth_source.on_lost(frame, pyramid, self.store.world_pose(last)) if reinit
               else None)
        if new is not None:
            self._new_keyframe(new)
            self.store.add_frame(frame.index, frame.timestamp, new.id, None, lost=True)
            rec.keyframe_id, rec.new_keyframe, rec.reinitialised = new.id, True, True
            rec.keypoints = new.keypoints
        else:  # the last pose, kept relative to the same keyframe
            self.store.add_frame(frame.index, frame.timestamp, last.parent_id, last.pose_in_parent,
                                 lost=True)
        return self._record(rec)

    def close(self) -> None:
        """End of the sequence: the mapping depth source finalises its keyframe; the back end
        finishes its queue and its last optimisation, whose poses are applied."""
        if self.relocaliser is not None:
            self.relocaliser.close()
        self.depth_source.close()
        self._sync_mapping()
        self._feed_backend()
        if self.backend is not None:
            self.backend.wait_idle()
            self.backend.close()
            self._apply_backend_poses()
        self._fill_lost_stretches()

    def _fill_lost_stretches(self) -> None:
        """At the end, after the final optimisation: every stretch of lost (or dropped) frames
        between two tracked frames A and B gets the poses interpolated between A's and B's on
        the SE(3) geodesic, by timestamp, relative to B's keyframe (the one tracking resumed
        on), instead of A's pose repeated: the final trajectory's best estimate where the
        camera could not be tracked. The frames stay flagged lost (stats.json); a stretch at
        the end of the sequence keeps the last pose; live records saw the kept pose; a lost frame
        that is a keyframe's own (dataset depth's re-initialisation) stays with its keyframe."""
        store = self.store
        frames = store.frames

        def fill(fp) -> bool:
            return fp.lost and fp.pose_in_parent is not None

        n, i = len(frames), 0
        while i < n:
            if not fill(frames[i]):
                i += 1
                continue
            j = i
            while j < n and fill(frames[j]):
                j += 1
            if i > 0 and j < n:
                fa, fb = frames[i - 1], frames[j]
                kf = store.keyframe(fb.parent_id)
                to_kf = kf.pose.inverse()
                a = (to_kf @ store.world_pose(fa)).to_se3()
                d = (a.inverse() @ (to_kf @ store.world_pose(fb)).to_se3()).log()
                span = fb.timestamp - fa.timestamp
                for fp in frames[i:j]:
                    w = (fp.timestamp - fa.timestamp) / span if span > 0 else 0.0
                    store.set_frame_pose(fp.index, kf.id, a @ SE3.exp(w * d))
            i = j


def build_system(rt: Runtime, camera, pose_source: str = "track", depth_source: str = "mapping", *,
                 tracking_params: Mapping[str, Any] | None = None,
                 mapping_params: Mapping[str, Any] | None = None,
                 groundtruth: np.ndarray | None = None, seed: int = 0, map_observer=None,
                 backend: bool = True, threaded: bool = False, affine: bool | str = False
                 ) -> SlamSystem:
    """The system of a run mode by the CLI's names: ``pose_source`` ``track`` | ``groundtruth``
    (with ``groundtruth``: (N, 4, 4) camera-to-world, world = first camera), ``depth_source``
    ``mapping`` (``mapping_params``, ``seed`` of the random initialisation, ``map_observer`` for
    the DepthMap) | ``dataset``. ``backend``: with tracked poses, the pose graph, constraint
    search and relocalisation onto graph keyframes (:mod:`lsdflow.backend`); ``threaded``: the
    back end in its own thread (real-time mode) instead of lock-step. ``affine``: the tracker's
    brightness model, ``"off"`` (False), ``"gain"`` or ``"gain-offset"`` (True)
    (docs/photometric.md)."""
    if pose_source not in ("track", "groundtruth"):
        raise ValueError(f"pose_source must be 'track' or 'groundtruth', not {pose_source!r}")
    if depth_source not in ("mapping", "dataset"):
        raise ValueError(f"depth_source must be 'mapping' or 'dataset', not {depth_source!r}")
    if pose_source == "groundtruth" and groundtruth is None:
        raise ValueError("pose_source 'groundtruth' needs the ground-truth poses")
    if pose_source == "groundtruth" and depth_source == "dataset":
        raise ValueError("dataset depth tracks every frame on depth images; it is not combined "
                         "with ground-truth poses")
    poses = (TrackerPoses(SE3Tracker(affine_settings(affine))) if pose_source == "track"
             else GroundTruthPoses(groundtruth))
    depth = (MappedDepth(mapping_params, seed, map_observer, threaded=threaded)
             if depth_source == "mapping" else DatasetDepth())
    system = SlamSystem(rt, camera, poses, depth, tracking_params)
    if backend and pose_source == "track":  # ground-truth poses need no pose graph
        from .backend import Backend
        metric = depth_source == "dataset"
        system.backend = Backend(rt, camera, system.tracking.compute_units, system.tracking.unroll,
                                 fix_scale=metric, min_index=0, threaded=threaded,
                                 overlap=not threaded, tracking=None,
                                 tracking_params=tracking_params)
    if threaded and pose_source == "track":
        system.relocaliser = BackgroundRelocaliser(rt, tracking_params, system.tracker)
    return system
