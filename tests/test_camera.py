"""Tests of host/camera.py: Camera geometry, calibration parsing, undistortion, presets."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.camera import (
    Camera,
    Undistorter,
    check_pyramid_size,
    load_calibration,
    preset,
    write_calibration,
)
from lsdflow.errors import CalibrationError, InputError

FOV_EXAMPLE = "0.527334 0.827306 0.473568 0.499436 0.928161\n752 480\n{mode}\n640 480\n"
TUM1_K = (517.3, 516.5, 318.6, 255.3)
TUM1_D = (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)


def write(tmp_path: Path, text: str, name: str = "camera.txt") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def fov_source_pixel(und: Undistorter, x: float, y: float) -> tuple[float, float]:
    """Independent forward FOV model: input pixel seen at output pixel (x, y)."""
    inp, out, omega = und.input_camera, und.camera, und.distortion[0]
    xu, yu = (x - out.cx) / out.fx, (y - out.cy) / out.fy
    ru = math.hypot(xu, yu)
    rd = math.atan(ru * 2 * math.tan(omega / 2)) / omega
    s = rd / ru
    return inp.fx * s * xu + inp.cx, inp.fy * s * yu + inp.cy


# ---- Camera ---------------------------------------------------------------------------------
def test_K_inv_is_inverse_of_K():
    cam = Camera(640, 480, 517.3, 516.5, 318.6, 255.3)
    np.testing.assert_allclose(cam.K @ cam.K_inv, np.eye(3), atol=1e-12)


def test_level_halves_focal_and_keeps_pixel_centre_convention():
    cam = Camera(640, 480, 500.0, 400.0, 319.5, 239.5)
    l2 = cam.level(2)
    assert (l2.width, l2.height) == (160, 120)
    assert (l2.fx, l2.fy) == (125.0, 100.0)
    assert (l2.cx, l2.cy) == ((319.5 + 0.5) / 4 - 0.5, (239.5 + 0.5) / 4 - 0.5)


def test_levels_lists_each_level_in_order():
    cam = Camera(640, 480, 500.0, 500.0, 320.0, 240.0)
    assert [c.width for c in cam.levels(5)] == [640, 320, 160, 80, 40]


def test_backproject_then_project_returns_pixels():
    cam = Camera(640, 480, 517.3, 516.5, 318.6, 255.3)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0, 640, 20), rng.uniform(0, 480, 20)
    pts = cam.backproject(u, v, rng.uniform(0.5, 5.0, 20))
    np.testing.assert_allclose(cam.project(pts), np.stack([u, v], 1), atol=1e-9)


# ---- parsing ---------------------------------------------------------------------------------
def test_lsd_fov_line_converts_relative_intrinsics_to_pixel_centres(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="crop")))
    cam = und.input_camera
    assert und.model == "fov"
    assert cam.size == (752, 480)
    assert cam.fx == pytest.approx(0.527334 * 752)
    assert cam.fy == pytest.approx(0.827306 * 480)
    assert cam.cx == pytest.approx(0.473568 * 752 - 0.5)
    assert cam.cy == pytest.approx(0.499436 * 480 - 0.5)
    assert und.distortion == (0.928161,)


def test_lsd_opencv_line_in_pixels(tmp_path):
    und = load_calibration(write(tmp_path, "500 500 350 240 0.1 0.01 0.001 0.002\n752 480\ncrop\n640 480\n"))
    assert und.model == "radtan"
    assert und.input_camera == Camera(752, 480, 500.0, 500.0, 350.0, 240.0)
    assert und.distortion == (0.1, 0.01, 0.001, 0.002, 0.0)


def test_lsd_opencv_relative_intrinsics_are_multiplied_without_offset(tmp_path):
    und = load_calibration(write(tmp_path, "0.8 1.0 0.5 0.5 0.1 0 0 0\n640 480\nnone\n640 480\n"))
    assert und.input_camera == Camera(640, 480, 512.0, 480.0, 320.0, 240.0)


def test_opencv_line_with_k3(tmp_path):
    und = load_calibration(write(tmp_path, "517.3 516.5 318.6 255.3 0.2624 -0.9531 -0.0054 0.0026 1.1633\n640 480\nnone\n640 480\n"))
    assert und.distortion == TUM1_D


def test_dso_radtan_in_pixels(tmp_path):
    und = load_calibration(write(tmp_path, "RadTan 517.3 516.5 318.6 255.3 0.2624 -0.9531 -0.0054 0.0026\n640 480\ncrop\n640 480\n"))
    assert und.model == "radtan"
    assert und.input_camera == Camera(640, 480, *TUM1_K)
    assert und.distortion == TUM1_D[:4] + (0.0,)


def test_dso_relative_intrinsics_subtract_half_pixel(tmp_path):
    und = load_calibration(write(tmp_path, "RadTan 0.8 1.0 0.5 0.5 0 0 0 0\n640 480\nnone\n640 480\n"))
    assert und.input_camera == Camera(640, 480, 512.0, 480.0, 319.5, 239.5)


def test_dso_fov_line(tmp_path):
    und = load_calibration(write(tmp_path, "FOV 400 390.5 376 240 0.9\n752 480\nfull\n640 480\n"))
    assert und.model == "fov"
    assert und.input_camera == Camera(752, 480, 400.0, 390.5, 376.0, 240.0)
    assert und.distortion == (0.9,)


def test_dso_pinhole_with_equal_sizes_is_identity(tmp_path):
    und = load_calibration(write(tmp_path, "Pinhole 500 500 320 240 0\n640 480\nnone\n640 480\n"))
    assert und.model == "pinhole"
    assert und.is_identity
    assert und.camera == Camera(640, 480, 500.0, 500.0, 320.0, 240.0)


def test_comments_and_blank_lines_are_ignored(tmp_path):
    text = "# my camera\n\n0.8 1.0 0.5 0.5 0   # pinhole\n\n640 480\nnone\n# output\n640 480\n"
    assert load_calibration(write(tmp_path, text)).is_identity


# ---- output modes ----------------------------------------------------------------------------
def test_fov_crop_maps_left_and_top_edges_to_the_input_edges(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="crop")))
    out = und.camera
    assert fov_source_pixel(und, 0.0, out.cy)[0] == pytest.approx(0.0, abs=1e-9)
    assert fov_source_pixel(und, out.cx, 0.0)[1] == pytest.approx(0.0, abs=1e-9)


def test_fov_crop_output_is_almost_all_valid(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="crop")))
    valid = und.map_x > -1.0
    # edge rows/columns map to within ~1 px of the input border (LSD-SLAM's w_out/w_in scaling)
    assert valid[2:-2, 2:-2].all()


def test_fov_full_keeps_every_input_corner_inside_the_output(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="full")))
    inp, out, omega = und.input_camera, und.camera, und.distortion[0]
    d2t = 2 * math.tan(omega / 2)
    for u, v in [(0, 0), (751, 0), (0, 479), (751, 479)]:
        xd, yd = (u - inp.cx) / inp.fx, (v - inp.cy) / inp.fy
        rd = math.hypot(xd, yd)
        s = math.tan(rd * omega) / d2t / rd
        x, y = out.fx * s * xd + out.cx, out.fy * s * yd + out.cy
        # within 0.5 px of the border: LSD-SLAM scales by w_out/w_in rather than (w_out-1)/(w_in-1)
        assert -1.0 <= x <= out.width and -1.0 <= y <= out.height
    assert not (und.map_x > -1.0).all()  # the bent input border leaves black output corners


def test_fov_explicit_output_intrinsics(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="0.5 0.75 0.5 0.5 0")))
    assert und.camera == Camera(640, 480, 320.0, 360.0, 319.5, 239.5)


def test_fov_none_with_nonzero_omega_is_rejected(tmp_path):
    path = write(tmp_path, FOV_EXAMPLE.format(mode="none"))
    with pytest.raises(CalibrationError, match=r"camera\.txt line 3: .*'none' needs omega = 0"):
        load_calibration(path)


def test_pinhole_none_with_other_output_size_scales(tmp_path):
    und = load_calibration(write(tmp_path, "0.8 1.0 0.5 0.5 0\n640 480\nnone\n320 240\n"))
    assert not und.is_identity
    assert und.camera.fx == pytest.approx(256.0)
    assert und.camera.cx == pytest.approx(159.5)
    img = np.tile(np.round(0.3 * np.arange(640)).astype(np.uint8)[None, :], (480, 1))
    out = und(img)
    assert out.shape == (240, 320)
    # output column x sees input column 2x + 0.5; three roundings of <= 0.5 grey levels each
    np.testing.assert_allclose(out[100, 10:300].astype(float), 0.3 * (2 * np.arange(10, 300) + 0.5), atol=1.0)


def test_opencv_crop_and_full_use_get_optimal_new_camera_matrix(tmp_path):
    K = np.array([[500.0, 0, 350], [0, 500, 240], [0, 0, 1]])
    D = np.array([0.1, 0.01, 0.001, 0.002, 0.0])
    for mode, alpha in (("crop", 0.0), ("full", 1.0)):
        und = load_calibration(write(tmp_path, f"500 500 350 240 0.1 0.01 0.001 0.002\n752 480\n{mode}\n640 480\n"))
        new_k, _ = cv2.getOptimalNewCameraMatrix(K, D, (752, 480), alpha, (640, 480), centerPrincipalPoint=False)
        np.testing.assert_allclose(und.camera.K, new_k, rtol=1e-12)


def test_opencv_none_keeps_input_intrinsics(tmp_path):
    und = load_calibration(write(tmp_path, "500 500 350 240 0.1 0.01 0.001 0.002\n752 480\nnone\n752 480\n"))
    assert und.camera == und.input_camera
    assert not und.is_identity


def test_opencv_zero_distortion_none_is_identity_and_returns_image_unchanged(tmp_path):
    und = load_calibration(write(tmp_path, "500 500 350 240 0 0 0 0\n752 480\nnone\n752 480\n"))
    img = np.random.default_rng(1).integers(0, 256, (480, 752), dtype=np.uint8)
    assert und.is_identity
    assert und(img) is img


# ---- remap correctness -----------------------------------------------------------------------
def test_fov_remap_table_matches_forward_distortion_model(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="crop")))
    for x, y in [(100, 50), (320, 240), (600, 400), (17, 461)]:
        sx, sy = fov_source_pixel(und, x, y)
        assert und.map_x[y, x] == pytest.approx(sx, abs=2e-4)
        assert und.map_y[y, x] == pytest.approx(sy, abs=2e-4)


def test_fov_undistorted_blob_lands_at_pinhole_projection(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="crop")))
    inp, out, omega = und.input_camera, und.camera, und.distortion[0]
    point = np.array([0.3, -0.2, 1.0])  # camera frame
    xu, yu = point[:2] / point[2]
    ru = math.hypot(xu, yu)
    s = math.atan(ru * 2 * math.tan(omega / 2)) / omega / ru
    su, sv = inp.fx * s * xu + inp.cx, inp.fy * s * yu + inp.cy
    yy, xx = np.mgrid[0:480, 0:752]
    img = np.round(250 * np.exp(-((xx - su) ** 2 + (yy - sv) ** 2) / (2 * 2.0**2))).astype(np.uint8)
    res = und(img).astype(np.float64)
    oy, ox = np.mgrid[0 : out.height, 0 : out.width]
    centroid = np.array([(res * ox).sum(), (res * oy).sum()]) / res.sum()
    np.testing.assert_allclose(centroid, out.project(point[None])[0], atol=0.1)


def test_opencv_remap_agrees_with_cv2_undistort_points():
    und = preset("tum1")
    K, D = und.input_camera.K, np.array(und.distortion)
    out_px = np.array([[50, 40], [320, 240], [600, 60], [100, 430], [500, 400]], dtype=np.float64)
    src = np.stack([und.map_x[out_px[:, 1].astype(int), out_px[:, 0].astype(int)],
                    und.map_y[out_px[:, 1].astype(int), out_px[:, 0].astype(int)]], 1)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    back = cv2.undistortPoints(src.reshape(-1, 1, 2), K, D, P=und.camera.K, criteria=crit).reshape(-1, 2)
    np.testing.assert_allclose(back, out_px, atol=0.01)


def test_colour_image_keeps_channels():
    und = preset("tum1")
    img = np.full((480, 640, 3), 100, dtype=np.uint8)
    out = und(img)
    assert out.shape == (480, 640, 3) and out.dtype == np.uint8
    assert out[240, 320].tolist() == [100, 100, 100]


def test_invalid_output_pixels_are_zero(tmp_path):
    und = load_calibration(write(tmp_path, FOV_EXAMPLE.format(mode="full")))
    out = und(np.full((480, 752), 200, dtype=np.uint8))
    invalid = und.map_x < -1.0
    assert invalid.any()
    assert (out[invalid] == 0).all() and (out[~invalid] == 200).all()


def test_depth_undistortion_is_nearest_and_never_mixes_values():
    und = preset("tum1")
    rng = np.random.default_rng(2)
    values = np.array([1000, 2500, 7000, 12000], dtype=np.uint16)
    depth = values[rng.integers(0, 4, (480, 640))]
    out = und.undistort_depth(depth)
    assert out.dtype == np.uint16
    assert set(np.unique(out)) <= set(values.tolist()) | {0}
    assert ((out == 0) == (und.map_x < -1.0)).all()


def test_image_of_wrong_size_is_rejected_with_both_sizes():
    with pytest.raises(InputError, match=r"frame7\.png: image size 320x240 differs from the calibration input size 640x480"):
        preset("tum1")(np.zeros((240, 320), np.uint8), name="frame7.png")


# ---- errors ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text, message",
    [
        ("1 2 3\n640 480\nnone\n640 480\n", r"line 1: expected 5 numbers .*got 3 fields"),
        ("0.8 1.0 abc 0.5 0\n640 480\nnone\n640 480\n", r"line 1: field cx/w is not a number: 'abc'"),
        ("0.8 1.0 0.5 0.5 0\nabc\nnone\n640 480\n", r"line 2: expected 'width height', got 'abc'"),
        ("0.8 1.0 0.5 0.5 0\n640 0\nnone\n640 480\n", r"line 2: width and height must be positive"),
        ("-0.8 1.0 0.5 0.5 0\n640 480\nnone\n640 480\n", r"line 1: fx/w must be positive"),
        ("RadTan 0 500 320 240 0 0 0 0\n640 480\nnone\n640 480\n", r"line 1: fx must be positive"),
        ("0.8 1.0 0.5 0.5 0\n640 480\nstretch\n640 480\n", r"line 3: expected output mode 'crop', 'full', 'none' or 'e1 e2 e3 e4 0', got 'stretch'"),
        ("0.8 1.0 0.5 0.5 0\n640 480\nnone\n", r"line 4: missing 'width height' of the output images"),
        ("KannalaBrandt 1 2 3 4 5 6 7 8\n640 480\nnone\n640 480\n", r"line 1: camera model 'KannalaBrandt' is not supported"),
        ("0.8 1.0 0.5 0.5 0\n640 480\nnone\n640 480\n640 480\n", r"line 5: unexpected extra line"),
        ("# header\n0.8 1.0 0.5 0.5 0\n640 x480\nnone\n640 480\n", r"line 3: expected 'width height', got '640 x480'"),
    ],
)
def test_calibration_errors_name_file_line_and_field(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(CalibrationError, match=r"camera\.txt " + message):
        load_calibration(path)


def test_missing_calibration_file_is_named(tmp_path):
    with pytest.raises(CalibrationError, match=r"nothere\.txt does not exist"):
        load_calibration(tmp_path / "nothere.txt")


# ---- presets ---------------------------------------------------------------------------------
def test_tum1_preset_undistorts_keeping_K():
    und = preset("tum1")
    assert und.input_camera == Camera(640, 480, *TUM1_K)
    assert und.camera == und.input_camera
    assert und.distortion == TUM1_D
    assert not und.is_identity


def test_tum2_preset_values():
    und = preset("tum2")
    assert und.camera == Camera(640, 480, 520.9, 521.0, 325.1, 249.7)
    assert und.distortion == (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)


def test_tum3_preset_is_identity():
    und = preset("tum3")
    assert und.is_identity
    assert und.camera == Camera(640, 480, 535.4, 539.2, 320.1, 247.6)


def test_unknown_preset_lists_valid_names():
    with pytest.raises(CalibrationError, match=r"'tum4'.*tum1, tum2, tum3"):
        preset("tum4")


# ---- pyramid size ----------------------------------------------------------------------------
def test_pyramid_size_accepts_multiples_of_16():
    check_pyramid_size(Camera(640, 480, 500.0, 500.0, 320.0, 240.0))


def test_pyramid_size_rejects_and_suggests_the_nearest_smaller_size():
    with pytest.raises(InputError) as e:
        check_pyramid_size(Camera(752, 470, 500.0, 500.0, 376.0, 235.0))
    msg = str(e.value)
    assert "752x470 is rejected" in msg
    assert "line 4 of camera.txt" in msg
    assert "'752 464'" in msg


# ---- write / load round trip -----------------------------------------------------------------
def test_written_calibration_loads_back_the_same_camera_exactly(tmp_path):
    rng = np.random.default_rng(3)
    cams = [Camera(640, 480, 517.3, 516.5, 318.6, 255.3), Camera(64, 48, 50.0, 50.0, 31.5, 23.5)]
    for _ in range(20):
        w, h = int(rng.integers(1, 80)) * 16, int(rng.integers(1, 60)) * 16
        cams.append(Camera(w, h, rng.uniform(50, 2000), rng.uniform(50, 2000), rng.uniform(-10, w + 10), rng.uniform(-10, h + 10)))
    for i, cam in enumerate(cams):
        path = tmp_path / f"cam{i}.txt"
        write_calibration(path, cam, comment="synthetic")
        und = load_calibration(path)
        assert und.camera == cam, (path.read_text(), und.camera)
        assert und.is_identity
