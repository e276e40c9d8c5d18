"""Tests of the TUM RGB-D reader (host/datasets/tum.py) and open_sequence."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.camera import Camera, write_calibration
from lsdflow.datasets import Frame, TumRgbdSequence, open_sequence
from lsdflow.datasets.tum import associate
from lsdflow.errors import CalibrationError, InputError

SMALL = Camera(64, 48, 60.0, 60.0, 31.5, 23.5)


def make_sequence(
    root: Path,
    rgb_stamps=(1.0, 1.1, 1.2, 1.3),
    depth_stamps=(1.005, 1.11, 1.19, 1.5),
    size=(64, 48),
    calib: Camera | None = SMALL,
    seed: int = 0,
) -> Path:
    """A TUM-layout folder with random grey PNGs, depth PNGs and a pinhole camera.txt."""
    rng = np.random.default_rng(seed)
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    w, h = size
    lines = ["# color images", "# timestamp filename"]
    for t in rgb_stamps:
        name = f"rgb/{t:.6f}.png"
        cv2.imwrite(str(root / name), rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
        lines.append(f"{t:.6f} {name}")
    (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    lines = ["# depth maps"]
    for k, t in enumerate(depth_stamps):
        name = f"depth/{t:.6f}.png"
        cv2.imwrite(str(root / name), np.full((h, w), 5000 * (k + 1), dtype=np.uint16))
        lines.append(f"{t:.6f} {name}")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    gt = ["# timestamp tx ty tz qx qy qz qw"]
    for k, t in enumerate(np.arange(0.9, 1.45, 0.01)):
        gt.append(f"{t:.4f} {k * 0.01:.4f} 0 0 0 0 0 1")
    (root / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    if calib is not None:
        write_calibration(root / "camera.txt", calib)
    return root


def test_frames_are_grey_float32_with_camera_and_timestamp(tmp_path):
    seq = TumRgbdSequence(make_sequence(tmp_path / "s"))
    f = seq[1]
    raw = cv2.imread(f.path, cv2.IMREAD_GRAYSCALE)
    assert isinstance(f, Frame)
    assert len(seq) == 4 and f.index == 1 and f.timestamp == 1.1
    assert f.image.dtype == np.float32 and f.image.shape == (48, 64)
    np.testing.assert_array_equal(f.image, raw.astype(np.float32))  # identity calibration
    assert f.camera == SMALL == seq.camera


def test_depth_is_associated_closest_first_and_converted_to_metres(tmp_path):
    seq = TumRgbdSequence(make_sequence(tmp_path / "s"))
    # depth 1.005 -> rgb 1.0, 1.11 -> rgb 1.1, 1.19 -> rgb 1.2; 1.5 is too far from 1.3
    assert [None if seq[i].depth is None else float(seq[i].depth[0, 0]) for i in range(4)] == [1.0, 2.0, 3.0, None]
    assert seq[0].depth.dtype == np.float32


def test_contested_depth_goes_to_the_closer_frame():
    rgb = np.array([1.000, 1.015])
    depth = np.array([1.012])
    np.testing.assert_array_equal(associate(rgb, depth), [-1, 0])


def test_association_is_one_to_one_and_respects_tolerance():
    rgb = np.array([0.0, 0.1, 0.2])
    depth = np.array([0.019, 0.0205, 0.1])
    np.testing.assert_array_equal(associate(rgb, depth), [0, 2, -1])


def test_a_pair_exactly_max_dt_apart_is_associated():
    # the one edge rule (lsdflow.datasets.associate): |a - b| <= max_dt; 0.25 and these sums are
    # exact in binary, so the first pair lies exactly on the limit and the second just past it
    rgb = np.array([0.0, 1.0])
    depth = np.array([0.25, 1.25 + 2.0 ** -20])
    np.testing.assert_array_equal(associate(rgb, depth, max_dt=0.25), [0, -1])


def test_groundtruth_for_uses_the_same_one_to_one_association(tmp_path):
    seq = TumRgbdSequence(make_sequence(tmp_path / "s"))
    gt_t, gt_p = seq.groundtruth()
    # 1.1004 and 1.1006 both lie closest to gt 1.10; the closer one takes it, the other gets its
    # next closest free pose (1.11, 0.0094 away); 1.50 has none within 0.02 s
    stamps = np.array([1.1006, 1.1004, 1.50])
    got = seq.groundtruth_for(stamps)
    match = associate(stamps, gt_t)
    k110, k111 = (int(np.argmin(np.abs(gt_t - s))) for s in (1.10, 1.11))
    assert match.tolist() == [k111, k110, -1]
    np.testing.assert_array_equal(got[:2], gt_p[match[:2]])
    assert np.isnan(got[2]).all()


def test_max_frames_truncates(tmp_path):
    seq = TumRgbdSequence(make_sequence(tmp_path / "s"), max_frames=2)
    assert len(seq) == 2
    np.testing.assert_array_equal(seq.timestamps, [1.0, 1.1])


def test_negative_index_and_out_of_range(tmp_path):
    seq = TumRgbdSequence(make_sequence(tmp_path / "s"))
    assert seq[-1].index == 3
    with pytest.raises(IndexError):
        seq[4]


def test_groundtruth_for_gives_nearest_pose_or_nan(tmp_path):
    seq = TumRgbdSequence(make_sequence(tmp_path / "s"))
    stamps, poses = seq.groundtruth()
    assert seq.has_groundtruth and poses.shape == (stamps.size, 7)
    gt = seq.groundtruth_for(np.array([1.0, 1.104, 2.0]))
    assert gt[0, 0] == pytest.approx(0.10) and gt[0, 6] == 1.0
    assert gt[1, 0] == pytest.approx(0.20)  # 1.10 is the nearest ground-truth stamp
    assert np.isnan(gt[2]).all()


def test_explicit_calibration_file_wins_over_camera_txt(tmp_path):
    root = make_sequence(tmp_path / "s")
    other = Camera(64, 48, 70.0, 70.0, 31.5, 23.5)
    write_calibration(tmp_path / "other.txt", other)
    assert TumRgbdSequence(root, calib=tmp_path / "other.txt", camera="tum1").camera == other


def test_preset_wins_over_camera_txt(tmp_path):
    root = make_sequence(tmp_path / "s", rgb_stamps=(1.0,), depth_stamps=(1.0,), size=(640, 480))
    assert TumRgbdSequence(root, camera="tum3").camera.fx == 535.4


def test_camera_txt_in_folder_is_used_by_default(tmp_path):
    assert TumRgbdSequence(make_sequence(tmp_path / "s")).undistorter.source.endswith("camera.txt")


def test_missing_calibration_lists_the_three_ways(tmp_path):
    root = make_sequence(tmp_path / "s", calib=None)
    with pytest.raises(CalibrationError, match=r"no camera calibration found .*calib.*preset.*camera\.txt"):
        TumRgbdSequence(root)


def test_missing_folder_is_named(tmp_path):
    with pytest.raises(InputError, match=r"nowhere does not exist"):
        TumRgbdSequence(tmp_path / "nowhere")


def test_folder_without_rgb_txt_is_rejected_by_open_sequence(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty: unknown sequence layout; understood layouts: TUM RGB-D"):
        open_sequence(tmp_path / "empty")


def test_open_sequence_detects_tum_layout(tmp_path):
    seq = open_sequence(make_sequence(tmp_path / "s"), max_frames=3)
    assert isinstance(seq, TumRgbdSequence) and len(seq) == 3


def test_malformed_rgb_line_names_file_and_line(tmp_path):
    root = make_sequence(tmp_path / "s")
    text = (root / "rgb.txt").read_text().splitlines()
    text[3] = "1.1rgb/1.100000.png"  # line 4: one field
    (root / "rgb.txt").write_text("\n".join(text) + "\n")
    with pytest.raises(InputError, match=r"rgb\.txt line 4: expected 'timestamp filename'"):
        TumRgbdSequence(root)


def test_non_numeric_timestamp_names_file_and_line(tmp_path):
    root = make_sequence(tmp_path / "s")
    text = (root / "rgb.txt").read_text().replace("1.200000 rgb", "t1.2 rgb")
    (root / "rgb.txt").write_text(text)
    with pytest.raises(InputError, match=r"rgb\.txt line 5: timestamp 't1.2' is not a number"):
        TumRgbdSequence(root)


def test_decreasing_timestamps_are_rejected(tmp_path):
    root = make_sequence(tmp_path / "s")
    text = (root / "rgb.txt").read_text().replace("1.300000 rgb", "1.050000 rgb")
    (root / "rgb.txt").write_text(text)
    with pytest.raises(InputError, match=r"rgb\.txt line 6: timestamps must increase"):
        TumRgbdSequence(root)


def test_missing_image_is_named_when_read(tmp_path):
    root = make_sequence(tmp_path / "s")
    (root / "rgb" / "1.200000.png").unlink()
    seq = TumRgbdSequence(root)
    with pytest.raises(InputError, match=r"1\.200000\.png .*missing or unreadable"):
        seq[2]


def test_missing_first_image_is_reported_by_the_constructor(tmp_path):
    root = make_sequence(tmp_path / "s")
    (root / "rgb" / "1.000000.png").unlink()
    with pytest.raises(InputError, match=r"1\.000000\.png .*missing or unreadable"):
        TumRgbdSequence(root)


def test_image_size_differing_from_calibration_is_rejected(tmp_path):
    root = make_sequence(tmp_path / "s")
    with pytest.raises(InputError, match=r"image size 64x48 differs from the calibration input size 640x480"):
        TumRgbdSequence(root, camera="tum1")


def test_output_size_not_multiple_of_16_is_cropped(tmp_path):
    """72x48 -> the central 64x48 (issue 10: cropped, not refused), principal point moved by 4."""
    cam = Camera(72, 48, 60.0, 60.0, 35.5, 23.5)
    root = make_sequence(tmp_path / "s", size=(72, 48), calib=cam)
    seq = TumRgbdSequence(root)
    assert seq.camera == Camera(64, 48, 60.0, 60.0, 31.5, 23.5)
    frame = seq[0]
    raw = cv2.imread(str(seq._rgb[0]), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(frame.image, raw[:, 4:68].astype(np.float32))


# ---- real data -------------------------------------------------------------------------------
def test_real_fr1_xyz_head_sequence(tum_xyz):
    seq = open_sequence(tum_xyz, camera="tum1")
    assert len(seq) == 37
    # associate.py's greedy closest-first pairing leaves these 5 colour frames without depth
    # (their nearest depth image is taken by a closer neighbour; the next one is > 0.02 s away)
    assert np.flatnonzero(~seq.has_depth).tolist() == [2, 11, 14, 23, 31]
    assert np.isfinite(seq.groundtruth_for(seq.timestamps)).all()
    f = seq[0]
    assert f.image.shape == (480, 640) and f.depth.shape == (480, 640)
    assert 0.3 < float(np.median(f.depth[f.depth > 0])) < 5.0


def test_real_frame_is_undistorted(tum_xyz):
    seq = TumRgbdSequence(tum_xyz, camera="tum1", max_frames=1)
    f = seq[0]
    raw = cv2.imread(f.path, cv2.IMREAD_GRAYSCALE).astype(np.float32)
    np.testing.assert_array_equal(f.image, seq.undistorter(raw.astype(np.uint8)).astype(np.float32))
    assert np.abs(f.image - raw).mean() > 1.0
