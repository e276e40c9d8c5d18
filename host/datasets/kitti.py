"""Reader for the KITTI odometry layout (one sequence of ``data_odometry_gray`` / ``_color``).

A sequence folder (``sequences/XX``) holds::

    image_0/ (grey left) or image_2/ (colour left)   000000.png, 000001.png, ...
    times.txt                                        one timestamp (seconds) per image
    calib.txt                                        'P0: 12 numbers' ... 'P3:', 'Tr:'

The camera is the 3x4 projection matrix of the chosen image folder (``P0`` for ``image_0``,
``P2`` for ``image_2``): ``fx = P[0,0]``, ``fy = P[1,1]``, ``cx = P[0,2]``, ``cy = P[1,2]``, pixel
centres at integer coordinates, no distortion (KITTI's images are rectified). ``image_0`` is
used when both are there, unless ``image="image_2"``. A ``calib`` file or ``camera`` preset
overrides calib.txt.

Ground truth (``poses/XX.txt``, outside the sequence folder in KITTI's download) is given with
``groundtruth=FILE``: one 3x4 camera-to-world row per image, so line k gets the timestamp of
image k and ``groundtruth_for(stamps)`` finds it by time (any TUM or EuRoC file works as well,
:mod:`lsdflow.datasets.groundtruth_files`).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from lsdflow.camera import Camera, Undistorter, load_calibration, preset
from lsdflow.datasets.folder import ImageFilesSequence, list_images, read_times
from lsdflow.datasets.sequence import existing_path
from lsdflow.errors import CalibrationError, InputError

#: The image folders of a KITTI sequence this reader can use, and their projection matrices.
IMAGE_FOLDERS = {"image_0": "P0", "image_2": "P2"}


def is_kitti(folder: Path) -> bool:
    return (
        (folder / "calib.txt").is_file()
        and (folder / "times.txt").is_file()
        and any((folder / name).is_dir() for name in IMAGE_FOLDERS)
    )


def read_projection(path: Path, key: str) -> np.ndarray:
    """The 3x4 projection matrix ``key`` ('P0' ...) of a KITTI calib.txt."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path} cannot be read: {e}") from None
    for number, raw in enumerate(text.splitlines(), start=1):
        name, sep, rest = raw.partition(":")
        if not sep or name.strip() != key:
            continue
        toks = rest.split()
        if len(toks) != 12:
            raise CalibrationError(
                f"{path} line {number}: {key} needs 12 numbers (a 3x4 matrix), got {len(toks)}"
            )
        vals = []
        for k, tok in enumerate(toks):
            try:
                v = float(tok)
            except ValueError:
                raise CalibrationError(
                    f"{path} line {number}: {key} value {k} is not a number: {tok!r}"
                ) from None
            if not math.isfinite(v):
                raise CalibrationError(
                    f"{path} line {number}: {key} value {k} is not finite: {tok!r}"
                )
            vals.append(v)
        P = np.array(vals).reshape(3, 4)
        if not (P[0, 0] > 0 and P[1, 1] > 0):
            raise CalibrationError(
                f"{path} line {number}: {key} focal lengths P[0,0], P[1,1] must be positive"
            )
        if P[0, 1] != 0 or P[1, 0] != 0 or tuple(P[2, :3]) != (0.0, 0.0, 1.0):
            raise CalibrationError(
                f"{path} line {number}: {key} is not a rectified projection "
                "[fx 0 cx tx; 0 fy cy ty; 0 0 1 tz]"
            )
        return P
    raise CalibrationError(f"{path}: no line '{key}: ...' (the projection matrix of the camera)")


class KittiSequence(ImageFilesSequence):
    """A KITTI odometry sequence (see the module docstring)."""

    layout = "KITTI odometry"

    def __init__(
        self,
        path: str | os.PathLike,
        calib: str | os.PathLike | None = None,
        camera: str | None = None,
        max_frames: int | None = None,
        groundtruth: str | os.PathLike | None = None,
        image: str | None = None,
    ) -> None:
        self.path = existing_path(path)
        if image is None:
            image = next((n for n in IMAGE_FOLDERS if (self.path / n).is_dir()), None)
            if image is None:
                raise InputError(
                    f"{self.path} has no {' or '.join(f'{n}/' for n in IMAGE_FOLDERS)}"
                )
        elif image not in IMAGE_FOLDERS:
            raise InputError(
                f"KITTI image folder must be one of {', '.join(IMAGE_FOLDERS)}, got {image!r}"
            )
        self.image_folder = self.path / image
        if not self.image_folder.is_dir():
            raise InputError(f"{self.image_folder} does not exist")
        self._images = list_images(self.image_folder)
        if not self._images:
            raise InputError(f"{self.image_folder} holds no images")
        stamps = read_times(self.path / "times.txt", count=len(self._images))
        self._key = IMAGE_FOLDERS[image]
        self._calib_file = self.path / "calib.txt"
        self._calib_arg, self._camera_arg = calib, camera
        first = self._read_raw(0)
        h, w = first.shape[:2]
        undistorter = self._undistorter_for(w, h)
        self._setup(stamps, undistorter, max_frames, groundtruth=groundtruth)

    def _undistorter_for(self, w: int, h: int) -> Undistorter:
        if self._calib_arg is not None:
            return load_calibration(self._calib_arg)
        if self._camera_arg is not None:
            return preset(self._camera_arg)
        if not self._calib_file.is_file():
            raise CalibrationError(f"{self.path} has no calib.txt; give a calibration file (calib)")
        P = read_projection(self._calib_file, self._key)
        cam = Camera(w, h, float(P[0, 0]), float(P[1, 1]), float(P[0, 2]), float(P[1, 2]))
        source = f"{self._calib_file} {self._key}"
        return Undistorter("pinhole", cam, (0.0,), "none", (w, h), source=source)
