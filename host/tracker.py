"""SE(3) frame tracking: the Levenberg-Marquardt loop over pyramid levels (facts 4.6-4.7).

The host keeps the control; every residual evaluation is one pass of the tracking core
(:class:`DeviceEvaluator`) or of its NumPy reference (:class:`ReferenceEvaluator`, used by the
benchmark's reference timing and by tests). Both return a :class:`~lsdflow.tracking.pipeline.TrackResult`
holding the error and the normal equations at the evaluated pose, so an accepted step's
evaluation already carries the system for the next iteration (the thesis's core "pre-computes
the linear system in case it is required in the next step").

Loop, per level l = 4 .. 1 (facts 4.6), with T the pose keyframe -> frame:

1. evaluate at T; fewer than 1 % of the level's pixels in bounds -> DIVERGED;
2. E_last = error, lambda = 0;
3. up to maxIts[l] outer iterations (4: 0, 3: 100, 2: 50, 1: 20), each retrying with
   k = 1, 2, ...: solve (A + lambda diag(A)) delta = -b, T_new = exp(delta) T, evaluate (the
   divergence check applies); if E < E_last accept (level converged when E / E_last > 0.999;
   lambda <- 0 if lambda <= 0.2 else lambda / 2), else stop the level if |delta|^2 <= 1e-8,
   or lambda <- 0.2 if lambda == 0 else lambda * 2^k and retry.

Good/bad counts, usage and the per-keypoint good flags (refPixelWasGood, at level 1) come from
the LAST evaluation, which may belong to a rejected step, exactly as in LSD-SLAM.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pyopencl as cl

from . import constants as C
from .lie import SE3
from .tracking.pipeline import TrackingPipeline, TrackResult
from .tracking.types import FLAG_GOOD, FLAG_IN_BOUNDS


class Evaluator(Protocol):
    """One residual pass at a pose, for a (keyframe, frame) pair fixed at construction."""

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray) -> TrackResult: ...

    def good_flags(self, level: int) -> np.ndarray:
        """Per-keypoint good-and-in-bounds of the last evaluation at ``level``, (n,) bool."""
        ...

    def level_size(self, level: int) -> tuple[int, int]: ...


class DeviceEvaluator:
    """The OpenCL tracking core for one keyframe reference and one frame pyramid."""

    def __init__(self, pipeline: TrackingPipeline, reference, frame):
        self.pipeline = pipeline
        self.reference = reference
        self.frame = frame

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray) -> TrackResult:
        return self.pipeline.evaluate(self.reference.level(level),
                                      self.frame.tracking_frame(level, self.pipeline.fixed_point),
                                      self.frame.cameras[level], R, t)

    def good_flags(self, level: int) -> np.ndarray:
        f = self.pipeline.last_flags()
        return (f & (FLAG_IN_BOUNDS | FLAG_GOOD)) == (FLAG_IN_BOUNDS | FLAG_GOOD)

    def level_size(self, level: int) -> tuple[int, int]:
        c = self.frame.cameras[level]
        return c.width, c.height


class ReferenceEvaluator:
    """The NumPy reference of the same pass, on host copies of the keypoints and frame."""

    def __init__(self, keypoints: dict[int, tuple[np.ndarray, np.ndarray]],
                 frames: dict[int, np.ndarray], cameras, fixed_point: bool):
        from .reference.tracking import evaluate as ref_evaluate

        self._evaluate = ref_evaluate
        self.keypoints = keypoints
        self.frames = frames
        self.cameras = cameras
        self.fixed_point = fixed_point
        self._flags: np.ndarray | None = None

    @classmethod
    def from_device(cls, reference, frame, fixed_point: bool) -> "ReferenceEvaluator":
        """Copy a TrackingReference's keypoints and a FramePyramid's levels to the host."""
        from .tracking.pipeline import from_block_layout

        q = reference.rt.queue
        kps, frames = {}, {}
        for l, kp in reference.keypoints.items():
            a = np.empty(kp.n_slots * 4, np.float32)
            b = np.empty(kp.n_slots * 2, np.float32)
            cl.enqueue_copy(q, a, kp.xyzd)
            cl.enqueue_copy(q, b, kp.iv, is_blocking=True)
            kps[l] = (from_block_layout(a, 4, kp.unroll)[:kp.n], from_block_layout(b, 2, kp.unroll)[:kp.n])
            frames[l] = frame.host_fixed(l) if fixed_point else frame.host_image(l)
        return cls(kps, frames, frame.cameras, fixed_point)

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray) -> TrackResult:
        xyzd, iv = self.keypoints[level]
        sums, flags = self._evaluate(xyzd, iv, self.frames[level], R, t, self.cameras[level],
                                     self.fixed_point)
        self._flags = flags
        return TrackResult.from_sums(sums, len(xyzd))

    def good_flags(self, level: int) -> np.ndarray:
        return (self._flags & (FLAG_IN_BOUNDS | FLAG_GOOD)) == (FLAG_IN_BOUNDS | FLAG_GOOD)

    def level_size(self, level: int) -> tuple[int, int]:
        c = self.cameras[level]
        return c.width, c.height


@dataclass(frozen=True)
class TrackerSettings:
    """LM settings (facts 1.2), per level 0..4."""

    max_its: tuple[int, ...] = C.MAX_ITS_PER_LEVEL
    lambda_initial: float = C.LAMBDA_INITIAL
    lambda_success_fac: float = C.LAMBDA_SUCCESS_FAC
    lambda_fail_fac: float = C.LAMBDA_FAIL_FAC
    step_size_min: float = C.STEP_SIZE_MIN
    convergence_eps: float = C.CONVERGENCE_EPS
    min_level: int = C.SE3_TRACKING_MIN_LEVEL
    max_level: int = C.SE3_TRACKING_MAX_LEVEL - 1


@dataclass
class TrackOutcome:
    """Result of tracking one frame against one keyframe."""

    T: SE3                      #: keyframe -> frame
    diverged: bool
    good: bool                  #: trackingWasGood (facts 4.6 step 5)
    good_count: int
    bad_count: int
    n_in: int
    usage: float                #: pointUsage of the last evaluation
    last_residual: float        #: weighted error of the last accepted step (0 if none)
    iterations: dict[int, int] = field(default_factory=dict)   #: accepted+rejected outer its per level
    evaluations: dict[int, int] = field(default_factory=dict)  #: core passes per level
    good_flags: np.ndarray | None = None  #: level-1 refPixelWasGood per keypoint of that level
    time_ms: float = 0.0

    @property
    def frame_to_keyframe(self) -> SE3:
        return self.T.inverse()

    @property
    def initial_tracked_residual(self) -> float:
        """lastResidual / pointUsage: feeds the stereo variance (facts 4.6, 7.6)."""
        return self.last_residual / self.usage if self.usage > 0 else self.last_residual


class SE3Tracker:
    def __init__(self, settings: TrackerSettings | None = None):
        self.s = settings or TrackerSettings()

    def track(self, ev: Evaluator, T_init: SE3) -> TrackOutcome:
        s = self.s
        t0 = time.perf_counter()
        T = T_init
        last_residual = 0.0
        iterations: dict[int, int] = {}
        evaluations: dict[int, int] = {}
        res: TrackResult | None = None

        def run(level: int, T_: SE3) -> TrackResult:
            evaluations[level] = evaluations.get(level, 0) + 1
            return ev.evaluate(level, T_.R, T_.t)

        def diverged_at(level: int, r: TrackResult) -> bool:
            w, h = ev.level_size(level)
            return not (r.n_in >= C.MIN_GOODPERALL_PIXEL_ABSMIN * w * h) or not np.isfinite(r.error)

        for level in range(s.max_level, s.min_level - 1, -1):
            res = run(level, T)
            if diverged_at(level, res):
                return self._lost(T_init, res, iterations, evaluations, t0)
            current = res
            e_last = current.error
            lam = s.lambda_initial
            its = 0
            done = False
            for _ in range(s.max_its[level]):
                its += 1
                k = 0
                while True:
                    k += 1
                    H = current.A.copy()
                    H[np.diag_indices(6)] *= 1.0 + lam
                    try:
                        delta = np.linalg.solve(H, -current.b)
                    except np.linalg.LinAlgError:
                        delta = np.full(6, np.nan)
                    if not np.all(np.isfinite(delta)):
                        return self._lost(T_init, current, iterations, evaluations, t0)
                    T_new = SE3.exp(delta) @ T
                    res = run(level, T_new)
                    if diverged_at(level, res):
                        return self._lost(T_init, res, iterations, evaluations, t0)
                    if res.error < e_last:
                        T = T_new
                        current = res
                        if res.error / e_last > s.convergence_eps:
                            done = True
                        e_last = res.error
                        last_residual = e_last
                        lam = 0.0 if lam <= 0.2 else lam * s.lambda_success_fac
                        break
                    if float(delta @ delta) <= s.step_size_min:
                        done = True
                        break
                    lam = 0.2 if lam == 0 else lam * s.lambda_fail_fac ** k
                if done:
                    break
            iterations[level] = its

        w1, h1 = ev.level_size(s.min_level)
        good = (res.good / (w1 * h1) > C.MIN_GOODPERALL_PIXEL
                and res.good / max(res.good + res.bad, 1) > C.MIN_GOODPERGOODBAD_PIXEL)
        return TrackOutcome(T=T, diverged=False, good=bool(good), good_count=res.good,
                            bad_count=res.bad, n_in=res.n_in, usage=res.usage,
                            last_residual=last_residual, iterations=iterations,
                            evaluations=evaluations, good_flags=ev.good_flags(s.min_level),
                            time_ms=(time.perf_counter() - t0) * 1e3)

    @staticmethod
    def _lost(T_init: SE3, res: TrackResult, iterations, evaluations, t0) -> TrackOutcome:
        return TrackOutcome(T=T_init, diverged=True, good=False, good_count=res.good,
                            bad_count=res.bad, n_in=res.n_in, usage=res.usage, last_residual=0.0,
                            iterations=iterations, evaluations=evaluations, good_flags=None,
                            time_ms=(time.perf_counter() - t0) * 1e3)
