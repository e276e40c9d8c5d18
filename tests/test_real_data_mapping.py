"""The mapping modes of ``lsdflow run`` on the first 37 frames of TUM RGB-D fr1/xyz (../shared;
skips cleanly without it): full monocular SLAM (tracking on the depth that mapping makes) and
mapping with the motion-capture poses. One run per mode (about 3 s each on two cores, PoCL).

Measured on 2026-12-14 (PoCL pthread, the default design point):
* monocular (``--pose-source track``, seeds 0, 1, 2): no frame lost, 4 keyframes, ATE RMSE 7.41 /
  7.30 / 7.33 mm after Sim(3) alignment (scale 1.09), keyframe depth (scale-aligned per
  keyframe) with a median relative inverse-depth error of 11.5 / 11.3 / 11.5 % and 41 % coverage.
  Bounds (re-measured 2026-12-17, seed 0: 7.39 mm, scale 1.095, 11.5 %, 41 %): ATE 10.5 mm,
  scale 0.985-1.205, depth median 16 %, coverage 32 %. A monocular run over 1.2 s from a random
  depth start has no room to average its error out, so a few millimetres of drift between
  devices or seeds is expected; a real regression (a lost frame, a wrong keyframe change, a
  sign error in propagation) costs centimetres or makes tracking fail.
* ground-truth poses (``--pose-source groundtruth``, metric, no scale alignment): 4 keyframes,
  coverage 23-38 % (mean 31 %), median |rho - rho_gt| / rho_gt 25 % overall (43 % on the first
  keyframe after 6 updates, 16-19 % on the last two after 11), and no scale bias: the median of
  rho / rho_gt per keyframe is 0.94-0.98. Bounds: coverage 25 %, median error 35 %, scale
  0.91-1.09. The error is much larger than on the synthetic sequences (0.4 %) because the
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
    # measured 7.385 mm, scale 1.0947 on 2026-12-17 (AMD EPYC, PoCL 3.0): ATE bound 1.42x, scale
    # band measured x [0.9, 1.1] (the scale of a monocular run is its own gauge, fixed by the seed)
    assert 0 < t["ate_rmse"] < 0.0105, f"ATE RMSE {t['ate_rmse'] * 1e3:.2f} mm"
    assert 0.985 < t["ate_scale"] < 1.205, f"scale {t['ate_scale']:.4f}"


def test_monocular_keyframe_depth_within_the_measured_bounds(mono_dir):
    d = json.loads((mono_dir / "eval.json").read_text())["depth"]["overall"]
    assert d["metric"] is False
    # measured coverage 0.4146, median 0.1146 on 2026-12-17 (AMD EPYC, PoCL 3.0): bounds 1.3x,
    # 1.4x
    assert d["coverage_mean"] > 0.32, d
    assert d["rel_err_median"] < 0.16, d


def test_groundtruth_poses_give_metric_depth_without_scale_bias(gt_dir, tum_xyz):
    ev = json.loads((gt_dir / "eval.json").read_text())["depth"]
    o = ev["overall"]
    assert o["metric"] is True and o["keyframes"] >= 2
    # measured coverage 0.3140, median 0.2458 on 2026-12-17 (AMD EPYC, PoCL 3.0): bounds 1.26x
    # (kept; 1.3x would loosen it), 1.42x
    assert o["coverage_mean"] > 0.25, o
    assert o["rel_err_median"] < 0.35, o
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
        # measured 0.942, 0.974, 0.976, 0.967 for keyframes 0-3 on 2026-12-17 (AMD EPYC,
        # PoCL 3.0): |1 - ratio| <= 0.058; the bound allows 0.09 (1.5x)
        assert 0.91 < ratio < 1.09, f"keyframe {kid}: median rho / rho_gt {ratio:.3f}"
