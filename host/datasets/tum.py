"""Reader for the TUM RGB-D benchmark layout.

A sequence folder holds ``rgb.txt`` (``timestamp filename`` per line), optionally ``depth.txt``
(same form, 16-bit PNGs in ``1/depth_scale`` metres, 0 = no depth) and ``groundtruth.txt``
(``timestamp tx ty tz qx qy qz qw``, camera-to-world). Lines starting with ``#`` are comments.
Timestamps are seconds (floats).

Depth frames are associated with colour frames, and ground-truth poses with any list of stamps
(``groundtruth_for``), by the project's one timestamp association
(:mod:`lsdflow.datasets.associate`, as the benchmark's ``associate.py``): greedily, closest pairs
first, each stamp used at most once, only pairs at most 0.02 s apart. A colour frame without a
partner has ``depth = None``.

Calibration, first found wins: an explicit calibration file (``calib``), a preset name
(``camera``, e.g. ``tum1``), ``camera.txt`` in the sequence folder.

The constructor validates the lists, the first image and the calibration eagerly; frames are read
lazily by ``__getitem__`` (grey via ``cv2.IMREAD_GRAYSCALE``, then undistorted; see
:mod:`lsdflow.datasets.frame`); a frame's depth image is decoded on the first read of its
``depth`` (a monocular run decodes only its keyframes'), a missing one is an error at once.
"""
from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from lsdflow.camera import (
    TUM_PRESETS,
    Undistorter,
    load_calibration,
    preset,
)
from lsdflow.datasets.associate import MAX_DT, partners, poses_at
from lsdflow.datasets.frame import Frame, make_frame
from lsdflow.datasets.groundtruth_files import read_tum
from lsdflow.datasets.sequence import FrameSequence, existing_path, parse_number
from lsdflow.errors import CalibrationError, InputError
from lsdflow.imageio import read_image

#: Maximum colour/depth time difference for association (seconds), as TUM's associate.py.
DEPTH_MAX_DT = MAX_DT


def _read_list(path: Path, fields: int, what: str) -> tuple[np.ndarray, list[list[str]], list[int]]:
    """Parse a TUM list file: returns (timestamps, remaining fields, line numbers) per entry.

    Each non-comment line must hold a float timestamp and exactly ``fields`` more fields.
    """
    stamps: list[float] = []
    rows: list[list[str]] = []
    numbers: list[int] = []
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path} cannot be read: {e}") from e
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        toks = line.split()
        if len(toks) != 1 + fields:
            raise InputError(f"{path} line {number}: expected '{what}', got {line!r}")
        stamps.append(parse_number(path, number, toks[0], hint=f" (expected '{what}')"))
        rows.append(toks[1:])
        numbers.append(number)
    return np.array(stamps, dtype=np.float64), rows, numbers


def _check_increasing(path: Path, stamps: np.ndarray, numbers: list[int]) -> None:
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{path} line {numbers[i + 1]}: timestamps must increase, but "
            f"{float(stamps[i + 1])!r} follows {float(stamps[i])!r} (line {numbers[i]})"
        )


def associate(a: np.ndarray, b: np.ndarray, max_dt: float = DEPTH_MAX_DT) -> np.ndarray:
    """``match[i]``: the index into ``b`` associated with ``a[i]``, or -1
    (:func:`lsdflow.datasets.associate.partners`, with the depth association's default)."""
    return partners(a, b, max_dt)


def resolve_calibration(folder: Path, calib: str | os.PathLike | None, camera: str | None) -> Undistorter:
    """Calibration by priority: ``calib`` file > ``camera`` preset > ``folder/camera.txt``."""
    if calib is not None:
        return load_calibration(calib)
    if camera is not None:
        return preset(camera)
    default = folder / "camera.txt"
    if default.is_file():
        return load_calibration(default)
    raise CalibrationError(
        f"no camera calibration found for {folder}: give (1) a calibration file (calib), "
        f"(2) a camera preset name (camera: {', '.join(TUM_PRESETS)}), or (3) put a "
        f"camera.txt into {folder}"
    )


