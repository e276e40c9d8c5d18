"""Constraint search and the reciprocal Sim(3) test (lsdflow.constraints, facts §11), with
synthetic keyframe poses and fake aligners that return known transforms."""
from __future__ import annotations

import math

import numpy as np
import pytest

import lsdflow.constraints as cs
from lsdflow.camera import Camera
from lsdflow.lie import SE3, Sim3, so3_exp
from lsdflow.posegraph import HUBER_CONSTRAINT, HUBER_PARENT_FALLBACK, PoseGraph

CAM = Camera(640, 480, 525.0, 525.0, 319.5, 239.5)
# An un-normalised 7x7 Hessian (υ, ω, σ) of the magnitude a level-1 alignment of some 10^4 points
# gives (facts §5): the §11.4 bounds (3000-6000 x 1.5) are in these units.
INFO = np.diag([2e7, 2e7, 1e7, 5e7, 5e7, 8e7, 3e7])


def _kf(k, T, idepth=1.0, parent=None, index=None):
    return cs.KeyframeView(k, k if index is None else index, T, idepth, CAM, parent)


def _close(a: Sim3, b: Sim3, tol: float) -> bool:
    return float(np.abs(a.matrix() - b.matrix()).max()) <= tol


class FakeAligner:
    """Tracks 'frame' on 'ref' by returning the TRUE frame->ref Sim(3) if the initial estimate is
    within ``basin`` (|log| of the error), else diverges. ``lies[(ref, frame)] = xi`` makes that
    direction wrong by exp(xi) (from level ``lie_from_level`` down), an inconsistent pair."""

    def __init__(self, truth, basin=0.6, lies=None, lie_from_level=4):
        self.truth = truth
        self.basin = basin
        self.lies = lies or {}
        self.lie_from_level = lie_from_level
        self.calls = []

    def __call__(self, ref, frame, init, levels):
        self.calls.append((ref, frame, init, levels))
        true = self.truth[ref].inverse() @ self.truth[frame]
        if np.linalg.norm((init.inverse() @ true).log()) > self.basin:
            return cs.AlignResult(init, np.zeros((7, 7)), math.nan, 0.0, diverged=True)
        if (ref, frame) in self.lies and levels[1] <= self.lie_from_level:
            true = true @ Sim3.exp(self.lies[(ref, frame)])
        return cs.AlignResult(true, INFO, residual=4.5, usage=0.8)


# --------------------------------------------------------------------------------------------
# §11.4 consistency and the staged test
# --------------------------------------------------------------------------------------------
def test_reciprocal_consistency_matches_a_hand_computation():
    # S_BA = I, S_AB = exp(d) a pure rotation: Adj is orthogonal, so Σ = 2/h I and c = h |d|²/2.
    d = np.array([0, 0, 0, 0.01, -0.02, 0.005, 0.0])
    h = 1e4
    c = cs.reciprocal_consistency(Sim3.exp(d), h * np.eye(7), Sim3.identity(), h * np.eye(7))
    assert c == pytest.approx(h * (d @ d) / 2.0, rel=1e-9)
    # Consistent pair: S_AB = S_BA^-1 gives 0 whatever the poses.
    rng = np.random.default_rng(0)
    S = Sim3.random(rng)
    assert cs.reciprocal_consistency(S.inverse(), INFO, S, INFO) == pytest.approx(0.0, abs=1e-12)
    # Anisotropic information weighs the directions differently.
    H = np.diag([1e2, 1e2, 1e2, 1e6, 1e6, 1e6, 1e2])
    rot = cs.reciprocal_consistency(Sim3.exp([0, 0, 0, 1e-3, 0, 0, 0]), H, Sim3.identity(), H)
    trans = cs.reciprocal_consistency(Sim3.exp([1e-3, 0, 0, 0, 0, 0, 0]), H, Sim3.identity(), H)
    assert rot == pytest.approx(1e4 * trans, rel=1e-6)


def _truth_pair():
    return {0: Sim3.identity(), 1: Sim3(so3_exp([0, 0.1, 0]), [0.3, 0.0, 0.05], s=1.2)}


