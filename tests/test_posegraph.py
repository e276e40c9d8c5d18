"""The keyframe pose graph (lsdflow.posegraph, facts §13): conventions against gtsam, the
information permutation, the between convention, loop closure with drift and scale drift."""
from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from lsdflow.lie import Sim3, so3_exp
from lsdflow.posegraph import (
    GTSAM_FROM_LSDFLOW, HUBER_CONSTRAINT, PERMUTATION, BackgroundOptimizer, PoseGraph,
    graph_distances, information_from_gtsam, information_to_gtsam, sim3_from_gtsam,
    sim3_to_gtsam, tangent_from_gtsam, tangent_to_gtsam,
)


def _close(a: Sim3, b: Sim3, tol: float) -> bool:
    return float(np.abs(a.matrix() - b.matrix()).max()) <= tol


def _random_spd(rng: np.random.Generator, cond: float = 1e3) -> np.ndarray:
    """A random symmetric positive definite 7x7 with eigenvalues spread over ``cond``."""
    Q, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    return Q @ np.diag(np.geomspace(1.0, cond, 7)) @ Q.T


# --------------------------------------------------------------------------------------------
# conversions
# --------------------------------------------------------------------------------------------
def test_conversion_round_trip_action_and_homomorphism():
    rng = np.random.default_rng(1)
    p = rng.normal(size=3)
    for _ in range(20):
        a, b = Sim3.random(rng), Sim3.random(rng)
        ga, gb = sim3_to_gtsam(a), sim3_to_gtsam(b)
        assert _close(sim3_from_gtsam(ga), a, 1e-12)
        np.testing.assert_allclose(ga.transformFrom(p), a.act(p), rtol=0, atol=1e-12)
        assert _close(sim3_from_gtsam(ga * gb), a @ b, 1e-12)
        assert _close(sim3_from_gtsam(ga.inverse()), a.inverse(), 1e-12)
        assert _close(sim3_from_gtsam(ga.between(gb)), a.inverse() @ b, 1e-12)


def test_tangent_order_exp_and_log_agree_up_to_the_permutation():
    rng = np.random.default_rng(2)
    for _ in range(20):
        xi = rng.normal(size=7) * 0.5
        G = gtsam.Similarity3.Expmap(tangent_to_gtsam(xi))
        assert _close(sim3_from_gtsam(G), Sim3.exp(xi), 1e-12)
        np.testing.assert_allclose(
            tangent_from_gtsam(gtsam.Similarity3.Logmap(sim3_to_gtsam(Sim3.exp(xi)))), xi,
            rtol=0, atol=1e-12)
        # Without the permutation the two exponentials differ: the order really is different.
        assert not _close(sim3_from_gtsam(gtsam.Similarity3.Expmap(xi)), Sim3.exp(xi), 1e-3)
    assert list(GTSAM_FROM_LSDFLOW) == [3, 4, 5, 0, 1, 2, 6]
    np.testing.assert_array_equal(PERMUTATION @ np.arange(7.0), [3, 4, 5, 0, 1, 2, 6])


