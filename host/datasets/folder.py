"""Reader for a plain folder of images, and the machinery every image-file reader shares.

Plain image folder layout::

    folder/            image files (.png .jpg .jpeg .pgm .ppm .bmp .tif .tiff), in name order
                       (numbers in names compare as numbers: img2 before img10)
    folder/camera.txt  the calibration (or ``calib`` / ``camera`` arguments)
    folder/times.txt   optional: one timestamp (seconds) per line, line k for image k;
                       without it, ``fps`` gives frame k the time k / fps

Ground truth only from a ``groundtruth=FILE`` argument (TUM, EuRoC CSV or KITTI form,
:mod:`lsdflow.datasets.groundtruth_files`).

:class:`ImageSequence` is the base of this reader and of the EuRoC, KITTI, TUM-mono and video
readers (:class:`ImageFilesSequence` of those whose frames are image files): the
:class:`~lsdflow.datasets.SequenceReader` interface on top of a subclass's ``_read_raw(i)`` (the
raw image of frame i) and ``_frame_name(i)`` (for messages and ``Frame.path``). Frames go raw ->
grey uint8 -> photometric calibration (if any, float32) -> undistortion ->
:class:`~lsdflow.datasets.frame.Frame`; without photometric calibration this is exactly
:func:`~lsdflow.datasets.frame.make_frame`, as for TUM RGB-D.
"""
from __future__ import annotations

import abc
import math
import os
import re
from pathlib import Path
from typing import Callable

import numpy as np

import cv2

from lsdflow.camera import Undistorter
from lsdflow.datasets.associate import MAX_DT
from lsdflow.datasets.frame import Frame, make_frame, to_grey_u8
from lsdflow.datasets.groundtruth_files import GroundTruth
from lsdflow.datasets.photometric import PhotometricCalibration
from lsdflow.datasets.sequence import FrameSequence, existing_path, parse_number
from lsdflow.datasets.tum import resolve_calibration
from lsdflow.errors import InputError
from lsdflow.imageio import read_image

#: File name endings of the images a folder reader lists (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")


def natural_key(name: str) -> list:
    """Sort key comparing digit runs as numbers (``img2`` < ``img10``), then the text."""
    return [(0, int(p), p) if p.isdigit() else (1, 0, p) for p in re.split(r"(\d+)", name)]


