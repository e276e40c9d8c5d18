"""The mapping modes of ``lsdflow run`` on the first 37 frames of TUM RGB-D fr1/xyz (../shared;
skips cleanly without it): full monocular SLAM (tracking on the depth that mapping makes) and
mapping with the motion-capture poses. One run per mode (about 3 s each on two cores, PoCL).

Measured on 2026-12-14 (PoCL pthread, the default design point):
* monocular (``--pose-source track``, seeds 0, 1, 2): no frame lost, 4 keyframes, ATE RMSE 7.41 /
  7.30 / 7.33 mm after Sim(3) alignment (scale 1.09), keyframe depth (scale-aligned per
  keyframe) with a median relative inverse-depth error of 11.5 / 11.3 / 11.5 % and 41 % coverage.
  Bounds: ATE 12 mm, depth median 20 %, coverage 30 %. A monocular run over 1.2 s from a random
  depth start has no room to average its error out, so a few millimetres of drift between
  devices or seeds is expected; a real regression (a lost frame, a wrong keyframe change, a
  sign error in propagation) costs centimetres or makes tracking fail.
* ground-truth poses (``--pose-source groundtruth``, metric, no scale alignment): 4 keyframes,
  coverage 23-38 % (mean 31 %), median |rho - rho_gt| / rho_gt 25 % overall (43 % on the first
  keyframe after 6 updates, 16-19 % on the last two after 11), and no scale bias: the median of
  rho / rho_gt per keyframe is 0.94-0.98. Bounds: coverage 25 %, median error 35 %, scale
  0.85-1.15. The error is much larger than on the synthetic sequences (0.4 %) because the
  baselines are short (about 1 cm per frame at 1-2 m: a disparity of a few pixels), the camera
  has a rolling shutter that motion-capture poses do not model, and each keyframe gets only 6-11
  updates; the monocular mode does better because its own tracked poses are consistent with the
  images.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lsdflow.cli import main
from lsdflow.datasets import open_sequence

N_FRAMES = 37


def _run(tum_xyz: Path, out: Path, *extra: str) -> Path:
    rc = main(["run", str(tum_xyz), "--out", str(out), "--camera", "tum1", "--quiet", *extra])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def mono_dir(tum_xyz: Path, tmp_path_factory) -> Path:
    return _run(tum_xyz, tmp_path_factory.mktemp("fr1mono") / "run", "--seed", "0")


@pytest.fixture(scope="module")
def gt_dir(tum_xyz: Path, tmp_path_factory) -> Path:
    return _run(tum_xyz, tmp_path_factory.mktemp("fr1gt") / "run", "--pose-source", "groundtruth")


def test_monocular_tracks_every_frame_within_the_measured_ate(mono_dir):
    stats = json.loads((mono_dir / "stats.json").read_text())
    s = stats["summary"]
    assert s["frames"] == N_FRAMES and s["lost_frames"] == 0
    assert 2 <= s["keyframes"] <= 6
    lines = [ln for ln in (mono_dir / "trajectory.txt").read_text().splitlines()
             if ln.strip() and not ln.startswith("#")]
    assert len(lines) == N_FRAMES
    ev = json.loads((mono_dir / "eval.json").read_text())
    t = ev["trajectory"]
    assert t["align"] == "sim3"
    assert 0 < t["ate_rmse"] < 0.012, f"ATE RMSE {t['ate_rmse'] * 1e3:.2f} mm"
    assert 0.5 < t["ate_scale"] < 2.0


def test_monocular_keyframe_depth_within_the_measured_bounds(mono_dir):
    d = json.loads((mono_dir / "eval.json").read_text())["depth"]["overall"]
    assert d["metric"] is False
    assert d["coverage_mean"] > 0.30
    assert d["rel_err_median"] < 0.20


def test_groundtruth_poses_give_metric_depth_without_scale_bias(gt_dir, tum_xyz):
    ev = json.loads((gt_dir / "eval.json").read_text())["depth"]
    o = ev["overall"]
    assert o["metric"] is True and o["keyframes"] >= 2
    assert o["coverage_mean"] > 0.25
    assert o["rel_err_median"] < 0.35
    seq = open_sequence(tum_xyz, camera="tum1")
    stamps = seq.timestamps
    rows = [ln.split() for ln in (gt_dir / "keyframes.txt").read_text().splitlines()
            if ln.strip() and not ln.startswith("#")]
    assert len(rows) == o["keyframes"]
    for row in rows:
        kid, ts = int(row[0]), float(row[1])
        frame = seq[int(np.argmin(np.abs(stamps - ts)))]
        rho = np.load(gt_dir / "keyframes" / f"{kid}_idepth.npy")
        var = np.load(gt_dir / "keyframes" / f"{kid}_var.npy")
        assert rho.dtype == np.float32 and rho.shape == frame.depth.shape
        assert np.array_equal(np.isnan(rho), np.isnan(var))
        m = np.isfinite(rho) & (frame.depth > 0)
        ratio = float(np.median(rho[m] * frame.depth[m]))  # rho / rho_gt
        assert 0.85 < ratio < 1.15, f"keyframe {kid}: median rho / rho_gt {ratio:.3f}"
