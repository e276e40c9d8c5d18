"""The plain image-folder reader (host/datasets/folder.py) and layout detection by open_sequence."""
from __future__ import annotations

import numpy as np
import pytest

from reader_data import N, synth_frames, tum_line, write_folder
from lsdflow.datasets import ImageFolderSequence, open_sequence
from lsdflow.datasets.folder import natural_key
from lsdflow.errors import CalibrationError, InputError
from lsdflow.lie import SE3


def test_frames_in_natural_name_order_with_times(tmp_path):
    names = ["img10.png", "img2.png", "img1.png", "img9.jpg", "img11.png"]  # jpg: lossy, not compared
    root = write_folder(tmp_path / "f", times=True, names=names)
    seq = open_sequence(root)
    images, _, cam = synth_frames()
    assert isinstance(seq, ImageFolderSequence) and len(seq) == N and seq.camera == cam
    order = sorted(names, key=natural_key)
    assert order == ["img1.png", "img2.png", "img9.jpg", "img10.png", "img11.png"]
    assert [seq[k].path.rsplit("/", 1)[1] for k in range(N)] == order
    np.testing.assert_array_equal(seq.timestamps, 100.0 + 0.25 * np.arange(N))
    np.testing.assert_array_equal(seq[3].image, images[names.index("img10.png")].astype(np.float32))


def test_fps_gives_the_timestamps_without_times_txt(tmp_path):
    root = write_folder(tmp_path / "f")
    seq = open_sequence(root, fps=20)
    np.testing.assert_array_equal(seq.timestamps, np.arange(N) / 20.0)
    with pytest.raises(InputError, match=r"without times.txt needs a frame rate for its timestamps \(fps, on the command line --fps\)"):
        open_sequence(root)
    for bad in (0, -3, float("nan"), "x"):
        with pytest.raises(InputError, match=r"fps must be a"):
            open_sequence(root, fps=bad)


def test_times_and_fps_together_are_refused(tmp_path):
    root = write_folder(tmp_path / "f", times=True)
    with pytest.raises(InputError, match=r"both times.txt and a frame rate \(fps=30\) give timestamps"):
        open_sequence(root, fps=30)


def test_images_in_an_images_subfolder(tmp_path):
    root = write_folder(tmp_path / "f" / "images")
    (root / "camera.txt").rename(root.parent / "camera.txt")
    seq = open_sequence(root.parent, fps=5, max_frames=2)
    assert isinstance(seq, ImageFolderSequence) and len(seq) == 2


def test_groundtruth_argument(tmp_path):
    root = write_folder(tmp_path / "f")
    _, poses, _ = synth_frames()
    gt = tmp_path / "gt.txt"
    gt.write_text("".join(tum_line(k / 10.0, T) + "\n" for k, T in enumerate(poses)))
    seq = open_sequence(root, fps=10, groundtruth=gt)
    got = np.array([SE3.from_tum(*p).matrix() for p in seq.groundtruth_for(seq.timestamps)])
    np.testing.assert_allclose(got, np.array(poses), atol=1e-8)


def test_missing_calibration_and_wrong_image_size(tmp_path):
    root = write_folder(tmp_path / "f")
    (root / "camera.txt").unlink()
    with pytest.raises(CalibrationError, match=r"no camera calibration found for .*put a camera.txt into"):
        ImageFolderSequence(root, fps=1)
    with pytest.raises(InputError, match=r"image size 64x48 differs from the calibration input size 640x480 \(preset tum1\)"):
        ImageFolderSequence(root, fps=1, camera="tum1")


def test_malformed_times_txt(tmp_path):
    root = write_folder(tmp_path / "f", times=True)
    (root / "times.txt").write_text("1\n2\nthree\n4\n5\n")
    with pytest.raises(InputError, match=r"times.txt line 3: timestamp 'three' is not a number"):
        ImageFolderSequence(root)
    (root / "times.txt").write_text("1\n2\n3\n")
    with pytest.raises(InputError, match=rf"times.txt: lists 3 timestamps, but there are {N} images"):
        ImageFolderSequence(root)


def test_unknown_layouts_and_missing_paths(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"empty: unknown sequence layout; understood layouts: TUM RGB-D"):
        open_sequence(tmp_path / "empty")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(InputError, match=r"notes.txt: is a file, but not a video"):
        open_sequence(tmp_path / "notes.txt")
    with pytest.raises(InputError, match=r"sequence folder .*nowhere does not exist"):
        open_sequence(tmp_path / "nowhere")