def test_consistent_pair_gives_both_edges_coarse_to_fine():
    truth = _truth_pair()
    align = FakeAligner(truth)
    init = truth[0].inverse() @ truth[1] @ Sim3.exp([0.01, 0, 0, 0, 0.01, 0, 0.02])
    t = cs.test_constraint(align, 0, 1, init)
    assert t.accepted and t.stage == 2 and t.consistency == pytest.approx(0.0, abs=1e-9)
    # Levels 4-3, then 2, then 1, each B-on-A then A-on-B (§11.4).
    assert [(c[0], c[1], c[3]) for c in align.calls] == [
        (0, 1, (4, 3)), (1, 0, (4, 3)), (0, 1, (2, 2)), (1, 0, (2, 2)), (0, 1, (1, 1)),
        (1, 0, (1, 1))]
    # The estimates carry over: stage 2 starts where stage 1 ended (here: the truth).
    assert _close(align.calls[0][2], init, 0.0)
    assert _close(align.calls[2][2], truth[0].inverse() @ truth[1], 1e-12)
    e1, e2 = t.edges
    assert (e1.a, e1.b, e2.a, e2.b) == (0, 1, 1, 0)
    assert _close(e1.measurement, truth[0].inverse() @ truth[1], 1e-12)    # T_a^-1 T_b
    assert _close(e2.measurement, truth[1].inverse() @ truth[0], 1e-12)
    assert e1.huber == pytest.approx(474.34, abs=0.01) and e1.kind == "constraint"
    np.testing.assert_array_equal(e1.information, INFO)
    assert e1.residual == 4.5 and e1.usage == 0.8


def test_inconsistent_pair_is_rejected_and_remembered():
    truth = _truth_pair()
    # A on B's reference is off by 3 cm and 1 degree: measured c = 14785 > 3000 * 1.5.
    align = FakeAligner(truth, lies={(1, 0): np.array([0.03, 0, 0, 0, 0.017, 0, 0])})
    failures = cs.FailureMemory()
    init = truth[0].inverse() @ truth[1]
    t = cs.test_constraint(align, 0, 1, init, failures=failures)
    assert not t.accepted and t.stage == 0 and t.edges == ()
    assert t.consistency > 3000 * 1.5
    assert len(failures) == 1 and failures.skip_close(0, 1, init)
    assert not failures.skip_close(0, 1, init @ Sim3.exp([0.2, 0, 0, 0, 0, 0, 0]))
    # The same lie passes with the parent's strictness 100 (bound 300000).
    assert cs.test_constraint(align, 0, 1, init, strictness=cs.PARENT_STRICTNESS).accepted


def test_inconsistency_at_a_finer_level_fails_at_that_stage():
    truth = _truth_pair()
    align = FakeAligner(truth, lies={(0, 1): np.array([0, 0, 0.05, 0, 0, 0, 0.02])},
                        lie_from_level=2)
    t = cs.test_constraint(align, 0, 1, truth[0].inverse() @ truth[1])
    assert not t.accepted and t.stage == 1 and len(align.calls) == 4


def test_divergence_and_degenerate_results_fail():
    truth = _truth_pair()
    far_off = Sim3(t=[3.0, 0, 0])
    t = cs.test_constraint(FakeAligner(truth), 0, 1, far_off)     # outside the basin
    assert not t.accepted and t.consistency == cs.FAILED_CONSISTENCY

    def zero_scale_info(ref, frame, init, levels):
        H = INFO.copy()
        H[6, 6] = 0.0
        return (truth[ref].inverse() @ truth[frame], H, 1.0, 0.9)     # tuple form
    assert not cs.test_constraint(zero_scale_info, 0, 1, Sim3.identity()).accepted

    def huge_scale(ref, frame, init, levels):
        return (Sim3(s=1e11), INFO, 1.0, 0.9)
    assert not cs.test_constraint(huge_scale, 0, 1, Sim3.identity()).accepted


