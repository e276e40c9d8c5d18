"""The TUM monoVO / LSD-SLAM reader (host/datasets/tum_mono.py) and the photometric calibration
(host/datasets/photometric.py), on tiny synthetic sequences in that layout."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from reader_data import H, N, W, synth_frames, write_tum_mono
from lsdflow import synth
from lsdflow.camera import load_calibration
from lsdflow.datasets import TumMonoSequence, open_sequence
from lsdflow.errors import InputError

#: An inverse response G^-1(k) = 0.5 + 1000 (k / 255)^2 (a gamma of 2, in arbitrary units).
K = np.arange(256, dtype=np.float64)
G_INV = 0.5 + 1000.0 * (K / 255.0) ** 2


def write_pcalib(root, values=G_INV) -> None:
    (root / "pcalib.txt").write_text(" ".join(repr(float(v)) for v in values) + "\n")


def radial_vignette(peak: int = 60000, falloff: float = 0.4) -> np.ndarray:
    """16-bit vignette: ``peak`` in the centre, ``(1 - falloff) * peak`` in the corners."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    r2 = ((x - (W - 1) / 2) ** 2 + (y - (H - 1) / 2) ** 2) / (((W - 1) / 2) ** 2 + ((H - 1) / 2) ** 2)
    return np.rint(peak * (1.0 - falloff * r2)).astype(np.uint16)


def camera_raw(irradiance: np.ndarray, vignette16: np.ndarray) -> np.ndarray:
    """What the camera records: raw = G(V * E), G the inverse of 255 (k / 255)^2 (G_INV rescaled)."""
    v = vignette16.astype(np.float64) / vignette16.max()
    return np.clip(np.rint(255.0 * np.sqrt(np.clip(irradiance * v, 0, 255) / 255.0)), 0, 255).astype(np.uint8)


def test_frames_timestamps_exposures_and_camera(tmp_path):
    seq = open_sequence(write_tum_mono(tmp_path / "s"))
    images, _, cam = synth_frames()
    assert isinstance(seq, TumMonoSequence) and len(seq) == N and seq.photometric is None
    np.testing.assert_array_equal(seq.timestamps, [float(f"{1341845127.0 + k / 30.0:.6f}") for k in range(N)])
    np.testing.assert_array_equal(seq.exposure_ms, 10.0 + np.arange(N))
    assert seq.camera == cam
    f = seq[3]
    assert f.index == 3 and f.path.endswith("images/00003.png")
    np.testing.assert_array_equal(f.image, images[3].astype(np.float32))


def test_images_from_a_zip_and_without_exposures(tmp_path):
    seq = open_sequence(write_tum_mono(tmp_path / "s", zipped=True, exposures=False), max_frames=2)
    images, _, _ = synth_frames()
    assert len(seq) == 2 and seq.exposure_ms is None
    assert seq[1].path.endswith("images.zip:00001.png")
    (seq.path / "images").mkdir()  # an empty images/ beside the zip does not hide it
    assert len(TumMonoSequence(seq.path)) == N
    np.testing.assert_array_equal(seq[1].image, images[1].astype(np.float32))


def test_photometric_formula_is_dsos(tmp_path):
    root = write_tum_mono(tmp_path / "s")
    write_pcalib(root)
    v16 = radial_vignette()
    cv2.imwrite(str(root / "vignette.png"), v16)
    seq = TumMonoSequence(root)
    raw = synth_frames()[0][2].astype(np.int64)
    g = 255.0 * (G_INV - G_INV[0]) / (G_INV[-1] - G_INV[0])  # DSO rescales G^-1 to 0..255
    v = v16 / float(v16.max())  # and the vignette to max 1
    expected = np.minimum(g[raw] / v, 255.0)
    np.testing.assert_allclose(seq[2].image, expected, rtol=1e-6)
    assert seq[2].image.dtype == np.float32 and "pcalib.txt" in seq.photometric.source
    # photometric=False: the raw images
    off = TumMonoSequence(root, photometric=False)
    assert off.photometric is None
    np.testing.assert_array_equal(off[2].image, raw.astype(np.float32))
    assert open_sequence(root, photometric=False).photometric is None


def test_a_known_response_and_vignette_are_undone(tmp_path):
    # a flat grey wall (irradiance 120) recorded through the vignette and a gamma response comes
    # back flat, up to the 8-bit rounding of the camera
    v16 = radial_vignette()
    flat = camera_raw(np.full((H, W), 120.0), v16)
    assert int(flat.max()) - int(flat.min()) > 20  # what the camera recorded is far from flat
    # and a textured frame of the renderer comes back as rendered
    scene = synth._shared_scene(0)
    truth = synth.render_image(scene, np.eye(4), synth.default_camera(W, H)).astype(np.float64)
    raw = camera_raw(truth, v16)
    root = write_tum_mono(tmp_path / "s", images=[flat, raw])
    write_pcalib(root, 255.0 * (K / 255.0) ** 2)
    cv2.imwrite(str(root / "vignette.png"), v16)
    seq = TumMonoSequence(root)
    assert np.abs(seq[0].image - 120.0).max() <= 1.0
    err = np.abs(seq[1].image - truth)
    assert err.max() <= 2.5 and err.mean() < 0.5
    off = np.abs(TumMonoSequence(root, photometric=False)[1].image - truth)
    assert off.mean() > 10 * err.mean()


