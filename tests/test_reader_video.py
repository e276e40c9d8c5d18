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


# ------------------------------------------------------------ damaged files: one error, no noise ----
def _damaged(path, how):
    data = bytearray(path.read_bytes())
    if how == "truncate":
        data = data[: int(len(data) * 0.7)]
    else:  # flip bytes in the frame data
        start = int(len(data) * 0.6)
        for i in range(start, start + 200, 3):
            data[i] ^= 0x5A
    out = path.with_name(f"{how}{path.suffix}")
    out.write_bytes(bytes(data))
    return out


@pytest.mark.parametrize("name, fourcc", [("clip.avi", "MJPG"), ("clip.mp4", "mp4v")])
@pytest.mark.parametrize("how", ["truncate", "flip"])
def test_damaged_video_is_one_error_without_decoder_noise(tmp_path, capfd, name, fourcc, how):
    bad = _damaged(write_video(tmp_path / name, fourcc=fourcc), how)
    capfd.readouterr()
    with pytest.raises(InputError, match=rf"video .*{bad.name} (cannot be opened|is damaged or "
                                         r"truncated at frame \d)") as exc:
        list(VideoSequence(bad))
    cap = capfd.readouterr()
    assert cap.err == "" and cap.out == ""
    assert "@ 0x" not in str(exc.value) and "\n" not in str(exc.value)


def test_max_frames_reads_the_frames_before_the_damage(tmp_path, capfd):
    good = write_video(tmp_path / "clip.avi")
    bad = _damaged(good, "truncate")
    with pytest.raises(InputError, match=r"at frame (\d+) .*; --max-frames \1 reads") as exc:
        VideoSequence(bad)
    k = int(str(exc.value).split("at frame ")[1].split()[0])
    assert 0 < k < N
    frames = list(VideoSequence(bad, max_frames=k))
    assert len(frames) == k
    for f, d in zip(frames, decode_all(good)):
        np.testing.assert_array_equal(f.image, d.astype(np.float32))
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("data", [b"", b"hello, this is not a video\n", b"\x00" * 5000])
def test_a_file_that_is_not_a_video(tmp_path, capfd, data):
    bad = tmp_path / "x.mp4"
    bad.write_bytes(data)
    with pytest.raises(InputError, match=r"x.mp4 cannot be opened \(not a video OpenCV can decode"):
        VideoSequence(bad)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("name, fourcc", [("clip.avi", "MJPG"), ("clip.mp4", "mp4v")])
def test_a_good_video_reads_without_a_message(tmp_path, capfd, name, fourcc):
    seq = VideoSequence(write_video(tmp_path / name, fourcc=fourcc))
    assert len(list(seq)) == N and seq[1].index == 1   # in order, then a re-open
    assert capfd.readouterr().err == ""


def test_quietly_returns_ffmpeg_messages_and_drops_the_rest(capfd):
    import os

    from lsdflow.datasets.video import quietly

    def noisy():
        os.write(2, b"[h264 @ 0x55d0aa01] error while decoding MB 3 4\n[ WARN:0@0.1] global x\n"
                    b"Unexpected element. Expected: LIST.\n")
        return 7

    assert quietly(noisy) == (7, ["error while decoding MB 3 4"])
    assert quietly(lambda: 1) == (1, [])
    os.write(2, b"after\n")  # fd 2 is back
    assert capfd.readouterr().err == "after\n"
