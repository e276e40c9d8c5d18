"""Sim(3) alignment of two keyframes over pyramid levels: what the constraint search calls.

:func:`align_sim3` aligns keyframe A's points with keyframe B (its image and inverse depth) with
the shared LM loop (host/tracker.py, :class:`~lsdflow.tracker.Sim3Tracker`) over the Sim(3) core
(:class:`~lsdflow.sim3.pipeline.Sim3Pipeline`), coarse to fine.

Convention: the estimate ``T`` maps A's camera coordinates into B's, p_B = s R p_A + t, in B's
depth units. Two keyframes that see the scene from the same place with the same image, B's
inverse depths being A's divided by ``s`` (B's depths s times A's), align to
T = (R = I, t = 0, scale s). ``Sim3Outcome.target_to_reference`` is S_B->A, the measurement
LSD-SLAM's tryTrackSim3 takes from "tracking B on A's reference" (facts 11.4).

Keyframes are :class:`~lsdflow.pyramid.TrackingReference` objects: A contributes its keypoints
(re-laid out for the Sim(3) pipeline's compute units and lanes, with A's half-central-difference
gradient at each keypoint's pixel for the ESM gradient), B its image pyramid (frame cache) and its
inverse-depth pyramid. The first use of a keyframe with a pipeline caches its keypoints on it.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pyopencl as cl

from ..lie import Sim3
from ..opencl import Runtime
from ..tracker import Sim3Outcome, Sim3Tracker, TrackerSettings, sim3_settings
from ..tracking.pipeline import blocks_per_cu, from_block_layout
from .pipeline import Sim3Keypoints, Sim3Pipeline, Sim3Result, Sim3Target


def half_gradient_at(image: np.ndarray, pixel: np.ndarray) -> np.ndarray:
    """(n, 2) float32 half central differences (facts 3) of ``image`` at pixel indices y*w + x
    (keypoints lie in 1..w-2 x 1..h-2, so every neighbour exists)."""
    img = np.asarray(image, np.float32)
    w = img.shape[1]
    x, y = pixel % w, pixel // w
    half = np.float32(0.5)
    return np.stack([half * (img[y, x + 1] - img[y, x - 1]),
                     half * (img[y + 1, x] - img[y - 1, x])], axis=1).astype(np.float32)


def host_keypoints(reference, level: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xyzd (n,4), iv (n,2), grad (n,2)) of a TrackingReference level, copied to the host."""
    kp = reference.level(level)
    q = reference.rt.queue
    a = np.empty(kp.n_slots * 4, np.float32)
    b = np.empty(kp.n_slots * 2, np.float32)
    cl.enqueue_copy(q, a, kp.xyzd)
    cl.enqueue_copy(q, b, kp.iv, is_blocking=True)
    xyzd = from_block_layout(a, 4, kp.unroll)[:kp.n]
    iv = from_block_layout(b, 2, kp.unroll)[:kp.n]
    # the image is read on the REFERENCE's queue (the thread that built it owns that queue; the
    # pyramid's own queue may be another thread's, and two threads on one queue can deadlock)
    c = reference.cameras[level]
    img = np.empty((c.height, c.width), np.float32)
    cl.enqueue_copy(q, img, reference.pyramid.image[level], is_blocking=True)
    grad = half_gradient_at(img, kp.pixel)
    return xyzd, iv, grad


def sim3_keypoints(reference, pipeline: Sim3Pipeline, level: int) -> Sim3Keypoints:
    """The keypoints of ``reference`` at ``level`` in ``pipeline``'s layout (cached on it)."""
    cache = reference.__dict__.setdefault("_sim3_keypoints", {})
    key = (pipeline.compute_units, pipeline.unroll, level)
    if key not in cache:
        cache[key] = Sim3Keypoints.upload(pipeline.rt.context, level,
                                          *host_keypoints(reference, level),
                                          pipeline.compute_units, pipeline.unroll)
    return cache[key]


def sim3_target(reference, fixed_point: bool, level: int) -> Sim3Target:
    """What the pipeline reads of a TrackingReference as the target at ``level``."""
    return Sim3Target(reference.pyramid.tracking_frame(level, fixed_point),
                      reference.idepth[level], reference.var[level], reference.cameras[level])


class Sim3DeviceEvaluator:
    """The OpenCL Sim(3) core for one (reference keyframe A, target keyframe B) pair."""

    def __init__(self, pipeline: Sim3Pipeline, reference, target):
        self.pipeline = pipeline
        self.reference = reference
        self.target = target
        self._targets: dict[int, Sim3Target] = {}

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray, s: float) -> Sim3Result:
        if level not in self._targets:
            self._targets[level] = sim3_target(self.target, self.pipeline.fixed_point, level)
        return self.pipeline.evaluate(sim3_keypoints(self.reference, self.pipeline, level),
                                      self._targets[level], R, t, s)

    def level_size(self, level: int) -> tuple[int, int]:
        c = self.target.cameras[level]
        return c.width, c.height