# --------------------------------------------------------------------------------------------
# §11.2 candidates, §11.3 close / far and limits
# --------------------------------------------------------------------------------------------
def test_euclidean_overlap_distance_and_angle():
    new = _kf(0, Sim3.identity())
    others = [
        _kf(1, Sim3(t=[0.3, 0, 0])),                             # d² = 0.09: in
        _kf(2, Sim3(t=[1.3, 0, 0])),                             # d² = 1.69 > 15/9: out
        _kf(3, Sim3(so3_exp([0, math.pi / 2, 0]), [0.3, 0, 0])),  # 90 degrees: out
        _kf(4, Sim3(so3_exp([0, math.radians(35), 0]), [0.3, 0, 0])),   # 35 < 41.9: in
        _kf(5, Sim3(so3_exp([0, math.radians(45), 0]), [0.3, 0, 0])),   # 45 > 41.9: out
        _kf(6, Sim3(t=[1.2, 0, 0], s=2.0)),                      # distFac 1/2: d² = 0.36: in
        _kf(7, Sim3(t=[1.2, 0, 0]), idepth=0.5),                 # both scales: min(0.5, 1)
        _kf(8, Sim3(t=[1.2, 0, 0]), idepth=2.0),                 # min(2, 1) = 1: d² 1.44 in
    ]
    got = cs.euclidean_overlap(new, others, cs.CANDIDATE_DISTANCE_TH, 0.75, True)
    assert got == [1, 4, 6, 7, 8]
    # One-sided scale: KF 8's own factor 2 counts, d² = 5.76: out.
    assert 8 not in cs.euclidean_overlap(new, others, cs.CANDIDATE_DISTANCE_TH, 0.75, False)
    fx, fy = new.fov
    assert math.degrees(0.75 * 0.5 * (fx + fy)) == pytest.approx(41.9, abs=0.05)


def test_find_candidates_exclusions_and_appearance():
    kfs = {k: _kf(k, Sim3(t=[0.1 * k, 0, 0]), parent=k - 1 if k else None) for k in range(10)}
    kfs[20] = _kf(20, Sim3(t=[10.0, 0, 0]), index=10)            # far away, seen by appearance
    kfs[21] = _kf(21, Sim3(t=[11.0, 0, 0]), index=11)            # its graph neighbour
    new = _kf(9, kfs[9].cam_to_world, parent=8)
    adjacency = {k: set() for k in kfs}
    adjacency[9] = {7}
    adjacency[7] = {9}
    adjacency[20] = {21}
    adjacency[21] = {20}
    got = cs.find_candidates(new, kfs, adjacency)
    # not itself (9), not the parent (8), not a neighbour (7), not index < 5 (0..4)
    assert got == [5, 6]
    assert cs.find_candidates(new, kfs, adjacency, min_index=0) == [0, 1, 2, 3, 4, 5, 6]
    assert cs.find_candidates(new, kfs, adjacency, appearance_match=20) == [5, 6, 20, 21]


def test_close_check_both_directions_with_the_disturbance():
    truth = {0: Sim3.identity(), 1: Sim3(so3_exp([0, 0.1, 0]), [0.2, 0, 0])}
    seen = []

    def track(ref, frame, init, bias=0.0, good=True):
        seen.append((ref, frame, init))
        T = (truth[frame].inverse() @ truth[ref]).to_se3()       # ref -> frame
        if ref == 0:
            T = SE3(so3_exp([0, 0, bias]) @ T.R, T.t)
        return T, good

    c2n = truth[0].inverse() @ truth[1]
    assert cs.close_check(track, 0, 1, c2n)
    (r1, f1, i1), (r2, f2, i2) = seen
    assert (r1, f1, r2, f2) == (1, 0, 0, 1)
    d = so3_exp(cs.CLOSE_DISTURBANCE)
    np.testing.assert_allclose(i1.R, c2n.to_se3().R @ d, atol=1e-12)            # on the right
    np.testing.assert_allclose(i2.R, d @ c2n.to_se3().inverse().R, atol=1e-12)  # on the left
    assert not cs.close_check(lambda r, f, i: track(r, f, i, bias=0.1), 0, 1, c2n)
    assert cs.close_check(lambda r, f, i: track(r, f, i, bias=0.08), 0, 1, c2n)
    assert not cs.close_check(lambda r, f, i: track(r, f, i, good=(r != 0)), 0, 1, c2n)


def test_split_limits_and_failure_skips():
    kfs = {k: _kf(k, Sim3(t=[0.1 * k, 0, 0])) for k in range(12)}
    new = _kf(11, kfs[11].cam_to_world, parent=10)
    distances = {10: 0, 9: 1, 8: 2, 7: 3, 6: 4, 5: 5}
    close, far = cs.split_close_far(new, [5, 6, 7, 8, 9], kfs, distances, appearance_match=8)
    assert close == [5, 6, 7, 8, 9] and far == [5, 6, 8]
    # limit_close drops the most connected inside the set first (ties: lowest id)
    adjacency = {k: {k - 1, k + 1} for k in range(12)}
    # 1 and 3 (two neighbours inside, lowest ids); then 2 has only one left
    assert cs.limit_close(list(range(12)), adjacency, limit=10) == [0, 2, 4, 5, 6, 7, 8, 9, 10, 11]
    kept = cs.limit_far(list(range(20)), seed=3, keep=7)
    assert len(kept) == cs.MAX_FAR_CANDIDATES and 7 in kept
    assert kept == cs.limit_far(list(range(20)), seed=3, keep=7)      # deterministic
    mem = cs.FailureMemory()
    mem.record(11, 5, Sim3.identity())
    assert mem.skip_far(11, 5) and not mem.skip_far(11, 6)
    mem.record(11, 6, Sim3(t=[0.5, 0, 0]))
    assert not mem.skip_far(11, 6)


