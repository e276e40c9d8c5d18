"""Dataset readers: one small class per on-disk layout, all with the same interface.

A reader is constructed from a folder (plus calibration options), validates it eagerly and then
delivers undistorted frames lazily:

* ``len(seq)``, ``seq[i] -> Frame`` (:class:`~lsdflow.datasets.frame.Frame`), iteration;
* ``seq.timestamps`` (float64 seconds), ``seq.camera`` (output pinhole camera),
  ``seq.undistorter``;
* ``seq.has_groundtruth``, ``seq.groundtruth() -> (stamps, poses (N, 7))`` and
  ``seq.groundtruth_for(stamps, max_dt)`` (poses ``tx ty tz qx qy qz qw``, camera-to-world).

:func:`open_sequence` picks the reader by looking at the folder (or file): TUM RGB-D, EuRoC MAV,
KITTI odometry, TUM monoVO / LSD-SLAM, a video file, a plain image folder (``_LAYOUTS``, one
entry per layout: a detector and a constructor). ``groundtruth=FILE`` (TUM, EuRoC CSV or KITTI
form, :mod:`lsdflow.datasets.groundtruth_files`) gives any layout its ground truth.
"""
from __future__ import annotations

import inspect
import os
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from lsdflow.camera import Camera, Undistorter
from lsdflow.datasets.frame import Frame
from lsdflow.datasets.euroc import EurocSequence, is_euroc
from lsdflow.datasets.folder import ImageFolderSequence, is_image_folder
from lsdflow.datasets.groundtruth_files import WithGroundTruth
from lsdflow.datasets.kitti import KittiSequence, is_kitti
from lsdflow.datasets.tum import TumRgbdSequence
from lsdflow.datasets.tum_mono import TumMonoSequence, is_tum_mono
from lsdflow.datasets.video import VIDEO_SUFFIXES, VideoSequence, is_video
from lsdflow.errors import InputError

__all__ = ["EurocSequence", "Frame", "ImageFolderSequence", "KittiSequence", "SequenceReader",
           "TumMonoSequence", "TumRgbdSequence", "VideoSequence", "open_sequence"]


class SequenceReader(Protocol):
    """The interface every dataset reader implements."""

    def __len__(self) -> int: ...

    def __getitem__(self, i: int) -> Frame: ...

    @property
    def timestamps(self) -> np.ndarray: ...

    @property
    def camera(self) -> Camera: ...

    @property
    def undistorter(self) -> Undistorter: ...

    @property
    def has_groundtruth(self) -> bool: ...

    def groundtruth(self) -> tuple[np.ndarray, np.ndarray]: ...

    def groundtruth_for(self, stamps: np.ndarray, max_dt: float = 0.02) -> np.ndarray: ...


def _is_tum_rgbd(folder: Path) -> bool:
    return folder.is_dir() and (folder / "rgb.txt").is_file()


#: (layout description, detector, reader class); the first detector that matches wins.
_LAYOUTS: list[tuple[str, Callable[[Path], bool], Callable[..., SequenceReader]]] = [
    ("TUM RGB-D (rgb.txt with 'timestamp filename' lines)", _is_tum_rgbd, TumRgbdSequence),
    ("EuRoC MAV (mav0/cam0/data.csv, sensor.yaml)", is_euroc, EurocSequence),
    ("KITTI odometry (image_0/ or image_2/, times.txt, calib.txt)", is_kitti, KittiSequence),
    ("TUM monoVO / LSD-SLAM (images/ or images.zip, times.txt, camera.txt)", is_tum_mono,
     TumMonoSequence),
    (f"a video file ({' '.join(VIDEO_SUFFIXES)})", is_video, VideoSequence),
    ("a plain image folder (images, camera.txt, times.txt or fps)", is_image_folder,
     ImageFolderSequence),
]


def open_sequence(
    path: str | os.PathLike,
    calib: str | os.PathLike | None = None,
    camera: str | None = None,
    max_frames: int | None = None,
    groundtruth: str | os.PathLike | None = None,
    fps: float | None = None,
    photometric: bool = True,
    resize: str = "crop",
) -> SequenceReader:
    """Open the sequence in folder (or video file) ``path`` with the reader its layout needs.

    ``groundtruth``: a ground-truth file for any layout (replaces the layout's own);
    ``fps``: the frame rate of a layout without timestamps (an image folder without times.txt,
    a video whose container has no usable times); ``photometric``: apply a photometric
    calibration where the layout has one (TUM monoVO), default True; ``resize``: how an image
    size the pyramid cannot divide is made divisible at undistortion, ``crop`` (default) or
    ``scale`` (:meth:`lsdflow.camera.Undistorter.fit_pyramid`).
    """
    folder = Path(path)
    if not folder.exists():
        raise InputError(f"sequence folder {folder} does not exist")
    for desc, detect, reader in _LAYOUTS:
        if detect(folder):
            seq = _construct(reader, desc, folder, groundtruth, fps, photometric,
                             calib=calib, camera=camera, max_frames=max_frames)
            if resize != "crop":
                seq.undistorter.fit_pyramid(resize)
            return seq
    known = "; ".join(desc for desc, _, _ in _LAYOUTS)
    what = "is a file, but not a video" if folder.is_file() else "unknown sequence layout"
    raise InputError(f"{folder}: {what}; understood layouts: {known}")


def reader_options(args) -> dict:
    """The sequence options of a parsed command line (``--calib``, ``--camera``,
    ``--groundtruth``, ``--fps``, ``--no-photometric``, ``--resize``) as keyword arguments of
    :func:`open_sequence`, so that every command that takes them passes all of them on."""
    return {"calib": getattr(args, "calib", None), "camera": getattr(args, "camera", None),
            "groundtruth": getattr(args, "groundtruth", None), "fps": getattr(args, "fps", None),
            "photometric": getattr(args, "photometric", True),
            "resize": getattr(args, "resize", "crop")}


def _construct(reader, desc: str, folder: Path, groundtruth, fps, photometric,
               **kwargs) -> SequenceReader:
    """Call ``reader`` with the options it takes; a ground-truth file for a reader without the
    argument wraps it (:class:`~lsdflow.datasets.groundtruth_files.WithGroundTruth`), and a frame
    rate it cannot use is an error (its layout has timestamps of its own)."""
    accepted = inspect.signature(reader).parameters
    if fps is not None:
        if "fps" not in accepted:
            raise InputError(f"{folder}: a frame rate (fps) is not used by the layout {desc}, "
                             "which has timestamps of its own")
        kwargs["fps"] = fps
    if "photometric" in accepted:
        kwargs["photometric"] = photometric
    if groundtruth is not None and "groundtruth" in accepted:
        kwargs["groundtruth"] = groundtruth
    seq = reader(folder, **kwargs)
    if groundtruth is not None and "groundtruth" not in accepted:
        seq = WithGroundTruth(seq, groundtruth)
    return seq
