"""The video reader (host/datasets/video.py) on a tiny MJPG .avi of synthetic frames."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from reader_data import N, synth_frames, write_video
from lsdflow.datasets import VideoSequence, open_sequence
from lsdflow.errors import InputError


def decode_all(path):
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    cap.release()
    return out


@pytest.mark.parametrize("name, fourcc", [("clip.avi", "MJPG"), ("clip.mp4", "mp4v")])
def test_frames_in_order_with_container_timestamps(tmp_path, name, fourcc):
    path = write_video(tmp_path / "v" / name, fps=10.0, fourcc=fourcc)
    seq = open_sequence(path)
    images, _, cam = synth_frames()
    assert isinstance(seq, VideoSequence) and len(seq) == N and seq.camera == cam
    np.testing.assert_allclose(seq.timestamps, np.arange(N) / 10.0, atol=1e-9)
    decoded = decode_all(path)
    frames = list(seq)
    assert [f.index for f in frames] == list(range(N)) and frames[2].path.endswith(f"{name} frame 2")
    for k, (f, d) in enumerate(zip(frames, decoded)):
        np.testing.assert_array_equal(f.image, d.astype(np.float32))
        # the codecs are lossy, but each frame is closest to the picture written at its place
        err = [np.abs(f.image - img).mean() for img in images]
        assert int(np.argmin(err)) == k and err[k] < 5.0


def test_random_access_reopens_and_gives_the_same_frames(tmp_path):
    seq = VideoSequence(write_video(tmp_path / "clip.avi"))
    last = seq[N - 1].image
    first = seq[0].image
    np.testing.assert_array_equal(seq[N - 1].image, last)
    np.testing.assert_array_equal(seq[0].image, first)
    assert np.abs(first - last).mean() > 1.0


def test_fps_replaces_the_container_times_and_max_frames(tmp_path):
    seq = open_sequence(write_video(tmp_path / "clip.avi", fps=10.0), fps=4, max_frames=3)
    np.testing.assert_array_equal(seq.timestamps, [0.0, 0.25, 0.5])
    assert len(seq) == 3


def test_bad_video_files(tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(InputError, match=r"broken.mp4 (cannot be opened|has no frames)"):
        open_sequence(bad)
    path = write_video(tmp_path / "clip.avi")
    (tmp_path / "camera.txt").unlink()
    with pytest.raises(InputError, match=r"no camera calibration found"):
        VideoSequence(path)
    with pytest.raises(InputError, match=r"video file .*gone.avi does not exist"):
        VideoSequence(tmp_path / "gone.avi")