# --------------------------------------------------------------------------------------------
# §11.5 parent edge and the whole search
# --------------------------------------------------------------------------------------------
def test_parent_edge_and_its_fallback():
    truth = _truth_pair()
    new, parent = _kf(1, truth[1], parent=0), _kf(0, truth[0])
    test, edges, fell_back = cs.parent_edges(FakeAligner(truth), new, parent)
    assert test.accepted and not fell_back and len(edges) == 2
    assert all(e.kind == "parent" and e.huber == HUBER_CONSTRAINT for e in edges)

    def diverges(ref, frame, init, levels):
        return cs.AlignResult(init, np.zeros((7, 7)), diverged=True)
    test, edges, fell_back = cs.parent_edges(diverges, new, parent)
    assert fell_back and not test.accepted and len(edges) == 1
    (e,) = edges
    assert (e.a, e.b, e.kind) == (1, 0, "parent")
    assert _close(e.measurement, truth[1].inverse() @ truth[0], 1e-12)
    assert e.huber == pytest.approx(HUBER_PARENT_FALLBACK) and e.huber == pytest.approx(94.868,
                                                                                     abs=1e-3)
    assert e.information[0, 0] == pytest.approx(0.8098 * 4e7)
    np.testing.assert_array_equal(e.information, e.information.T)


def _out_and_back(n=12, step=0.4):
    """Keyframes that translate sideways out and come back (looking along +z): KF k at x =
    step * min(k, n - 1 - k) ... with a pose guess whose drift grows along the chain."""
    truth, guess = {}, {}
    half = n // 2
    for k in range(n):
        x = step * (k if k < half else n - 1 - k)
        truth[k] = Sim3(t=[x, 0.0, 0.1 * (k >= half)])
        drift = Sim3.exp([0.01 * k, 0.0, 0.0, 0.0, 0.002 * k, 0.0, 0.004 * k])
        guess[k] = truth[k] @ drift
    return truth, guess


def test_find_constraints_closes_the_return_path_and_rejects_a_liar():
    truth, guess = _out_and_back()
    n = len(truth)
    kfs = {k: _kf(k, guess[k], parent=k - 1 if k else None) for k in range(n - 1)}  # 11 not yet
    new = kfs[n - 2]                                     # KF 10 at x = 0.4, parent 9 at 0.8
    adjacency = {k: set() for k in range(n)}
    for k in range(1, n - 2):                            # chain edges up to KF 9
        adjacency[k - 1].add(k)
        adjacency[k].add(k - 1)
    align = FakeAligner(truth, lies={(3, 10): np.array([0.0, 0.04, 0, 0.02, 0, 0, 0])})
    failures = cs.FailureMemory()
    r = cs.find_constraints(new, kfs, adjacency, align, failures=failures, min_index=0)
    # Candidates within sqrt(15/9) = 1.29 scene depths, not the parent 9: x in {0, .4, .8, 1.2,
    # 1.6} -> 0, 1, 2, 3, 4 (outbound) and 7, 8 (return); far = graph distance >= 4 from KF 9.
    assert r.candidates == [0, 1, 2, 3, 4, 7, 8]
    assert r.close == [0, 1, 2, 3, 4, 7, 8] and r.far == [0, 1, 2, 3, 4]
    accepted = sorted(t.b for t in r.tests if t.accepted)
    assert accepted == [0, 1, 2, 4, 7, 8, 9]            # 3 lied; 9 is the parent test
    # KF 3 failed as close (from the pose guess) and again as far (from the identity).
    assert [t.b for t in r.tests if not t.accepted] == [3, 3] and len(failures) == 2
    assert not r.parent_fallback and r.tried == 1 + 7 + 1 and r.accepted == 7
    assert len(r.edges) == 2 * 7
    for e in r.edges:
        assert _close(e.measurement, truth[e.a].inverse() @ truth[e.b], 1e-9)
    assert {e.kind for e in r.edges if 9 in (e.a, e.b)} == {"parent"}
    # A re-run skips what failed before (same initial estimates): KF 3 is not tried again.
    again = cs.find_constraints(new, kfs, adjacency, align, failures=failures, min_index=0)
    assert 3 not in again.close and 3 not in again.far and again.accepted == 7

    # The edges go straight into the pose graph, which pulls the drifted guesses to the truth.
    g = PoseGraph()
    for k in range(n - 1):
        g.add_keyframe(k, guess[k] if k else truth[0])
    for k in range(1, n - 2):
        g.add_edge(k - 1, k, truth[k - 1].inverse() @ truth[k], INFO, kind="parent")
    for e in r.edges:
        e.add_to(g)
    g.optimize()
    err = max(np.linalg.norm(g.pose(k).t - truth[k].t) for k in range(n - 1))
    err_guess = max(np.linalg.norm(guess[k].t - truth[k].t) for k in range(n - 1))
    assert err_guess > 0.05 and err < 1e-6