def test_8_bit_vignette_alone_and_response_alone(tmp_path):
    root = write_tum_mono(tmp_path / "s")
    v8 = np.full((H, W), 200, np.uint8)
    v8[:, : W // 2] = 100
    cv2.imwrite(str(root / "vignette.png"), v8)
    raw = synth_frames()[0][0].astype(np.float64)
    np.testing.assert_allclose(TumMonoSequence(root)[0].image, np.minimum(raw / (v8 / 200.0), 255), rtol=1e-6)
    (root / "vignette.png").unlink()
    write_pcalib(root)
    g = 255.0 * (G_INV - G_INV[0]) / (G_INV[-1] - G_INV[0])
    np.testing.assert_allclose(TumMonoSequence(root)[0].image, g[raw.astype(int)], rtol=1e-6)


def test_photometric_correction_comes_before_the_undistortion(tmp_path):
    # the vignette lives in the raw (distorted) image, so it is undone there, then the FOV
    # undistortion resamples; the other order would give a different picture
    root = write_tum_mono(tmp_path / "s")
    (root / "camera.txt").write_text("0.8 1.07 0.5 0.5 0.9\n64 48\ncrop\n64 48\n")
    v8 = np.full((H, W), 250, np.uint8)
    v8[:, (np.arange(W) // 3) % 2 == 0] = 200  # stripes: a resampled stripe lands elsewhere
    cv2.imwrite(str(root / "vignette.png"), v8)
    seq = TumMonoSequence(root)
    und = load_calibration(root / "camera.txt")
    assert not und.is_identity and seq.camera == und.camera
    raw = synth_frames()[0][1]
    corrected = np.minimum(raw.astype(np.float64) / (v8 / 250.0), 255.0).astype(np.float32)
    np.testing.assert_array_equal(seq[1].image, und(corrected))
    wrong = np.minimum(und(raw).astype(np.float64) / (v8 / 250.0), 255.0)
    assert np.abs(seq[1].image - wrong).mean() > 4.0  # 6.9 measured


@pytest.mark.parametrize("text, message", [
    (" ".join(str(k) for k in range(255)), r"pcalib.txt: expected 256 values of the inverse response G\^-1\(0..255\), got 255"),
    (" ".join(str(k) for k in range(200)) + "\n" + " ".join(str(k) for k in range(200, 255)) + " x",
     r"pcalib.txt line 2: value 255 of the inverse response is not a number: 'x'"),
    (" ".join(str(min(k, 100)) for k in range(256)), r"must increase strictly, but value 101 \(100.0\) follows value 100 \(100.0\)"),
    (" ".join(str(k) for k in range(255)) + " inf", r"pcalib.txt line 1: value 255 of the inverse response is not finite"),
])
def test_malformed_pcalib(tmp_path, text, message):
    root = write_tum_mono(tmp_path / "s")
    (root / "pcalib.txt").write_text(text + "\n")
    with pytest.raises(InputError, match=message):
        TumMonoSequence(root)
    TumMonoSequence(root, photometric=False)  # not read when switched off


@pytest.mark.parametrize("image, message", [
    (np.full((H, W + 16), 100, np.uint16), rf"vignette .*vignette.png: size {W + 16}x{H} differs from the image size {W}x{H}"),
    (np.zeros((H, W), np.uint16), r"vignette .*vignette.png is 0 everywhere"),
    (np.full((H, W, 3), 100, np.uint8), r"vignette .*: expected a single-channel 8- or 16-bit image"),
    (None, r"vignette .*vignette.png is missing or not a readable image"),
])
def test_malformed_vignette(tmp_path, image, message):
    root = write_tum_mono(tmp_path / "s")
    if image is None:
        (root / "vignette.png").write_bytes(b"garbage")
    else:
        cv2.imwrite(str(root / "vignette.png"), image)
    with pytest.raises(InputError, match=message):
        TumMonoSequence(root)


@pytest.mark.parametrize("line, message", [
    ("00001 abc 10", r"times.txt line 2: timestamp 'abc' is not a number"),
    ("00001 1341845127.5", r"times.txt line 2: some lines give an exposure time and some do not"),
    ("00001 1341845127.5 -1", r"times.txt line 2: exposure_ms must be positive"),
    ("00001", r"times.txt line 2: expected 'id timestamp \[exposure_ms\]', got '00001'"),
    ("00009 1341845127.04 10", r"times.txt line 2: image '00009' is not in .*images \(1 of"),
    ("00001 1341845000 10", r"times.txt line 2: timestamps must increase"),
])
def test_malformed_times(tmp_path, line, message):
    root = write_tum_mono(tmp_path / "s")
    lines = (root / "times.txt").read_text().splitlines()
    lines[1] = line
    (root / "times.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=message):
        TumMonoSequence(root)


def test_a_corrupt_zip_is_named(tmp_path):
    root = write_tum_mono(tmp_path / "s", zipped=True)
    (root / "images.zip").write_bytes(b"PK not really")
    with pytest.raises(InputError, match=r"images.zip is not a readable zip file"):
        open_sequence(root)
