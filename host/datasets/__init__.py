"""Dataset readers: one small class per on-disk layout, all with the same interface.

A reader is constructed from a folder (plus calibration options), validates it eagerly and then
delivers undistorted frames lazily:

* ``len(seq)``, ``seq[i] -> Frame`` (:class:`~lsdflow.datasets.frame.Frame`), iteration;
* ``seq.timestamps`` (float64 seconds), ``seq.camera`` (output pinhole camera),
  ``seq.undistorter``;
* ``seq.has_groundtruth``, ``seq.groundtruth() -> (stamps, poses (N, 7))`` and
  ``seq.groundtruth_for(stamps, max_dt)`` (poses ``tx ty tz qx qy qz qw``, camera-to-world).

:func:`open_sequence` picks the reader by looking at the folder. Today it knows the TUM RGB-D
layout; TUM-mono, EuRoC, plain image folders or video can be added as further reader classes with
this interface and one more entry in ``_LAYOUTS`` (a detector and a constructor).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from lsdflow.camera import Camera, Undistorter
from lsdflow.datasets.frame import Frame
from lsdflow.datasets.tum import TumRgbdSequence
from lsdflow.errors import InputError

__all__ = ["Frame", "SequenceReader", "TumRgbdSequence", "open_sequence"]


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
    return (folder / "rgb.txt").is_file()


#: (layout description, detector, reader class); the first detector that matches wins.
_LAYOUTS: list[tuple[str, Callable[[Path], bool], Callable[..., SequenceReader]]] = [
    ("TUM RGB-D (rgb.txt with 'timestamp filename' lines)", _is_tum_rgbd, TumRgbdSequence),
]


def open_sequence(
    path: str | os.PathLike,
    calib: str | os.PathLike | None = None,
    camera: str | None = None,
    max_frames: int | None = None,
) -> SequenceReader:
    """Open the sequence in folder ``path`` with the reader its layout needs."""
    folder = Path(path)
    if not folder.is_dir():
        raise InputError(f"sequence folder {folder} does not exist")
    for _, detect, reader in _LAYOUTS:
        if detect(folder):
            return reader(folder, calib=calib, camera=camera, max_frames=max_frames)
    known = "; ".join(desc for desc, _, _ in _LAYOUTS)
    raise InputError(f"{folder}: unknown sequence layout; understood layouts: {known}")