# --------------------------------------------------------------------------------------------
# appearance: thumbnail NCC
# --------------------------------------------------------------------------------------------
def _smooth_texture(rng, h, w):
    import cv2
    t = rng.uniform(0, 255, size=(h // 8, w // 8)).astype(np.float32)
    return cv2.resize(t, (w, h), interpolation=cv2.INTER_CUBIC)


def test_thumbnail_index_recognises_a_revisited_place_and_not_a_new_one():
    rng = np.random.default_rng(11)
    world = _smooth_texture(rng, 480, 2400)           # a long "corridor" of texture
    places = {k: world[:, 300 * k:300 * k + 320] for k in range(7)}   # keyframe views, 320 wide
    index = cs.ThumbnailIndex()
    for k in range(6):                                # place 6 is never indexed
        index.add(k, places[k][::2, :])
    # A revisit of place 3: shifted by 6 pixels, darker, with sensor noise.
    revisit = world[:, 906:906 + 320] * 0.7 + 20.0 + rng.normal(0, 3.0, (480, 320))
    best = index.best_match(revisit[::2, :])
    assert best is not None and best[0] == 3 and best[1] > 0.8
    assert index.best_match(revisit[::2, :], exclude={3}) is None     # the others are unlike it
    assert index.best_match(places[6][::2, :]) is None                # an unseen place
    scores = index.scores(revisit[::2, :])
    assert max(v for k, v in scores.items() if k != 3) < cs.THUMBNAIL_MIN_SCORE
    with pytest.raises(ValueError, match="already"):
        index.add(3, places[3])
    d = cs.thumbnail_descriptor(places[0])
    assert d.shape == (32 * 24,) and abs(d.sum()) < 1e-9 and np.linalg.norm(d) == pytest.approx(1)


def test_appearance_match_becomes_a_far_candidate_with_its_neighbours():
    kfs = {k: _kf(k, Sim3(t=[5.0 * k, 0, 0]), parent=k - 1 if k else None) for k in range(12)}
    new = kfs[11]
    adjacency = {k: set() for k in kfs}
    for k in range(1, 11):
        adjacency[k - 1].add(k)
        adjacency[k].add(k - 1)
    truth = {k: Sim3(t=[0.05 * (k == 11), 0, 0]) for k in kfs}   # KF 11 really is next to all
    r = cs.find_constraints(new, kfs, adjacency, FakeAligner(truth), appearance_match=6)
    # No Euclidean candidates (5 m apart in the guesses); the match 6 and its neighbours 5 and 7.
    assert r.candidates == [5, 6, 7]
    # Far: the match and what is >= 4 edges from the parent 10 (7 is 3 away: close only).
    assert r.far == [5, 6] and r.close == [5, 6, 7]
    # From the (wrong) guesses the close tests diverge; from the identity the far ones succeed.
    # The parent's test starts from the guess too and fails: the fallback edge is used.
    assert sorted(t.b for t in r.tests if t.accepted) == [5, 6]
    assert r.parent_fallback and r.tried == 3 + 2 + 1


def test_keyframe_view_from_a_keyframe_and_mean_inverse_depth():
    from lsdflow.keyframes import Keyframe
    idepth = np.full((4, 5), np.nan, np.float32)
    idepth[1, 1:4] = [0.5, 1.0, 1.5]
    idepth[2, 2] = -0.1                                   # below -0.05: not written (§8.9)
    idepth[2, 3] = -0.04                                  # written
    assert cs.mean_inverse_depth(idepth) == pytest.approx((0.5 + 1.0 + 1.5 - 0.04) / 4)
    kf = Keyframe(7, 70, 1.0, Sim3(t=[1.0, 0, 0]), idepth=idepth)
    v = cs.KeyframeView.from_keyframe(kf, 3, CAM, parent=5)
    assert (v.id, v.index, v.parent, v.camera) == (7, 3, 5, CAM)
    assert v.mean_idepth == pytest.approx(0.74) and v.cam_to_world is kf.pose
    with pytest.raises(ValueError, match="no inverse-depth"):
        cs.mean_inverse_depth(np.full((2, 2), np.nan))


def test_back_end_keeps_the_better_informed_direction_of_each_test():
    """lsdflow.backend's edge policy "best": of an accepted test's two edges (the pair's two
    alignments) only the one with the larger log-determinant of its information enters the
    graph; "both" keeps LSD-SLAM's pair; a parent fallback edge (no test) is kept either way."""
    from lsdflow.backend import Backend, best_direction

    truth = _truth_pair()
    new, parent = _kf(1, truth[1], parent=0), _kf(0, truth[0])
    test, edges, _ = cs.parent_edges(FakeAligner(truth), new, parent)
    weak, strong = edges[0], cs.EdgeProposal(edges[1].a, edges[1].b, edges[1].measurement,
                                             edges[1].information * 1.5, edges[1].kind)
    assert best_direction((weak, strong)) is strong
    assert best_direction((strong, weak)) is strong
    fallback = cs.EdgeProposal(2, 1, Sim3(), cs.PARENT_FALLBACK_INFORMATION.copy(), "parent")
    accepted = cs.ConstraintTest(1, 0, True, 2, 1.0, test.b_to_a, test.a_to_b, (weak, strong))
    failed = cs.ConstraintTest(2, 1, False, 0, 1e20, Sim3(), Sim3())
    res = cs.SearchResult(1, tests=[accepted, failed], edges=[weak, strong, fallback])
    backend = object.__new__(Backend)     # only the policy is needed, no device
    backend.edge_policy = "best"
    assert backend._edges_of(res) == [strong, fallback]
    backend.edge_policy = "both"
    assert backend._edges_of(res) == [weak, strong, fallback]
    with pytest.raises(ValueError, match="edge_policy"):
        Backend(None, CAM, 1, 1, edge_policy="one")


def test_back_end_final_retrack_retests_moved_keyframes_only():
    """lsdflow.backend.Backend.retrack (facts 11.1, run at the end of a sequence): a keyframe whose
    optimised pose moved since its search is searched again without the parent test (here: from
    the corrected estimate its loop to keyframe 0 now passes, one edge enters and the graph is
    optimised); keyframes that did not move and the first keyframe are not re-tested."""
    from lsdflow.backend import Backend

    truth = {0: Sim3(), 1: Sim3(t=[0.4, 0.0, 0.0]), 2: Sim3(t=[0.1, 0.0, 0.05])}
    backend = Backend(None, CAM, 1, 1, appearance=False, close_test=False, min_index=0)
    align = FakeAligner(truth, basin=0.2)
    backend._align = lambda: align
    off = Sim3.exp([0.3, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0])      # where keyframe 2 was searched from
    for k in range(3):
        backend.graph.add_keyframe(k, truth[k])
        backend._views[k] = _kf(k, truth[k], parent=k - 1 if k else None)
        backend.initial_poses[k] = truth[k]
        backend._searched_at[k] = truth[k] @ off if k == 2 else truth[k]
        if k:
            backend.graph.add_edge(k - 1, k, truth[k - 1].inverse() @ truth[k], INFO, kind="parent")
    assert backend.retrack() == 1
    assert [c[:2] for c in align.calls] == [(2, 0), (0, 2)] * 3    # 2 vs 0, three stages
    (e,) = [e for e in backend.graph.edges() if e.kind == "constraint"]
    assert {e.a, e.b} == {0, 2} and _close(e.measurement, truth[e.a].inverse() @ truth[e.b], 1e-9)
    st = backend.stats
    assert st.retrack_edges == 1 and st.optimizations == 1 and st.searches[-1]["retrack"]
    assert backend.take_poses() is not None
    # nothing moved since: a second pass tests nothing
    align.calls.clear()
    assert backend.retrack() == 0 and align.calls == []
