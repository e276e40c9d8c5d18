"""Ground-truth files in TUM, EuRoC CSV and KITTI form (host/datasets/groundtruth_files.py), and
``groundtruth=FILE`` for a layout whose reader does not take it itself (TUM RGB-D)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from reader_data import T_BS_EXAMPLE, kitti_line, rotation, synth_frames, tum_line
from lsdflow.camera import write_calibration
from lsdflow.datasets import open_sequence
from lsdflow.datasets.groundtruth_files import (
    GroundTruth,
    body_to_camera,
    detect_form,
    read_euroc,
    read_groundtruth,
    read_kitti,
    read_tum,
)
from lsdflow.errors import InputError
from lsdflow.lie import SE3


def matrices(poses7: np.ndarray) -> np.ndarray:
    return np.array([SE3.from_tum(*p).matrix() for p in poses7])


def camera_poses(n: int = 6) -> list[np.ndarray]:
    out = []
    for k in range(n):
        T = np.eye(4)
        T[:3, :3] = rotation([1.0, 2.0, 0.5 + k], 0.3 * k + 0.1)
        T[:3, 3] = [0.1 * k, -0.05 * k, 1.0 + 0.02 * k]
        out.append(T)
    return out


def euroc_csv(path, stamps_ns, body_poses) -> None:
    rows = ["#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []"]
    for ns, T in zip(stamps_ns, body_poses):
        x, y, z, w = SE3(T[:3, :3], T[:3, 3]).to_tum()[3:]
        rows.append(f"{ns}," + ",".join(repr(float(v)) for v in (*T[:3, 3], w, x, y, z, 0.5, 0.25)))
    path.write_text("\n".join(rows) + "\n")


def test_the_form_is_detected_from_the_content(tmp_path):
    T = camera_poses(1)[0]
    (tmp_path / "a.txt").write_text("# tum\n" + tum_line(1.5, T) + "\n")
    (tmp_path / "b.txt").write_text(kitti_line(T) + "\n")
    euroc_csv(tmp_path / "c.csv", [10], [T])
    assert [detect_form(tmp_path / n) for n in ("a.txt", "b.txt", "c.csv")] == ["tum", "kitti", "euroc"]
    (tmp_path / "d.txt").write_text("1 2 3 4 5\n")
    with pytest.raises(InputError, match=r"d.txt line 1: not a ground-truth form .* got 5 fields"):
        detect_form(tmp_path / "d.txt")


def test_tum_file_is_taken_as_it_is_and_sorted(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("# t tx ty tz qx qy qz qw\n2.0 1 2 3 0 0 0 2\n1.0 4 5 6 0.5 0.5 0.5 0.5\n"
                 "3.0 nan nan nan nan nan nan nan\n")
    t, poses = read_tum(p)
    np.testing.assert_array_equal(t, [1.0, 2.0])  # sorted; the all-nan line means "no pose"
    np.testing.assert_array_equal(poses, [[4, 5, 6, 0.5, 0.5, 0.5, 0.5], [1, 2, 3, 0, 0, 0, 2]])


@pytest.mark.parametrize("text, message", [
    ("1.0 0 0 0 0 0 0 0\n", r"line 1: the quaternion has zero length"),
    ("1.0 0 0 0 0 0 0 1\n2.0 0 x 0 0 0 0 1\n", r"line 2: field ty is not a number: 'x'"),
    ("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", r"line 2: expected 'timestamp tx ty tz qx qy qz qw' \(TUM\), got 7 fields"),
    ("1.0 0 0 inf 0 0 0 1\n", r"line 1: field tz is not finite"),
    ("1.0 0 0 0 nan 0 0 1\n", r"line 1: field qx is not finite"),
    ("# nothing\n", r"holds no poses"),
])
def test_malformed_tum_files_name_the_line_and_field(tmp_path, text, message):
    p = tmp_path / "gt.txt"
    p.write_text(text)
    with pytest.raises(InputError, match=message):
        read_groundtruth(p)


def test_missing_or_unreadable_file(tmp_path):
    with pytest.raises(InputError, match=r"ground-truth file .*nope.txt does not exist"):
        read_groundtruth(tmp_path / "nope.txt")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(InputError, match=r"bin.txt cannot be read"):
        read_groundtruth(tmp_path / "bin.txt")


def test_euroc_body_poses_are_moved_to_the_camera_with_T_BS(tmp_path):
    cams = camera_poses()
    bodies = [T @ np.linalg.inv(T_BS_EXAMPLE) for T in cams]
    stamps_ns = [1403715273262142976 + k * 5_000_000 for k in range(len(cams))]
    euroc_csv(tmp_path / "data.csv", stamps_ns, bodies)
    t, poses = read_euroc(tmp_path / "data.csv", T_BS_EXAMPLE)
    np.testing.assert_array_equal(t, [ns / 10**9 for ns in stamps_ns])
    np.testing.assert_allclose(matrices(poses), np.array(cams), atol=1e-12)
    assert np.all(poses[:, 6] >= 0)
    # without T_BS (identity) the poses are the body's
    _, body7 = read_euroc(tmp_path / "data.csv")
    np.testing.assert_allclose(matrices(body7), np.array(bodies), atol=1e-12)


def test_euroc_quaternion_is_read_w_first(tmp_path):
    # a 90 degree turn about z: w = cos 45, z = sin 45 (the file order is w, x, y, z)
    c = math.sqrt(0.5)
    (tmp_path / "gt.csv").write_text(f"#timestamp,px,py,pz,qw,qx,qy,qz\n1000000000,1,2,3,{c},0,0,{c}\n")
    t, poses = read_euroc(tmp_path / "gt.csv")
    assert t.tolist() == [1.0]
    np.testing.assert_allclose(poses[0], [1, 2, 3, 0, 0, c, c], atol=1e-15)


def test_body_to_camera_of_the_identity_body_is_T_BS():
    got = body_to_camera(np.array([[0, 0, 0, 0, 0, 0, 1.0]]), T_BS_EXAMPLE)
    np.testing.assert_allclose(matrices(got)[0], T_BS_EXAMPLE, atol=1e-14)


@pytest.mark.parametrize("line, message", [
    ("1.5,0,0,0,1,0,0,0", r"line 2: field timestamp is not an integer number of nanoseconds: '1.5'"),
    ("100,0,0,0,1,0,0", r"line 2: expected 'timestamp_ns,p_x,p_y,p_z,q_w,q_x,q_y,q_z\[,...\]' \(EuRoC CSV\), got 7 fields"),
    ("100,0,0,0,0,0,0,0", r"line 2: the quaternion has zero length"),
    ("100,0,a,0,1,0,0,0", r"line 2: field p_RS_R_y is not a number: 'a'"),
])
def test_malformed_euroc_files_name_the_line_and_field(tmp_path, line, message):
    p = tmp_path / "gt.csv"
    p.write_text("#timestamp,px,py,pz,qw,qx,qy,qz\n" + line + "\n")
    with pytest.raises(InputError, match=message):
        read_groundtruth(p)


def test_kitti_rows_take_the_image_timestamps(tmp_path):
    cams = camera_poses(4)
    p = tmp_path / "00.txt"
    p.write_text("".join(kitti_line(T) + "\n" for T in cams))
    stamps = np.array([0.0, 0.1, 0.2, 0.3])
    t, poses = read_kitti(p, stamps)
    np.testing.assert_array_equal(t, stamps)
    np.testing.assert_allclose(matrices(poses), np.array(cams), atol=1e-11)
    with pytest.raises(InputError, match=r"00.txt: a KITTI pose file has one line per image, but it has 4 pose lines and the sequence 5 images"):
        read_kitti(p, np.arange(5.0))


def test_a_kitti_row_that_is_no_rotation_is_refused(tmp_path):
    T = camera_poses(1)[0]
    T[:3, :3] *= 1.1
    p = tmp_path / "00.txt"
    p.write_text(kitti_line(np.eye(4)) + "\n" + kitti_line(T) + "\n")
    with pytest.raises(InputError, match=r"00.txt line 2: the 3x3 block is not a rotation"):
        read_groundtruth(p, image_stamps=np.arange(2.0))
    p.write_text(kitti_line(np.eye(4)) + "\n" + " ".join(["0"] * 11) + "\n")
    with pytest.raises(InputError, match=r"line 2: expected 12 numbers"):
        read_groundtruth(p, image_stamps=np.arange(2.0))


def test_lookup_associates_within_max_dt_or_gives_nan():
    gt = GroundTruth(np.array([1.0, 2.0, 3.0]), np.arange(21.0).reshape(3, 7), "mem", "tum")
    got = gt.lookup(np.array([2.01, 5.0, 0.995]))
    np.testing.assert_array_equal(got[0], np.arange(7.0, 14.0))
    np.testing.assert_array_equal(got[2], np.arange(0.0, 7.0))
    assert np.isnan(got[1]).all()


def _tum_rgbd(root):
    images, poses, cam = synth_frames()
    (root / "rgb").mkdir(parents=True)
    lines = []
    for k, img in enumerate(images[:3]):
        cv2.imwrite(str(root / "rgb" / f"{k}.png"), img)
        lines.append(f"{10 + k * 0.5} rgb/{k}.png")
    (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    write_calibration(root / "camera.txt", cam)
    return root, poses


def test_groundtruth_argument_for_tum_rgbd_in_kitti_form(tmp_path):
    root, poses = _tum_rgbd(tmp_path / "s")
    pose_file = tmp_path / "poses.txt"
    pose_file.write_text("".join(kitti_line(T) + "\n" for T in poses[:3]))
    seq = open_sequence(root, groundtruth=pose_file)
    assert seq.has_groundtruth and len(seq) == 3 and seq[1].index == 1
    assert seq.groundtruth_source == str(pose_file) and seq.camera == synth_frames()[2]
    got = seq.groundtruth_for(seq.timestamps)
    np.testing.assert_allclose(matrices(got), np.array(poses[:3]), atol=1e-11)
    assert not open_sequence(root).has_groundtruth


def test_fps_is_refused_where_the_layout_has_timestamps(tmp_path):
    root, _ = _tum_rgbd(tmp_path / "s")
    with pytest.raises(InputError, match=r"a frame rate \(fps\) is not used by the layout TUM RGB-D"):
        open_sequence(root, fps=30)