def test_between_factor_cost_is_the_quadratic_form_of_the_right_perturbation():
    """gtsam's factor with information_to_gtsam(H) costs exactly 0.5 δ^T H δ when the measured
    relative pose is T_ab exp(δ) (δ in lsdflow order): the permutation is right."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        T_a, T_ab = Sim3.random(rng), Sim3.random(rng)
        delta = rng.normal(size=7) * 0.3
        H = _random_spd(rng)
        T_b = T_a @ T_ab @ Sim3.exp(delta)
        factor = gtsam.BetweenFactorSimilarity3(
            0, 1, sim3_to_gtsam(T_ab),
            gtsam.noiseModel.Gaussian.Information(information_to_gtsam(H)))
        values = gtsam.Values()
        values.insert(0, sim3_to_gtsam(T_a))
        values.insert(1, sim3_to_gtsam(T_b))
        np.testing.assert_allclose(factor.unwhitenedError(values), tangent_to_gtsam(delta),
                                   rtol=0, atol=1e-9)
        assert factor.error(values) == pytest.approx(0.5 * delta @ H @ delta, rel=1e-9)
        # The unpermuted matrix gives a different cost (the test can tell).
        wrong = gtsam.BetweenFactorSimilarity3(
            0, 1, sim3_to_gtsam(T_ab), gtsam.noiseModel.Gaussian.Information(H))
        assert abs(wrong.error(values) - factor.error(values)) > 1e-3 * factor.error(values)


def test_left_perturbation_information_is_re_expressed_with_the_adjoint():
    rng = np.random.default_rng(4)
    for _ in range(10):
        T_a, T_ab = Sim3.random(rng), Sim3.random(rng)
        delta = rng.normal(size=7) * 0.3
        H = _random_spd(rng)
        T_b = T_a @ Sim3.exp(delta) @ T_ab           # exp(δ) T_ab measured
        factor = gtsam.BetweenFactorSimilarity3(
            0, 1, sim3_to_gtsam(T_ab), gtsam.noiseModel.Gaussian.Information(
                information_to_gtsam(H, T_ab, tangent="left")))
        values = gtsam.Values()
        values.insert(0, sim3_to_gtsam(T_a))
        values.insert(1, sim3_to_gtsam(T_b))
        assert factor.error(values) == pytest.approx(0.5 * delta @ H @ delta, rel=1e-8)
    H = _random_spd(rng)
    np.testing.assert_allclose(information_from_gtsam(information_to_gtsam(H)), H, atol=1e-12)


# --------------------------------------------------------------------------------------------
# small graphs
# --------------------------------------------------------------------------------------------
def test_between_convention_edge_is_first_inverse_times_second():
    """An edge (a, b, T_ab) puts b at T_a @ T_ab (LSD-SLAM's secondToFirst, facts §13)."""
    rng = np.random.default_rng(5)
    T0, T01 = Sim3.random(rng), Sim3.random(rng, trans_scale=0.3, rot_scale=0.5)
    g = PoseGraph()
    g.add_keyframe(0, T0)
    g.add_keyframe(1, Sim3.identity())
    g.add_edge(0, 1, T01, np.eye(7) * 100.0, kind="parent", huber=None)
    g.optimize()
    assert _close(g.pose(0), T0, 0.0)                 # the anchor is exact
    assert _close(g.pose(1), T0 @ T01, 1e-9)


def test_anisotropic_information_gives_the_weighted_compromise():
    """Two conflicting edges 0->1 with different anisotropic information: the optimum of vertex 1
    is, to first order, (H1 + H2)^-1 (H1 d1 + H2 d2) in lsdflow's (υ, ω, σ) order."""
    rng = np.random.default_rng(6)
    d1 = rng.normal(size=7) * 1e-3
    d2 = rng.normal(size=7) * 1e-3
    # Edge 1 trusts translation x, rotation z and the scale; edge 2 the rest.
    H1 = np.diag([1e4, 1.0, 1.0, 1.0, 1.0, 1e4, 1e4])
    H2 = np.diag([1.0, 1e4, 1e4, 1e4, 1e4, 1.0, 1.0]) + _random_spd(rng, 10.0)
    expected = np.linalg.solve(H1 + H2, H1 @ d1 + H2 @ d2)

    g = PoseGraph()
    g.add_keyframe(0, Sim3.identity())
    g.add_keyframe(1, Sim3.identity())
    g.add_edge(0, 1, Sim3.exp(d1), H1, huber=None)
    g.add_edge(0, 1, Sim3.exp(d2), H2, huber=None)
    g.optimize()
    got = g.pose(1).log()
    # The conflicts are 1e-3, so second-order terms are ~1e-6.
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-6)
    # The weighting matters: the plain mean is far from it (component-wise up to ~1e-3).
    assert np.abs(got - 0.5 * (d1 + d2)).max() > 1e-4
    # And feeding gtsam the unpermuted matrices would land elsewhere.
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorSimilarity3(0, gtsam.Similarity3(),
                                           gtsam.noiseModel.Isotropic.Sigma(7, 1e-6)))
    for d, H in ((d1, H1), (d2, H2)):
        graph.add(gtsam.BetweenFactorSimilarity3(0, 1, sim3_to_gtsam(Sim3.exp(d)),
                                                 gtsam.noiseModel.Gaussian.Information(H)))
    values = gtsam.Values()
    values.insert(0, gtsam.Similarity3())
    values.insert(1, gtsam.Similarity3())
    wrong = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    wrong_xi = sim3_from_gtsam(wrong.atSimilarity3(1)).log()
    assert np.abs(wrong_xi - expected).max() > 1e-4