class Sim3ReferenceEvaluator:
    """The NumPy reference of the same pass (lsdflow.reference.sim3), on host copies.

    It reproduces the device's banked float32 sums, so the LM loop over it takes the same steps
    as over the device, bit for bit.
    """

    def __init__(self, pipeline: Sim3Pipeline, reference, target):
        from ..reference.sim3 import evaluate

        self._evaluate = evaluate
        self.cu, self.unroll, self.banks = pipeline.compute_units, pipeline.unroll, pipeline.banks
        self.fixed_point = pipeline.fixed_point
        self.reference, self.target = reference, target
        self._levels: dict[int, tuple] = {}

    def _level(self, level: int) -> tuple:
        if level not in self._levels:
            xyzd, iv, grad = host_keypoints(self.reference, level)
            n = len(xyzd)
            slots = self.cu * blocks_per_cu(n, self.cu, self.unroll) * self.unroll

            def pad(a):
                out = np.zeros((slots, a.shape[1]), np.float32)
                out[:n] = a
                return out

            tg = self.target
            frame = (tg.pyramid.host_fixed(level) if self.fixed_point
                     else tg.pyramid.host_image(level))
            idepth = tg.pyramid.to_host(tg.idepth[level], level)
            var = tg.pyramid.to_host(tg.var[level], level)
            self._levels[level] = (pad(xyzd), pad(iv), pad(grad), n, frame, idepth, var)
        return self._levels[level]

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray, s: float) -> Sim3Result:
        xyzd, iv, grad, n, frame, idepth, var = self._level(level)
        sR, t32, Q = Sim3Pipeline.kernel_pose(R, t, s)
        sums, _ = self._evaluate(xyzd, iv, grad, frame, idepth, var, sR, t32, Q,
                                 self.target.cameras[level], self.fixed_point, self.cu,
                                 self.unroll, self.banks)
        return Sim3Result.from_sums(sums.astype(np.float64).sum(axis=0), n)

    def level_size(self, level: int) -> tuple[int, int]:
        c = self.target.cameras[level]
        return c.width, c.height


class FixedScale:
    """An evaluator whose normal equations leave the scale out: the sigma row and column of A
    become (0, .., 0, 1) and b's sigma entry 0, so every LM step has delta_sigma = 0 exactly and
    the scale stays that of the initial estimate (the depth-source mode holds it at 1). The
    information stays the full 7x7 sum."""

    def __init__(self, inner):
        self.inner = inner

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray, s: float) -> Sim3Result:
        res = self.inner.evaluate(level, R, t, s)
        A, b = res.A.copy(), res.b.copy()
        A[6, :] = A[:, 6] = 0.0
        A[6, 6] = 1.0
        b[6] = 0.0
        res.A, res.b = A, b
        return res

    def level_size(self, level: int) -> tuple[int, int]:
        return self.inner.level_size(level)


def pipeline_for(rt: Runtime, params: dict | None = None) -> Sim3Pipeline:
    """One Sim(3) pipeline per runtime and parameter set (built once, then reused)."""
    cache = rt.__dict__.setdefault("_sim3_pipelines", {})
    key = tuple(sorted((params or {}).items()))
    if key not in cache:
        cache[key] = Sim3Pipeline(rt, params)
    return cache[key]


def align_sim3(rt: Runtime, kf_a, kf_b, init: Sim3, max_level: int = 4, min_level: int = 1,
               pipeline: Sim3Pipeline | None = None, settings: TrackerSettings | None = None,
               evaluator: Any = None, fix_scale: bool = False) -> Sim3Outcome:
    """Align keyframe A's points with keyframe B over levels ``max_level`` .. ``min_level``.

    ``kf_a``, ``kf_b``: TrackingReference objects of one runtime; ``init``: the A -> B estimate
    to start from (module docstring for the convention). Returns a
    :class:`~lsdflow.tracker.Sim3Outcome`: the A -> B estimate, the un-normalised 7x7
    information (Hessian) at it, the mean residuals, usage, counts and whether it diverged.
    ``evaluator`` replaces the device pipeline (e.g. a :class:`Sim3ReferenceEvaluator`);
    ``fix_scale`` keeps the scale of ``init`` (:class:`FixedScale`).
    """
    pipe = pipeline or pipeline_for(rt)
    ev = evaluator or Sim3DeviceEvaluator(pipe, kf_a, kf_b)
    if fix_scale:
        ev = FixedScale(ev)
    return Sim3Tracker(settings or sim3_settings(max_level, min_level)).track(ev, init)


def sim3_aligner(rt: Runtime, references, pipeline: Sim3Pipeline | None = None,
                 fix_scale: bool = False):
    """The ``align`` callable of host/constraints.py over :func:`align_sim3`.

    ``references`` maps keyframe ids to TrackingReference objects. The callable
    ``align(ref_id, frame_id, init_frame_to_ref, (coarsest, finest))`` tracks keyframe
    ``frame_id`` on ``ref_id``'s points (A = ref, B = frame here) from the inverse of the given
    frame -> reference estimate and returns the 5-tuple (frame_to_ref Sim3, 7x7 information,
    residual, usage, diverged).
    """
    def align(ref_id, frame_id, init_frame_to_ref: Sim3, levels: tuple[int, int]):
        coarsest, finest = levels
        out = align_sim3(rt, references[ref_id], references[frame_id],
                         init_frame_to_ref.inverse(), max_level=coarsest, min_level=finest,
                         pipeline=pipeline, fix_scale=fix_scale)
        return (out.target_to_reference, out.information, out.residual, out.usage, out.diverged)

    return align
