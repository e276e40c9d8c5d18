"""Reader for the EuRoC MAV layout (ASL dataset format), monocular: one camera, ``cam0``.

A sequence folder (``V1_01_easy/``, or its ``mav0/`` itself) holds::

    mav0/cam0/data.csv        '#timestamp [ns],filename', then 'stamp_ns,stamp_ns.png' per image
    mav0/cam0/data/           the images (8-bit grey PNG, 752x480)
    mav0/cam0/sensor.yaml     T_BS (camera-to-body 4x4), resolution, camera_model: pinhole,
                              intrinsics [fu, fv, cu, cv], distortion_model: radial-tangential,
                              distortion_coefficients [k1, k2, p1, p2]
    mav0/state_groundtruth_estimate0/data.csv   optional ground truth of the body (IMU) frame

Timestamps are integer nanoseconds, delivered as float64 seconds (``ns / 1e9``, one rounding).
The camera is undistorted with OpenCV's radial-tangential model to the same size, output mode
``crop`` (only valid pixels; a ``calib`` file or ``camera`` preset overrides sensor.yaml).

Ground truth: the body poses (position, quaternion w first) are moved to the camera with
``T_BS``, ``T_WC = T_WB @ T_BS``, so trajectories and ATE are of the camera
(:func:`lsdflow.datasets.groundtruth_files.read_euroc`). A ``groundtruth=FILE`` argument
replaces it (an EuRoC CSV given so is moved with this sequence's ``T_BS`` as well).

``sensor.yaml`` is OpenCV-flavoured YAML (``%YAML:1.0``); :func:`parse_yaml` reads the small
subset it uses (``key: value``, nested mappings by indentation, ``[...]`` lists that may span
lines, ``#`` comments, ``!!opencv-matrix`` tags), so PyYAML is not needed.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lsdflow.camera import Camera, Undistorter, load_calibration, preset
from lsdflow.datasets.folder import ImageFilesSequence, check_increasing
from lsdflow.datasets.groundtruth_files import GroundTruth, _nanoseconds
from lsdflow.datasets.sequence import existing_path
from lsdflow.errors import CalibrationError, InputError

#: The largest difference of T_BS's rotation block from an orthonormal matrix accepted.
T_BS_TOL = 1e-3


# --------------------------------------------------------------------------------------------
# sensor.yaml
# --------------------------------------------------------------------------------------------
@dataclass
class YamlItem:
    """One value of :func:`parse_yaml`: a string, a list of strings or a dict, and its line."""

    value: Any
    line: int


def _strip_comment(line: str) -> str:
    quote = None
    for k, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#" and (k == 0 or line[k - 1] in " \t"):
            return line[:k]
    return line


def _unquote(s: str) -> str:
    s = s.strip()
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "\"'":
        return s[1:-1]
    return s


def parse_yaml(path: Path) -> dict[str, YamlItem]:
    """The subset of YAML that EuRoC's ``sensor.yaml`` uses; CalibrationError naming the line
    otherwise."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"{path} cannot be read: {e}") from None
    root: dict[str, YamlItem] = {}
    stack: list[tuple[int, dict]] = [(-1, root)]
    i = 0
    while i < len(lines):
        number = i + 1
        raw = _strip_comment(lines[i]).rstrip()
        i += 1
        content = raw.strip()
        if not content or content.startswith("%") or content in ("---", "..."):
            continue
        indent = len(raw) - len(raw.lstrip(" "))
        if raw[:indent + 1].lstrip(" ").startswith("\t"):
            raise CalibrationError(
                f"{path} line {number}: tabs are not allowed for indentation in YAML"
            )
        if content.startswith("- "):
            raise CalibrationError(
                f"{path} line {number}: block lists ('- item') are not supported; use [a, b, ...]"
            )
        key, sep, value = content.partition(":")
        if not sep or not key.strip():
            raise CalibrationError(f"{path} line {number}: expected 'key: value', got {content!r}")
        key = _unquote(key)
        value = value.strip()
        if value.startswith("!!"):  # an OpenCV type tag ("!!opencv-matrix"): a mapping follows
            value = ""
        item: YamlItem
        if value.startswith("["):
            while "]" not in value and i < len(lines):
                value += " " + _strip_comment(lines[i]).strip()
                i += 1
            if not value.endswith("]"):
                raise CalibrationError(
                    f"{path} line {number}: the list of {key!r} is not closed with ']'"
                )
            inner = value[1:-1].strip()
            item = YamlItem([_unquote(x) for x in inner.split(",")] if inner else [], number)
        elif value:
            item = YamlItem(_unquote(value), number)
        else:
            item = YamlItem({}, number)
        while stack[-1][0] >= indent:
            stack.pop()
        parent = stack[-1][1]
        if key in parent:
            raise CalibrationError(
                f"{path} line {number}: {key!r} is given twice (first on line {parent[key].line})"
            )
        parent[key] = item
        if isinstance(item.value, dict):
            stack.append((indent, item.value))
    return root


