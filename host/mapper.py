"""The mapping depth source: keyframe depth from the mapping core, as LSD-SLAM's mapping thread.

:class:`MappedDepth` is the ``mapping`` depth source of :class:`lsdflow.system.SlamSystem`. It
owns the keyframe's device map (:class:`lsdflow.depthmap.DepthMap`) and the queue of tracked
frames a mapping thread would consume (facts 10); each mapping iteration either changes the
keyframe (when the system asks for one) or updates the keyframe with ONE reference frame, the
oldest queued one whose tracking parent is the current keyframe. By default it runs sequentially
(LSD-SLAM's dataset mode with hz = 0: the tracker waits until the queue is empty), which is
deterministic.

* The first keyframe: random inverse depth (facts 8.7) when the poses come from tracking (the
  random hypotheses bootstrap it); EMPTY when the poses are metric (ground truth), so every
  estimate comes from stereo.
* A keyframe change propagates the depth into the new keyframe (facts 8.3-8.4); with tracked
  poses the new depth is normalised to mean inverse depth 1 and the factor becomes the scale of
  the new keyframe's Sim(3) pose (the trajectory has the arbitrary scale of the first keyframe);
  with metric poses there is no normalisation (inverse depth in 1/m).
* A finished keyframe (changed away from, or the last one at :meth:`close`) is finalised
  (facts 8.5); its inverse depth and variance are read back into its
  :class:`lsdflow.keyframes.Keyframe` and it goes to ``finished_queue`` (for the back end); a
  keyframe changed away from drops its tracking reference but keeps its device pyramid (the back
  end, relocalisation and re-activation track against old keyframes).
* A finished keyframe keeps its re-activation data (facts 8.5 step 4, :class:`ReactivationData`
  in ``MappedDepth.reactivation`` by keyframe id): the raw inverse depth, variance and validity
  counter of every hypothesis, and which invalid pixels were blacklisted. Re-activation
  (:meth:`MappedDepth.reactivate`, facts 8.6 setFromExistingKF) loads exactly that state back into
  the device map (:func:`reactivated_records`), regularises it once and hands it to tracking.
* ``threaded=True`` (real-time mode): a mapping thread with its own command queue
  (:meth:`MappedDepth._worker`); see :mod:`lsdflow.threads`.

Every mapping iteration is a :class:`MapRecord` in ``map_records`` (``stats.json``).
"""
from __future__ import annotations

import sys
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

import numpy as np

from .depthmap import DepthMap, TrackedFrame, UpdateObserver, lazy_depth, tracking_flags_grid
from .errors import InputError
from .keyframes import Keyframe
from .lie import Sim3
from .mapping.pipeline import MapUpdateResult
from .mapping.types import MAP_RECORD
from .pyramid import TrackingReference
import pyopencl as cl


#: facts 8.5: the re-activation variance of an invalid pixel, and of one that was blacklisted
#: (blacklisted < -1, LSD-SLAM's MIN_BLACKLIST)
REACT_INVALID_VAR, REACT_BLACKLISTED_VAR = -1.0, -2.0


