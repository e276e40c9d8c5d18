"""``lsdflow run`` on the first 37 frames of TUM RGB-D fr1/xyz (../shared; skips cleanly without it).

One run per module (about 3 s on two cores, PoCL), then one test per output.

ATE bound: measured 5.14 mm RMSE (SE3-aligned, 37 poses, 3 keyframes; the same to 1 um on PoCL's
pthread and basic drivers and with TRACK_CU=1, TRACK_UNROLL=4, TRACK_FIXED_POINT=0 or the fused
variant; 5.1355 mm on 2026-12-17, AMD EPYC, PoCL 3.0). The bound is 7.2 mm, 1.4x that: a
regression making tracking 1.5x worse fails. The ground truth is motion capture at ~1 mm
accuracy, the keyframe depth is Kinect depth (noise of a few mm at 1-2 m, holes at edges), and
over only 37 frames (1.2 s, 38 cm of motion) and a few keyframes the error has no room to
average out, so a small change in the tracker (e.g. rounding on another device) may move it by a
millimetre or two; a real regression (a wrong sign, a lost frame, a bad keyframe) costs
centimetres.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lsdflow.cli import main

N_FRAMES = 37
#: see the module docstring: measured 5.14 mm on 2026-12-17 (AMD EPYC, PoCL 3.0), bound 1.4x
ATE_RMSE_BOUND_M = 0.0072


@pytest.fixture(scope="module")
def run_dir(tum_xyz: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fr1xyz") / "run"
    rc = main(["run", str(tum_xyz), "--out", str(out), "--camera", "tum1", "--depth-source",
               "dataset", "--quiet"])
    assert rc == 0
    return out


def rgb_stamps(tum_xyz: Path) -> list[str]:
    lines = (tum_xyz / "rgb.txt").read_text().splitlines()
    return [ln.split()[0] for ln in lines if ln.strip() and not ln.startswith("#")]


def test_run_writes_every_output_file(run_dir):
    names = sorted(p.name for p in run_dir.iterdir())
    assert names == ["eval.json", "graph.txt", "map.ply", "stats.json", "tracking_ms.png",
                     "trajectory.png", "trajectory.txt"]


def test_trajectory_has_one_tum_line_per_frame_with_the_rgb_timestamps(run_dir, tum_xyz):
    lines = [ln for ln in (run_dir / "trajectory.txt").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    assert len(lines) == N_FRAMES
    rows = np.array([[float(v) for v in ln.split()] for ln in lines])
    assert rows.shape == (N_FRAMES, 8)  # timestamp tx ty tz qx qy qz qw
    expected = [float(s) for s in rgb_stamps(tum_xyz)]
    assert len(expected) == N_FRAMES
    np.testing.assert_allclose(rows[:, 0], expected, rtol=0, atol=1e-6)  # 6 decimals written
    assert np.allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0, atol=1e-6)  # unit quaternions
    # world = first camera; the ground truth moves up to 0.384 m away from the first pose
    np.testing.assert_allclose(rows[0, 1:], [0, 0, 0, 0, 0, 0, 1], atol=1e-9)
    assert 0.35 < np.linalg.norm(rows[:, 1:4], axis=1).max() < 0.42


def test_stats_hold_per_frame_records_and_totals(run_dir):
    stats = json.loads((run_dir / "stats.json").read_text())
    frames = stats["frames"]
    assert len(frames) == N_FRAMES
    assert [f["index"] for f in frames] == list(range(N_FRAMES))
    assert frames[0]["new_keyframe"] and frames[0]["track_ms"] == 0.0
    for f in frames[1:]:
        assert f["track_ms"] > 0
        assert set(f["iterations"]) == {"1", "2", "3", "4"} and f["iterations"]["4"] == 0
        assert f["good"] > 0 and f["bad"] >= 0 and f["good"] + f["bad"] <= f["n_in"]
        assert f["keypoints"] > 1000
        assert f["lost"] is False
    s = stats["summary"]
    assert s["frames"] == N_FRAMES and s["lost_frames"] == 0
    assert 1 <= s["keyframes"] <= 4
    for key in ("wall_s", "fps", "track_ms_mean", "track_ms_median", "track_ms_p95", "track_ms_max",
                "evaluations_mean"):
        assert s[key] > 0, key
    assert stats["run"]["camera"]["width"] == 640 and "device" in stats["run"]


def test_ate_is_within_the_measured_bound(run_dir):
    ev = json.loads((run_dir / "eval.json").read_text())["trajectory"]
    assert ev["n_est"] == N_FRAMES and ev["n_gt_matched"] == N_FRAMES
    assert ev["align"] == "se3" and ev["ate_scale"] == 1.0
    assert 0 < ev["ate_rmse"] < ATE_RMSE_BOUND_M, f"ATE RMSE {ev['ate_rmse'] * 1e3:.2f} mm"


def test_eval_has_the_rpe_keys(run_dir):
    ev = json.loads((run_dir / "eval.json").read_text())["trajectory"]
    for key in ("rpe_delta_s", "rpe_delta_frames", "rpe_delta_frames_used", "rpe_n_pairs",
                "rpe_trans_rmse", "rpe_trans_mean", "rpe_trans_median", "rpe_rot_rmse",
                "rpe_rot_mean", "rpe_rot_median", "rpe_trans_rmse_per_s", "rpe_rot_rmse_per_s"):
        assert key in ev and np.isfinite(ev[key]), key
    assert ev["rpe_n_pairs"] >= 1


def test_plots_are_png_images(run_dir):
    import cv2

    for name in ("trajectory.png", "tracking_ms.png"):
        data = (run_dir / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        img = cv2.imread(str(run_dir / name))
        assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
