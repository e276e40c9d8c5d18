"""What every sequence reader shares, the TUM RGB-D reader (:mod:`lsdflow.datasets.tum`) and the
image-file readers on :class:`~lsdflow.datasets.folder.ImageSequence` alike.

* :func:`existing_path`: the sequence folder (or video file) a constructor is given, checked;
* :func:`parse_number`: a timestamp (or other number) field of a list file, finite;
* :class:`FrameSequence`: ``len()``, index checks, iteration and the ``timestamps``, ``camera``
  and ``undistorter`` of the :class:`~lsdflow.datasets.SequenceReader` interface, over a
  reader's ``_stamps`` (one per frame) and ``_undistorter``.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from lsdflow.camera import Camera, Undistorter
from lsdflow.errors import InputError


def existing_path(path: str | os.PathLike, what: str = "sequence folder",
                  file: bool = False) -> Path:
    """``path`` as a Path; InputError "``what`` PATH does not exist" unless it is a folder (a
    file with ``file``)."""
    p = Path(path)
    if not (p.is_file() if file else p.is_dir()):
        raise InputError(f"{what} {p} does not exist")
    return p


def parse_number(path: Path, number: int, token: str, field: str = "timestamp",
                 hint: str = "") -> float:
    """``token``, field ``field`` of line ``number`` of ``path``, as a finite float; InputError
    "PATH line N: FIELD 'TOKEN' is not a number``hint``" or "... is not finite"."""
    try:
        v = float(token)
    except ValueError:
        raise InputError(f"{path} line {number}: {field} {token!r} is not a number{hint}") from None
    if not math.isfinite(v):
        raise InputError(f"{path} line {number}: {field} {token!r} is not finite")
    return v


class FrameSequence:
    """The frame-list part of the reader interface; subclasses set ``_stamps`` (float64 seconds,
    one per frame) and ``_undistorter`` and implement ``__getitem__`` with :meth:`_index`."""

    _stamps: np.ndarray
    _undistorter: Undistorter

    def __len__(self) -> int:
        return int(self._stamps.size)

    def _index(self, i: int) -> int:
        """``i`` (negative counts from the end) as 0 .. len - 1; IndexError out of range."""
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range (sequence has {n} frames)")
        return i % n

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    @property
    def timestamps(self) -> np.ndarray:
        """Frame timestamps (seconds, float64), one per frame."""
        return self._stamps.copy()

    @property
    def camera(self) -> Camera:
        """The undistorted pinhole camera of the frames."""
        return self._undistorter.camera

    @property
    def undistorter(self) -> Undistorter:
        return self._undistorter