@dataclass(eq=False)
class ReactivationData:
    """What a finished keyframe keeps for re-activation (facts 8.5 step 4), per level-0 pixel:
    the raw inverse depth and variance and the validity counter of its hypothesis; an invalid
    pixel has variance -1 (:data:`REACT_INVALID_VAR`), or -2 if it was blacklisted. Kept sparse:
    a bit per pixel says which are kept (those with a hypothesis or a blacklist mark) and their
    9 bytes follow in pixel order, so a semi-dense map costs its share of the image; the dense
    (h, w) arrays are made on demand (:attr:`idepth`, :attr:`var`, :attr:`validity`)."""

    shape: tuple                      #: (h, w)
    kept: np.ndarray                  #: np.packbits of the (h * w,) mask of the pixels kept
    idepth_at: np.ndarray             #: float32 raw inverse depth there (0 where blacklisted)
    var_at: np.ndarray                #: float32 raw variance there (-2 where blacklisted)
    validity_at: np.ndarray           #: uint8 validity counter there

    @classmethod
    def from_records(cls, records: np.ndarray) -> "ReactivationData":
        """From the map's records (MAP_RECORD, as :meth:`DepthMap.host_records` reads them) after
        finalisation."""
        valid = records["valid"] != 0
        var = np.where(valid, records["var"],
                       np.where(records["blacklisted"] < -1, np.float32(REACT_BLACKLISTED_VAR),
                                np.float32(REACT_INVALID_VAR))).astype(np.float32)
        mask = (var != np.float32(REACT_INVALID_VAR)).ravel()
        index = np.flatnonzero(mask)
        idepth = np.where(valid, records["idepth"], np.float32(0)).astype(np.float32)
        validity = np.where(valid, records["validity"], 0).astype(np.uint8)
        return cls(records.shape, np.packbits(mask), idepth.ravel()[index], var.ravel()[index],
                   validity.ravel()[index])

    @property
    def index(self) -> np.ndarray:
        """Flat indices of the pixels kept, in order."""
        n = int(np.prod(self.shape))
        return np.flatnonzero(np.unpackbits(self.kept, count=n))

    def _dense(self, values: np.ndarray, fill, dtype) -> np.ndarray:
        out = np.full(self.shape, fill, dtype)
        out.ravel()[self.index] = values
        return out

    @property
    def idepth(self) -> np.ndarray:
        """(h, w) float32 raw inverse depth, 0 where invalid."""
        return self._dense(self.idepth_at, 0, np.float32)

    @property
    def var(self) -> np.ndarray:
        """(h, w) float32 raw variance, -1 where invalid, -2 where blacklisted."""
        return self._dense(self.var_at, REACT_INVALID_VAR, np.float32)

    @property
    def validity(self) -> np.ndarray:
        """(h, w) uint8 validity counter, 0 where invalid."""
        return self._dense(self.validity_at, 0, np.uint8)

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.kept, self.idepth_at, self.var_at, self.validity_at))


