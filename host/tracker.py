"""Direct alignment: ONE Levenberg-Marquardt loop over pyramid levels (facts 4.6-4.7, 5) for
SE(3) frame tracking (:class:`SE3Tracker`) and Sim(3) keyframe-to-keyframe alignment
(:class:`Sim3Tracker`); :func:`levenberg_marquardt` is parameterised by the group
(:class:`LMGroup`: tangent dimension, exp applied on the left, divergence rules) and the settings.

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

Brightness model (beyond LSD-SLAM, ``TrackerSettings.affine``, :func:`affine_settings`;
docs/photometric.md): the frame's gain a (and, in the gain-offset mode, offset b) against the
keyframe enter the residual, r = (a I_kf + b) - I_frame. They alternate with the pose: at the
start of every level, after step 1, (a, b) is re-fitted in closed form from that evaluation's
sums (host/tracking/affine.py) and the pose evaluated again with it; the new model is kept only
if the error drops. The LM iterations then run with (a, b) fixed. Off (the default here), (a, b)
stays (1, 0) and every pass is LSD-SLAM's, bit for bit.

Sim(3) differs only in its data (facts 5): 7 tangent entries (v, w, sigma), the Sim(3) core's
normal equations normalised by the photometric plus depth residual count, up to 5, 20, 50, 100,
100 iterations on levels 0..4 (no level-4 override), divergence below 0.5 % of the level's pixels
or 10 points, and a step with delta.delta outside [0, 1) diverges. The caller picks the levels
(the constraint search runs 4..3, then 2, then 1: host/sim3/align.py).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np
import pyopencl as cl

from . import constants as C
from .lie import SE3, Sim3
from .tracking.affine import IDENTITY, AffineSettings, change, fit_affine
from .tracking.pipeline import TrackingPipeline, TrackResult
from .tracking.types import FLAG_GOOD, FLAG_IN_BOUNDS


class Evaluator(Protocol):
    """One residual pass at a pose (and brightness model (a, b), host/tracking/affine.py), for a
    (keyframe, frame) pair fixed at construction."""

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray,
                 affine: tuple[float, float] = IDENTITY) -> TrackResult: ...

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

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray,
                 affine: tuple[float, float] = IDENTITY) -> TrackResult:
        return self.pipeline.evaluate(self.reference.level(level),
                                      self.frame.tracking_frame(level, self.pipeline.fixed_point),
                                      self.frame.cameras[level], R, t, affine)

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

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray,
                 affine: tuple[float, float] = IDENTITY) -> TrackResult:
        xyzd, iv = self.keypoints[level]
        sums, flags = self._evaluate(xyzd, iv, self.frames[level], R, t, self.cameras[level],
                                     self.fixed_point, affine)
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
    #: the affine brightness model (module docstring; beyond LSD-SLAM): off keeps (a, b) = (1, 0)
    affine: bool = False
    affine_fit: AffineSettings = AffineSettings()


def affine_settings(mode, base: TrackerSettings | None = None) -> TrackerSettings:
    """``base`` (default settings) with the brightness model ``mode``: ``"off"`` / False,
    ``"gain"``, ``"gain-offset"`` / True (host/tracking/affine.py MODES)."""
    from dataclasses import replace

    from .tracking.affine import MODES

    mode = {False: "off", True: "gain-offset"}.get(mode, mode)
    if mode not in MODES:
        raise ValueError(f"affine mode must be one of {', '.join(MODES)}, not {mode!r}")
    base = base or TrackerSettings()
    return replace(base, affine=mode != "off",
                   affine_fit=replace(base.affine_fit, offset=mode == "gain-offset"))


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
    #: the frame's brightness against the keyframe, I_frame ~ a I_kf + b ((1, 0) when off)
    affine: tuple[float, float] = IDENTITY

    @property
    def frame_to_keyframe(self) -> SE3:
        return self.T.inverse()

    @property
    def initial_tracked_residual(self) -> float:
        """lastResidual / pointUsage: feeds the stereo variance (facts 4.6, 7.6)."""
        return self.last_residual / self.usage if self.usage > 0 else self.last_residual


@dataclass(frozen=True)
class LMGroup:
    """What the LM loop needs to know of the group it optimises over (SE(3) or Sim(3)).

    ``exp`` maps a tangent step of ``dim`` entries to a group element; the loop applies it on the
    LEFT, T <- exp(delta) T (facts, notation). An evaluation diverges when fewer than
    ``min_in_fraction`` of the level's pixels (or fewer than ``min_in_abs`` points) are in
    bounds, or its error is not finite. ``max_step_sq``: a step with delta.delta not in
    [0, max_step_sq) diverges (Sim(3), facts 5); None: only a non-finite step does (SE(3)).
    """

    name: str
    dim: int
    exp: Callable[[np.ndarray], Any]
    min_in_fraction: float
    min_in_abs: int = 0
    max_step_sq: float | None = None


SE3_GROUP = LMGroup("SE3", 6, SE3.exp, C.MIN_GOODPERALL_PIXEL_ABSMIN)


@dataclass
class LMRun:
    """What one run of :func:`levenberg_marquardt` leaves: the estimate, the evaluation at it
    (``current``), the last evaluation of all (``last``, maybe a rejected step's) and counters."""

    T: Any
    diverged: bool
    current: Any
    last: Any
    last_residual: float
    last_accepted: bool
    iterations: dict[int, int]
    evaluations: dict[int, int]


def levenberg_marquardt(evaluate: Callable[[int, Any], Any], level_size: Callable[[int], tuple],
                        T_init: Any, s: TrackerSettings, group: LMGroup,
                        refine: Callable[[int, Any, Any, Callable], Any] | None = None) -> LMRun:
    """The LM loop over levels ``s.max_level`` .. ``s.min_level`` (facts 4.6, shared by the SE(3)
    frame tracker and the Sim(3) keyframe aligner, facts 5): ONE implementation for both groups.

    ``evaluate(level, T)`` returns an object with ``A``, ``b`` (normalised normal equations),
    ``error`` and ``n_in``; the step solves (A + lambda diag(A)) delta = -b and T_new =
    group.exp(delta) T. On divergence the run stops with ``diverged`` and T = T_init.
    ``refine(level, T, current, run)``: called once per level after step 1 (the brightness
    model's re-fit, which may change what ``evaluate`` computes); it returns the evaluation to
    go on from (``current`` or one it made with ``run(level, T)``, which counts it).
    """
    T = T_init
    last_residual = 0.0
    last_accepted = False
    iterations: dict[int, int] = {}
    evaluations: dict[int, int] = {}
    res = current = None

    def run(level: int, T_: Any):
        evaluations[level] = evaluations.get(level, 0) + 1
        return evaluate(level, T_)

    def diverged_at(level: int, r) -> bool:
        w, h = level_size(level)
        return (not (r.n_in >= group.min_in_fraction * w * h) or r.n_in < group.min_in_abs
                or not np.isfinite(r.error))

    def lost(r) -> LMRun:
        return LMRun(T_init, True, current, r, 0.0, False, iterations, evaluations)

    for level in range(s.max_level, s.min_level - 1, -1):
        res = run(level, T)
        if diverged_at(level, res):
            return lost(res)
        current = res
        if refine is not None:
            current = refine(level, T, current, run)
            res = current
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
                H[np.diag_indices(group.dim)] *= 1.0 + lam
                try:
                    delta = np.linalg.solve(H, -current.b)
                except np.linalg.LinAlgError:
                    delta = np.full(group.dim, np.nan)
                if not np.all(np.isfinite(delta)):
                    return lost(current)
                if group.max_step_sq is not None and not (float(delta @ delta) < group.max_step_sq):
                    return lost(current)
                T_new = group.exp(delta) @ T
                res = run(level, T_new)
                if diverged_at(level, res):
                    return lost(res)
                if res.error < e_last:
                    T = T_new
                    current = res
                    last_accepted = True
                    if res.error / e_last > s.convergence_eps:
                        done = True
                    e_last = res.error
                    last_residual = e_last
                    lam = 0.0 if lam <= 0.2 else lam * s.lambda_success_fac
                    break
                last_accepted = False
                if float(delta @ delta) <= s.step_size_min:
                    done = True
                    break
                lam = 0.2 if lam == 0 else lam * s.lambda_fail_fac ** k
            if done:
                break
        iterations[level] = its
    return LMRun(T, False, current, res, last_residual, last_accepted, iterations, evaluations)


class SE3Tracker:
    """Frame tracking: :func:`levenberg_marquardt` over SE(3) on the tracking core."""

    def __init__(self, settings: TrackerSettings | None = None):
        self.s = settings or TrackerSettings()

    def track(self, ev: Evaluator, T_init: SE3,
              affine: tuple[float, float] = IDENTITY) -> TrackOutcome:
        """Track from ``T_init`` (keyframe -> frame); with ``settings.affine`` the brightness
        model starts from ``affine`` (e.g. the previous frame's on this keyframe)."""
        t0 = time.perf_counter()
        if not self.s.affine:
            run = levenberg_marquardt(lambda level, T: ev.evaluate(level, T.R, T.t),
                                      ev.level_size, T_init, self.s, SE3_GROUP)
            ab = IDENTITY
        else:
            state = [tuple(map(float, affine))]
            fit_s = self.s.affine_fit

            def refine(level, T, current, run_):
                for _ in range(fit_s.refits_per_level):
                    ab_new = fit_affine(current.sums, fit_s)
                    if ab_new is None or change(state[0], ab_new) < fit_s.min_change:
                        break
                    old, state[0] = state[0], ab_new
                    res = run_(level, T)
                    if not (res.error < current.error and res.n_in == current.n_in):
                        state[0] = old      # keep the model that fits better
                        break
                    current = res
                return current

            run = levenberg_marquardt(lambda level, T: ev.evaluate(level, T.R, T.t, state[0]),
                                      ev.level_size, T_init, self.s, SE3_GROUP, refine)
            ab = state[0]
        res = run.last
        if run.diverged:
            return TrackOutcome(T=T_init, diverged=True, good=False, good_count=res.good,
                                bad_count=res.bad, n_in=res.n_in, usage=res.usage,
                                last_residual=0.0, iterations=run.iterations,
                                evaluations=run.evaluations, good_flags=None,
                                time_ms=(time.perf_counter() - t0) * 1e3,
                                affine=tuple(map(float, affine)))
        w1, h1 = ev.level_size(self.s.min_level)
        good = (res.good / (w1 * h1) > C.MIN_GOODPERALL_PIXEL
                and res.good / max(res.good + res.bad, 1) > C.MIN_GOODPERGOODBAD_PIXEL)
        return TrackOutcome(T=run.T, diverged=False, good=bool(good), good_count=res.good,
                            bad_count=res.bad, n_in=res.n_in, usage=res.usage,
                            last_residual=run.last_residual, iterations=run.iterations,
                            evaluations=run.evaluations, good_flags=ev.good_flags(self.s.min_level),
                            time_ms=(time.perf_counter() - t0) * 1e3, affine=ab)


# ---------------------------------------------------------------------------------- Sim(3) ----
#: Sim(3) LM iterations per level 0..4 (facts 1.2, 5): the frame tracker's level-4 override to 0
#: does not apply to the constraint tracker
SIM3_MAX_ITS_PER_LEVEL = C.SIM3_MAX_ITS_PER_LEVEL
#: Sim(3) divergence (facts 5): fewer than 0.5 % of the level's pixels or fewer than 10 points in
#: bounds, or a step with delta.delta not in [0, 1)
SIM3_GROUP = LMGroup("Sim3", 7, Sim3.exp, 0.5 * C.MIN_GOODPERALL_PIXEL_ABSMIN, 10, 1.0)


def sim3_settings(max_level: int = C.SE3_TRACKING_MAX_LEVEL - 1,
                  min_level: int = C.SE3_TRACKING_MIN_LEVEL) -> TrackerSettings:
    """The Sim(3) LM settings over levels max_level .. min_level (facts 1.2; SIM3TRACKING levels
    equal the SE3 ones, 4 .. 1; the constraint search runs 4..3, 2, 1 in turn, facts 11.4)."""
    return TrackerSettings(max_its=SIM3_MAX_ITS_PER_LEVEL, min_level=min_level,
                           max_level=max_level)


class Sim3Evaluator(Protocol):
    """One Sim(3) residual pass at an estimate (R, t, s), reference -> target keyframe."""

    def evaluate(self, level: int, R: np.ndarray, t: np.ndarray, s: float): ...

    def level_size(self, level: int) -> tuple[int, int]: ...


@dataclass
class Sim3Outcome:
    """Result of aligning a reference keyframe's points with a target keyframe (facts 5)."""

    T: Sim3                      #: reference -> target (p_target = s R p_ref + t)
    diverged: bool
    information: np.ndarray      #: un-normalised 7x7 sum(W J J^T) at T, final level (0 if diverged)
    residual: float              #: (sum W_p r_p^2 + sum W_d r_d^2) / (n_p + n_d) at T
    mean_photometric: float      #: sum W_p r_p^2 / n_p at T
    mean_depth: float            #: sum W_d r_d^2 / n_d at T
    usage: float                 #: pointUsage of the last evaluation
    good_count: int
    bad_count: int
    n_in: int                    #: photometric residuals (points in bounds) of the last evaluation
    n_depth: int                 #: depth residuals of the last evaluation
    iterations: dict[int, int] = field(default_factory=dict)
    evaluations: dict[int, int] = field(default_factory=dict)
    time_ms: float = 0.0

    @property
    def target_to_reference(self) -> Sim3:
        """S_target->reference, the direction LSD-SLAM's tracker returns (facts 5)."""
        return self.T.inverse()


class Sim3Tracker:
    """Keyframe-to-keyframe alignment: :func:`levenberg_marquardt` over Sim(3) on the Sim(3) core
    (host/sim3/), the same loop as :class:`SE3Tracker`."""

    def __init__(self, settings: TrackerSettings | None = None):
        self.s = settings or sim3_settings()

    def track(self, ev: Sim3Evaluator, T_init: Sim3) -> Sim3Outcome:
        t0 = time.perf_counter()
        run = levenberg_marquardt(lambda level, T: ev.evaluate(level, T.R, T.t, T.s),
                                  ev.level_size, T_init, self.s, SIM3_GROUP)
        last, cur = run.last, run.current
        diverged = run.diverged or not (run.T.s > 0 and np.isfinite(run.T.s))
        info = np.zeros((7, 7)) if diverged or cur is None else cur.information.copy()
        ok = not diverged and cur is not None
        return Sim3Outcome(T=T_init if diverged else run.T, diverged=diverged, information=info,
                           residual=cur.error if ok else float("inf"),
                           mean_photometric=cur.mean_photometric if ok else float("inf"),
                           mean_depth=cur.mean_depth if ok else float("inf"),
                           usage=last.usage, good_count=last.good, bad_count=last.bad,
                           n_in=last.n_in, n_depth=last.n_depth, iterations=run.iterations,
                           evaluations=run.evaluations, time_ms=(time.perf_counter() - t0) * 1e3)
