"""The EuRoC MAV reader (host/datasets/euroc.py) on a tiny synthetic sequence in EuRoC's layout."""
from __future__ import annotations

import numpy as np
import pytest

from reader_data import EUROC_DT_NS, EUROC_T0_NS, H, N, T_BS_EXAMPLE, W, synth_frames, tum_line, write_euroc
from lsdflow.camera import Camera, Undistorter
from lsdflow.datasets import EurocSequence, open_sequence
from lsdflow.datasets.euroc import parse_yaml, read_sensor_yaml
from lsdflow.errors import CalibrationError, InputError
from lsdflow.lie import SE3


def matrices(poses7):
    return np.array([SE3.from_tum(*p).matrix() for p in poses7])


def test_frames_timestamps_and_camera(tmp_path):
    root = write_euroc(tmp_path / "V1_01_easy")
    seq = open_sequence(root)
    images, _, cam = synth_frames()
    assert isinstance(seq, EurocSequence) and len(seq) == N
    np.testing.assert_array_equal(seq.timestamps, [(EUROC_T0_NS + k * EUROC_DT_NS) / 10**9 for k in range(N)])  # one rounding
    np.testing.assert_array_equal(seq.T_BS, T_BS_EXAMPLE)
    # no distortion: the frames are the images, through the same crop undistortion
    u = seq.undistorter
    assert u.model == "radtan" and u.input_camera == cam and u.distortion == (0.0,) * 5
    f = seq[2]
    assert f.index == 2 and f.timestamp == seq.timestamps[2] and f.camera == seq.camera
    expected = Undistorter("radtan", cam, (0.0,) * 5, "crop", (W, H))(np.array(images[2]))
    np.testing.assert_array_equal(f.image, expected.astype(np.float32))
    assert f.path.endswith(f"{EUROC_T0_NS + 2 * EUROC_DT_NS}.png")


def test_radial_tangential_distortion_is_undone(tmp_path):
    dist = (-0.28, 0.07, 0.0002, 0.00002)
    seq = EurocSequence(write_euroc(tmp_path / "s", distortion=dist))
    images, _, cam = synth_frames()
    ref = Undistorter("radtan", cam, dist + (0.0,), "crop", (W, H))
    assert seq.undistorter.distortion == dist + (0.0,)
    assert seq.camera == ref.camera and seq.camera.fx < cam.fx  # barrel: the valid region is wider
    np.testing.assert_array_equal(seq[0].image, ref(np.array(images[0])).astype(np.float32))


def test_groundtruth_is_of_the_camera(tmp_path):
    # the file holds body poses T_WB = T_WC @ T_BS^-1; the reader gives back T_WC = T_WB @ T_BS
    seq = EurocSequence(write_euroc(tmp_path / "s"))
    _, poses, _ = synth_frames()
    assert seq.has_groundtruth
    got = seq.groundtruth_for(seq.timestamps)
    np.testing.assert_allclose(matrices(got), np.array(poses), atol=1e-9)
    # and not of the body
    assert np.abs(matrices(got)[1][:3, 3] - (poses[1] @ np.linalg.inv(T_BS_EXAMPLE))[:3, 3]).max() > 0.01


def test_mav0_folder_itself_and_max_frames(tmp_path):
    root = write_euroc(tmp_path / "s")
    seq = open_sequence(root / "mav0", max_frames=2)
    assert isinstance(seq, EurocSequence) and len(seq) == 2 and seq.has_groundtruth


def test_groundtruth_argument_replaces_the_sequences_own(tmp_path):
    root = write_euroc(tmp_path / "s")
    seq = EurocSequence(root)
    other = tmp_path / "other.txt"
    other.write_text("".join(tum_line(t, np.eye(4)) + "\n" for t in seq.timestamps))
    seq2 = open_sequence(root, groundtruth=other)
    np.testing.assert_allclose(matrices(seq2.groundtruth_for(seq.timestamps)), np.array([np.eye(4)] * N), atol=1e-15)
    assert seq2.groundtruth_source == str(other)