def test_huber_kernel_limits_an_outlier_edge():
    """Three agreeing edges and one grossly wrong one between two keyframes: least squares takes
    the mean, the Huber kernel (in Mahalanobis units, like g2o's) stays with the majority."""
    def solve(huber):
        g = PoseGraph()
        g.add_keyframe(0, Sim3.identity())
        g.add_keyframe(1, Sim3.identity())
        info = np.eye(7) * 1e4
        for x in (0.99, 1.0, 1.01, 5.0):                  # the last is the outlier; truth is 1
            g.add_edge(0, 1, Sim3(t=[x, 0.0, 0.0]), info, huber=huber)
        g.optimize()
        return g.pose(1).t[0]

    x_l2, x_huber = solve(None), solve(HUBER_CONSTRAINT / 50.0)
    assert x_l2 == pytest.approx(2.0, abs=1e-6)          # the mean of the four
    assert abs(x_huber - 1.0) < 0.05 * abs(x_l2 - 1.0)


# --------------------------------------------------------------------------------------------
# loops
# --------------------------------------------------------------------------------------------
def _square_loop(n_per_side: int = 5, side: float = 2.0) -> list[Sim3]:
    """Camera-to-world ground truth around a square in the x-z plane, looking along the path,
    turning 90 degrees at each corner; the last pose is back at the first position."""
    poses = []
    step = side / n_per_side
    pos = np.zeros(3)
    for corner in range(4):
        R = so3_exp([0.0, -corner * math.pi / 2.0, 0.0])
        direction = R @ np.array([0.0, 0.0, 1.0])
        for _ in range(n_per_side):
            poses.append(Sim3(R, pos.copy()))
            pos = pos + step * direction
    poses.append(Sim3(so3_exp([0.0, -2.0 * math.pi, 0.0]), pos.copy()))   # back at the start
    return poses


def _drifting_loop_graph(truth: list[Sim3], drift: Sim3, loop_information: float
                         ) -> tuple[PoseGraph, dict[int, Sim3]]:
    """Odometry edges truth_rel @ drift (systematic drift), initial guesses chained from them, one
    loop edge between the last and the first keyframe with the true relative pose."""
    g = PoseGraph()
    guess = truth[0]
    info = np.diag([1e4, 1e4, 1e4, 1e5, 1e5, 1e5, 1e5])     # υ, ω, σ
    g.add_keyframe(0, guess)
    for k in range(1, len(truth)):
        rel = truth[k - 1].inverse() @ truth[k] @ drift
        guess = guess @ rel
        g.add_keyframe(k, guess)
        g.add_edge(k - 1, k, rel, info, kind="parent", huber=None)
    last = len(truth) - 1
    g.add_edge(last, 0, truth[last].inverse() @ truth[0], info * loop_information,
               kind="constraint", huber=None)
    return g, g.poses()


def _position_errors(poses: dict[int, Sim3], truth: list[Sim3]) -> np.ndarray:
    return np.array([np.linalg.norm(poses[k].t - truth[k].t) for k in range(len(truth))])


