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

Decoder messages: FFmpeg (through OpenCV) prints its complaints about a damaged file straight to
the process's standard error (``[mov,mp4,... @ 0x...] moov atom not found``, ``[h264 @ 0x...]
error while decoding MB ...``). Every open, grab and read runs with file descriptor 2 captured
(:func:`lsdflow.imageio.captured_stderr`), decoding single-threaded so that a message belongs to
the call that printed it. A file that does not open gives one :class:`InputError` with the
decoder's reason; a message while a frame is decoded means the file is damaged or truncated
there, and is one InputError naming the frame (``--max-frames`` can stop before it), as a PNG
the decoder complains about is refused (host/imageio.py). Other captured text is dropped: OpenCV's
own log lines and messages of its built-in AVI parser (``Unexpected element. Expected: LIST``,
which come with a failed open), and whatever another thread wrote to stderr in that moment (a
redraw of the progress bar; it is redrawn with the next frame).
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Callable, TypeVar

import cv2
import numpy as np

from lsdflow.datasets.folder import ImageSequence, check_fps, check_max_frames
from lsdflow.datasets.sequence import existing_path
from lsdflow.datasets.tum import resolve_calibration
from lsdflow.errors import InputError
from lsdflow.imageio import captured_stderr

#: File name endings the layout detector takes for a video (case-insensitive).
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")


def is_video(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in VIDEO_SUFFIXES


#: An FFmpeg log line: ``[<component> @ 0x<address>] <message>``.
_FFMPEG_LINE = re.compile(r"^\[([^\]@]+) @ (?:0x)?[0-9a-fA-F]+\] ?(.*)$")
#: Decode single-threaded (an open parameter), so that a decoder message is printed during
#: the call that decoded the damaged frame. Builds without the property decode as they do.
_OPEN_PARAMS = ([cv2.CAP_PROP_N_THREADS, 1] if hasattr(cv2, "CAP_PROP_N_THREADS") else [])

_T = TypeVar("_T")


def quietly(call: Callable[[], _T]) -> tuple[_T, list[str]]:
    """``call()`` with fd 2 captured: its result and FFmpeg's messages (the ``[... @ 0x...]``
    prefix removed); any other captured text is dropped (module docstring)."""
    with captured_stderr() as noise:
        result = call()
    found = (_FFMPEG_LINE.match(line.strip()) for line in noise[0].splitlines())
    return result, [m[2].strip() or m[1].strip() for m in found if m]


def _reason(messages: list[str]) -> str:
    """The decoder's first message, for an error line (one line, at most 120 characters)."""
    text = " ".join(messages[0].split())
    return text if len(text) <= 120 else text[:117] + "..."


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
                ok, messages = quietly(cap.grab)
                if messages:
                    self._damaged(len(msec), messages)
                if not ok:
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
        if _OPEN_PARAMS:
            cap, messages = quietly(lambda: cv2.VideoCapture(str(self.path), cv2.CAP_ANY,
                                                             _OPEN_PARAMS))
        else:  # an OpenCV without open parameters
            cap, messages = quietly(lambda: cv2.VideoCapture(str(self.path)))
        if not cap.isOpened():
            cap.release()
            why = f": {_reason(messages)}" if messages else ""
            raise InputError(f"video {self.path} cannot be opened (not a video OpenCV can "
                             f"decode{why})")
        if messages:  # opening decodes the first frame
            cap.release()
            self._damaged(0, messages)
        return cap

    def _damaged(self, k: int, messages: list[str]) -> None:
        more = "" if k == 0 else f"; --max-frames {k} reads the frames before it"
        raise InputError(f"video {self.path} is damaged or truncated at frame {k} (decoder: "
                         f"{_reason(messages)}){more}")

    def _frame_name(self, i: int) -> str:
        return f"{self.path} frame {i}"

    def _read_raw(self, i: int) -> np.ndarray:
        if self._cap is None or i < self._next:
            if self._cap is not None:
                self._cap.release()
            self._cap, self._next = self._open(), 0
        while self._next < i:
            ok, messages = quietly(self._cap.grab)
            if messages:
                self._damaged(self._next, messages)
            if not ok:
                raise InputError(f"video {self.path}: frame {self._next} cannot be read any more")
            self._next += 1
        (ok, img), messages = quietly(self._cap.read)
        if messages:
            self._damaged(i, messages)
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
