"""The KITTI odometry reader (host/datasets/kitti.py) on a tiny synthetic sequence in KITTI's layout."""
from __future__ import annotations

import numpy as np
import pytest

from reader_data import N, synth_frames, write_kitti
from lsdflow.datasets import KittiSequence, open_sequence
from lsdflow.errors import CalibrationError, InputError
from lsdflow.lie import SE3


def matrices(poses7):
    return np.array([SE3.from_tum(*p).matrix() for p in poses7])


def test_frames_timestamps_and_camera_from_P0(tmp_path):
    seq_dir, _ = write_kitti(tmp_path)
    seq = open_sequence(seq_dir)
    images, _, cam = synth_frames()
    assert isinstance(seq, KittiSequence) and len(seq) == N
    np.testing.assert_array_equal(seq.timestamps, [float(f"{k * 0.103:.6e}") for k in range(N)])
    assert seq.camera == cam and seq.undistorter.is_identity
    assert seq.undistorter.source.endswith("calib.txt P0")
    for k in (0, 3):
        np.testing.assert_array_equal(seq[k].image, images[k].astype(np.float32))
    assert not seq.has_groundtruth
    with pytest.raises(InputError, match=r"has no ground truth; give one with groundtruth=FILE"):
        seq.groundtruth()


def test_colour_image_2_uses_P2(tmp_path):
    seq_dir, _ = write_kitti(tmp_path, folder="image_2")
    seq = KittiSequence(seq_dir)
    images, _, cam = synth_frames()
    assert seq.undistorter.source.endswith("calib.txt P2") and seq.camera == cam
    np.testing.assert_array_equal(seq[1].image, images[1].astype(np.float32))  # grey from BGR
    with pytest.raises(InputError, match=r"image_0 does not exist"):
        KittiSequence(seq_dir, image="image_0")


def test_groundtruth_poses_by_index_and_time(tmp_path):
    seq_dir, pose_file = write_kitti(tmp_path)
    seq = open_sequence(seq_dir, groundtruth=pose_file, max_frames=3)
    _, poses, _ = synth_frames()
    assert seq.has_groundtruth and len(seq) == 3
    # the pose file has one row per image of the whole sequence, also with max_frames
    t, _ = seq.groundtruth()
    assert t.size == N
    got = seq.groundtruth_for(seq.timestamps)
    np.testing.assert_allclose(matrices(got), np.array(poses[:3]), atol=1e-11)
    assert np.isnan(seq.groundtruth_for(np.array([seq.timestamps[1] + 0.05]))).all()


def test_a_pose_file_with_another_row_count_is_refused(tmp_path):
    seq_dir, pose_file = write_kitti(tmp_path)
    pose_file.write_text("".join(pose_file.read_text().splitlines(keepends=True)[:-1]))
    with pytest.raises(InputError, match=rf"00.txt: a KITTI pose file has one line per image, but it has {N - 1} pose lines and the sequence {N} images"):
        KittiSequence(seq_dir, groundtruth=pose_file)


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.replace("P0: ", "Q0: "), r"calib.txt: no line 'P0: ...'"),
    (lambda s: s.replace("P0: ", "P0: 1 "), r"calib.txt line 1: P0 needs 12 numbers \(a 3x4 matrix\), got 13"),
    (lambda s: s.replace("P0: ", "P0: x", 1), r"calib.txt line 1: P0 value 0 is not a number"),
    (lambda s: s.replace("P0: ", "P0: -", 1), r"calib.txt line 1: P0 focal lengths"),
])
def test_malformed_calib_names_line_and_field(tmp_path, edit, message):
    seq_dir, _ = write_kitti(tmp_path)
    calib = seq_dir / "calib.txt"
    calib.write_text(edit(calib.read_text()))
    with pytest.raises(CalibrationError, match=message):
        KittiSequence(seq_dir)


def test_times_must_match_the_images_and_increase(tmp_path):
    seq_dir, _ = write_kitti(tmp_path)
    times = seq_dir / "times.txt"
    lines = times.read_text().splitlines()
    times.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match=rf"times.txt: lists {N - 1} timestamps, but there are {N} images"):
        KittiSequence(seq_dir)
    times.write_text("\n".join([lines[1], lines[0]] + lines[2:]) + "\n")
    with pytest.raises(InputError, match=r"times.txt line 2: timestamps must increase"):
        KittiSequence(seq_dir)
    times.write_text("\n".join(lines[:2] + ["0.3 0.4"] + lines[3:]) + "\n")
    with pytest.raises(InputError, match=r"times.txt line 3: expected one timestamp in seconds, got '0.3 0.4'"):
        KittiSequence(seq_dir)


def test_an_unreadable_image_is_named(tmp_path):
    seq_dir, _ = write_kitti(tmp_path)
    (seq_dir / "image_0" / "000002.png").write_bytes(b"not a png")
    seq = KittiSequence(seq_dir)  # only the first image is decoded eagerly
    with pytest.raises(InputError, match=r"image .*000002.png \(frame 2\) is missing or unreadable"):
        seq[2]
