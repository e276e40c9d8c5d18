"""Constraint search and loop closure between keyframes (facts §11), as pure functions.

The pieces, in the order LSD-SLAM's ``findConstraintsForNewKeyFrames`` runs them for a newly
finished keyframe (:func:`find_constraints` runs them all):

1. **Candidates** (§11.2, :func:`find_candidates`): keyframes whose camera centre is within
   ``distance_th`` of the new one's, measured in units of the scene depth (distance times mean
   inverse depth / scale), and whose optical axis is within ``angle_th`` of half the field of view
   (:func:`euclidean_overlap`); plus appearance matches and their graph neighbours (LSD-SLAM's
   optional FAB-MAP, here any callable, e.g. :class:`ThumbnailIndex`); minus the graph neighbours
   of the new keyframe, itself, its parent and the first ``INITIALIZATION_PHASE_COUNT``
   keyframes.
2. **Close versus far** (§11.3, :func:`split_close_far`): close = both SE(3) trackings good and
   their rotations consistent (an optional callable; without one every candidate counts as
   close); far = the appearance match or a candidate at least 4 edges from the new keyframe's
   parent. Earlier failures with the same initial estimate are skipped (:class:`FailureMemory`);
   at most 10 close (fewest mutual neighbours kept) and 5 far (seeded random) are tested.
3. **The test** (§11.4, :func:`test_constraint`): Sim(3) alignment in both directions, coarse to
   fine (levels 4-3, then 2, then 1), each stage gated by the reciprocal consistency
   ``Δ^T Σ^-1 Δ`` (:func:`reciprocal_consistency`) against 3000, 4000, 6000 × strictness; the last
   stage yields the two edges.
4. **The parent edge** (§11.5, :func:`parent_edges`): the parent is tested with strictness 100;
   if that fails, one fallback edge from the current poses with a fixed information matrix.

The Sim(3) aligner is a callable so the real pipeline can be plugged in later and a fake in
tests::

    align(ref_id, frame_id, init_frame_to_ref: Sim3, levels: tuple[int, int]) -> AlignResult

It tracks keyframe ``frame_id`` on ``ref_id``'s reference from the initial estimate
``init_frame_to_ref`` (frame camera -> reference camera, p -> s R p + t), over pyramid levels
``levels = (coarsest, finest)`` inclusive, and returns the frame-to-reference Sim(3), its 7x7
information (the un-normalised Hessian, facts §5, lsdflow tangent order (υ, ω, σ)), the mean
residual, the point usage and whether it diverged. A plain tuple ``(Sim3, information,
residual, usage)`` or ``(…, diverged)`` is accepted too.

Edges come out as :class:`EdgeProposal` values whose fields are the arguments of
:meth:`lsdflow.posegraph.PoseGraph.add_edge` (:meth:`EdgeProposal.add_to`): ``measurement`` is
``T_a^-1 T_b`` for camera-to-world poses T (b's camera into a's), e.g. the first edge of a test
(a = new keyframe A, b = candidate B) carries S_B->A from tracking B on A's reference.

No thresholds on the alignment's residual or usage are applied here: LSD-SLAM's constraint test
has none (§11.4); the aligner's own divergence rule (§5: too few points, a bad step, scale <= 0)
arrives as ``diverged``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping, Optional, Sequence

import numpy as np

from . import constants as C
from .lie import SE3, Sim3, so3_exp
from .posegraph import HUBER_CONSTRAINT, HUBER_PARENT_FALLBACK, LOOPCLOSURE_STRICTNESS

KeyframeId = int

# --------------------------------------------------------------------------------------------
# Constants of the facts sheet
# --------------------------------------------------------------------------------------------
#: maxLoopClosureCandidates: most close candidates tested per keyframe (§0, §11.3).
MAX_LOOP_CLOSURE_CANDIDATES = 10
#: Most far candidates tested: max(5, (10 + 1) / 2) = 5 (§11.3).
MAX_FAR_CANDIDATES = max(5, (MAX_LOOP_CLOSURE_CANDIDATES + 1) // 2)
#: The parent's test uses this strictness instead of loopclosureStrictness (§11.4, §11.5).
PARENT_STRICTNESS = 100.0
#: Candidate-distance threshold at closeness 1: 15 / KFDistWeight^2 (= 15/9 with ROS, §11.2).
CANDIDATE_DISTANCE_TH = 15.0 / C.KF_DIST_WEIGHT**2
#: Stages of the test: (coarsest level, finest level) and the consistency bound / strictness.
TEST_STAGES: tuple[tuple[tuple[int, int], float], ...] = (
    ((4, 3), 3000.0),
    ((2, 2), 4000.0),
    ((1, 1), 6000.0),
)
#: Candidates at least this many unit-weight edges from the new keyframe's parent are "far".
FAR_GRAPH_DISTANCE = 4
#: Close test: |log(R_f2c R_c2f)| must stay below this (radians, §11.3).
CLOSE_ROTATION_CONSISTENCY = 0.09
#: Close test: rotation disturbance exp((0.05, 0, 0)) of both SE(3) trackings' initial estimates.
CLOSE_DISTURBANCE = np.array([0.05, 0.0, 0.0])
#: A close candidate is skipped if a stored failure has |log(f2c · stored c2f)| below this.
FAILED_CLOSE_TOLERANCE = 0.1
#: A far candidate is skipped if a stored failed initial estimate has |log| below this.
FAILED_FAR_TOLERANCE = 0.2
#: Sophus' double epsilon: a tracked scale outside [1e-10, 1e10] fails (§11.4).
SCALE_EPSILON = 1e-10
#: What a failed tryTrackSim3 returns as its consistency (§11.4).
FAILED_CONSISTENCY = 1e20
#: Fixed information of the parent fallback edge, (υ, ω, σ) order, times 1e9 / 25 (§11.5).
PARENT_FALLBACK_INFORMATION = np.array([
    [0.8098, -0.1507, -0.0557, 0.1211, 0.7657, 0.0120, 0.0],
    [-0.1507, 2.1724, -0.1103, -1.9279, -0.1182, 0.1943, 0.0],
    [-0.0557, -0.1103, 0.2643, -0.0021, -0.0657, -0.0028, 0.0304],
    [0.1211, -1.9279, -0.0021, 2.3110, 0.1039, -0.0934, 0.0005],
    [0.7657, -0.1182, -0.0657, 0.1039, 1.0545, 0.0743, -0.0028],
    [0.0120, 0.1943, -0.0028, -0.0934, 0.0743, 0.4511, 0.0],
    [0.0, 0.0, 0.0304, 0.0005, -0.0028, 0.0, 0.0228],
]) * (1e9 / 25.0)
PARENT_FALLBACK_INFORMATION.flags.writeable = False


# --------------------------------------------------------------------------------------------
# Plain data
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class KeyframeView:
    """What the search needs of one keyframe in the graph.

    ``index`` is its position in the list of finished keyframes (LSD-SLAM's idxInKeyframes);
    ``camera`` anything with ``width, height, fx, fy`` (an :class:`lsdflow.camera.Camera`) at
    level 0; ``mean_idepth`` its depth map's mean inverse depth in its own scale.
    """

    id: KeyframeId
    index: int
    cam_to_world: Sim3
    mean_idepth: float
    camera: object
    parent: Optional[KeyframeId] = None

    @classmethod
    def from_keyframe(cls, kf, index: int, camera, parent: Optional[KeyframeId] = None
                      ) -> "KeyframeView":
        """The view of an :class:`lsdflow.keyframes.Keyframe` (``id``, ``pose``, ``idepth``)."""
        return cls(int(kf.id), int(index), kf.pose, mean_inverse_depth(kf.idepth), camera, parent)

    @property
    def fov(self) -> tuple[float, float]:
        """(fov_x, fov_y) = 2 atan(w / (2 f)) per axis (§11.2)."""
        c = self.camera
        return (2.0 * math.atan(c.width / (2.0 * c.fx)), 2.0 * math.atan(c.height / (2.0 * c.fy)))


def mean_inverse_depth(idepth: np.ndarray) -> float:
    """LSD-SLAM's meanIdepth (§8.9): the mean of the estimates with ρ >= -0.05 (NaN = none in
    lsdflow's host arrays). ValueError if there is none."""
    rho = np.asarray(idepth, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        written = rho[np.isfinite(rho) & (rho >= -0.05)]
    if written.size == 0:
        raise ValueError("the keyframe has no inverse-depth estimate (no mean inverse depth)")
    return float(written.mean())


@dataclass(frozen=True)
class AlignResult:
    """One Sim(3) alignment: ``frame_to_ref`` and its 7x7 ``information`` (lsdflow order)."""

    frame_to_ref: Sim3
    information: np.ndarray
    residual: float = math.nan
    usage: float = math.nan
    diverged: bool = False

    @classmethod
    def coerce(cls, value) -> "AlignResult":
        """An AlignResult from itself or from a tuple (Sim3, information, residual, usage[,
        diverged])."""
        if isinstance(value, cls):
            return value
        if isinstance(value, tuple) and len(value) in (4, 5):
            return cls(value[0], np.asarray(value[1], dtype=np.float64), float(value[2]),
                       float(value[3]), bool(value[4]) if len(value) == 5 else False)
        raise TypeError(f"align must return an AlignResult or a 4/5-tuple, got {value!r}")


Aligner = Callable[[KeyframeId, KeyframeId, Sim3, tuple[int, int]], object]
#: ``track_se3(ref_id, frame_id, ref_to_frame_init: SE3) -> (ref_to_frame: SE3, good: bool)``,
#: LSD-SLAM's level-4 permaref tracking (§4.8) used by the close test.
SE3Tracker = Callable[[KeyframeId, KeyframeId, SE3], tuple[SE3, bool]]


@dataclass(frozen=True)
class EdgeProposal:
    """An edge for :meth:`lsdflow.posegraph.PoseGraph.add_edge`: ``measurement = T_a^-1 T_b``."""

    a: KeyframeId
    b: KeyframeId
    measurement: Sim3
    information: np.ndarray
    kind: str
    residual: float = math.nan
    usage: float = math.nan
    huber: Optional[float] = HUBER_CONSTRAINT
    consistency: float = math.nan     #: the reciprocal consistency that admitted it

    def add_to(self, graph) -> object:
        """Add this edge to a PoseGraph (returns the graph's Edge)."""
        return graph.add_edge(self.a, self.b, self.measurement, self.information, kind=self.kind,
                              residual=self.residual, usage=self.usage, huber=self.huber)


@dataclass(frozen=True)
class ConstraintTest:
    """Outcome of :func:`test_constraint` for keyframes A (new) and B (candidate)."""

    a: KeyframeId
    b: KeyframeId
    accepted: bool
    stage: int                        #: index into TEST_STAGES of the last stage run
    consistency: float                #: the last stage's reciprocal consistency
    b_to_a: Sim3                      #: the estimates after the last stage run
    a_to_b: Sim3
    edges: tuple[EdgeProposal, ...] = ()


@dataclass
class SearchResult:
    """What :func:`find_constraints` did for one new keyframe (for stats.json)."""

    new_id: KeyframeId
    candidates: list[KeyframeId] = field(default_factory=list)
    close: list[KeyframeId] = field(default_factory=list)
    far: list[KeyframeId] = field(default_factory=list)
    tests: list[ConstraintTest] = field(default_factory=list)
    edges: list[EdgeProposal] = field(default_factory=list)
    parent_fallback: bool = False

    @property
    def tried(self) -> int:
        return len(self.tests)

    @property
    def accepted(self) -> int:
        return sum(1 for t in self.tests if t.accepted)


# --------------------------------------------------------------------------------------------
# Appearance: a global thumbnail descriptor for far loops (in place of LSD-SLAM's FAB-MAP, §11.2)
# --------------------------------------------------------------------------------------------
#: Thumbnail size (width, height) the keyframe image is area-averaged to.
THUMBNAIL_SIZE = (32, 24)
#: Gaussian blur of the thumbnail (sigma in thumbnail pixels), against aliasing and small shifts.
THUMBNAIL_BLUR_SIGMA = 1.0
#: Smallest normalised cross-correlation accepted as an appearance match (see ThumbnailIndex).
THUMBNAIL_MIN_SCORE = 0.7


def thumbnail_descriptor(image: np.ndarray, size: tuple[int, int] = THUMBNAIL_SIZE,
                         blur_sigma: float = THUMBNAIL_BLUR_SIGMA) -> np.ndarray:
    """The image area-averaged to ``size`` (OpenCV INTER_AREA), blurred, zero-mean and unit-norm
    (float64 vector): the dot product of two is their normalised cross-correlation, invariant to
    an affine change of brightness."""
    import cv2

    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2 or min(img.shape) < 2:
        raise ValueError(f"a grey image (h, w) is needed, got shape {img.shape}")
    t = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    if blur_sigma > 0:
        t = cv2.GaussianBlur(t, (0, 0), blur_sigma)
    v = t.astype(np.float64).ravel()
    v -= v.mean()
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


class ThumbnailIndex:
    """Appearance-based place recognition for far loop candidates: keyframe thumbnails compared by
    normalised cross-correlation (:func:`thumbnail_descriptor`).

    LSD-SLAM's optional FAB-MAP (§11.2) needs a trained vocabulary; this is the honest small
    replacement the issue allows. Its match only nominates a *far candidate*: the Sim(3) test with
    the reciprocal check (§11.4) still decides, so a false match costs one test, not a wrong edge.

    Measured (lsdflow.synth room, seed 0, 640x480): 24 keyframes every 0.25 m around a 6 m
    rectangular loop (camera looking into the room, yaw 0 or +-20 degrees by side); 24 queries
    half-way between keyframes, disturbed by N(0, 5 cm) in x, y, z and N(0, 3 degrees) in yaw.
    Top-1 match within 0.3 m and 15 degrees: 22 of 24 (the two misses at corners, where the yaw
    jumps by 20 degrees). Best correct score: median 0.89; best score of a keyframe more than 1 m
    away: median 0.32, max 0.586. At the default ``min_score`` 0.7: 16 of 24 queries matched,
    all correctly, none falsely (0.6 would give 19 of 24 with a margin of only 0.014).
    """

    def __init__(self, min_score: float = THUMBNAIL_MIN_SCORE,
                 size: tuple[int, int] = THUMBNAIL_SIZE,
                 blur_sigma: float = THUMBNAIL_BLUR_SIGMA) -> None:
        self.min_score = float(min_score)
        self.size = size
        self.blur_sigma = blur_sigma
        self._ids: list[KeyframeId] = []
        self._rows: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._ids)

    def descriptor(self, image: np.ndarray) -> np.ndarray:
        return thumbnail_descriptor(image, self.size, self.blur_sigma)

    def add(self, kf_id: KeyframeId, image: np.ndarray) -> None:
        """Index a keyframe's grey image (ids must be new)."""
        if kf_id in self._ids:
            raise ValueError(f"keyframe {kf_id} is already in the appearance index")
        self._ids.append(kf_id)
        self._rows.append(self.descriptor(image))

    def scores(self, image: np.ndarray) -> dict[KeyframeId, float]:
        """NCC of the image with every indexed keyframe."""
        if not self._ids:
            return {}
        s = np.stack(self._rows) @ self.descriptor(image)
        return {k: float(v) for k, v in zip(self._ids, s)}

    def best_match(self, image: np.ndarray, exclude: Iterable[KeyframeId] = (),
                   min_score: Optional[float] = None) -> Optional[tuple[KeyframeId, float]]:
        """The best-scoring keyframe not in ``exclude`` with score >= ``min_score`` (default: the
        index's), as (id, score); ties go to the lower id. None if there is none."""
        bound = self.min_score if min_score is None else float(min_score)
        skip = set(exclude)
        best = None
        for k, v in sorted(self.scores(image).items()):
            if k in skip or v < bound:
                continue
            if best is None or v > best[1]:
                best = (k, v)
        return best


# --------------------------------------------------------------------------------------------
# §11.2 candidates
# --------------------------------------------------------------------------------------------
def euclidean_overlap(new: KeyframeView, others: Iterable[KeyframeView], distance_th: float,
                      angle_th: float, check_both_scales: bool) -> list[KeyframeId]:
    """Keyframes near ``new`` in position and viewing direction (findEuclideanOverlapFrames).

    * distance: ``|Δposition · f|² <= distance_th`` with ``f = other.mean_idepth / other.scale``,
      with ``check_both_scales`` the smaller of that and ``new.mean_idepth / new.scale``;
    * angle: the optical axes' (3rd rotation column) dot product ``>= cos(angle_th · ½ (fov_x +
      fov_y))`` with new's field of view.
    Ids in the order of ``others``; ``new`` itself is not excluded here.
    """
    fov_x, fov_y = new.fov
    cos_th = math.cos(angle_th * 0.5 * (fov_x + fov_y))
    pos = new.cam_to_world.t
    axis = new.cam_to_world.R[:, 2]
    own_fac = new.mean_idepth / new.cam_to_world.s
    out = []
    for o in others:
        fac = o.mean_idepth / o.cam_to_world.s
        if check_both_scales and own_fac < fac:
            fac = own_fac
        d = (pos - o.cam_to_world.t) * fac
        if float(d @ d) > distance_th:
            continue
        if float(o.cam_to_world.R[:, 2] @ axis) < cos_th:
            continue
        out.append(o.id)
    return out


def find_candidates(new: KeyframeView, keyframes: Mapping[KeyframeId, KeyframeView],
                    adjacency: Mapping[KeyframeId, Iterable[KeyframeId]],
                    closeness: float = 1.0, appearance_match: Optional[KeyframeId] = None,
                    min_index: int = C.INITIALIZATION_PHASE_COUNT) -> list[KeyframeId]:
    """Constraint candidates of ``new`` among the graph's ``keyframes`` (§11.2, §11.3 exclusions).

    Euclidean overlap with distance ``15 / KFDistWeight² · closeness``, angle factor
    ``1 - 0.25 · closeness`` and both scales; plus ``appearance_match`` and its graph neighbours;
    minus new's graph neighbours, new itself, keyframes not in ``keyframes``, new's parent and
    keyframes with ``index < min_index``. Sorted by id (deterministic).
    """
    found = set(euclidean_overlap(new, keyframes.values(), CANDIDATE_DISTANCE_TH * closeness,
                                  1.0 - 0.25 * closeness, True))
    if appearance_match is not None and appearance_match in keyframes:
        found.add(appearance_match)
        found.update(adjacency.get(appearance_match, ()))
    found -= set(adjacency.get(new.id, ()))
    return sorted(k for k in found if _eligible(k, new, keyframes, min_index))


def _eligible(k: KeyframeId, new: KeyframeView, keyframes: Mapping[KeyframeId, KeyframeView],
              min_index: int) -> bool:
    return (k != new.id and k in keyframes and k != new.parent
            and keyframes[k].index >= min_index)


# --------------------------------------------------------------------------------------------
# §11.3 close / far, earlier failures, limits
# --------------------------------------------------------------------------------------------
def relative_estimate(new: KeyframeView, other: KeyframeView) -> Sim3:
    """``T_new^-1 T_other``: other's camera into new's (candidateToFrame, the close init)."""
    return new.cam_to_world.inverse() @ other.cam_to_world


def close_check(track_se3: SE3Tracker, new_id: KeyframeId, cand_id: KeyframeId,
                cand_to_new: Sim3) -> bool:
    """§11.3 close test: SE(3) tracking in both directions, both good, rotations consistent.

    c2f (candidate -> new) starts from the scale-free ``cand_to_new`` with exp(0.05, 0, 0)
    applied on the right of its rotation; f2c from its inverse with the disturbance on the left.
    """
    disturbance = so3_exp(CLOSE_DISTURBANCE)
    c2f_init = cand_to_new.inverse().to_se3().inverse()
    c2f_init = SE3(c2f_init.R @ disturbance, c2f_init.t)
    c2f, good = track_se3(cand_id, new_id, c2f_init)
    if not good:
        return False
    f2c_init = cand_to_new.to_se3().inverse()
    f2c_init = SE3(disturbance @ f2c_init.R, f2c_init.t)
    f2c, good = track_se3(new_id, cand_id, f2c_init)
    if not good:
        return False
    return SE3(f2c.R @ c2f.R).rotation_angle() < CLOSE_ROTATION_CONSISTENCY


class FailureMemory:
    """Failed tests per (new keyframe, candidate) with the initial estimate used (§11.3-11.4)."""

    def __init__(self) -> None:
        self._failed: dict[tuple[KeyframeId, KeyframeId], list[Sim3]] = {}

    def record(self, new_id: KeyframeId, cand_id: KeyframeId, cand_to_new_init: Sim3) -> None:
        self._failed.setdefault((new_id, cand_id), []).append(cand_to_new_init)

    def skip_close(self, new_id: KeyframeId, cand_id: KeyframeId, cand_to_new: Sim3) -> bool:
        """A stored failure with |log(f2c · stored)| < 0.1 (f2c = cand_to_new^-1)."""
        f2c = cand_to_new.inverse()
        return any(float(np.linalg.norm((f2c @ s).log())) < FAILED_CLOSE_TOLERANCE
                   for s in self._failed.get((new_id, cand_id), ()))

    def skip_far(self, new_id: KeyframeId, cand_id: KeyframeId) -> bool:
        """A stored failed initial estimate near the identity (|log| < 0.2)."""
        return any(float(np.linalg.norm(s.log())) < FAILED_FAR_TOLERANCE
                   for s in self._failed.get((new_id, cand_id), ()))

    def __len__(self) -> int:
        return sum(len(v) for v in self._failed.values())


def split_close_far(new: KeyframeView, candidates: Sequence[KeyframeId],
                    keyframes: Mapping[KeyframeId, KeyframeView],
                    distances_from_parent: Mapping[KeyframeId, int],
                    track_se3: Optional[SE3Tracker] = None,
                    appearance_match: Optional[KeyframeId] = None
                    ) -> tuple[list[KeyframeId], list[KeyframeId]]:
    """(close, far) of §11.3. A candidate may be in both. Unreachable candidates count as far.
    Without ``track_se3`` every candidate passes the close test."""
    close, far = [], []
    for k in candidates:
        if track_se3 is None or close_check(track_se3, new.id, k,
                                            relative_estimate(new, keyframes[k])):
            close.append(k)
    for k in candidates:
        if k == appearance_match or distances_from_parent.get(k, math.inf) >= FAR_GRAPH_DISTANCE:
            far.append(k)
    return close, far


def limit_close(close: Sequence[KeyframeId], adjacency: Mapping[KeyframeId, Iterable[KeyframeId]],
                limit: int = MAX_LOOP_CLOSURE_CANDIDATES) -> list[KeyframeId]:
    """At most ``limit``: repeatedly drop the one with the most neighbours inside the set
    (ties: the lowest id), as §11.3. Order kept."""
    kept = list(close)
    while len(kept) > limit:
        inside = set(kept)
        counts = [(len(inside & set(adjacency.get(k, ()))), -k) for k in kept]
        kept.pop(counts.index(max(counts)))
    return kept


def limit_far(far: Sequence[KeyframeId], seed: int, limit: int = MAX_FAR_CANDIDATES,
              keep: Optional[KeyframeId] = None) -> list[KeyframeId]:
    """At most ``limit``: drop at random (numpy Generator seeded with ``seed``), never ``keep``
    (the appearance match), as §11.3. Order kept."""
    kept = list(far)
    rng = np.random.default_rng(seed)
    while len(kept) > limit:
        removable = [i for i, k in enumerate(kept) if k != keep]
        kept.pop(removable[int(rng.integers(len(removable)))])
    return kept


# --------------------------------------------------------------------------------------------
# §11.4 the reciprocal test
# --------------------------------------------------------------------------------------------
def reciprocal_consistency(a_to_b: Sim3, info_ab: np.ndarray, b_to_a: Sim3,
                           info_ba: np.ndarray) -> float:
    """``Δ^T Σ^-1 Δ`` with ``Δ = log(S_AB S_BA)`` and ``Σ = H_AB^-1 + Adj(S_AB) H_BA^-1
    Adj(S_AB)^T`` (§11.4; lsdflow tangent order, float64). 1e20 if a matrix is singular."""
    try:
        adj = a_to_b.adjoint()
        sigma = np.linalg.inv(info_ab) + adj @ np.linalg.inv(info_ba) @ adj.T
        delta = (a_to_b @ b_to_a).log()
        return float(delta @ np.linalg.solve(sigma, delta))
    except np.linalg.LinAlgError:
        return FAILED_CONSISTENCY


def _track_ok(r: AlignResult) -> bool:
    s = r.frame_to_ref.s
    H = np.asarray(r.information)
    return (not r.diverged and SCALE_EPSILON <= s <= 1.0 / SCALE_EPSILON
            and H.shape == (7, 7) and bool(np.all(np.isfinite(H)))
            and H[0, 0] != 0.0 and H[6, 6] != 0.0)


def try_track_sim3(align: Aligner, a_id: KeyframeId, b_id: KeyframeId, levels: tuple[int, int],
                   a_to_b: Sim3, b_to_a: Sim3
                   ) -> tuple[float, Optional[AlignResult], Optional[AlignResult]]:
    """tryTrackSim3: B on A's reference (-> S_BA, H_BA), then A on B's (-> S_AB, H_AB), from the
    given estimates; returns (consistency, result_ba, result_ab), consistency 1e20 on failure."""
    ba = AlignResult.coerce(align(a_id, b_id, b_to_a, levels))
    if not _track_ok(ba):
        return FAILED_CONSISTENCY, ba, None
    ab = AlignResult.coerce(align(b_id, a_id, a_to_b, levels))
    if not _track_ok(ab):
        return FAILED_CONSISTENCY, ba, ab
    c = reciprocal_consistency(ab.frame_to_ref, np.asarray(ab.information), ba.frame_to_ref,
                               np.asarray(ba.information))
    return c, ba, ab


def test_constraint(align: Aligner, a_id: KeyframeId, b_id: KeyframeId, b_to_a_init: Sim3,
                    strictness: float = LOOPCLOSURE_STRICTNESS, kind: str = "constraint",
                    failures: Optional[FailureMemory] = None) -> ConstraintTest:
    """testConstraint (§11.4), A = the new keyframe, B = the candidate, coarse to fine.

    ``b_to_a_init`` is the initial S_B->A (the current relative pose T_A^-1 T_B for close
    candidates, the identity for far ones); the estimates carry over between stages. On success
    the two edges (A, B, S_BA, H_BA) and (B, A, S_AB, H_AB) with the Huber width of §11.4. A
    failure is recorded in ``failures`` with ``b_to_a_init``.
    """
    b_to_a, a_to_b = b_to_a_init, b_to_a_init.inverse()
    consistency = FAILED_CONSISTENCY
    for stage, (levels, bound) in enumerate(TEST_STAGES):
        consistency, ba, ab = try_track_sim3(align, a_id, b_id, levels, a_to_b, b_to_a)
        if ba is not None:
            b_to_a = ba.frame_to_ref
        if ab is not None:
            a_to_b = ab.frame_to_ref
        if not consistency <= bound * strictness:           # NaN fails too
            if failures is not None:
                failures.record(a_id, b_id, b_to_a_init)
            return ConstraintTest(a_id, b_id, False, stage, consistency, b_to_a, a_to_b)
    edges = (
        EdgeProposal(a_id, b_id, ba.frame_to_ref, np.array(ba.information, dtype=np.float64),
                     kind, ba.residual, ba.usage, HUBER_CONSTRAINT, consistency),
        EdgeProposal(b_id, a_id, ab.frame_to_ref, np.array(ab.information, dtype=np.float64),
                     kind, ab.residual, ab.usage, HUBER_CONSTRAINT, consistency),
    )
    return ConstraintTest(a_id, b_id, True, len(TEST_STAGES) - 1, consistency, b_to_a, a_to_b,
                          edges)


test_constraint.__test__ = False    # a library function named like LSD-SLAM's, not a pytest test


# --------------------------------------------------------------------------------------------
# §11.5 the parent edge
# --------------------------------------------------------------------------------------------
def parent_edges(align: Aligner, new: KeyframeView, parent: KeyframeView,
                 failures: Optional[FailureMemory] = None
                 ) -> tuple[ConstraintTest, list[EdgeProposal], bool]:
    """Test the parent with strictness 100 (from the current relative pose); on failure one
    fallback edge (new, parent, T_new^-1 T_parent) with the fixed information and Huber
    474.3 / 5. Returns (test, edges of kind "parent", fell_back)."""
    init = relative_estimate(new, parent)
    test = test_constraint(align, new.id, parent.id, init, PARENT_STRICTNESS, kind="parent",
                           failures=failures)
    if test.accepted:
        return test, list(test.edges), False
    fallback = EdgeProposal(new.id, parent.id, init, PARENT_FALLBACK_INFORMATION.copy(),
                            "parent", math.nan, math.nan, HUBER_PARENT_FALLBACK, test.consistency)
    return test, [fallback], True


# --------------------------------------------------------------------------------------------
# §11.1-11.5 together
# --------------------------------------------------------------------------------------------
def find_constraints(new: KeyframeView, keyframes: Mapping[KeyframeId, KeyframeView],
                     adjacency: Mapping[KeyframeId, Iterable[KeyframeId]], align: Aligner,
                     track_se3: Optional[SE3Tracker] = None,
                     appearance_match: Optional[KeyframeId] = None,
                     failures: Optional[FailureMemory] = None, force_parent: bool = True,
                     closeness: float = 1.0, min_index: int = C.INITIALIZATION_PHASE_COUNT,
                     strictness: float = LOOPCLOSURE_STRICTNESS) -> SearchResult:
    """The constraint search for one keyframe (findConstraintsForNewKeyFrames, §11).

    ``keyframes``: the keyframes in the graph (``new`` may be among them); ``adjacency``: the
    graph's neighbour sets (:meth:`PoseGraph.adjacency`). Close candidates start from the current
    relative pose, far ones from the identity (§11.3); a candidate accepted as close is not tested
    again as far. With ``force_parent`` (a newly finished keyframe) the parent edge of §11.5 is
    added. The far subset is drawn with the seed ``new.id`` (deterministic).
    """
    failures = failures if failures is not None else FailureMemory()
    result = SearchResult(new.id)
    result.candidates = find_candidates(new, keyframes, adjacency, closeness, appearance_match,
                                        min_index)
    if new.parent is not None and new.parent in keyframes:
        from .posegraph import graph_distances
        distances = graph_distances(adjacency, new.parent)
    else:
        distances = {}
    close, far = split_close_far(new, result.candidates, keyframes, distances, track_se3,
                                 appearance_match)
    init = {k: relative_estimate(new, keyframes[k]) for k in result.candidates}
    close = [k for k in close if not failures.skip_close(new.id, k, init[k])]
    far = [k for k in far if not failures.skip_far(new.id, k)]
    result.close = limit_close(close, adjacency)
    result.far = limit_far(far, seed=new.id, keep=appearance_match)

    accepted = set()
    for k in result.close:
        t = test_constraint(align, new.id, k, init[k], strictness, failures=failures)
        result.tests.append(t)
        if t.accepted:
            accepted.add(k)
            result.edges.extend(t.edges)
    for k in result.far:
        if k in accepted:
            continue
        t = test_constraint(align, new.id, k, Sim3.identity(), strictness, failures=failures)
        result.tests.append(t)
        if t.accepted:
            result.edges.extend(t.edges)
    if force_parent and new.parent is not None and new.parent in keyframes:
        t, edges, fell_back = parent_edges(align, new, keyframes[new.parent], failures)
        result.tests.append(t)
        result.edges.extend(edges)
        result.parent_fallback = fell_back
    return result
