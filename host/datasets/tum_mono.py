"""Reader for the TUM monoVO layout (also LSD-SLAM's and DSO's sequence folders).

A sequence folder holds::

    images/ or images.zip   the frames, named by their id (00000.jpg or .png ...); images/
                            is used when both are there (and it holds images)
    times.txt               'id timestamp [exposure_ms]' per line (seconds; exposure optional)
    camera.txt              the calibration (FOV / ATAN for TUM monoVO; any format of
                            lsdflow.camera), or the ``calib`` / ``camera`` arguments
    pcalib.txt              optional: the inverse response G^-1, 256 values
    vignette.png            optional: the vignette, 8- or 16-bit, raw image size

The photometric calibration (:mod:`lsdflow.datasets.photometric`, DSO's formula
``I = G^-1(raw) / V``) is applied when ``pcalib.txt`` or ``vignette.png`` is there, unless
``photometric=False`` (LSD-SLAM ignores it; DSO uses it). The exposure times are kept
(``exposure_ms``) but not applied to the images, as in DSO (which models them in its affine
brightness terms). Ground truth only from a ``groundtruth=FILE`` argument (TUM monoVO's own
``groundtruthSync.txt`` is TUM form and can be given so).

Eager checks: every line of times.txt, that every id has an image, the first image, the
calibration and, when used, both photometric files. Images are decoded lazily.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import cv2
import numpy as np

from lsdflow.datasets.folder import IMAGE_SUFFIXES, ImageSequence, check_increasing, list_images
from lsdflow.datasets.photometric import PhotometricCalibration
from lsdflow.datasets.sequence import existing_path, parse_number
from lsdflow.datasets.tum import resolve_calibration
from lsdflow.errors import InputError
from lsdflow.imageio import decode_image


def is_tum_mono(folder: Path) -> bool:
    return (folder / "times.txt").is_file() and (
        (folder / "images").is_dir() or (folder / "images.zip").is_file()
    )


def read_mono_times(path: Path) -> tuple[list[str], np.ndarray, np.ndarray | None, list[int]]:
    """``times.txt`` of TUM monoVO: ``(ids, stamps, exposures in ms or None, line numbers)``."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path} cannot be read: {e}") from None
    ids, stamps, exposures, numbers = [], [], [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        toks = line.split()
        if len(toks) not in (2, 3):
            raise InputError(
                f"{path} line {number}: expected 'id timestamp [exposure_ms]', got {line!r}"
            )
        if exposures and len(toks) != 3 or not exposures and ids and len(toks) == 3:
            raise InputError(
                f"{path} line {number}: some lines give an exposure time and some do not"
            )
        for k, field in ((1, "timestamp"), (2, "exposure_ms"))[: len(toks) - 1]:
            v = parse_number(path, number, toks[k], field)
            if field == "exposure_ms" and v <= 0:
                raise InputError(
                    f"{path} line {number}: exposure_ms must be positive, got {toks[k]!r}"
                )
            (stamps if k == 1 else exposures).append(v)
        ids.append(toks[0])
        numbers.append(number)
    if not ids:
        raise InputError(f"{path} lists no images")
    t = np.array(stamps, dtype=np.float64)
    check_increasing(t, lambda k: f"{path} line {numbers[k]}")
    exp = np.array(exposures, dtype=np.float64) if exposures else None
    return ids, t, exp, numbers


def _stems(names: list[str], where: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for name in names:
        stem = os.path.splitext(os.path.basename(name))[0]
        if stem in out:
            raise InputError(f"{where}: two images have the id {stem!r}: {out[stem]} and {name}")
        out[stem] = name
    return out


class TumMonoSequence(ImageSequence):
    """A TUM monoVO / LSD-SLAM sequence (see the module docstring)."""

    layout = "TUM monoVO"

    def __init__(
        self,
        path: str | os.PathLike,
        calib: str | os.PathLike | None = None,
        camera: str | None = None,
        max_frames: int | None = None,
        groundtruth: str | os.PathLike | None = None,
        photometric: bool = True,
    ) -> None:
        self.path = existing_path(path)
        times = self.path / "times.txt"
        if not times.is_file():
            raise InputError(f"{self.path} has no times.txt (not a TUM monoVO sequence)")
        ids, stamps, self.exposure_ms, numbers = read_mono_times(times)
        self._zip: zipfile.ZipFile | None = None
        folder = self.path / "images"
        # images/ wins, unless it is empty and images.zip is there (an unpacking that failed)
        if folder.is_dir() and (list_images(folder) or not (self.path / "images.zip").is_file()):
            where = f"{folder}"
            available = _stems([p.name for p in list_images(folder)], where)
            self._source = folder
        else:
            zpath = self.path / "images.zip"
            if not zpath.is_file():
                raise InputError(f"{self.path} has neither images/ nor images.zip")
            try:
                self._zip = zipfile.ZipFile(zpath)
                names = [n for n in self._zip.namelist() if not n.endswith("/")
                         and os.path.splitext(n)[1].lower() in IMAGE_SUFFIXES]
            except (OSError, zipfile.BadZipFile) as e:
                raise InputError(f"{zpath} is not a readable zip file: {e}") from None
            where = f"{zpath}"
            available = _stems(names, where)
            self._source = zpath
        missing = [k for k, i in enumerate(ids) if i not in available]
        if missing:
            k = missing[0]
            raise InputError(
                f"{times} line {numbers[k]}: image {ids[k]!r} is not in {where} "
                f"({len(missing)} of {len(ids)} ids have no image)"
            )
        self._entries = [available[i] for i in ids]
        undistorter = resolve_calibration(self.path, calib, camera)
        photo = None
        if photometric:
            pcalib, vignette = self.path / "pcalib.txt", self.path / "vignette.png"
            photo = PhotometricCalibration.load(pcalib if pcalib.is_file() else None,
                                                vignette if vignette.is_file() else None,
                                                undistorter.input_size)
        self._setup(stamps, undistorter, max_frames, photometric=photo, groundtruth=groundtruth)
        if self.exposure_ms is not None:
            self.exposure_ms = self.exposure_ms[: len(self)]

    def _frame_name(self, i: int) -> str:
        if self._zip is not None:
            return f"{self._source}:{self._entries[i]}"
        return str(self._source / self._entries[i])

    def _read_raw(self, i: int) -> np.ndarray:
        name = self._frame_name(i)
        img = None
        try:
            if self._zip is not None:
                data = np.frombuffer(self._zip.read(self._entries[i]), dtype=np.uint8)
            else:
                data = np.fromfile(self._source / self._entries[i], dtype=np.uint8)
            if data.size:
                img = decode_image(data.tobytes(), cv2.IMREAD_GRAYSCALE)
        except (OSError, zipfile.BadZipFile, KeyError) as e:
            raise InputError(f"image {name} (frame {i}) cannot be read: {e}") from None
        if img is None:
            raise InputError(f"image {name} (frame {i}) is missing or unreadable")
        return img