def test_sensor_yaml_subset_parser(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("%YAML:1.0\n---\n# c\nname: 'a # b'  # comment\nT: !!opencv-matrix\n  rows: 2\n"
                 "  data: [1, 2,\n     3, 4]\nlist: []\nafter: x\n")
    y = parse_yaml(p)
    assert y["name"].value == "a # b" and y["after"].value == "x" and y["after"].line == 10
    assert y["T"].value["rows"].value == "2" and y["T"].value["data"].value == ["1", "2", "3", "4"]
    assert y["list"].value == []


def _yaml_with(tmp_path, old, new):
    root = write_euroc(tmp_path / "s")
    y = root / "mav0" / "cam0" / "sensor.yaml"
    text = y.read_text()
    assert old in text
    y.write_text(text.replace(old, new))
    return root


@pytest.mark.parametrize("old, new, message", [
    ("distortion_model: radial-tangential", "distortion_model: equidistant",
     r"sensor.yaml line 21: distortion_model 'equidistant' is not supported"),
    ("camera_model: pinhole", "camera_model: omni", r"sensor.yaml line 19: camera_model 'omni' is not supported"),
    ("resolution: [64, 48]", "resolution: [64]", r"sensor.yaml line 18: field 'resolution' needs 2 numbers, got 1"),
    ("rate_hz: 20\n", "rate_hz: 20\nintrinsics: [1, 2, 3, 4]\n", r"line 21: 'intrinsics' is given twice \(first on line 18\)"),
    ("  rows: 4\n", "", r"sensor.yaml: field 'rows' under 'T_BS' is missing"),
    ("data: [", "data: [x, ", r"sensor.yaml line 11: field 'T_BS data' needs 16 numbers, got 17"),
    ("intrinsics: [", "intrinsics: [-", r"the focal lengths fu, fv must be positive"),
    ("  data: [", "\tdata: [", r"sensor.yaml line 11: tabs are not allowed"),
])
def test_malformed_sensor_yaml_names_line_and_field(tmp_path, old, new, message):
    root = _yaml_with(tmp_path, old, new)
    with pytest.raises(CalibrationError, match=message):
        EurocSequence(root)


def test_T_BS_must_be_a_rigid_transform(tmp_path):
    root = write_euroc(tmp_path / "s", T_BS=np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(CalibrationError, match=r"sensor.yaml line 11: the rotation block of T_BS is not a rotation"):
        EurocSequence(root)


def test_malformed_image_list_and_missing_images(tmp_path):
    root = write_euroc(tmp_path / "s")
    csv = root / "mav0" / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:2] + ["12x,12.png"] + lines[2:]) + "\n")
    with pytest.raises(InputError, match=r"data.csv line 3: field timestamp is not an integer number of nanoseconds: '12x'"):
        EurocSequence(root)
    csv.write_text("\n".join(lines[:2] + lines[3:] + [lines[2]]) + "\n")
    with pytest.raises(InputError, match=rf"data.csv line {N + 1}: timestamps must increase"):
        EurocSequence(root)
    csv.write_text("\n".join(lines + [f"{EUROC_T0_NS + 99 * EUROC_DT_NS},gone.png"]) + "\n")
    with pytest.raises(InputError, match=rf"data.csv line {N + 2}: image .*gone.png does not exist \(1 of {N + 1}"):
        EurocSequence(root)


def test_malformed_groundtruth_csv_names_the_line(tmp_path):
    root = write_euroc(tmp_path / "s")
    gt = root / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    lines = gt.read_text().splitlines()
    lines[3] = lines[3].replace(",", ",nan,", 1).rsplit(",", 1)[0]
    gt.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"state_groundtruth_estimate0/data.csv line 4: field p_RS_R_x is not finite"):
        EurocSequence(root)


def test_read_sensor_yaml_values(tmp_path):
    root = write_euroc(tmp_path / "s", distortion=(0.1, 0.2, 0.3, 0.4))
    s = read_sensor_yaml(root / "mav0" / "cam0" / "sensor.yaml")
    _, _, cam = synth_frames()
    assert s.size == (W, H) and s.intrinsics == (cam.fx, cam.fy, cam.cx, cam.cy)
    assert s.distortion == (0.1, 0.2, 0.3, 0.4, 0.0)
    assert s.undistorter("x").input_camera == Camera(W, H, cam.fx, cam.fy, cam.cx, cam.cy)


#: cam0/sensor.yaml of EuRoC V1_01_easy as the dataset ships it.
EUROC_V101_CAM0 = """%YAML:1.0
---
# General sensor definitions.
sensor_type: camera
comment: VI-Sensor cam0 (MT9M034)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,
         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,
        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,
         0.0, 0.0, 0.0, 1.0]

# Camera specific definitions.
rate_hz: 20
resolution: [752, 480]
camera_model: pinhole
intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv
distortion_model: radial-tangential
distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
"""


def test_the_real_euroc_sensor_yaml(tmp_path):
    p = tmp_path / "sensor.yaml"
    p.write_text(EUROC_V101_CAM0)
    s = read_sensor_yaml(p)
    assert s.size == (752, 480) and s.intrinsics == (458.654, 457.296, 367.215, 248.375)
    assert s.distortion == (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0)
    assert s.T_BS[0].tolist() == [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975]
    assert s.T_BS[2, 0] == -0.0257744366974 and s.T_BS[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    u = s.undistorter(str(p))
    assert u.camera.size == (752, 480) and u.camera.fx < 458.654  # barrel: the valid region is wider
