"""Property tests for lsdflow.lie: the SO(3) helpers, SE(3) and Sim(3).

Every group property runs over fixed-seed samples (``tangent_samples``) from four regimes:
``tiny`` (angles and log-scales ~1e-9), ``small`` (log-uniform from 1e-12 to 0.3, so across the
series / closed-form switch-overs), ``ordinary`` and ``near_pi`` (angles pi - 1e-9 .. pi - 1e-5).
Poses are compared by |log(T_expected^-1 T_actual)|. The exponential maps are checked against an
independent matrix exponential (scaling and squaring of the Taylor series) of the generator.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest

from lsdflow import lie
from lsdflow.lie import (
    SE3,
    Sim3,
    hat,
    quat_to_rot,
    rot_to_quat,
    sim3_w_matrix,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inverse,
    so3_log,
    vee,
)

N_SAMPLES = 50
CASES = ("tiny", "small", "ordinary", "near_pi")
GROUPS = (SE3, Sim3)
_CASE_SEEDS = {"tiny": 11, "small": 12, "ordinary": 13, "near_pi": 14}
_GROUP_SEEDS = {"SE3": 100, "Sim3": 200, "SO3": 300}

by_group = pytest.mark.parametrize("group", GROUPS, ids=lambda g: g.__name__)
by_case = pytest.mark.parametrize("case", CASES)
# Cases whose rotations stay clear of pi, where log is smooth (finite differences do not jump).
by_smooth_case = pytest.mark.parametrize("case", ("tiny", "small", "ordinary"))


# --------------------------------------------------------------------------------------------
# Samples and references
# --------------------------------------------------------------------------------------------
def _angles(case: str, rng: np.random.Generator, n: int) -> np.ndarray:
    if case == "tiny":
        return 10.0 ** rng.uniform(-10.0, -8.0, n)
    if case == "small":
        return 10.0 ** rng.uniform(-12.0, -0.5, n)
    if case == "ordinary":
        return rng.uniform(0.0, 3.0, n)
    if case == "near_pi":
        return math.pi - 10.0 ** rng.uniform(-9.0, -5.0, n)
    raise AssertionError(case)


def _log_scales(case: str, rng: np.random.Generator, n: int) -> np.ndarray:
    signs = rng.choice([-1.0, 1.0], n)
    if case == "tiny":
        return signs * 10.0 ** rng.uniform(-10.0, -8.0, n)
    if case == "small":
        return signs * 10.0 ** rng.uniform(-12.0, -0.5, n)
    return rng.uniform(-1.5, 1.5, n)


def rotation_vectors(case: str, n: int = N_SAMPLES) -> list[np.ndarray]:
    """``n`` rotation vectors with angles from ``case`` about uniformly random axes."""
    rng = np.random.default_rng(_GROUP_SEEDS["SO3"] + _CASE_SEEDS[case])
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return list(axes * _angles(case, rng, n)[:, None])


def tangent_samples(group: type, case: str, n: int = N_SAMPLES) -> list[np.ndarray]:
    """``n`` fixed-seed tangent vectors of ``group``: translation part ~ N(0, 1) per axis."""
    rng = np.random.default_rng(_GROUP_SEEDS[group.__name__] + _CASE_SEEDS[case])
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    w = axes * _angles(case, rng, n)[:, None]
    v = rng.normal(size=(n, 3))
    parts = [v, w] if group is SE3 else [v, w, _log_scales(case, rng, n)[:, None]]
    return list(np.hstack(parts))


def pose_samples(group: type, case: str, n: int = N_SAMPLES) -> list:
    return [group.exp(xi) for xi in tangent_samples(group, case, n)]


def dof(group: type) -> int:
    return 6 if group is SE3 else 7


def pose_error(expected, actual) -> float:
    """|log(expected^-1 @ actual)|: zero exactly when the two transforms are equal."""
    return float(np.linalg.norm((expected.inverse() @ actual).log()))


def expm_reference(X: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a 30-term Taylor series (test reference)."""
    norm = float(np.abs(X).sum(axis=1).max())
    squarings = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.0 else 0
    Y = X / 2.0**squarings
    result = np.eye(X.shape[0])
    term = np.eye(X.shape[0])
    for k in range(1, 30):
        term = term @ Y / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def generator(group: type, xi: np.ndarray) -> np.ndarray:
    """The 4x4 Lie-algebra matrix of ``xi``: [[hat(w) (+ sigma I), v], [0, 0]]."""
    X = np.zeros((4, 4))
    X[:3, :3] = hat(xi[3:6])
    if group is Sim3:
        X[:3, :3] += xi[6] * np.eye(3)
    X[:3, 3] = xi[:3]
    return X