def _field(path: Path, d: dict[str, YamlItem], key: str, parent: str | None = None) -> YamlItem:
    if key not in d:
        where = f" under {parent!r}" if parent else ""
        raise CalibrationError(f"{path}: field {key!r}{where} is missing")
    return d[key]


def _numbers(path: Path, item: YamlItem, key: str, count: tuple[int, ...]) -> list[float]:
    if not isinstance(item.value, list):
        raise CalibrationError(
            f"{path} line {item.line}: field {key!r} must be a list [...], got {item.value!r}"
        )
    if len(item.value) not in count:
        want = " or ".join(str(c) for c in count)
        raise CalibrationError(
            f"{path} line {item.line}: field {key!r} needs {want} numbers, got {len(item.value)}"
        )
    out = []
    for k, tok in enumerate(item.value):
        try:
            v = float(tok)
        except ValueError:
            raise CalibrationError(
                f"{path} line {item.line}: field {key!r} value {k} is not a number: {tok!r}"
            ) from None
        if not math.isfinite(v):
            raise CalibrationError(
                f"{path} line {item.line}: field {key!r} value {k} is not finite: {tok!r}"
            )
        out.append(v)
    return out


@dataclass
class EurocCamera:
    """What sensor.yaml says about a camera."""

    T_BS: np.ndarray                      #: camera (sensor) to body, 4x4
    size: tuple[int, int]                 #: (width, height)
    intrinsics: tuple[float, float, float, float]  #: fu fv cu cv (pixels)
    distortion: tuple[float, ...]         #: k1 k2 p1 p2 k3 (k3 = 0 unless given)

    def undistorter(self, source: str, mode: str = "crop") -> Undistorter:
        cam = Camera(self.size[0], self.size[1], *self.intrinsics)
        return Undistorter("radtan", cam, self.distortion, mode, self.size, source=source)


def read_sensor_yaml(path: Path) -> EurocCamera:
    """Parse and check EuRoC's ``sensor.yaml`` of a camera."""
    if not path.is_file():
        raise CalibrationError(f"{path} does not exist (the EuRoC camera calibration)")
    y = parse_yaml(path)
    tbs = _field(path, y, "T_BS")
    if not isinstance(tbs.value, dict):
        raise CalibrationError(
            f"{path} line {tbs.line}: T_BS must be a mapping with rows, cols and data"
        )
    for key in ("rows", "cols"):
        item = _field(path, tbs.value, key, "T_BS")
        if item.value != "4":
            raise CalibrationError(
                f"{path} line {item.line}: T_BS {key} must be 4, got {item.value!r}"
            )
    data = _field(path, tbs.value, "data", "T_BS")
    T = np.array(_numbers(path, data, "T_BS data", (16,))).reshape(4, 4)
    data_line = tbs.value["data"].line
    R = T[:3, :3]
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise CalibrationError(
            f"{path} line {data_line}: the last row of T_BS must be 0 0 0 1, got {T[3].tolist()}"
        )
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > T_BS_TOL or np.linalg.det(R) <= 0:
        raise CalibrationError(
            f"{path} line {data_line}: the rotation block of T_BS is not a rotation (|R^T R - I| "
            f"= {err:.3g})"
        )

    model = _field(path, y, "camera_model")
    if str(model.value).lower() != "pinhole":
        raise CalibrationError(
            f"{path} line {model.line}: camera_model {model.value!r} is not supported (pinhole is)"
        )
    res = _numbers(path, _field(path, y, "resolution"), "resolution", (2,))
    if any(v != int(v) or v <= 0 for v in res):
        raise CalibrationError(
            f"{path} line {y['resolution'].line}: resolution must be two positive integers, got "
            f"{res}"
        )
    intr = _numbers(path, _field(path, y, "intrinsics"), "intrinsics", (4,))
    if not (intr[0] > 0 and intr[1] > 0):
        raise CalibrationError(
            f"{path} line {y['intrinsics'].line}: the focal lengths fu, fv must be positive, got "
            f"{intr[:2]}"
        )
    dmodel = _field(path, y, "distortion_model")
    if str(dmodel.value).lower() not in ("radial-tangential", "radtan"):
        raise CalibrationError(
            f"{path} line {dmodel.line}: distortion_model {dmodel.value!r} is not supported "
            "(radial-tangential is)"
        )
    key = "distortion_coefficients"
    dist = _numbers(path, _field(path, y, key), key, (4, 5))
    k3 = (0.0,) * (5 - len(dist))
    return EurocCamera(T, (int(res[0]), int(res[1])), tuple(intr), tuple(dist) + k3)