def reactivated_records(data: ReactivationData) -> np.ndarray:
    """Facts 8.6 setFromExistingKF, the loading step: a pixel with variance > 0 becomes a valid
    hypothesis with the stored raw inverse depth, variance and validity (blacklist 0, next stereo
    frame 0, smoothed values -1 until the next regularisation); a stored -2 becomes an invalid
    pixel with blacklisted -2, every other pixel is invalid with blacklisted 0."""
    var = data.var
    ok = var > 0
    rec = np.zeros(var.shape, MAP_RECORD)
    rec["valid"] = ok
    rec["blacklisted"] = np.where(var == np.float32(REACT_BLACKLISTED_VAR), -2, 0)
    rec["validity"] = np.where(ok, data.validity, 0)
    rec["idepth"] = np.where(ok, data.idepth, np.float32(0))
    rec["var"] = np.where(ok, var, np.float32(0))
    rec["sidepth"] = np.where(ok, np.float32(-1), np.float32(0))
    rec["svar"] = np.where(ok, np.float32(-1), np.float32(0))
    return rec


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
                 observer: UpdateObserver | None = None, threaded: bool = False):
        self.threaded = threaded
        self.mapping_params = mapping_params
        self.seed = seed
        self.observer = observer
        self.depth: DepthMap | None = None
        self.queue = MappingQueue()
        self.map_records: list[MapRecord] = []
        self.keyframe: Keyframe | None = None
        self._frame_of_kf: TrackedFrame | None = None
        self.finished_queue: list[Keyframe] = []    #: finished keyframes for the back end
        #: re-activation data of every finished keyframe, by id (facts 8.5; the latest finish)
        self.reactivation: dict[int, ReactivationData] = {}
        self.next_id = lambda: 0 if self.keyframe is None else self.keyframe.id + 1

    # --- set-up -------------------------------------------------------------------------------
    def bind(self, rt, camera, tracking, metric_poses: bool) -> None:
        """Make the device map (called once by the system)."""
        self.tracking = tracking
        self.metric = metric_poses
        if self.threaded:   # the mapping thread's own command queue (same context)
            from .backend import fork_runtime
            rt = fork_runtime(rt)
        self.rt = rt
        self.depth = DepthMap(rt, camera, self.mapping_params, observer=self.observer)
        self.new_keyframes: list[Keyframe] = []     #: threaded: keyframes made, not yet taken
        self.dropped = 0                            #: threaded: queued frames never mapped
        self._cv = threading.Condition()
        self._commands: list = []
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @property
    def pyramid_fixed_point(self) -> bool:
        return True  # the mapping core reads the fixed-point level-0 cache

    def _refresh_reference(self) -> None:
        if not self.threaded:
            self.keyframe.reference = self.depth.tracking_reference(self.tracking.compute_units,
                                                                    self.tracking.unroll)
            return
        # double-buffered hand-over: the tracking thread gets a reference with buffers of its own
        # (the map's buffers are rewritten by the next update while tracking still reads these)
        pipe, ctx, q = self.depth.pipe, self.rt.context, self.rt.queue
        nbytes = self.depth.camera.width * self.depth.camera.height * 4
        d = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, nbytes)
        v = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, nbytes)
        cl.enqueue_copy(q, d, pipe.depth_idepth)
        cl.enqueue_copy(q, v, pipe.depth_var)
        self.keyframe.reference = TrackingReference(self.rt, self.keyframe.pyramid, d, v,
                                                    self.tracking.compute_units,
                                                    self.tracking.unroll)

    def _finish(self, kf: Keyframe) -> None:
        t0 = time.perf_counter()
        res = self.depth.finalize()
        kf.idepth, kf.var = self.depth.host_depth()
        self.reactivation[kf.id] = ReactivationData.from_records(self.depth.host_records())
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
        if self.threaded:
            self._prepare(pyramid)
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
                               tracking_flags_grid(getattr(est, "reference", None) or kf.reference,
                                                   est.good_flags), float(est.residual),
                               depth_gt=lazy_depth(frame), image=np.asarray(frame.image, np.float32),
                               affine=tuple(getattr(est, "affine", (1.0, 0.0))))
        if self.threaded:
            self._prepare(pyramid)
            self._command(("track", tracked, make_keyframe,
                           not getattr(self, "skip_mapping", False)))
            return None
        if make_keyframe:
            self._frame_of_kf = tracked     # the LATEST tracked frame becomes the keyframe
        elif not getattr(self, "skip_mapping", False):
            self.queue.push(tracked, kf.frames_mapped)
        new = None
        while self._frame_of_kf is not None or len(self.queue):
            new = self._map_iteration() or new
        return new

    # --- the mapping thread (real-time mode) ---------------------------------------------------
    @staticmethod
    def _prepare(pyramid) -> None:
        """Threaded: the pyramid's lazy device work (gradients) done in the tracking thread on its
        own queue, and finished, before the mapping thread's queue reads it."""
        pyramid.max_gradient(0)
        pyramid.rt.queue.finish()

    def _command(self, cmd, wait: bool = False) -> None:
        self._raise()
        if self._thread is None:
            self._thread = threading.Thread(target=self._worker, name="lsdflow-mapping",
                                            daemon=True)
            self._thread.start()
        with self._cv:
            self._commands.append(cmd)
            self._cv.notify_all()
            if wait:
                self._cv.wait_for(lambda: not any(c is cmd for c in self._commands)
                                  and not self._busy_cmd or self._error is not None)
        self._raise()

    _busy_cmd = False

    def _worker(self) -> None:
        try:
            while True:
                with self._cv:
                    self._cv.wait_for(lambda: self._commands or self._frame_of_kf is not None
                                      or len(self.queue))
                    cmds, self._commands = self._commands, []
                    self._busy_cmd = bool(cmds)
                stop = False
                for cmd in cmds:
                    if cmd[0] == "track":
                        _, tracked, make_kf, do_map = cmd
                        if tracked.parent_id != self.keyframe.id:
                            continue        # tracked on a keyframe already replaced
                        if make_kf:
                            self._frame_of_kf = tracked
                        elif do_map:
                            self.queue.push(tracked, self.keyframe.frames_mapped)
                    elif cmd[0] == "reactivate":
                        self._reactivate(cmd[1], cmd[2])
                    elif cmd[0] == "close":
                        self._close()
                        stop = True
                with self._cv:
                    self._busy_cmd = False
                    self._cv.notify_all()
                if stop:
                    return
                if self._frame_of_kf is None and len(self.queue) > 1:
                    # real time: map the newest frame, drop what mapping could not keep up with
                    newest = self.queue.frames[-1]
                    self.dropped += len(self.queue) - 1
                    self.queue.frames.clear()
                    self.queue.frames.append(newest)
                new = self._map_iteration()
                if new is not None:
                    with self._cv:
                        self.new_keyframes.append(new)
        except BaseException as exc:        # surfaced in the tracking thread
            with self._cv:
                self._error = exc
                self._busy_cmd = False
                self._cv.notify_all()

    def take_new_keyframes(self) -> list[Keyframe]:
        """Threaded: the keyframes the mapping thread made since the last call, in order."""
        self._raise()
        with self._cv:
            out, self.new_keyframes = self.new_keyframes, []
        return out

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            if isinstance(err, InputError):     # bad input (a keyframe's unreadable depth
                raise err                       # image): the one-line error, from any thread
            raise RuntimeError(f"the mapping thread failed: {err}") from err

    def reactivate(self, current: Keyframe, kf: Keyframe) -> None:
        """See :meth:`_reactivate` (threaded: done by the mapping thread; the caller waits)."""
        if self.threaded:
            self._command(("reactivate", current, kf), wait=True)
        else:
            self._reactivate(current, kf)

    def _reactivate(self, current: Keyframe, kf: Keyframe) -> None:
        """Re-activate the finished keyframe ``kf`` (facts 8.6 setFromExistingKF): ``current`` is
        finalised; ``kf``'s re-activation data (its full hypothesis state when it was finished:
        raw inverse depth, variance, validity, blacklist) is loaded back into the device map
        (:func:`reactivated_records`), regularised once (facts 8.2, no occlusion removal) and set
        as the tracking depth; its per-activation counters restart at 0."""
        if current is not None and not current.finished:
            self._finish(current)
        if current is not None:
            current.reference = None
        self._frame_of_kf = None
        self.queue.frames.clear()
        t0 = time.perf_counter()
        self.keyframe = kf
        data = self.reactivation.get(kf.id)
        if data is None:        # never finished by this mapper (no state kept): its final depth
            ok = np.isfinite(kf.idepth) & (kf.idepth > 0) & np.isfinite(kf.var)
            depth = np.where(ok, 1.0 / np.where(ok, kf.idepth, 1.0), 0.0).astype(np.float32)
            self.depth.init_from_depth(kf, depth)
        else:
            self.depth.keyframe = kf
            cl.enqueue_copy(self.rt.queue, self.depth.current, reactivated_records(data))
            self.depth._filters(fill=False, regularize=True)
        self.depth.reactivated = True
        kf.finished = False
        kf.frames_mapped = 0
        kf.frames_tracked = 0
        self._refresh_reference()
        self.map_records.append(MapRecord("reactivate", kf.id, kf.frame_index,
                                          (time.perf_counter() - t0) * 1e3,
                                          self.depth.last_result.summary()))

    def close(self) -> None:
        """Finalise the current keyframe (end of the sequence; threaded: after the mapping
        thread has handled what was handed to it)."""
        if self.threaded and self._thread is not None:
            self._command(("close",))
            self._thread.join()
            self._thread = None
            self._raise()
            return
        self._close()

    def _close(self) -> None:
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
            self._last_id = max(self.next_id(), getattr(self, "_last_id", 0) + 1)
            new = Keyframe(self._last_id, frame.index, frame.timestamp, pose_new, frame.pyramid,
                           image=frame.image, depth_gt=frame.ground_truth_depth(), parent_id=kf.id)
            scale, passes = self.depth.create_keyframe(new, frame.frame_to_kf, frame.tracking_flags,
                                                       normalize_scale=not self.metric)
            if scale != 1.0:
                new.pose = kf.pose @ Sim3.from_se3(frame.frame_to_kf, scale)
            if not self.threaded:           # (threaded: the tracking thread drops it on taking
                kf.reference = None         # the new keyframe) the old keyframe keeps its pyramid
            self.keyframe = new
            self.depth.reactivated = False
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