def test_square_loop_with_drift_closes():
    truth = _square_loop()
    # Per step: 1 cm sideways, 0.5 degrees of yaw, 0.2 degrees of pitch (about x).
    drift = Sim3(so3_exp([0.0035, 0.0087, 0.0]), [0.01, 0.0, 0.0])
    g, before = _drifting_loop_graph(truth, drift, loop_information=10.0)
    last = len(truth) - 1
    gap_before = np.linalg.norm(before[last].t - before[0].t)
    err_before = _position_errors(before, truth)
    result = g.optimize()
    after = g.poses()
    gap_after = np.linalg.norm(after[last].t - after[0].t)
    err_after = _position_errors(after, truth)
    # Measured (gtsam 4.3.0): gap 0.2526 m -> 0.0001 m; mean position error 0.1428 -> 0.0378 m,
    # max 0.2526 -> 0.0688 m (the systematic per-edge drift stays in the shape); 3 LM iterations;
    # graph error 18283 -> 75.
    assert gap_before > 0.2
    assert gap_after < 0.005
    assert err_after.mean() < 0.35 * err_before.mean()
    assert err_after.max() < 0.35 * err_before.max()
    assert result.error_after < 1e-2 * result.error_before
    assert g.pose(0) is not None and _close(g.pose(0), truth[0], 0.0)


def test_square_loop_with_scale_drift_is_corrected():
    """Sim(3): odometry whose scale grows 2 % per keyframe; the loop edge fixes the scale too."""
    truth = _square_loop()
    drift = Sim3(so3_exp([0.0, 0.005, 0.0]), [0.0, 0.0, 0.0], s=1.02)
    g, before = _drifting_loop_graph(truth, drift, loop_information=10.0)
    last = len(truth) - 1
    scale_before = before[last].s
    gap_before = np.linalg.norm(before[last].t - before[0].t)
    g.optimize()
    after = g.poses()
    gap_after = np.linalg.norm(after[last].t - after[0].t)
    err_before, err_after = _position_errors(before, truth), _position_errors(after, truth)
    # Measured (gtsam 4.3.0): last keyframe's scale 1.4859 -> 1.0020 (truth 1); gap 0.7089 ->
    # 0.0000 m; mean position error 0.2833 -> 0.0016 m, max 0.7089 -> 0.0030 m; 4 LM iterations.
    assert scale_before > 1.4
    assert abs(after[last].s - 1.0) < 0.01
    assert gap_before > 0.5 and gap_after < 0.005
    assert err_after.mean() < 0.02 * err_before.mean()


def test_optimisation_is_deterministic():
    truth = _square_loop(4)
    drift = Sim3(so3_exp([0.0, 0.01, 0.0]), [0.01, 0.0, 0.0], s=1.01)
    runs = []
    for _ in range(2):
        g, _ = _drifting_loop_graph(truth, drift, loop_information=5.0)
        g.optimize()
        runs.append(b"".join(T.matrix().tobytes() for T in g.poses().values()))
    assert runs[0] == runs[1]


def test_background_optimiser_threaded_and_lock_step_agree():
    truth = _square_loop(4)
    drift = Sim3(so3_exp([0.0, 0.01, 0.0]), [0.01, 0.0, 0.0])
    g_sync, _ = _drifting_loop_graph(truth, drift, 5.0)
    seen = []
    sync = BackgroundOptimizer(g_sync, deterministic=True,
                               on_optimized=lambda r, p: seen.append(len(p)))
    r = sync.notify()
    assert r is not None and r.edges == len(truth) and seen == [len(truth)]

    g_thr, _ = _drifting_loop_graph(truth, drift, 5.0)
    with BackgroundOptimizer(g_thr, deterministic=False) as bg:
        assert bg.notify() is None
        assert bg.wait_idle(timeout=60.0)
    assert len(bg.results) >= 1
    for k, T in g_sync.poses().items():
        assert _close(T, g_thr.pose(k), 1e-9)


