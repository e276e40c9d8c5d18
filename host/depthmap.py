"""The keyframe's semi-dense inverse-depth map on the device, and its life cycle (facts 7-8).

:class:`DepthMap` owns two record buffers (``current`` and ``other``: every pass of the mapping
pipeline reads one and writes the other, then they swap) and drives the mapping core and the
life-cycle kernels:

* ``init_random`` (facts 8.7, the first keyframe of a monocular run), ``init_from_depth``;
* ``update(frame)``: one mapping iteration with one reference frame (observe, fill holes,
  regularise, setDepth: facts 7.1);
* ``create_keyframe(new, ...)``: propagate -> regularise with occlusion removal -> fill holes and
  regularise -> optional scale normalisation to mean inverse depth 1 -> setDepth (facts 8.4);
* ``finalize()``: fill holes and regularise, setDepth (facts 8.5);
* ``tracking_reference(...)``: the tracker's view of the current depth (TrackingReference).

The keyframe it maps is a :class:`lsdflow.keyframes.Keyframe` (its pyramid and counters). An
``observer`` (any object with ``on_update(inputs)``) passed to the constructor is told the
inputs of every ``update`` as host arrays (:class:`UpdateInputs`): the replay and ``--compare``
machinery (:mod:`lsdflow.replay`) and tests use it; without one nothing is read back.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple, Protocol

import numpy as np
import pyopencl as cl

from .errors import InputError
from .keyframes import Keyframe
from .lie import SE3
from .mapping.codes import FSTAT_SIDEPTH_VALID, STAT_VALID
from .mapping.lifecycle import MapLifecycle
from .mapping.pipeline import MappingPipeline, MapUpdateResult
from .mapping.types import MAP_RECORD
from .mapping.update import make_update
from .opencl import Runtime
from .pyramid import FramePyramid, TrackingReference

MF = cl.mem_flags


@dataclass
class TrackedFrame:
    """A tracked frame as the mapping side needs it (a reference frame for stereo)."""

    index: int                        #: frame id (monotonic)
    timestamp: float
    pyramid: FramePyramid
    frame_to_kf: SE3                  #: pose relative to its tracking parent, in the parent's units
    parent_id: int                    #: the keyframe it was tracked on
    tracking_flags: np.ndarray | None #: refPixelWasGood, (h/2, w/2) uint8, or None
    tracking_residual: float          #: initialTrackedResidual
    #: the sequence's depth (m), or a callable returning it (decoded only if the frame becomes a
    #: keyframe: :meth:`ground_truth_depth`)
    depth_gt: Any = field(default=None, repr=False)
    image: np.ndarray | None = field(default=None, repr=False)
    #: brightness against the parent keyframe from tracking, I ~ a I_kf + b (docs/photometric.md)
    affine: tuple = (1.0, 0.0)

    def ground_truth_depth(self) -> np.ndarray | None:
        """``depth_gt`` as an array (or None), decoding it now if it was handed over lazily."""
        return self.depth_gt() if callable(self.depth_gt) else self.depth_gt


def lazy_depth(frame) -> Any:
    """An input frame's depth for a :class:`TrackedFrame`: the array when it is already decoded
    (or the frame has none), else a callable that decodes it on demand (a monocular run decodes
    the depth of its keyframes only, not on the tracking path)."""
    if getattr(frame, "depth_loaded", True):
        return frame.depth
    return lambda: frame.depth


def tracking_flags_grid(reference: TrackingReference, good: np.ndarray | None, level: int = 1) -> np.ndarray:
    """refPixelWasGood at ``level`` from the per-keypoint flags of the last evaluation
    (facts 3: a grid of the level's size, all true where no keypoint wrote)."""
    cam = reference.cameras[level]
    grid = np.ones(cam.width * cam.height, np.uint8)
    if good is not None:
        kp = reference.level(level)
        grid[kp.pixel] = np.asarray(good[:kp.n], np.uint8)
    return grid.reshape(cam.height, cam.width)


class UpdateInputs(NamedTuple):
    """The inputs of one ``MappingPipeline.update`` as host arrays (what an observer is told)."""

    records: np.ndarray               #: the keyframe's records before the update
    kf_image: np.ndarray              #: keyframe image, level 0
    kf_cache: np.ndarray              #: keyframe cache (fixed-point or float image)
    ref_cache: np.ndarray             #: reference frame cache
    flags: np.ndarray | None          #: refPixelWasGood, or None
    update: np.void                   #: the update's parameter record (make_update)


class UpdateObserver(Protocol):
    def on_update(self, inputs: UpdateInputs) -> None: ...


class DepthMap:
    def __init__(self, rt: Runtime, camera, mapping_params: Mapping[str, Any] | None = None,
                 observer: UpdateObserver | None = None):
        self.rt = rt
        self.camera = camera
        self.pipe = MappingPipeline(rt, camera, mapping_params)
        self.life = MapLifecycle(rt, self.pipe.params)
        n = camera.width * camera.height
        self.records = [cl.Buffer(rt.context, MF.READ_WRITE, MAP_RECORD.itemsize * n) for _ in range(2)]
        self.cur = 0
        self.keyframe: Keyframe | None = None
        self._flags = cl.Buffer(rt.context, MF.READ_WRITE, max(1, (camera.width // 2) * (camera.height // 2)))
        self.last_result: MapUpdateResult | None = None
        self.observer = observer
        #: facts 8.6: the keyframe is a re-activated one (stereo never skips a pixel as already
        #: good, facts 7.3); set by the mapping depth source
        self.reactivated = False

    # --- buffers ------------------------------------------------------------------------------
    @property
    def current(self) -> cl.Buffer:
        return self.records[self.cur]

    @property
    def other(self) -> cl.Buffer:
        return self.records[1 - self.cur]

    def _swap(self) -> None:
        self.cur = 1 - self.cur

    def _cache(self, pyramid: FramePyramid) -> cl.Buffer:
        return pyramid.fixed[0] if self.pipe.fixed_point else pyramid.image[0]

    # --- passes of the mapping core -----------------------------------------------------------
    def _pass(self, ref_pyramid: FramePyramid, u: np.void, flags: np.ndarray | None = None) -> MapUpdateResult:
        kf = self.keyframe
        fbuf = None
        if flags is not None:
            cl.enqueue_copy(self.rt.queue, self._flags, np.ascontiguousarray(flags, np.uint8))
            fbuf = self._flags
        res = self.pipe.update(self.current, self.other, kf.pyramid.image[0], self._cache(kf.pyramid),
                               self._cache(ref_pyramid), fbuf, u)
        self._swap()
        self.last_result = res
        return res

    def _filters(self, *, fill: bool, regularize: bool, remove_occlusions: bool = False) -> MapUpdateResult:
        """A pass without stereo: fill holes / regularise / setDepth only."""
        u = make_update(self.camera, SE3(), observe=False, fill=fill, regularize=regularize,
                        remove_occlusions=remove_occlusions)
        return self._pass(self.keyframe.pyramid, u)

    # --- life cycle ---------------------------------------------------------------------------
    def init_random(self, kf: Keyframe, seed: int = 0) -> MapUpdateResult:
        """Random initialisation (facts 8.7) on the keyframe's textured pixels, then setDepth."""
        self.keyframe = kf
        self.life.init_random(kf.pyramid.max_gradient(0), self.current, self.camera.width,
                              self.camera.height, seed)
        return self._filters(fill=False, regularize=False)

    def init_empty(self, kf: Keyframe) -> MapUpdateResult:
        """No hypotheses at all: every pixel is created by stereo (ground-truth-pose mapping)."""
        self.keyframe = kf
        cl.enqueue_fill_buffer(self.rt.queue, self.current, np.uint8(0), 0,
                               MAP_RECORD.itemsize * self.camera.width * self.camera.height)
        return self._filters(fill=False, regularize=False)

    def init_from_depth(self, kf: Keyframe, depth: np.ndarray) -> MapUpdateResult:
        """Initialisation from a metric depth image (facts 8.7, ground-truth variant)."""
        self.keyframe = kf
        d = cl.Buffer(self.rt.context, MF.READ_ONLY | MF.COPY_HOST_PTR,
                      hostbuf=np.ascontiguousarray(np.nan_to_num(depth, nan=0.0), np.float32))
        self.life.init_depth(d, self.current, self.camera.width, self.camera.height)
        return self._filters(fill=False, regularize=False)

    def check_frame(self, frame: TrackedFrame) -> None:
        """Raise InputError when ``frame`` cannot serve as a stereo reference: a pose that is not
        finite, or an image whose size differs from the keyframe's."""
        M = frame.frame_to_kf.matrix() if hasattr(frame.frame_to_kf, "matrix") else np.asarray(frame.frame_to_kf)
        if not np.all(np.isfinite(M)):
            raise InputError(f"frame {frame.index}: its pose relative to keyframe {frame.parent_id} is "
                             "not finite; the frame cannot be used for stereo")
        c = frame.pyramid.cameras[0]
        if (c.width, c.height) != (self.camera.width, self.camera.height):
            raise InputError(f"frame {frame.index}: image is {c.width}x{c.height}, the keyframe is "
                             f"{self.camera.width}x{self.camera.height}")
        if frame.tracking_flags is not None and frame.tracking_flags.shape != (self.camera.height // 2,
                                                                               self.camera.width // 2):
            raise InputError(f"frame {frame.index}: tracking flags are {frame.tracking_flags.shape[::-1]}, "
                             f"expected {(self.camera.width // 2, self.camera.height // 2)}")

    def update(self, frame: TrackedFrame) -> MapUpdateResult:
        """One mapping iteration with ``frame`` as the stereo reference (facts 7.1).

        Raises InputError (and changes nothing) when the frame is unusable (:meth:`check_frame`).
        """
        self.check_frame(frame)
        kf = self.keyframe
        use_flags = frame.tracking_flags is not None and frame.parent_id == kf.id
        u = make_update(self.camera, frame.frame_to_kf.inverse(), tracking_residual=frame.tracking_residual,
                        ref_id=float(frame.index), frames_tracked=kf.frames_tracked,
                        frames_mapped=kf.frames_mapped, observe=True, fill=True, regularize=True,
                        use_tracking_flags=use_flags, reactivated=self.reactivated,
                        affine=frame.affine if frame.parent_id == kf.id else (1.0, 0.0))
        if self.observer is not None:
            fp = self.pipe.fixed_point
            cache = (lambda p: p.host_fixed(0)) if fp else (lambda p: p.host_image(0))
            self.observer.on_update(UpdateInputs(self.host_records(), kf.pyramid.host_image(0),
                                                 cache(kf.pyramid), cache(frame.pyramid),
                                                 frame.tracking_flags if use_flags else None, u))
        res = self._pass(frame.pyramid, u, frame.tracking_flags if use_flags else None)
        kf.frames_mapped += 1
        kf.frames_mapped_total += 1
        return res

    def finalize(self) -> MapUpdateResult:
        """Fill holes and regularise the keyframe one last time, setDepth (facts 8.5)."""
        return self._filters(fill=True, regularize=True)

    def create_keyframe(self, new: Keyframe, frame_to_old: SE3, tracking_flags: np.ndarray | None,
                        normalize_scale: bool) -> tuple[float, list[MapUpdateResult]]:
        """Propagate the current keyframe's depth into ``new`` (facts 8.3-8.4).

        ``frame_to_old``: the new keyframe's pose relative to the old one (old units);
        ``tracking_flags``: its refPixelWasGood from tracking on the old keyframe. Returns the
        scale factor applied (1 without normalisation) and the filter passes' results.
        """
        old = self.keyframe
        flags_buf = None
        if tracking_flags is not None:
            cl.enqueue_copy(self.rt.queue, self._flags, np.ascontiguousarray(tracking_flags, np.uint8))
            flags_buf = self._flags
        self.life.propagate(self.current, old.pyramid.image[0], new.pyramid.image[0],
                            new.pyramid.max_gradient(0), self.other, self.camera,
                            frame_to_old.inverse(), flags_buf)
        self._swap()
        self.keyframe = new
        passes = [self._filters(fill=False, regularize=True, remove_occlusions=True),
                  self._filters(fill=True, regularize=True)]
        scale = 1.0
        if normalize_scale:
            n_valid = float(passes[-1].stats[STAT_VALID])
            s = float(passes[-1].fstats[FSTAT_SIDEPTH_VALID])
            if n_valid > 0 and s > 0:
                scale = n_valid / s
                self.life.scale(self.current, self.camera.width, self.camera.height, scale)
                passes.append(self._filters(fill=False, regularize=False))
        return scale, passes

    # --- outputs ------------------------------------------------------------------------------
    def tracking_reference(self, compute_units: int, unroll: int) -> TrackingReference:
        """The tracker's view of the current tracking depth (setDepth output of the last pass)."""
        return TrackingReference(self.rt, self.keyframe.pyramid, self.pipe.depth_idepth,
                                 self.pipe.depth_var, compute_units, unroll)

    def host_depth(self) -> tuple[np.ndarray, np.ndarray]:
        """(idepth, var) of the tracking depth with NaN where there is no estimate."""
        d, v = self.pipe.read_depth()
        none = ~(v > 0)
        return np.where(none, np.nan, d).astype(np.float32), np.where(none, np.nan, v).astype(np.float32)

    def host_records(self) -> np.ndarray:
        return self.pipe.read_records(self.current)
