"""Reader for a video file (OpenCV ``cv2.VideoCapture``; whatever its FFmpeg build decodes).

``path`` is the video file (``.avi .mp4 .mov .mkv .webm .m4v .mpg .mpeg .wmv``). Frames are
read in order; colour frames are converted to grey (``cv2.cvtColor``, as
:func:`~lsdflow.datasets.frame.to_grey_u8`).

Timestamps come from the container: ``CAP_PROP_POS_MSEC`` after each frame is grabbed (the
presentation time of that frame), in seconds. They must increase strictly; a container without
usable times needs ``fps``, which then gives frame k the time k / fps instead.

Calibration, first found wins: ``calib`` file, ``camera`` preset, ``camera.txt`` beside the
video. Ground truth only from ``groundtruth=FILE``.

The constructor opens the video and grabs every frame once (to count them and read their
times; with ``max_frames``, only that many), and decodes the first. ``seq[i]`` decodes frame i;
reading in order decodes every frame once, any other order re-opens the file and grabs up to i.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from lsdflow.datasets.folder import ImageSequence, check_fps, check_max_frames
from lsdflow.datasets.sequence import existing_path
from lsdflow.datasets.tum import resolve_calibration
from lsdflow.errors import InputError

#: File name endings the layout detector takes for a video (case-insensitive).
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")


def is_video(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES


class VideoSequence(ImageSequence):
    """A video file (see the module docstring)."""

    layout = "video"

    def __init__(
        self,
        path: str | os.PathLike,
        calib: str | os.PathLike | None = None,
        camera: str | None = None,
        max_frames: int | None = None,
        groundtruth: str | os.PathLike | None = None,
        fps: float | None = None,
    ) -> None:
        self.path = existing_path(path, "video file", file=True)
        check_max_frames(max_frames)
        fps = check_fps(fps)
        self.fps = fps
        cap = self._open()
        msec: list[float] = []
        try:
            while max_frames is None or len(msec) < max_frames:
                if not cap.grab():
                    break
                msec.append(float(cap.get(cv2.CAP_PROP_POS_MSEC)))
        finally:
            cap.release()
        if not msec:
            raise InputError(f"video {self.path} has no frames that OpenCV can decode")
        if fps is not None:
            stamps = np.arange(len(msec), dtype=np.float64) / fps
        else:
            stamps = np.array(msec, dtype=np.float64) / 1000.0
            bad = np.flatnonzero(~np.isfinite(stamps) | (stamps < 0))
            if bad.size == 0 and stamps.size > 1:
                bad = np.flatnonzero(np.diff(stamps) <= 0) + 1
            if bad.size:
                k = int(bad[0])
                raise InputError(
                    f"video {self.path}: the container's timestamps are not usable (frame {k} at "
                    f"{msec[k]!r} ms{f' after {msec[k - 1]!r} ms' if k else ''}); give the frame "
                    "rate (fps, on the command line --fps)"
                )
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # index of the frame the open capture delivers next
        undistorter = resolve_calibration(self.path.parent, calib, camera)
        self._setup(stamps, undistorter, None, groundtruth=groundtruth)

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise InputError(f"video {self.path} cannot be opened (not a video OpenCV can decode)")
        return cap

    def _frame_name(self, i: int) -> str:
        return f"{self.path} frame {i}"

    def _read_raw(self, i: int) -> np.ndarray:
        if self._cap is None or i < self._next:
            if self._cap is not None:
                self._cap.release()
            self._cap, self._next = self._open(), 0
        while self._next < i:
            if not self._cap.grab():
                raise InputError(f"video {self.path}: frame {self._next} cannot be read any more")
            self._next += 1
        ok, img = self._cap.read()
        if not ok or img is None:
            raise InputError(f"video {self.path}: frame {i} cannot be decoded")
        self._next = i + 1
        return img

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __del__(self) -> None:
        cap = getattr(self, "_cap", None)
        if cap is not None:
            cap.release()