# --------------------------------------------------------------------------------------------
# The reader
# --------------------------------------------------------------------------------------------
def _mav0(folder: Path) -> Path:
    return folder / "mav0" if (folder / "mav0").is_dir() else folder


def is_euroc(folder: Path) -> bool:
    return (_mav0(folder) / "cam0" / "data.csv").is_file()


def read_image_list(path: Path) -> tuple[np.ndarray, list[str], list[int]]:
    """A camera's ``data.csv``: ``(stamps in s, file names, line numbers)``."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path} cannot be read: {e}") from None
    stamps, names, numbers = [], [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        toks = [t.strip() for t in line.split(",")]
        if len(toks) != 2 or not toks[1]:
            raise InputError(
                f"{path} line {number}: expected 'timestamp_ns,filename', got {line!r}"
            )
        stamps.append(_nanoseconds(path, number, toks[0]))
        names.append(toks[1])
        numbers.append(number)
    if not names:
        raise InputError(f"{path} lists no images")
    t = np.array(stamps, dtype=np.float64)
    check_increasing(t, lambda k: f"{path} line {numbers[k]}")
    return t, names, numbers


class EurocSequence(ImageFilesSequence):
    """A EuRoC MAV sequence, camera ``cam`` (see the module docstring)."""

    layout = "EuRoC MAV"

    def __init__(
        self,
        path: str | os.PathLike,
        calib: str | os.PathLike | None = None,
        camera: str | None = None,
        max_frames: int | None = None,
        groundtruth: str | os.PathLike | None = None,
        cam: str = "cam0",
    ) -> None:
        self.path = existing_path(path)
        mav0 = _mav0(self.path)
        cam_dir = mav0 / cam
        data_csv = cam_dir / "data.csv"
        if not data_csv.is_file():
            raise InputError(f"{self.path} has no {cam}/data.csv (not a EuRoC sequence)")
        stamps, names, numbers = read_image_list(data_csv)
        self._images = [cam_dir / "data" / n for n in names]
        missing = [k for k, p in enumerate(self._images) if not p.is_file()]
        if missing:
            k = missing[0]
            raise InputError(
                f"{data_csv} line {numbers[k]}: image {self._images[k]} does not exist "
                f"({len(missing)} of {len(names)} listed images are missing)"
            )
        sensor_yaml = cam_dir / "sensor.yaml"
        self.sensor = read_sensor_yaml(sensor_yaml)
        self.T_BS = self.sensor.T_BS.copy()
        if calib is not None:
            undistorter = load_calibration(calib)
        elif camera is not None:
            undistorter = preset(camera)
        else:
            undistorter = self.sensor.undistorter(str(sensor_yaml))
        gt_file = mav0 / "state_groundtruth_estimate0" / "data.csv"

        def own() -> GroundTruth | None:
            return GroundTruth.from_file(gt_file, T_BS=self.T_BS) if gt_file.is_file() else None

        self._setup(stamps, undistorter, max_frames, groundtruth=groundtruth, own_groundtruth=own)
