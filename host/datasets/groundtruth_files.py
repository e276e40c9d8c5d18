"""Ground-truth trajectory files in the three forms the datasets use, and the per-stamp lookup.

Every reader delivers ground truth the same way: ``(stamps (N,), poses (N, 7))`` with poses
``tx ty tz qx qy qz qw`` of the **camera**, camera-to-world, sorted by time. This module reads the
three file forms into that shape; :func:`read_groundtruth` tells the form from the content:

* **TUM** (``groundtruth.txt``): ``timestamp tx ty tz qx qy qz qw`` per line, seconds, whitespace
  separated, ``#`` comments. Camera poses; taken as they are (the quaternion is not renormalised).
  A line whose seven pose values are all ``nan`` means "no pose at this time" and is skipped.
* **EuRoC CSV** (``mav0/state_groundtruth_estimate0/data.csv``): comma separated,
  ``timestamp [ns], p_RS_R_x, p_RS_R_y, p_RS_R_z, q_RS_w, q_RS_x, q_RS_y, q_RS_z, ...`` (the
  quaternion **w first**; further columns - velocity, biases - are ignored), ``#`` header. These
  are poses of the body (IMU) frame; they are moved to the camera with the camera's extrinsics
  ``T_BS`` (sensor-to-body, from ``sensor.yaml``): ``T_WC = T_WB @ T_BS``. Identity when the
  sequence has no ``T_BS``.
* **KITTI** (``poses/XX.txt``): 12 numbers per line, the row-major 3x4 ``[R | t]`` of the left
  camera, camera-to-world, one line per image and no timestamps: line ``k`` belongs to image
  ``k`` of the sequence, so it takes the sequence's ``k``-th timestamp. The number of lines must
  equal the number of images.

Lookup per stamp (``groundtruth_for``) uses the project's one timestamp association
(:func:`lsdflow.datasets.associate.partners`): closest pairs first, one to one, within ``max_dt``.

Malformed content is an :class:`~lsdflow.errors.InputError` naming the file, line and field:
non-numbers, non-finite values, zero-length quaternions, KITTI rotations that are not rotations.
Nothing is ever written.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from lsdflow.datasets.associate import MAX_DT, poses_at
from lsdflow.errors import InputError
from lsdflow.lie import quat_to_rot, rot_to_quat

#: The file forms :func:`read_groundtruth` understands.
FORMS = ("tum", "euroc", "kitti")

_TUM_WHAT = "timestamp tx ty tz qx qy qz qw"
_EUROC_WHAT = "timestamp_ns,p_x,p_y,p_z,q_w,q_x,q_y,q_z[,...]"
_KITTI_WHAT = "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz"
_KITTI_FIELDS = tuple(_KITTI_WHAT.split())
_EUROC_FIELDS = ("timestamp", "p_RS_R_x", "p_RS_R_y", "p_RS_R_z",
                 "q_RS_w", "q_RS_x", "q_RS_y", "q_RS_z")
_TUM_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
#: A KITTI rotation may differ from an orthonormal matrix by this much (the files print 6-9 digits).
ROTATION_TOL = 1e-3


def _data_lines(path: Path) -> list[tuple[int, str]]:
    """``(line number, stripped text)`` of every line that is neither blank nor a ``#`` comment."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise InputError(f"ground-truth file {path} does not exist") from None
    except IsADirectoryError:
        raise InputError(f"ground-truth file {path} is a folder, not a file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"ground-truth file {path} cannot be read: {e}") from None
    out = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line and not line.startswith("#"):
            out.append((number, line))
    if not out:
        raise InputError(f"ground-truth file {path} holds no poses")
    return out


def _number(path: Path, number: int, token: str, field: str) -> float:
    try:
        v = float(token)
    except ValueError:
        raise InputError(
            f"{path} line {number}: field {field} is not a number: {token!r}"
        ) from None
    if not math.isfinite(v):
        raise InputError(f"{path} line {number}: field {field} is not finite: {token!r}")
    return v


def _check_quaternion(path: Path, number: int, q: np.ndarray) -> None:
    if not float(np.linalg.norm(q)) > 1e-6:
        raise InputError(f"{path} line {number}: the quaternion has zero length and is no rotation")


def _sorted(stamps: list[float], poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    t = np.array(stamps, dtype=np.float64)
    p = np.array(poses, dtype=np.float64).reshape(-1, 7)
    order = np.argsort(t, kind="stable")
    return t[order], p[order]


def detect_form(path: str | os.PathLike) -> str:
    """``"tum"``, ``"euroc"`` or ``"kitti"``, from the first pose line of the file."""
    path = Path(path)
    number, line = _data_lines(path)[0]
    if "," in line:
        return "euroc"
    n = len(line.split())
    if n == 8:
        return "tum"
    if n == 12:
        return "kitti"
    raise InputError(
        f"{path} line {number}: not a ground-truth form lsdflow knows: expected 8 fields "
        f"'{_TUM_WHAT}' (TUM), 12 numbers of a 3x4 pose (KITTI) or a comma-separated EuRoC line "
        f"'{_EUROC_WHAT}'; got {n} fields"
    )


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """A TUM trajectory: ``(stamps, poses (N, 7))`` sorted by time, values as in the file."""
    path = Path(path)
    stamps, poses = [], []
    for number, line in _data_lines(path):
        toks = line.split()
        if len(toks) != 8:
            raise InputError(
                f"{path} line {number}: expected '{_TUM_WHAT}' (TUM), got {len(toks)} fields"
            )
        if all(t.lower() == "nan" for t in toks[1:]):
            continue  # "no pose at this time" (e.g. TUM monoVO's groundtruthSync.txt)
        v = [_number(path, number, t, f) for t, f in zip(toks, _TUM_FIELDS)]
        _check_quaternion(path, number, np.array(v[4:]))
        stamps.append(v[0])
        poses.append(np.array(v[1:]))
    if not stamps:
        raise InputError(f"ground-truth file {path} holds no poses (every pose is nan)")
    return _sorted(stamps, poses)


def _check_transform(T: np.ndarray, source: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{source}: T_BS must be a finite 4x4 matrix")
    return T


def body_to_camera(poses: np.ndarray, T_BS: np.ndarray) -> np.ndarray:
    """Body poses ``(N, 7)`` (tx ty tz qx qy qz qw, body-to-world) moved to the sensor (camera)
    with ``T_BS`` (sensor-to-body 4x4): ``T_WC = T_WB @ T_BS``. Quaternions come out with w >= 0."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
    if poses.shape[0] == 0:
        return poses.copy()
    R_wb = quat_to_rot(poses[:, 3:7])
    R_bs = np.asarray(T_BS[:3, :3], np.float64)
    t_bs = np.asarray(T_BS[:3, 3], np.float64)
    R_wc = R_wb @ R_bs
    t_wc = np.einsum("nij,j->ni", R_wb, t_bs) + poses[:, :3]
    return np.concatenate([t_wc, rot_to_quat(R_wc)], axis=1)


def read_euroc(path: str | os.PathLike,
               T_BS: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A EuRoC ground-truth CSV as **camera** poses: ``(stamps in s, poses (N, 7))`` sorted.

    The CSV holds body poses (position, then the quaternion w, x, y, z); each is moved to the
    camera with ``T_BS`` (identity if None). Timestamps are integer nanoseconds.
    """
    path = Path(path)
    T = np.eye(4) if T_BS is None else _check_transform(T_BS, str(path))
    stamps, poses = [], []
    for number, line in _data_lines(path):
        toks = [t.strip() for t in line.split(",")]
        if len(toks) < 8:
            raise InputError(
                f"{path} line {number}: expected '{_EUROC_WHAT}' (EuRoC CSV), "
                f"got {len(toks)} fields"
            )
        stamps.append(_nanoseconds(path, number, toks[0]))
        v = [_number(path, number, t, f) for t, f in zip(toks[1:8], _EUROC_FIELDS[1:])]
        q_wxyz = np.array(v[3:7])
        _check_quaternion(path, number, q_wxyz)
        poses.append(np.array([v[0], v[1], v[2], q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]]))
    t, body = _sorted(stamps, poses)
    return t, body_to_camera(body, T)


def _nanoseconds(path: Path, number: int, token: str, field: str = "timestamp") -> float:
    """An integer nanosecond stamp as float64 seconds (one correctly rounded division)."""
    try:
        ns = int(token)
    except ValueError:
        raise InputError(
            f"{path} line {number}: field {field} is not an integer number of nanoseconds: "
            f"{token!r}"
        ) from None
    return ns / 1_000_000_000


def read_kitti(path: str | os.PathLike, image_stamps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A KITTI pose file: one 3x4 camera-to-world row per image; line ``k`` gets
    ``image_stamps[k]``. The line count must equal the number of images."""
    path = Path(path)
    image_stamps = np.asarray(image_stamps, dtype=np.float64).reshape(-1)
    lines = _data_lines(path)
    if len(lines) != image_stamps.size:
        raise InputError(
            f"{path}: a KITTI pose file has one line per image, but it has {len(lines)} pose lines "
            f"and the sequence {image_stamps.size} images"
        )
    poses = []
    for number, line in lines:
        toks = line.split()
        if len(toks) != 12:
            raise InputError(
                f"{path} line {number}: expected 12 numbers '{_KITTI_WHAT}' (KITTI), "
                f"got {len(toks)} fields"
            )
        m = np.array([_number(path, number, t, f)
                      for t, f in zip(toks, _KITTI_FIELDS)]).reshape(3, 4)
        R = m[:, :3]
        err = float(np.abs(R.T @ R - np.eye(3)).max())
        if err > ROTATION_TOL or np.linalg.det(R) <= 0:
            raise InputError(
                f"{path} line {number}: the 3x3 block is not a rotation (|R^T R - I| = {err:.3g}, "
                f"det = {np.linalg.det(R):.6g})"
            )
        poses.append(np.concatenate([m[:, 3], rot_to_quat(R)]))
    return image_stamps.copy(), np.array(poses, dtype=np.float64).reshape(-1, 7)


def read_groundtruth(
    path: str | os.PathLike,
    image_stamps: np.ndarray | None = None,
    T_BS: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, str]:
    """Read a ground-truth file of any form: ``(stamps, camera poses (N, 7), form)``.

    ``image_stamps``: the sequence's timestamps, one per image (needed by the KITTI form);
    ``T_BS``: the camera's sensor-to-body transform (used by the EuRoC form; identity if None).
    """
    form = detect_form(path)
    if form == "tum":
        return (*read_tum(path), form)
    if form == "euroc":
        return (*read_euroc(path, T_BS), form)
    if image_stamps is None:
        raise InputError(f"{path}: a KITTI pose file needs the sequence's image timestamps")
    return (*read_kitti(path, image_stamps), form)


class GroundTruth:
    """Parsed ground truth of a sequence: camera poses by time, and the per-stamp lookup."""

    def __init__(self, stamps: np.ndarray, poses: np.ndarray, source: str, form: str) -> None:
        self.stamps = np.asarray(stamps, dtype=np.float64)
        self.poses = np.asarray(poses, dtype=np.float64).reshape(-1, 7)
        self.source = str(source)
        self.form = form

    @classmethod
    def from_file(cls, path: str | os.PathLike, image_stamps: np.ndarray | None = None,
                  T_BS: np.ndarray | None = None) -> "GroundTruth":
        stamps, poses, form = read_groundtruth(path, image_stamps, T_BS)
        return cls(stamps, poses, str(path), form)

    def lookup(self, stamps: np.ndarray, max_dt: float = MAX_DT) -> np.ndarray:
        """The pose associated with each stamp ``(N, 7)``; NaN rows where none is within
        ``max_dt``."""
        return poses_at(stamps, self.stamps, self.poses, max_dt)


class WithGroundTruth:
    """A reader whose ground truth is replaced by a file (``groundtruth=`` for readers that do not
    take the argument themselves, e.g. TUM RGB-D). Everything else is the wrapped reader's."""

    def __init__(self, reader, path: str | os.PathLike) -> None:
        self._reader = reader
        self._gt = GroundTruth.from_file(path, image_stamps=reader.timestamps,
                                         T_BS=getattr(reader, "T_BS", None))

    def __getattr__(self, name):
        if name.startswith("__") or name == "_reader":  # copy/pickle probe before __init__
            raise AttributeError(name)
        return getattr(self._reader, name)

    def __len__(self) -> int:
        return len(self._reader)

    def __getitem__(self, i: int):
        return self._reader[i]

    def __iter__(self):
        return iter(self._reader)

    @property
    def has_groundtruth(self) -> bool:
        return True

    @property
    def groundtruth_source(self) -> str:
        """The file the ground truth comes from."""
        return self._gt.source

    def groundtruth(self) -> tuple[np.ndarray, np.ndarray]:
        return self._gt.stamps.copy(), self._gt.poses.copy()

    def groundtruth_for(self, stamps: np.ndarray, max_dt: float = MAX_DT) -> np.ndarray:
        return self._gt.lookup(stamps, max_dt)