def test_vertices_added_during_an_optimisation_follow_their_neighbour():
    g = PoseGraph()
    g.add_keyframe(0, Sim3.identity())
    g.add_keyframe(1, Sim3(t=[1.0, 0.0, 0.0]))
    old = g.poses()
    g.add_keyframe(2, Sim3(t=[2.0, 0.0, 0.0]))            # "added while the solver ran"
    g.add_edge(1, 2, Sim3(t=[1.0, 0.0, 0.0]), np.eye(7), kind="parent")
    moved = Sim3(t=[1.0, 0.5, 0.0])
    with g._lock:
        g._merge({0: old[0], 1: moved}, old)
    assert _close(g.pose(1), moved, 0.0)
    assert _close(g.pose(2), Sim3(t=[2.0, 0.5, 0.0]), 1e-12)


# --------------------------------------------------------------------------------------------
# bookkeeping and output
# --------------------------------------------------------------------------------------------
def test_graph_queries_and_distances():
    g = PoseGraph()
    for k in (3, 5, 7, 9):
        g.add_keyframe(k, Sim3.identity())
    g.add_edge(3, 5, Sim3.identity(), np.eye(7), kind="parent")
    g.add_edge(5, 7, Sim3.identity(), np.eye(7), kind="parent")
    assert g.anchor == 3 and len(g) == 4 and 9 in g and 4 not in g
    assert g.neighbours(5) == {3, 7}
    assert g.graph_distances(3) == {3: 0, 5: 1, 7: 2}
    assert graph_distances(g.adjacency(), 9) == {9: 0}


def test_bad_input_is_rejected():
    g = PoseGraph()
    g.add_keyframe(0, Sim3.identity())
    g.add_keyframe(1, Sim3.identity())
    with pytest.raises(ValueError, match="already"):
        g.add_keyframe(0, Sim3.identity())
    with pytest.raises(KeyError):
        g.add_edge(0, 2, Sim3.identity(), np.eye(7))
    with pytest.raises(ValueError, match="kind"):
        g.add_edge(0, 1, Sim3.identity(), np.eye(7), kind="loop")
    with pytest.raises(ValueError, match="positive definite"):
        g.add_edge(0, 1, Sim3.identity(), np.diag([1.0] * 6 + [0.0]))
    with pytest.raises(ValueError, match="7x7"):
        g.add_edge(0, 1, Sim3.identity(), np.eye(6))
    with pytest.raises(ValueError, match="different"):
        g.add_edge(1, 1, Sim3.identity(), np.eye(7))
    assert g.edges() == []


def test_write_graph_lines_parse_back(tmp_path):
    rng = np.random.default_rng(8)
    g = PoseGraph()
    for k in range(3):
        g.add_keyframe(k, Sim3.random(rng))
    m01 = Sim3.random(rng)
    m20 = Sim3.random(rng)
    g.add_edge(0, 1, m01, np.eye(7), kind="parent", residual=3.25)
    g.add_edge(2, 0, m20, np.eye(7), kind="constraint")
    path = tmp_path / "graph.txt"
    g.write_graph(path)
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == 2
    for line, (a, b, kind, m, res) in zip(lines, [(0, 1, "parent", m01, 3.25),
                                                 (2, 0, "constraint", m20, math.nan)]):
        f = line.split()
        assert len(f) == 12
        assert (int(f[0]), int(f[1]), f[2]) == (a, b, kind)
        v = [float(x) for x in f[3:]]
        from lsdflow.lie import SE3
        T = Sim3.from_se3(SE3.from_tum(*v[:7]), v[7])
        assert _close(T, m, 1e-7)
        assert (math.isnan(v[8]) and math.isnan(res)) or v[8] == res
    assert [p.name for p in tmp_path.iterdir()] == ["graph.txt"]
