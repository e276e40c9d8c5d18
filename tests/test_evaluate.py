"""Tests of host/evaluate.py (TUM trajectory I/O, association, Umeyama, ATE, RPE) and host/plots.py.

Known-answer tests where the maths gives the answer (a rigid or similar copy has zero error, a
constant offset or drift has a known error), and a cross-check against ``evo`` on a random noisy
trajectory (skipped when evo is not installed).
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.errors import InputError
from lsdflow.evaluate import (
    associate,
    ate,
    evaluate_trajectory,
    matrices_to_poses,
    poses_to_matrices,
    quat_to_rot,
    read_tum_trajectory,
    rot_to_quat,
    rpe,
    transform_trajectory,
    umeyama,
    write_tum_trajectory,
)
from lsdflow.plots import plot_series, plot_trajectories

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------

def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return quat_to_rot(q / np.linalg.norm(q))


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _random_trajectory(rng: np.random.Generator, n: int, rate_hz: float = 30.0, t0: float = 100.0):
    """A smooth random camera motion: stamps (n,), poses (n, 7)."""
    stamps = t0 + np.arange(n) / rate_hz
    velocity = np.cumsum(rng.normal(scale=0.02, size=(n, 3)), axis=0)
    positions = np.cumsum(velocity, axis=0) / rate_hz
    rot = np.eye(3)
    mats = np.zeros((n, 4, 4))
    for k in range(n):
        rot = rot @ _axis_angle(rng.normal(size=3), rng.normal(scale=0.02))
        mats[k, :3, :3] = rot
        mats[k, :3, 3] = positions[k]
        mats[k, 3, 3] = 1.0
    return stamps, matrices_to_poses(mats)


def _similarity(rng: np.random.Generator, scale: float) -> tuple[np.ndarray, np.ndarray, float]:
    return _random_rotation(rng), rng.normal(size=3), scale


# ----------------------------------------------------------------------------------------------
# quaternion helpers
# ----------------------------------------------------------------------------------------------

def test_quaternion_rotation_round_trip():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    back = rot_to_quat(quat_to_rot(q))
    np.testing.assert_allclose(back, q, atol=1e-12)


def test_rot_to_quat_handles_half_turns():
    for axis in np.eye(3):
        r = _axis_angle(axis, math.pi)
        np.testing.assert_allclose(quat_to_rot(rot_to_quat(r)), r, atol=1e-12)


# ----------------------------------------------------------------------------------------------
# TUM files
# ----------------------------------------------------------------------------------------------

def test_write_then_read_round_trips(tmp_path: Path):
    rng = np.random.default_rng(1)
    stamps, poses = _random_trajectory(rng, 20)
    f = tmp_path / "traj.txt"
    write_tum_trajectory(f, stamps, poses)
    s2, p2 = read_tum_trajectory(f)
    np.testing.assert_allclose(s2, stamps, rtol=0, atol=5e-7)
    np.testing.assert_allclose(p2, poses, rtol=1e-8, atol=1e-9)


def test_write_formats_stamps_with_six_decimals_and_values_with_nine_digits(tmp_path: Path):
    f = tmp_path / "traj.txt"
    write_tum_trajectory(f, [1305031102.25], [[1 / 3, 0, -2.5, 0, 0, 0, 1]])
    lines = [ln for ln in f.read_text().splitlines() if not ln.startswith("#")]
    assert lines == ["1305031102.250000 0.333333333 0 -2.5 0 0 0 1"]
    assert [p.name for p in tmp_path.iterdir()] == ["traj.txt"]  # no temporary file left


def test_read_accepts_comments_blank_lines_and_commas(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("# header\n\n1.0 1 2 3 0 0 0 1  # trailing comment\n2.0,4,5,6,0,0,0,1\n\t\n")
    stamps, poses = read_tum_trajectory(f)
    np.testing.assert_array_equal(stamps, [1.0, 2.0])
    np.testing.assert_array_equal(poses[:, :3], [[1, 2, 3], [4, 5, 6]])


def test_read_normalises_non_unit_quaternion(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("1.0 0 0 0 0 0 0.6 0.8002\n2.0 0 0 0 0 0 0 2\n")
    _, poses = read_tum_trajectory(f)
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-15)
    np.testing.assert_allclose(poses[1, 3:], [0, 0, 0, 1])


def test_read_wrong_field_count_names_file_and_line(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=rf"{f.name}:3: expected 8 fields.*found 7"):
        read_tum_trajectory(f)


def test_read_non_numeric_field_names_file_line_and_field(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 zero 0 0 0 0 1\n")
    with pytest.raises(InputError, match=rf"{f.name}:2: field 'zero' is not a number"):
        read_tum_trajectory(f)


def test_read_zero_quaternion_is_an_error_naming_the_line(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("1.0 0 0 0 0 0 0 1\n\n2.0 0 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match=rf"{f.name}:3: zero quaternion"):
        read_tum_trajectory(f)


def test_read_nan_value_is_an_error_naming_the_line(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("1.0 nan 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match=rf"{f.name}:1: non-finite"):
        read_tum_trajectory(f)


def test_read_missing_file_is_input_error(tmp_path: Path):
    with pytest.raises(InputError, match="not found"):
        read_tum_trajectory(tmp_path / "absent.txt")


def test_read_file_without_poses_is_input_error(tmp_path: Path):
    f = tmp_path / "traj.txt"
    f.write_text("# only a comment\n\n")
    with pytest.raises(InputError, match="no poses"):
        read_tum_trajectory(f)


def test_read_real_tum_groundtruth_and_associate_with_rgb_stamps(tum_xyz: Path):
    gt_stamps, gt_poses = read_tum_trajectory(tum_xyz / "groundtruth.txt")
    assert gt_poses.shape == (3000, 7)
    rgb_stamps = np.array(
        [float(ln.split()[0]) for ln in (tum_xyz / "rgb.txt").read_text().splitlines() if not ln.startswith("#")]
    )
    pairs = associate(rgb_stamps, gt_stamps, max_dt=0.02)
    assert pairs.shape == (37, 2)
    assert np.all(np.abs(rgb_stamps[pairs[:, 0]] - gt_stamps[pairs[:, 1]]) <= 0.02)


# ----------------------------------------------------------------------------------------------
# association
# ----------------------------------------------------------------------------------------------

def test_associate_takes_closest_pair_first_and_is_one_to_one():
    # b=0.010 is closer to a[1]=0.011 than to a[0]=0.0: a[1] gets it, a[0] takes the next free one.
    a = np.array([0.0, 0.011])
    b = np.array([0.010, -0.015])
    np.testing.assert_array_equal(associate(a, b, max_dt=0.02), [[0, 1], [1, 0]])


def test_associate_drops_stamps_beyond_max_dt():
    a = np.array([0.0, 1.0, 2.0])
    b = np.array([0.005, 1.03, 1.985])
    np.testing.assert_array_equal(associate(a, b, max_dt=0.02), [[0, 0], [2, 2]])


def test_associate_handles_unsorted_second_list():
    a = np.array([0.0, 1.0, 2.0])
    b = np.array([2.001, 0.002, 1.003])
    np.testing.assert_array_equal(associate(a, b), [[0, 1], [1, 2], [2, 0]])


def test_associate_of_empty_input_is_empty():
    assert associate(np.array([]), np.array([1.0])).shape == (0, 2)


def test_associate_includes_a_pair_exactly_max_dt_apart():
    # the one edge rule (lsdflow.datasets.associate): |a - b| <= max_dt (exact binary values)
    a = np.array([0.0, 1.0])
    b = np.array([0.25, 1.25 + 2.0 ** -20])
    np.testing.assert_array_equal(associate(a, b, max_dt=0.25), [[0, 0]])


def test_evaluation_and_depth_association_pair_stamps_alike():
    from lsdflow.datasets.tum import associate as depth_partners

    rng = np.random.default_rng(5)
    a = np.sort(rng.uniform(0.0, 2.0, 60))
    b = rng.uniform(0.0, 2.0, 70)
    pairs = associate(a, b, max_dt=0.02)
    match = depth_partners(a, b, max_dt=0.02)
    assert len(pairs) > 10
    np.testing.assert_array_equal(np.flatnonzero(match >= 0), pairs[:, 0])
    np.testing.assert_array_equal(match[pairs[:, 0]], pairs[:, 1])


# ----------------------------------------------------------------------------------------------
# Umeyama
# ----------------------------------------------------------------------------------------------

def test_umeyama_recovers_known_similarity_exactly():
    rng = np.random.default_rng(2)
    src = rng.normal(size=(30, 3))
    r, t, s = _similarity(rng, 2.5)
    dst = s * src @ r.T + t
    r2, t2, s2 = umeyama(src, dst, with_scale=True)
    np.testing.assert_allclose(r2, r, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    assert s2 == pytest.approx(s, rel=1e-12)


def test_umeyama_without_scale_recovers_known_rigid_transform_with_unit_scale():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(30, 3))
    r, t, _ = _similarity(rng, 1.0)
    r2, t2, s2 = umeyama(src, src @ r.T + t, with_scale=False)
    np.testing.assert_allclose(r2, r, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    assert s2 == 1.0


def test_umeyama_returns_a_proper_rotation_for_mirrored_points():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(40, 3))
    dst = src * np.array([1.0, 1.0, -1.0])  # a reflection: no rotation maps src onto dst
    r, t, s = umeyama(src, dst, with_scale=True)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    # The fit is no better than the best rotation can do: residual > 0.
    assert np.linalg.norm(dst - (s * src @ r.T + t)) > 1.0


def test_umeyama_recovers_rotation_of_planar_points():
    # Coplanar points: the covariance has rank 2 and the bare SVD product may be a reflection.
    rng = np.random.default_rng(5)
    src = np.column_stack((rng.normal(size=(25, 2)), np.zeros(25)))
    for seed in range(10):
        r, t, s = _similarity(np.random.default_rng(100 + seed), 0.7)
        dst = s * src @ r.T + t
        r2, t2, s2 = umeyama(src, dst, with_scale=True)
        np.testing.assert_allclose(r2, r, atol=1e-10)
        np.testing.assert_allclose(t2, t, atol=1e-10)
        assert s2 == pytest.approx(s, rel=1e-10)


def test_umeyama_with_scale_of_coincident_points_is_input_error():
    with pytest.raises(InputError, match="coincide"):
        umeyama(np.ones((5, 3)), np.zeros((5, 3)), with_scale=True)


# ----------------------------------------------------------------------------------------------
# ATE
# ----------------------------------------------------------------------------------------------

def test_ate_is_zero_for_rigidly_transformed_copy_with_se3_alignment():
    rng = np.random.default_rng(6)
    stamps, gt = _random_trajectory(rng, 60)
    r, t, _ = _similarity(rng, 1.0)
    est = transform_trajectory(gt, r.T, -r.T @ t)  # the inverse transform: gt = R est + t
    result = ate(stamps, est, stamps, gt, align="se3")
    assert result["rmse"] < 1e-12
    assert result["max"] < 1e-12
    assert result["scale"] == 1.0
    np.testing.assert_allclose(np.asarray(result["alignment"])[:3, :3], r, atol=1e-10)
    np.testing.assert_allclose(np.asarray(result["alignment"])[:3, 3], t, atol=1e-10)


def test_ate_is_zero_for_similar_copy_with_sim3_alignment():
    rng = np.random.default_rng(7)
    stamps, gt = _random_trajectory(rng, 60)
    r, t, s = _similarity(rng, 0.3)
    est = transform_trajectory(gt, r, t, s)
    result = ate(stamps, est, stamps, gt, align="sim3")
    assert result["rmse"] < 1e-12
    assert result["scale"] == pytest.approx(1.0 / s, rel=1e-12)


def test_ate_se3_alignment_does_not_correct_scale():
    rng = np.random.default_rng(8)
    stamps, gt = _random_trajectory(rng, 60)
    est = transform_trajectory(gt, np.eye(3), np.zeros(3), 0.5)
    assert ate(stamps, est, stamps, gt, align="se3")["rmse"] > 1e-3


def test_ate_without_alignment_of_constant_offset_is_its_length():
    rng = np.random.default_rng(9)
    stamps, gt = _random_trajectory(rng, 40)
    est = gt.copy()
    est[:, :3] += np.array([0.3, -0.4, 1.2])  # |offset| = 1.3 m
    result = ate(stamps, est, stamps, gt, align="none")
    for key in ("rmse", "mean", "median", "min", "max"):
        assert result[key] == pytest.approx(1.3, rel=1e-12)
    assert result["std"] == pytest.approx(0.0, abs=1e-12)
    assert result["n_pairs"] == 40
    assert result["alignment"] == np.eye(4).tolist()


def test_ate_uses_only_associated_poses():
    rng = np.random.default_rng(10)
    stamps, gt = _random_trajectory(rng, 40)
    est = gt.copy()
    est[:, :3] += 1.0
    est_stamps = stamps.copy()
    est_stamps[::2] += 5.0  # every other estimate has no ground truth near it
    assert ate(est_stamps, est, stamps, gt, align="none")["n_pairs"] == 20


def test_ate_with_fewer_than_two_associated_poses_is_input_error():
    stamps = np.array([0.0, 1.0])
    poses = np.tile([0, 0, 0, 0, 0, 0, 1.0], (2, 1))
    with pytest.raises(InputError, match="only 0 estimated pose"):
        ate(stamps + 10.0, poses, stamps, poses)


# ----------------------------------------------------------------------------------------------
# RPE
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("delta,unit", [(1, "frames"), (7, "frames"), (0.5, "seconds")])
def test_rpe_is_zero_for_rigidly_transformed_copy(delta, unit):
    rng = np.random.default_rng(11)
    stamps, gt = _random_trajectory(rng, 60)
    r, t, _ = _similarity(rng, 1.0)
    est = transform_trajectory(gt, r, t)
    result = rpe(stamps, est, stamps, gt, delta=delta, delta_unit=unit)
    assert result["trans_rmse"] < 1e-12
    assert result["rot_rmse"] < 1e-6  # degrees; arctan2 of ~1e-16 differences
    assert result["n_pairs"] > 0


def test_rpe_of_known_translation_drift():
    rng = np.random.default_rng(12)
    stamps, gt = _random_trajectory(rng, 50, rate_hz=20.0)
    drift = np.array([0.003, -0.004, 0.0])  # 5 mm per frame, in the world frame
    est = gt.copy()
    est[:, :3] += np.arange(50)[:, None] * drift
    result = rpe(stamps, est, stamps, gt, delta=4, delta_unit="frames")
    assert result["trans_rmse"] == pytest.approx(4 * 0.005, rel=1e-9)
    assert result["trans_median"] == pytest.approx(4 * 0.005, rel=1e-9)
    assert result["rot_rmse"] < 1e-6
    assert result["trans_rmse_per_s"] == pytest.approx(0.005 * 20.0, rel=1e-9)  # m/s
    assert result["n_pairs"] == 46


def test_rpe_of_known_rotation_drift():
    n, theta_deg = 30, 0.5
    stamps = np.arange(n) / 10.0
    gt = np.tile([0, 0, 0, 0, 0, 0, 1.0], (n, 1))
    est = matrices_to_poses(np.array([
        np.block([[_axis_angle([0, 0, 1], math.radians(theta_deg * k)), np.zeros((3, 1))], [np.zeros((1, 3)), 1]])
        for k in range(n)
    ]))
    result = rpe(stamps, est, stamps, gt, delta=3, delta_unit="frames")
    assert result["rot_rmse"] == pytest.approx(3 * theta_deg, rel=1e-9)
    assert result["rot_mean"] == pytest.approx(3 * theta_deg, rel=1e-9)
    assert result["rot_rmse_per_s"] == pytest.approx(theta_deg * 10.0, rel=1e-9)  # deg/s
    assert result["trans_rmse"] == 0.0


def test_rpe_consecutive_pairs_do_not_overlap():
    rng = np.random.default_rng(13)
    stamps, gt = _random_trajectory(rng, 31)
    result = rpe(stamps, gt, stamps, gt, delta=10, all_pairs=False)
    assert result["n_pairs"] == 3  # (0, 10), (10, 20), (20, 30)


def test_rpe_delta_in_seconds_matches_the_equivalent_frame_delta():
    rng = np.random.default_rng(14)
    stamps, gt = _random_trajectory(rng, 90, rate_hz=30.0)
    est = gt.copy()
    est[:, :3] += rng.normal(scale=0.01, size=(90, 3))
    by_frames = rpe(stamps, est, stamps, gt, delta=15, delta_unit="frames")
    by_seconds = rpe(stamps, est, stamps, gt, delta=0.5, delta_unit="seconds")
    assert by_seconds["n_pairs"] == by_frames["n_pairs"]
    assert by_seconds["trans_rmse"] == pytest.approx(by_frames["trans_rmse"], rel=1e-12)
    assert by_seconds["mean_span_s"] == pytest.approx(0.5, rel=1e-9)


def test_rpe_falls_back_to_the_whole_sequence_when_delta_in_frames_is_too_long():
    rng = np.random.default_rng(15)
    stamps, gt = _random_trajectory(rng, 6)
    result = rpe(stamps, gt, stamps, gt, delta=50, delta_unit="frames")
    assert result["delta"] == 50
    assert result["delta_used"] == 5
    assert result["delta_unit"] == "frames"
    assert result["n_pairs"] == 1


def test_rpe_falls_back_to_the_whole_sequence_when_delta_in_seconds_is_too_long():
    rng = np.random.default_rng(16)
    stamps, gt = _random_trajectory(rng, 6, rate_hz=10.0)
    result = rpe(stamps, gt, stamps, gt, delta=100.0, delta_unit="seconds")
    assert result["delta_used"] == pytest.approx(0.5, rel=1e-12)
    assert result["delta_unit"] == "seconds"
    assert result["n_pairs"] == 1


def test_rpe_with_fewer_than_two_associated_poses_is_input_error():
    poses = np.tile([0, 0, 0, 0, 0, 0, 1.0], (3, 1))
    with pytest.raises(InputError, match="need at least 2"):
        rpe(np.array([0.0, 1.0, 2.0]), poses, np.array([0.0, 5.0, 6.0]), poses)


# ----------------------------------------------------------------------------------------------
# evaluate_trajectory
# ----------------------------------------------------------------------------------------------

def test_evaluate_trajectory_is_plain_json_and_converts_rpe_delta_to_frames():
    rng = np.random.default_rng(17)
    stamps, gt = _random_trajectory(rng, 120, rate_hz=30.0)
    est = gt.copy()
    est[:, :3] += rng.normal(scale=0.01, size=(120, 3))
    result = evaluate_trajectory(stamps, est, stamps, gt, align="se3", rpe_delta_s=1.0)
    json.dumps(result, allow_nan=False)  # no numpy scalars, no nan

    def leaves(v):
        if isinstance(v, list):
            for x in v:
                yield from leaves(x)
        else:
            yield v

    assert all(type(x) in (int, float) for v in result.values() for x in leaves(v))
    assert result["rpe_delta_frames"] == 30
    assert result["n_est"] == 120 and result["n_gt_matched"] == 120
    direct = rpe(stamps, est, stamps, gt, delta=30, delta_unit="frames")
    assert result["rpe_trans_rmse"] == pytest.approx(direct["trans_rmse"], rel=1e-9)
    assert result["ate_rmse"] == pytest.approx(ate(stamps, est, stamps, gt)["rmse"], rel=1e-12)


def test_evaluate_trajectory_sim3_corrects_scale_for_rpe():
    rng = np.random.default_rng(18)
    stamps, gt = _random_trajectory(rng, 90)
    r, t, s = _similarity(rng, 0.25)
    est = transform_trajectory(gt, r, t, s)
    result = evaluate_trajectory(stamps, est, stamps, gt, align="sim3", rpe_delta_s=0.5)
    assert result["ate_rmse"] < 1e-10
    assert result["rpe_trans_rmse"] < 1e-10
    assert result["rpe_rot_rmse"] < 1e-5


# ----------------------------------------------------------------------------------------------
# cross-check against evo
# ----------------------------------------------------------------------------------------------

@pytest.fixture()
def evo(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    pytest.importorskip("evo")
    from evo.core import metrics, sync, trajectory

    return metrics, sync, trajectory


@pytest.fixture(scope="module")
def noisy_pair():
    """Ground truth at 100 Hz and a noisy, similarity-transformed estimate at ~30 Hz (200 poses)."""
    rng = np.random.default_rng(42)
    gt_stamps, gt = _random_trajectory(rng, 700, rate_hz=100.0)
    pick = np.round(np.arange(200) * (100.0 / 30.0)).astype(int)
    est_stamps = gt_stamps[pick] + rng.uniform(-0.002, 0.002, size=200)
    mats = poses_to_matrices(gt[pick])
    for m in mats:
        m[:3, :3] = m[:3, :3] @ _axis_angle(rng.normal(size=3), math.radians(rng.normal(scale=0.5)))
        m[:3, 3] += rng.normal(scale=0.01, size=3)
    r, t, s = _similarity(rng, 1.7)
    est = transform_trajectory(matrices_to_poses(mats), r, t, s)
    return est_stamps, est, gt_stamps, gt


def _evo_pair(evo, noisy_pair):
    _, sync, trajectory = evo
    est_stamps, est, gt_stamps, gt = noisy_pair
    wxyz = lambda p: p[:, [6, 3, 4, 5]]  # noqa: E731
    traj_est = trajectory.PoseTrajectory3D(
        positions_xyz=est[:, :3], orientations_quat_wxyz=wxyz(est), timestamps=est_stamps)
    traj_gt = trajectory.PoseTrajectory3D(
        positions_xyz=gt[:, :3], orientations_quat_wxyz=wxyz(gt), timestamps=gt_stamps)
    traj_gt, traj_est = sync.associate_trajectories(traj_gt, traj_est, max_diff=0.02)
    return traj_est, traj_gt


@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_ate_agrees_with_evo(evo, noisy_pair, align):
    metrics, _, _ = evo
    traj_est, traj_gt = _evo_pair(evo, noisy_pair)
    traj_est = copy.deepcopy(traj_est)
    traj_est.align(traj_gt, correct_scale=(align == "sim3"))
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((traj_gt, traj_est))
    expected = ape.get_all_statistics()
    ours = ate(*noisy_pair, align=align)
    assert ours["n_pairs"] == traj_est.num_poses == 200
    for key in ("rmse", "mean", "median", "std", "min", "max"):
        assert ours[key] == pytest.approx(expected[key], rel=1e-6), key


@pytest.mark.parametrize("all_pairs", [True, False])
@pytest.mark.parametrize("delta", [1, 10])
def test_rpe_agrees_with_evo(evo, noisy_pair, delta, all_pairs):
    metrics, _, _ = evo
    traj_est, traj_gt = _evo_pair(evo, noisy_pair)
    ours = rpe(*noisy_pair, delta=delta, delta_unit="frames", all_pairs=all_pairs)
    for relation, key in (
        (metrics.PoseRelation.translation_part, "trans_rmse"),
        (metrics.PoseRelation.rotation_angle_deg, "rot_rmse"),
    ):
        m = metrics.RPE(relation, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=all_pairs)
        m.process_data((traj_gt, traj_est))
        assert ours[key] == pytest.approx(m.get_statistic(metrics.StatisticsType.rmse), rel=1e-6), key
        assert ours["n_pairs"] == len(m.error)


def test_evaluate_trajectory_sim3_rpe_agrees_with_evo_after_alignment(evo, noisy_pair):
    metrics, _, _ = evo
    traj_est, traj_gt = _evo_pair(evo, noisy_pair)
    traj_est = copy.deepcopy(traj_est)
    traj_est.align(traj_gt, correct_scale=True)
    ours = evaluate_trajectory(*noisy_pair, align="sim3", rpe_delta_s=0.5)
    delta = round(0.5 / float(np.median(np.diff(noisy_pair[0]))))
    assert ours["rpe_delta_frames"] == delta
    m = metrics.RPE(metrics.PoseRelation.translation_part, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=True)
    m.process_data((traj_gt, traj_est))
    assert ours["rpe_trans_rmse"] == pytest.approx(m.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)


# ----------------------------------------------------------------------------------------------
# plots
# ----------------------------------------------------------------------------------------------

def _read_png(path: Path) -> np.ndarray:
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None
    return img


def _helix(n: int, radius: float = 1.0) -> np.ndarray:
    a = np.linspace(0, 4 * np.pi, n)
    return np.column_stack((radius * np.cos(a), 0.1 * a, radius * np.sin(a)))


@pytest.mark.parametrize("plane", ["xz", "xy", "yz"])
def test_plot_trajectories_writes_png_of_requested_size(tmp_path: Path, plane: str):
    f = tmp_path / "traj.png"
    plot_trajectories(f, {"gt": _helix(100), "est": _helix(100, 1.1)}, "top view", plane=plane, size=(640, 480))
    img = _read_png(f)
    assert img.shape == (480, 640, 3)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 10  # something was drawn


def test_plot_trajectories_differs_when_data_differ(tmp_path: Path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    plot_trajectories(a, {"gt": _helix(100), "est": _helix(100, 1.1)}, "t")
    plot_trajectories(b, {"gt": _helix(100), "est": _helix(100, 1.3)}, "t")
    assert not np.array_equal(_read_png(a), _read_png(b))


def test_plot_trajectories_of_a_single_point_and_nan_rows(tmp_path: Path):
    f = tmp_path / "one.png"
    with_nan = _helix(20)
    with_nan[5] = np.nan
    plot_trajectories(f, {"one": np.array([[1.0, 2.0, 3.0]]), "gap": with_nan, "empty": np.zeros((0, 3))}, "t")
    assert _read_png(f).shape == (700, 900, 3)


def test_plot_series_writes_png_of_requested_size(tmp_path: Path):
    f = tmp_path / "ms.png"
    x = np.arange(50)
    plot_series(f, x, {"track": 20 + np.sin(x), "map": 5 + np.cos(x)}, "timing", "frame", "ms", size=(500, 300))
    assert _read_png(f).shape == (300, 500, 3)


def test_plot_series_differs_when_data_differ(tmp_path: Path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    x = np.arange(50)
    plot_series(a, x, {"err": np.sin(x / 5)}, "t", "frame", "m")
    plot_series(b, x, {"err": np.cos(x / 5)}, "t", "frame", "m")
    assert not np.array_equal(_read_png(a), _read_png(b))


def test_plot_series_of_constant_and_single_values(tmp_path: Path):
    f1, f2 = tmp_path / "const.png", tmp_path / "single.png"
    plot_series(f1, np.arange(10), {"c": np.full(10, 3.0)}, "t", "frame", "ms")
    plot_series(f2, np.array([4.0]), {"s": np.array([np.nan])}, "t", "frame", "ms")
    assert _read_png(f1).shape == _read_png(f2).shape == (700, 900, 3)


def test_plot_series_rejects_length_mismatch(tmp_path: Path):
    with pytest.raises(ValueError, match="has 3 values but x has 4"):
        plot_series(tmp_path / "x.png", np.arange(4), {"bad": np.arange(3)}, "t", "x", "y")
    assert not (tmp_path / "x.png").exists()