def list_images(folder: Path) -> list[Path]:
    """The image files directly in ``folder``, in natural name order."""
    try:
        entries = [p for p in folder.iterdir()
                   if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    except OSError as e:
        raise InputError(f"{folder} cannot be listed: {e}") from None
    return sorted(entries, key=lambda p: natural_key(p.name))


def check_max_frames(max_frames: int | None) -> None:
    if max_frames is not None and max_frames < 1:
        raise InputError(f"max_frames must be at least 1, got {max_frames}")


def check_fps(fps: float | None) -> float | None:
    if fps is None:
        return None
    try:
        v = float(fps)
    except (TypeError, ValueError):
        raise InputError(f"fps must be a number, got {fps!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise InputError(f"fps must be a positive finite number of frames per second, got {fps!r}")
    return v


def check_increasing(stamps: np.ndarray, where: Callable[[int], str]) -> None:
    """InputError at the first stamp that does not exceed its predecessor; ``where(k)`` names
    the file and line of stamp k."""
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise InputError(
            f"{where(k)}: timestamps must increase, but {float(stamps[k])!r} follows "
            f"{float(stamps[k - 1])!r}"
        )


def read_times(path: Path, count: int | None = None) -> np.ndarray:
    """A times file of one timestamp (seconds) per line (KITTI, plain folders); ``#`` comments.

    ``count``: the number of images it must list. Timestamps must be finite and increase.
    """
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path} cannot be read: {e}") from None
    stamps, numbers = [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        toks = line.split()
        if len(toks) != 1:
            raise InputError(
                f"{path} line {number}: expected one timestamp in seconds, got {line!r}"
            )
        stamps.append(parse_number(path, number, toks[0]))
        numbers.append(number)
    if not stamps:
        raise InputError(f"{path} lists no timestamps")
    out = np.array(stamps, dtype=np.float64)
    check_increasing(out, lambda k: f"{path} line {numbers[k]}")
    if count is not None and out.size != count:
        raise InputError(
            f"{path}: lists {out.size} timestamps, but there are {count} images "
            "(one line per image)"
        )
    return out


class ImageSequence(FrameSequence, abc.ABC):
    """The :class:`~lsdflow.datasets.SequenceReader` interface on top of ``_read_raw(i)``.

    Subclasses set up their lists and call :meth:`_setup` at the end of their constructor, which
    validates the first image, the output size and the ground truth eagerly.
    """

    #: Short name of the layout, for messages.
    layout = "image sequence"
    #: Sensor-to-body transform of the camera (4x4) where the layout has one (EuRoC), else None.
    T_BS: np.ndarray | None = None

    # -- to implement ---------------------------------------------------------------------------
    @abc.abstractmethod
    def _read_raw(self, i: int) -> np.ndarray:
        """Frame ``i`` as the file or container holds it (grey or colour uint8)."""

    @abc.abstractmethod
    def _frame_name(self, i: int) -> str:
        """Frame ``i``'s name for messages (its file, or the video and frame number)."""

    # -- set-up ---------------------------------------------------------------------------------
    def _setup(
        self,
        stamps: np.ndarray,
        undistorter: Undistorter,
        max_frames: int | None,
        photometric: PhotometricCalibration | None = None,
        groundtruth: str | os.PathLike | None = None,
        own_groundtruth: Callable[[], GroundTruth | None] | None = None,
    ) -> None:
        """``stamps``: one per image of the whole sequence (before ``max_frames``); the ground
        truth is the ``groundtruth`` file if given, else ``own_groundtruth()`` (the layout's)."""
        check_max_frames(max_frames)
        self._all_stamps = np.asarray(stamps, dtype=np.float64)
        n = self._all_stamps.size if max_frames is None else min(max_frames, self._all_stamps.size)
        self._stamps = self._all_stamps[:n].copy()
        self._undistorter = undistorter
        self._photometric = photometric
        first = to_grey_u8(self._read_raw(0), self._frame_name(0))
        h, w = first.shape
        if (w, h) != undistorter.input_size:
            W, H = undistorter.input_size
            raise InputError(
                f"{self._frame_name(0)}: image size {w}x{h} differs from the calibration input "
                f"size {W}x{H} ({undistorter.source})"
            )
        undistorter.fit_pyramid("crop")  # a size the pyramid cannot divide: cropped
        if groundtruth is not None:
            self._gt = GroundTruth.from_file(groundtruth, image_stamps=self._all_stamps,
                                             T_BS=self.T_BS)
        else:
            self._gt = own_groundtruth() if own_groundtruth is not None else None

    # -- basic interface (len, iteration, timestamps, camera, undistorter: FrameSequence) -------
    def __getitem__(self, i: int) -> Frame:
        i = self._index(i)
        name = self._frame_name(i)
        grey = to_grey_u8(self._read_raw(i), name)
        t = float(self._stamps[i])
        if self._photometric is None:
            return make_frame(i, t, grey, self._undistorter, name)
        image = self._undistorter(self._photometric(grey, name), name=name).astype(np.float32)
        return Frame(i, t, image, self._undistorter.camera, None, name)

    @property
    def photometric(self) -> PhotometricCalibration | None:
        """The photometric calibration applied to every frame, or None."""
        return self._photometric

    # -- ground truth ---------------------------------------------------------------------------
    @property
    def has_groundtruth(self) -> bool:
        return self._gt is not None

    @property
    def groundtruth_source(self) -> str | None:
        """The file the ground truth comes from (None without ground truth)."""
        return None if self._gt is None else self._gt.source

    def groundtruth(self) -> tuple[np.ndarray, np.ndarray]:
        """``(stamps (N,), poses (N, 7))``, poses ``tx ty tz qx qy qz qw`` of the camera,
        camera-to-world, sorted by time."""
        if self._gt is None:
            raise InputError(
                f"{self.path} ({self.layout}) has no ground truth; give one with groundtruth=FILE"
            )
        return self._gt.stamps.copy(), self._gt.poses.copy()

    def groundtruth_for(self, stamps: np.ndarray, max_dt: float = MAX_DT) -> np.ndarray:
        """The ground-truth pose associated with each stamp ``(N, 7)``
        (:mod:`lsdflow.datasets.associate`); NaN rows where none is within ``max_dt``."""
        if self._gt is None:
            self.groundtruth()  # raises
        return self._gt.lookup(stamps, max_dt)


class ImageFilesSequence(ImageSequence):
    """An :class:`ImageSequence` whose frame i is the image file ``_images[i]`` (a plain folder,
    EuRoC, KITTI), read as grey."""

    _images: list[Path]

    def _frame_name(self, i: int) -> str:
        return str(self._images[i])

    def _read_raw(self, i: int) -> np.ndarray:
        p = self._images[i]
        img = read_image(p, cv2.IMREAD_GRAYSCALE) if p.is_file() else None
        if img is None:
            raise InputError(f"image {p} (frame {i}) is missing or unreadable")
        return img


def image_folder_of(folder: Path) -> Path | None:
    """Where a plain folder's images are: ``folder`` itself, or ``folder/images``; None if neither
    holds images."""
    if folder.is_dir() and list_images(folder):
        return folder
    sub = folder / "images"
    if sub.is_dir() and list_images(sub):
        return sub
    return None


def is_image_folder(path: Path) -> bool:
    return path.is_dir() and image_folder_of(path) is not None


class ImageFolderSequence(ImageFilesSequence):
    """A plain folder of images (see the module docstring)."""

    layout = "image folder"

    def __init__(
        self,
        path: str | os.PathLike,
        calib: str | os.PathLike | None = None,
        camera: str | None = None,
        max_frames: int | None = None,
        groundtruth: str | os.PathLike | None = None,
        fps: float | None = None,
    ) -> None:
        self.path = existing_path(path, "image folder")
        images_dir = image_folder_of(self.path)
        if images_dir is None:
            raise InputError(
                f"{self.path} holds no images ({', '.join(IMAGE_SUFFIXES)}), neither directly "
                "nor in images/"
            )
        self._images = list_images(images_dir)
        fps = check_fps(fps)
        times = self.path / "times.txt"
        if times.is_file():
            if fps is not None:
                raise InputError(
                    f"{self.path}: both times.txt and a frame rate (fps={fps:g}) give timestamps; "
                    "remove one of them"
                )
            stamps = read_times(times, count=len(self._images))
        elif fps is None:
            raise InputError(
                f"{self.path}: an image folder without times.txt needs a frame rate for its "
                "timestamps (fps, on the command line --fps)"
            )
        else:
            stamps = np.arange(len(self._images), dtype=np.float64) / fps
        self.fps = fps
        undistorter = resolve_calibration(self.path, calib, camera)
        self._setup(stamps, undistorter, max_frames, groundtruth=groundtruth)