class TumRgbdSequence(FrameSequence):
    """A TUM RGB-D sequence: ``len()``, ``seq[i] -> Frame``, timestamps, camera, ground truth."""

    def __init__(
        self,
        path: str | os.PathLike,
        calib: str | os.PathLike | None = None,
        camera: str | None = None,
        depth_scale: float = 5000.0,
        max_frames: int | None = None,
    ) -> None:
        self.path = existing_path(path)
        rgb_list = self.path / "rgb.txt"
        if not rgb_list.is_file():
            raise InputError(f"{self.path} has no rgb.txt (not a TUM RGB-D sequence)")
        if max_frames is not None and max_frames < 1:
            raise InputError(f"max_frames must be at least 1, got {max_frames}")
        if not depth_scale > 0:
            raise InputError(f"depth_scale must be positive, got {depth_scale}")
        self.depth_scale = float(depth_scale)

        stamps, rows, numbers = _read_list(rgb_list, 1, "timestamp filename")
        if stamps.size == 0:
            raise InputError(f"{rgb_list} lists no images")
        _check_increasing(rgb_list, stamps, numbers)
        if max_frames is not None:
            stamps, rows = stamps[:max_frames], rows[:max_frames]
        self._stamps = stamps
        self._rgb = [self.path / r[0] for r in rows]

        self._depth: list[Path | None] = [None] * len(self._rgb)
        depth_list = self.path / "depth.txt"
        if depth_list.is_file():
            d_stamps, d_rows, _ = _read_list(depth_list, 1, "timestamp filename")
            match = associate(stamps, d_stamps)
            self._depth = [self.path / d_rows[j][0] if j >= 0 else None for j in match]

        self._gt_file = self.path / "groundtruth.txt"
        self._gt: tuple[np.ndarray, np.ndarray] | None = None

        self._undistorter = resolve_calibration(self.path, calib, camera)
        first = self._read_grey(0)
        h, w = first.shape
        if (w, h) != self._undistorter.input_size:
            W, H = self._undistorter.input_size
            raise InputError(
                f"{self._rgb[0]}: image size {w}x{h} differs from the calibration input size "
                f"{W}x{H} ({self._undistorter.source})"
            )
        self._undistorter.fit_pyramid("crop")  # a size the pyramid cannot divide: cropped

    # -- basic interface (len, iteration, timestamps, camera, undistorter: FrameSequence) -------
    def __getitem__(self, i: int) -> Frame:
        i = self._index(i)
        grey = self._read_grey(i)
        depth_raw = None
        depth_path = self._depth[i]
        if depth_path is not None:
            if not depth_path.is_file():    # a missing file is reported when the frame is read
                raise InputError(f"depth image {depth_path} is missing or unreadable")

            def depth_raw(depth_path=depth_path):   # decoded on the first read of frame.depth
                raw = read_image(depth_path, cv2.IMREAD_UNCHANGED)
                if raw is None:
                    raise InputError(f"depth image {depth_path} is missing or unreadable")
                if raw.dtype != np.uint16:
                    raise InputError(f"depth image {depth_path}: {raw.dtype} pixels; TUM depth "
                                     f"images are 16-bit PNGs (depth in metres x {self.depth_scale:g})")
                return raw
        return make_frame(
            i,
            float(self._stamps[i]),
            grey,
            self._undistorter,
            str(self._rgb[i]),
            depth_raw=depth_raw,
            depth_scale=self.depth_scale,
            depth_path=str(depth_path),
        )

    def _read_grey(self, i: int) -> np.ndarray:
        p = self._rgb[i]
        # test first: cv2.imread of a missing file also prints a warning of its own on stderr
        img = read_image(p, cv2.IMREAD_GRAYSCALE) if p.is_file() else None
        if img is None:
            raise InputError(f"image {p} (rgb.txt entry {i + 1}) is missing or unreadable")
        return img

    @property
    def has_depth(self) -> np.ndarray:
        """Boolean per frame: a depth image was associated."""
        return np.array([d is not None for d in self._depth], dtype=bool)

    # -- ground truth ---------------------------------------------------------------------------
    @property
    def has_groundtruth(self) -> bool:
        return self._gt_file.is_file()

    @property
    def groundtruth_source(self) -> str | None:
        """The file the ground truth comes from (None without ground truth)."""
        return str(self._gt_file) if self.has_groundtruth else None

    def groundtruth(self) -> tuple[np.ndarray, np.ndarray]:
        """``(stamps (N,), poses (N, 7))``, poses ``tx ty tz qx qy qz qw`` camera-to-world, sorted."""
        if self._gt is None:
            if not self.has_groundtruth:
                raise InputError(f"{self.path} has no groundtruth.txt")
            # the one TUM trajectory parser (also behind --groundtruth): sorted by time
            self._gt = read_tum(self._gt_file)
        return self._gt[0].copy(), self._gt[1].copy()

    def groundtruth_for(self, stamps: np.ndarray, max_dt: float = MAX_DT) -> np.ndarray:
        """The ground-truth pose associated with each stamp ``(N, 7)`` (the closest one, by
        :mod:`lsdflow.datasets.associate`); NaN rows where none is within ``max_dt``."""
        return poses_at(stamps, *self.groundtruth(), max_dt)
