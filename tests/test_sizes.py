"""Any image size (issue 10): row buffers sized from the camera, every MAP_MAX_WIDTH either runs
or is refused in one line (never a crash), sizes the pyramid cannot divide cropped or scaled at
undistortion, tiny and huge sizes refused before anything is allocated.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lsdflow.camera import Camera, Undistorter, pyramid_size, write_calibration
from lsdflow.cli import main
from lsdflow.datasets import open_sequence
from lsdflow.mapping.params import MAPPING_PARAMS, fit_to_camera, row_buffer_width
from lsdflow.synth import render_sequence


def run(seq, out, *extra: str) -> int:
    return main(["run", str(seq), "--out", str(out), "--quiet", *extra])


def one_error_line(capfd) -> str:
    cap = capfd.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("lsdflow: error: "), lines
    assert "Traceback" not in cap.err
    return lines[0]


def image_folder(path: Path, w: int, h: int, n: int = 2) -> Path:
    """``n`` random-texture frames of ``w x h`` with a pinhole camera.txt (plain folder layout)."""
    path.mkdir(parents=True)
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 256, (h + 8, w + 8)).astype(np.float32), (0, 0), 2)
    for i in range(n):
        cv2.imwrite(str(path / f"{i:04d}.png"), np.clip(base[4:4 + h, 4 + i:4 + i + w] * 2 - 128,
                                                          0, 255).astype(np.uint8))
    write_calibration(path / "camera.txt", Camera(w, h, 0.8 * w, 0.8 * w, w / 2 - 0.5, h / 2 - 0.5))
    return path


# ------------------------------------------------------------------------ row buffer width ----
def test_row_buffer_width_is_sized_from_the_camera():
    base = MAPPING_PARAMS.defaults()
    assert row_buffer_width(752) == 752 and row_buffer_width(1241) == 1248 and row_buffer_width(10) == 64
    assert fit_to_camera(base, 640) == base                      # 640 holds 640: unchanged
    assert fit_to_camera(base, 752)["MAP_MAX_WIDTH"] == 752       # no flag needed
    assert fit_to_camera(base, 1241)["MAP_MAX_WIDTH"] == 1248
    # a value the user gave is the user's: kept (and refused by the pipeline when too short)
    assert fit_to_camera({**base, "MAP_MAX_WIDTH": 320}, 640, ["MAP_MAX_WIDTH=320"])["MAP_MAX_WIDTH"] == 320


@pytest.mark.parametrize("variant", ["fused", "dataflow"])
def test_map_max_width_2048_runs_with_the_same_results(tmp_path, variant):
    """The old segfault (exit 139 of MAP_MAX_WIDTH 1088-2048 on the pthread device): the row
    rings need more __local memory than the device has, so they move to __global memory
    (kernels/mapping/common.h, MAP_ROWS_GLOBAL); the run ends normally, with the keyframes of
    the default build byte for byte."""
    import pyopencl as cl

    from lsdflow.mapping.pipeline import local_memory_fits
    from lsdflow.opencl import Runtime

    seq = render_sequence(tmp_path / "s", frames=2, width=160, height=128)
    out, ref = tmp_path / "out", tmp_path / "ref"
    v = ["--map-param", f"MAP_VARIANT={variant}"]
    assert run(seq, out, "--pose-source", "groundtruth", "--map-param", "MAP_MAX_WIDTH=2048", *v) == 0
    assert run(seq, ref, "--pose-source", "groundtruth", *v) == 0
    for name in ("0_idepth.npy", "0_var.npy"):
        assert (out / "keyframes" / name).read_bytes() == (ref / "keyframes" / name).read_bytes()
    rt = Runtime()
    if rt.device.type == cl.device_type.CPU and rt.device.local_mem_size <= 600_000:
        # on this device the run above took the __global path
        defines = MAPPING_PARAMS.defines(MAPPING_PARAMS.resolve({"MAP_MAX_WIDTH": 2048,
                                                                 "MAP_VARIANT": variant}))
        src = "mapping/fused.cl" if variant == "fused" else "mapping/pipeline.cl"
        assert not local_memory_fits(rt, src, defines)


def test_a_1088_pixel_wide_sequence_maps_without_a_flag(tmp_path):
    """Row buffers sized from the camera: no flag for a wide image."""
    seq = image_folder(tmp_path / "w1088", 1088, 48)
    out = tmp_path / "out"
    assert run(seq, out, "--fps", "30") == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["run"]["mapping_params"]["MAP_MAX_WIDTH"] == 1088
    assert stats["summary"]["frames"] == 2


# --------------------------------------------------------------------- crop, scale, limits ----
def test_pyramid_size():
    assert pyramid_size(100, 100, "crop") == (96, 96)
    assert pyramid_size(1241, 376, "crop") == (1232, 368)
    assert pyramid_size(1241, 376, "scale") == (1248, 384)
    assert pyramid_size(752, 480, "crop") == (752, 480)


@pytest.mark.parametrize("resize", ["crop", "scale"])
def test_undistorter_fits_the_pyramid(resize):
    cam = Camera(100, 90, 90.0, 91.0, 49.5, 44.5)
    u = Undistorter("pinhole", cam, (0.0,), "none", (100, 90), source="cam.txt").fit_pyramid(resize)
    img = np.arange(100 * 90, dtype=np.uint32).reshape(90, 100).astype(np.uint8)
    out = u(img)
    if resize == "crop":
        assert u.camera == Camera(96, 80, 90.0, 91.0, 47.5, 39.5)
        assert np.array_equal(out, img[5:85, 2:98])
    else:  # nearest multiples: 96 x 96 (90 / 16 = 5.6 -> 6)
        assert u.camera.size == (96, 96)
        assert u.camera.fx == pytest.approx(90.0 * 0.96) and u.camera.fy == pytest.approx(91.0 * 96 / 90)
        assert out.shape == (96, 96)
    # a second call starts from the undistorted size
    assert u.fit_pyramid("crop").camera.size == (96, 80)


def test_resize_scale_from_the_command_line(tmp_path):
    seq = image_folder(tmp_path / "s", 100, 100)
    out = tmp_path / "out"
    assert run(seq, out, "--fps", "30", "--resize", "scale") == 0
    cam = json.loads((out / "stats.json").read_text())["run"]["camera"]
    assert (cam["width"], cam["height"]) == (96, 96) and cam["fx"] == pytest.approx(80 * 0.96)


def test_a_tiny_image_is_refused_in_one_line(tmp_path, capfd):
    seq = image_folder(tmp_path / "s", 16, 16)
    out = tmp_path / "out"
    assert run(seq, out, "--fps", "30") == 2
    line = one_error_line(capfd)
    assert str(seq / "camera.txt") in line and "width 16 is outside 48" in line
    assert not out.exists()


def test_a_huge_output_size_is_refused_before_any_allocation(tmp_path, capfd):
    seq = image_folder(tmp_path / "s", 64, 64)
    text = (seq / "camera.txt").read_text().splitlines()
    text[-1] = "100000 100000"  # line 4: the output size
    (seq / "camera.txt").write_text("\n".join(text) + "\n")
    out = tmp_path / "out"
    assert run(seq, out, "--fps", "30") == 2
    line = one_error_line(capfd)
    assert "output size" in line and "100000" in line and "16384" in line


def test_valid_sizes_are_untouched(tum_xyz):
    seq = open_sequence(tum_xyz, camera="tum1")
    assert seq.camera.size == (640, 480) and seq.undistorter.resize is None