def numerical_jacobian(f: Callable[[np.ndarray], np.ndarray], n: int,
                       h: float = 1e-6) -> np.ndarray:
    """Central differences of ``f`` at 0, one column per input coordinate."""
    columns = []
    for i in range(n):
        e = np.zeros(n)
        e[i] = h
        columns.append((f(e) - f(-e)) / (2.0 * h))
    return np.stack(columns, axis=1)


def rodrigues_reference(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis``, straight from Rodrigues' formula."""
    K = hat(axis)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


# --------------------------------------------------------------------------------------------
# SO(3) helpers
# --------------------------------------------------------------------------------------------
def test_hat_is_the_cross_product_and_vee_inverts_it():
    rng = np.random.default_rng(1)
    for _ in range(N_SAMPLES):
        w, p = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(hat(w) @ p, np.cross(w, p), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(vee(hat(w)), w)


@by_case
def test_so3_log_inverts_so3_exp(case):
    for w in rotation_vectors(case):
        err = np.abs(so3_log(so3_exp(w)) - w).max()
        assert err < 1e-14, f"w={w}: log(exp(w)) off by {err:.3g}"


@by_case
def test_so3_exp_inverts_so3_log(case):
    for w in rotation_vectors(case):
        R = so3_exp(w)
        err = np.abs(so3_exp(so3_log(R)) - R).max()
        assert err < 1e-15, f"w={w}: exp(log(R)) off by {err:.3g}"


@by_case
def test_so3_exp_matches_matrix_exponential(case):
    for w in rotation_vectors(case):
        err = np.abs(so3_exp(w) - expm_reference(hat(w))).max()
        assert err < 1e-14, f"w={w}: exp off by {err:.3g}"


@by_case
def test_so3_exp_gives_orthonormal_matrices(case):
    for w in rotation_vectors(case):
        R = so3_exp(w)
        assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14
        assert abs(np.linalg.det(R) - 1.0) < 1e-14


@pytest.mark.parametrize("delta", [1e-6, 1e-9, 1e-12])
def test_so3_log_is_accurate_just_below_pi(delta):
    rng = np.random.default_rng(2)
    for _ in range(N_SAMPLES):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.pi - delta
        w = so3_log(rodrigues_reference(axis, angle))
        err = np.abs(w - angle * axis).max()
        assert err < 1e-14, f"axis={axis}: log off by {err:.3g}"


def test_so3_log_at_exactly_pi_returns_angle_pi_about_the_axis():
    rng = np.random.default_rng(3)
    for _ in range(N_SAMPLES):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = rodrigues_reference(axis, math.pi)
        w = so3_log(R)
        assert abs(np.linalg.norm(w) - math.pi) < 1e-14
        assert min(np.abs(w - math.pi * axis).max(), np.abs(w + math.pi * axis).max()) < 1e-14
        assert np.abs(so3_exp(w) - R).max() < 1e-14


def test_so3_log_of_identity_is_exactly_zero():
    np.testing.assert_array_equal(so3_log(np.eye(3)), np.zeros(3))


def test_quat_to_rot_of_known_quaternion():
    half = math.pi / 4.0  # 90 degrees about z
    R = quat_to_rot([0.0, 0.0, math.sin(half), math.cos(half)])
    np.testing.assert_allclose(R, [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
                               rtol=0, atol=1e-15)


def test_quat_to_rot_normalises_its_input():
    q = np.array([0.1, -0.2, 0.3, 0.9])
    np.testing.assert_allclose(quat_to_rot(5.0 * q), quat_to_rot(q / np.linalg.norm(q)),
                               rtol=0, atol=1e-15)


def test_quaternion_conversions_of_a_stack_are_those_of_each_element():
    # the one conversion serves single poses (SE3.to_tum) and trajectories (evaluate) alike
    rng = np.random.default_rng(21)
    q = rng.normal(size=(3, 4, 4))
    R = quat_to_rot(q)
    assert R.shape == (3, 4, 3, 3)
    q_back = rot_to_quat(R)
    assert q_back.shape == (3, 4, 4)
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(R[i, j], quat_to_rot(q[i, j]))
            np.testing.assert_array_equal(q_back[i, j], rot_to_quat(R[i, j]))
    assert rot_to_quat(np.zeros((0, 3, 3))).shape == (0, 4)


@pytest.mark.parametrize("call, message", [
    (lambda: rot_to_quat(np.zeros((5, 3, 2))), "shape"),
    (lambda: quat_to_rot(np.zeros((5, 3))), "shape"),
    (lambda: quat_to_rot(np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])),
     r"q_xyzw\[1\].*zero"),
    (lambda: rot_to_quat(np.full((2, 3, 3), math.nan)), "finite"),
])
def test_bad_stacks_raise_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@by_case
def test_rot_to_quat_inverts_quat_to_rot_with_nonnegative_w(case):
    for w in rotation_vectors(case):
        angle = float(np.linalg.norm(w))
        axis = w / angle
        q = np.concatenate([math.sin(angle / 2.0) * axis, [math.cos(angle / 2.0)]])
        for sign in (1.0, -1.0):
            q_back = rot_to_quat(quat_to_rot(sign * q))
            assert q_back[3] >= 0.0
            assert np.abs(q_back - q).max() < 1e-15, f"q={q}: got {q_back}"


@by_case
def test_quat_to_rot_inverts_rot_to_quat(case):
    for w in rotation_vectors(case):
        R = so3_exp(w)
        # a square root, a division and sums of products, each rounded: a few ulps of entries
        # near 1 (1.1e-15 measured on AMD Zen 3, under 1e-15 on the Xeon, same seeds)
        assert np.abs(quat_to_rot(rot_to_quat(R)) - R).max() < 4e-15


@by_case
def test_left_jacobian_inverse_inverts_left_jacobian(case):
    for w in rotation_vectors(case):
        product = so3_left_jacobian_inverse(w) @ so3_left_jacobian(w)
        assert np.abs(product - np.eye(3)).max() < 1e-14


def _left_jacobian_reference(w: np.ndarray) -> np.ndarray:
    # J(w) = sum_k hat(w)^k / (k+1)! is the top-right block of exp([[hat(w), I], [0, 0]]).
    X = np.zeros((6, 6))
    X[:3, :3] = hat(w)
    X[:3, 3:] = np.eye(3)
    return expm_reference(X)[:3, 3:]


_SO3_FUNCTIONS = {
    "exp": (so3_exp, lambda w: expm_reference(hat(w))),
    "left_jacobian": (so3_left_jacobian, _left_jacobian_reference),
    "left_jacobian_inverse": (so3_left_jacobian_inverse,
                              lambda w: np.linalg.inv(_left_jacobian_reference(w))),
}


@pytest.mark.parametrize("name", sorted(_SO3_FUNCTIONS))
def test_so3_functions_are_accurate_on_both_sides_of_the_series_switch(name):
    function, reference = _SO3_FUNCTIONS[name]
    rng = np.random.default_rng(6)
    eps = lie._SERIES_EPS
    for angle in (eps * (1.0 - 1e-9), eps * (1.0 + 1e-9), 0.5 * eps, 2.0 * eps):
        for _ in range(20):
            axis = rng.normal(size=3)
            w = angle * axis / np.linalg.norm(axis)
            err = np.abs(function(w) - reference(w)).max()
            assert err < 1e-15, f"{name} at angle {angle}: off by {err:.3g}"


@by_smooth_case
def test_left_jacobian_is_the_derivative_of_exp(case):
    # exp(w + e) exp(w)^-1 = exp(J(w) e + O(e^2)).
    for w in rotation_vectors(case, n=10):
        R_inv = so3_exp(w).T
        numeric = numerical_jacobian(lambda e: so3_log(so3_exp(w + e) @ R_inv), 3)
        assert np.abs(numeric - so3_left_jacobian(w)).max() < 1e-8


@by_smooth_case
def test_left_jacobian_inverse_is_the_derivative_of_log(case):
    # log(exp(e) R) = log(R) + J(log R)^-1 e + O(e^2).
    for w in rotation_vectors(case, n=10):
        R = so3_exp(w)
        numeric = numerical_jacobian(lambda e: so3_log(so3_exp(e) @ R), 3)
        assert np.abs(numeric - so3_left_jacobian_inverse(w)).max() < 1e-8


# --------------------------------------------------------------------------------------------
# Generic group properties (SE3 and Sim3)
# --------------------------------------------------------------------------------------------
@by_group
@by_case
def test_log_inverts_exp(group, case):
    for xi in tangent_samples(group, case):
        err = np.abs(group.exp(xi).log() - xi).max()
        assert err < 1e-13, f"xi={xi}: log(exp(xi)) off by {err:.3g}"


@by_group
@by_case
def test_exp_inverts_log(group, case):
    for T in pose_samples(group, case):
        err = pose_error(T, group.exp(T.log()))
        assert err < 1e-13, f"{T}: exp(log(T)) off by {err:.3g}"


@by_group
@by_case
def test_exp_matches_matrix_exponential_of_generator(group, case):
    for xi in tangent_samples(group, case):
        expected = expm_reference(generator(group, xi))
        err = np.abs(group.exp(xi).matrix() - expected).max() / np.abs(expected).max()
        assert err < 1e-13, f"xi={xi}: exp off by {err:.3g} (relative)"


@by_group
def test_exp_of_zero_is_exactly_identity(group):
    T = group.exp(np.zeros(dof(group)))
    np.testing.assert_array_equal(T.matrix(), np.eye(4))


@by_group
def test_log_of_identity_is_exactly_zero(group):
    np.testing.assert_array_equal(group.identity().log(), np.zeros(dof(group)))
    np.testing.assert_array_equal(group().matrix(), np.eye(4))


@by_group
@by_case
def test_compose_with_inverse_is_identity(group, case):
    identity = group.identity()
    for T in pose_samples(group, case):
        assert pose_error(identity, T @ T.inverse()) < 1e-13
        assert pose_error(identity, T.inverse() @ T) < 1e-13


@by_group
@by_case
def test_inverse_of_exp_is_exp_of_negated_tangent(group, case):
    for xi in tangent_samples(group, case):
        assert pose_error(group.exp(-xi), group.exp(xi).inverse()) < 1e-13


@by_group
@by_case
def test_composition_is_associative(group, case):
    poses = pose_samples(group, case)
    for a, b, c in zip(poses, poses[1:], poses[2:]):
        assert pose_error((a @ b) @ c, a @ (b @ c)) < 1e-13


@by_group
@by_case
def test_composition_matches_matrix_product(group, case):
    poses = pose_samples(group, case)
    for a, b in zip(poses, poses[1:]):
        np.testing.assert_allclose((a @ b).matrix(), a.matrix() @ b.matrix(), rtol=0, atol=1e-14)


@by_group
@by_case
def test_act_matches_homogeneous_matrix_product(group, case):
    points = np.random.default_rng(4).normal(size=(20, 3))
    homogeneous = np.hstack([points, np.ones((20, 1))])
    for T in pose_samples(group, case):
        expected = (homogeneous @ T.matrix().T)[:, :3]
        np.testing.assert_allclose(T.act(points), expected, rtol=0, atol=1e-14)
        np.testing.assert_allclose(T.act(points[0]), expected[0], rtol=0, atol=1e-14)


@by_group
@by_case
def test_act_of_composition_is_composition_of_acts(group, case):
    points = np.random.default_rng(5).normal(size=(20, 3))
    poses = pose_samples(group, case)
    for a, b in zip(poses, poses[1:]):
        np.testing.assert_allclose((a @ b).act(points), a.act(b.act(points)), rtol=0, atol=1e-13)


@by_group
@by_case
def test_adjoint_conjugates_exponentials(group, case):
    poses = pose_samples(group, case)
    increments = tangent_samples(group, "ordinary")
    for T, xi in zip(poses, increments):
        xi = 0.3 * xi  # keep Adj xi's rotation below pi so that exp(Adj xi) is unambiguous
        lhs = T @ group.exp(xi) @ T.inverse()
        assert pose_error(group.exp(T.adjoint() @ xi), lhs) < 1e-13


@by_group
@by_case
def test_adjoint_is_the_derivative_of_conjugation(group, case):
    # d/de log(T exp(e) T^-1) at e = 0 equals Adj(T).
    for T in pose_samples(group, case, n=10):
        T_inv = T.inverse()
        numeric = numerical_jacobian(lambda e: (T @ group.exp(e) @ T_inv).log(), dof(group))
        adj = T.adjoint()
        assert np.abs(numeric - adj).max() < 1e-8 * max(1.0, np.abs(adj).max())


@by_group
@by_case
def test_log_of_left_increment_has_identity_derivative(group, case):
    # d/de log(exp(e) T T^-1) at e = 0 is the identity.
    for T in pose_samples(group, case, n=10):
        numeric = numerical_jacobian(lambda e: (group.exp(e) @ T @ T.inverse()).log(), dof(group))
        assert np.abs(numeric - np.eye(dof(group))).max() < 1e-8


@by_group
@by_case
def test_matrix_round_trip(group, case):
    for T in pose_samples(group, case):
        assert pose_error(T, group.from_matrix(T.matrix())) < 1e-14


@by_group
def test_elements_are_read_only(group):
    T = group.exp(tangent_samples(group, "ordinary", n=1)[0])
    with pytest.raises(ValueError):
        T.R[0, 0] = 2.0
    with pytest.raises(ValueError):
        T.t[0] = 2.0
    with pytest.raises(AttributeError):
        T.t = np.zeros(3)


@by_group
def test_random_is_deterministic_for_a_seed_and_respects_rot_scale(group):
    a = [group.random(np.random.default_rng(7), 2.0, 0.5) for _ in range(2)]
    np.testing.assert_array_equal(a[0].matrix(), a[1].matrix())
    rng = np.random.default_rng(8)
    assert all(group.random(rng, 1.0, 0.5).rotation_angle() <= 0.5 for _ in range(N_SAMPLES))


# --------------------------------------------------------------------------------------------
# SE3 specifics
# --------------------------------------------------------------------------------------------
@by_case
def test_se3_tum_round_trip_has_nonnegative_qw(case):
    for T in pose_samples(SE3, case):
        fields = T.to_tum()
        assert len(fields) == 7 and all(isinstance(f, float) for f in fields)
        assert fields[6] >= 0.0
        np.testing.assert_array_equal(fields[:3], T.t)
        assert pose_error(T, SE3.from_tum(*fields)) < 1e-15


def test_se3_from_tum_normalises_the_quaternion():
    T = SE3.from_tum(1.0, 2.0, 3.0, 0.0, 0.0, 2.0, 2.0)  # 90 degrees about z, length 2*sqrt(2)
    expected = SE3(so3_exp([0.0, 0.0, math.pi / 2.0]), [1.0, 2.0, 3.0])
    assert pose_error(expected, T) < 1e-15


def test_se3_from_matrix_reorthonormalises_a_noisy_rotation():
    rng = np.random.default_rng(9)
    for _ in range(N_SAMPLES):
        T = SE3.random(rng, 1.0, math.pi)
        M = T.matrix()
        M[:3, :3] += 1e-7 * rng.normal(size=(3, 3))
        repaired = SE3.from_matrix(M)
        assert np.abs(repaired.R.T @ repaired.R - np.eye(3)).max() < 1e-14
        assert pose_error(T, repaired) < 1e-6


def test_se3_translation_norm_and_rotation_angle_of_known_pose():
    T = SE3(so3_exp([0.0, 0.3, 0.0]), [3.0, 0.0, 4.0])
    assert T.translation_norm() == pytest.approx(5.0, abs=1e-15)
    assert T.rotation_angle() == pytest.approx(0.3, abs=1e-15)


def test_se3_exp_of_pure_translation_is_that_translation():
    T = SE3.exp([1.0, -2.0, 3.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(T.R, np.eye(3))
    np.testing.assert_array_equal(T.t, [1.0, -2.0, 3.0])


def test_se3_repr_shows_translation_and_quaternion():
    text = repr(SE3(so3_exp([0.0, 0.0, math.pi / 2.0]), [1.5, 0.0, -2.0]))
    assert text == "SE3(t=[1.5, 0, -2], q_xyzw=[0, 0, 0.707107, 0.707107])"


def test_se3_composition_rejects_other_types():
    with pytest.raises(TypeError):
        SE3() @ Sim3()


# --------------------------------------------------------------------------------------------
# Sim3 specifics
# --------------------------------------------------------------------------------------------
@by_case
def test_sim3_with_zero_sigma_equals_se3_exp(case):
    for xi in tangent_samples(SE3, case):
        S = Sim3.exp(np.append(xi, 0.0))
        assert S.s == 1.0
        assert pose_error(SE3.exp(xi), S.to_se3()) < 1e-14


@by_case
def test_sim3_with_tiny_sigma_is_close_to_se3_exp(case):
    sigma = 1e-10
    for xi in tangent_samples(SE3, case):
        S = Sim3.exp(np.append(xi, sigma))
        assert abs(S.s - 1.0) < 2.0 * sigma
        # W(w, sigma) - J(w) = O(sigma), with |v| of order 1.
        assert pose_error(SE3.exp(xi), S.to_se3()) < 10.0 * sigma


@by_case
def test_sim3_scales_compose_multiplicatively(case):
    poses = pose_samples(Sim3, case)
    for a, b in zip(poses, poses[1:]):
        assert (a @ b).s == pytest.approx(a.s * b.s, rel=1e-15)
        assert (a @ b).log()[6] == pytest.approx(a.log()[6] + b.log()[6], abs=1e-15)
        assert a.inverse().s == pytest.approx(1.0 / a.s, rel=1e-15)


def test_sim3_exp_of_pure_sigma_is_a_pure_scaling():
    S = Sim3.exp([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.log(3.0)])
    np.testing.assert_array_equal(S.R, np.eye(3))
    np.testing.assert_array_equal(S.t, np.zeros(3))
    assert S.s == pytest.approx(3.0, rel=1e-15)
    np.testing.assert_allclose(S.act([1.0, 2.0, 3.0]), [3.0, 6.0, 9.0], rtol=1e-15)


def test_sim3_w_matrix_with_zero_sigma_is_the_left_jacobian():
    for w in rotation_vectors("small") + rotation_vectors("ordinary"):
        assert np.abs(sim3_w_matrix(w, 0.0) - so3_left_jacobian(w)).max() < 1e-15


def test_sim3_w_matrix_is_accurate_on_both_sides_of_the_series_switch():
    # W(w, sigma) is the top-right block of exp([[hat(w) + sigma I, I], [0, 0]]).
    rng = np.random.default_rng(10)
    eps = lie._SIM3_SERIES_EPS
    for radius in (eps * (1.0 - 1e-9), eps * (1.0 + 1e-9), 0.1 * eps, 10.0 * eps):
        for _ in range(20):
            direction = rng.normal(size=4)
            direction *= radius / np.linalg.norm(direction)
            w, sigma = direction[:3], float(direction[3])
            X = np.zeros((6, 6))
            X[:3, :3] = hat(w) + sigma * np.eye(3)
            X[:3, 3:] = np.eye(3)
            expected = expm_reference(X)[:3, 3:]
            err = np.abs(sim3_w_matrix(w, sigma) - expected).max()
            assert err < 1e-15, f"|(w, sigma)| = {radius}: W off by {err:.3g}"


@by_case
def test_sim3_from_se3_and_to_se3_round_trip(case):
    for T in pose_samples(SE3, case):
        S = Sim3.from_se3(T, 2.5)
        assert S.scale == 2.5
        assert pose_error(T, S.to_se3()) == 0.0


def test_sim3_from_matrix_recovers_the_scale():
    rng = np.random.default_rng(11)
    for _ in range(N_SAMPLES):
        S = Sim3.random(rng, 1.0, math.pi, 2.0)
        assert Sim3.from_matrix(S.matrix()).s == pytest.approx(S.s, rel=1e-14)


def test_sim3_matrix_has_scaled_rotation_block():
    S = Sim3(so3_exp([0.1, 0.2, 0.3]), [1.0, 2.0, 3.0], 2.0)
    np.testing.assert_array_equal(S.matrix()[:3, :3], 2.0 * S.R)
    np.testing.assert_array_equal(S.matrix()[:3, 3], S.t)


# --------------------------------------------------------------------------------------------
# Rejected input
# --------------------------------------------------------------------------------------------
_NOT_A_ROTATION = np.diag([1.0, 1.0, 1.1])
_REFLECTION_4x4 = np.diag([1.0, 1.0, -1.0, 1.0])
_BAD_BOTTOM_ROW = np.eye(4) + np.eye(4, k=-3)
_NAN3 = [0.0, math.nan, 0.0]

BAD_CALLS = [
    ("hat-shape", lambda: hat(np.zeros(4)), "shape"),
    ("vee-shape", lambda: vee(np.zeros((3, 2))), "shape"),
    ("so3_exp-nan", lambda: so3_exp(_NAN3), "finite"),
    ("so3_log-shape", lambda: so3_log(np.eye(4)), "shape"),
    ("so3_log-inf", lambda: so3_log(np.full((3, 3), math.inf)), "finite"),
    ("quat-shape", lambda: quat_to_rot([0.0, 0.0, 1.0]), "shape"),
    ("quat-zero", lambda: quat_to_rot(np.zeros(4)), "zero length"),
    ("rot_to_quat-shape", lambda: rot_to_quat(np.eye(2)), "shape"),
    ("jinv-2pi", lambda: so3_left_jacobian_inverse([2.0 * math.pi, 0.0, 0.0]), "singular"),
    ("w_matrix-nan-sigma", lambda: sim3_w_matrix(np.zeros(3), math.nan), "finite"),
    ("se3-R-shape", lambda: SE3(np.eye(2), np.zeros(3)), "shape"),
    ("se3-t-shape", lambda: SE3(np.eye(3), np.zeros(2)), "shape"),
    ("se3-R-not-rotation", lambda: SE3(_NOT_A_ROTATION), "orthonormal"),
    ("se3-R-reflection", lambda: SE3(np.diag([1.0, 1.0, -1.0])), "determinant"),
    ("se3-exp-shape", lambda: SE3.exp(np.zeros(7)), "shape"),
    ("se3-exp-inf", lambda: SE3.exp([0.0, 0.0, math.inf, 0.0, 0.0, 0.0]), "finite"),
    ("se3-act-shape", lambda: SE3().act(np.zeros((5, 4))), "shape"),
    ("se3-act-nan", lambda: SE3().act(_NAN3), "finite"),
    ("se3-from_matrix-shape", lambda: SE3.from_matrix(np.eye(3)), "shape"),
    ("se3-from_matrix-bottom-row", lambda: SE3.from_matrix(_BAD_BOTTOM_ROW), "bottom row"),
    ("se3-from_matrix-reflection", lambda: SE3.from_matrix(_REFLECTION_4x4), "determinant"),
    ("se3-from_matrix-scaled", lambda: SE3.from_matrix(np.diag([2.0, 2.0, 2.0, 1.0])),
     "singular values"),
    ("se3-from_tum-nan", lambda: SE3.from_tum(0.0, 0.0, math.nan, 0.0, 0.0, 0.0, 1.0), "finite"),
    ("se3-from_tum-zero-quat", lambda: SE3.from_tum(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
     "zero length"),
    ("se3-random-rot_scale", lambda: SE3.random(np.random.default_rng(0), 1.0, 4.0), "rot_scale"),
    ("se3-random-rng", lambda: SE3.random(0), "rng"),
    ("sim3-negative-scale", lambda: Sim3(s=-1.0), "> 0"),
    ("sim3-zero-scale", lambda: Sim3(s=0.0), "> 0"),
    ("sim3-nan-scale", lambda: Sim3(s=math.nan), "finite"),
    ("sim3-exp-shape", lambda: Sim3.exp(np.zeros(6)), "shape"),
    ("sim3-exp-huge-sigma", lambda: Sim3.exp([0.0] * 6 + [800.0]), "sigma"),
    ("sim3-from_matrix-reflection", lambda: Sim3.from_matrix(_REFLECTION_4x4), "determinant"),
    ("sim3-from_se3-type", lambda: Sim3.from_se3(Sim3()), "SE3"),
    ("sim3-from_se3-scale", lambda: Sim3.from_se3(SE3(), 0.0), "> 0"),
]


@pytest.mark.parametrize("call, message", [c[1:] for c in BAD_CALLS], ids=[c[0] for c in BAD_CALLS])
def test_bad_input_raises_value_error_with_message(call, message):
    with pytest.raises(ValueError, match=message):
        call()
