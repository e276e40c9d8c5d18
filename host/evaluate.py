"""Trajectory files and trajectory metrics (ATE, RPE), in plain NumPy.

What this module is for: reading and writing trajectories in the TUM RGB-D format, associating an
estimate with ground truth by timestamp (:func:`lsdflow.datasets.associate.associate`, the
project's one association rule), aligning the two (Umeyama, SE(3) or Sim(3)) and measuring
the absolute trajectory error (ATE) and the relative pose error (RPE). The numbers agree with
``evo`` (``evo_ape`` / ``evo_rpe``) on the same input; ``tests/test_evaluate.py`` holds the two
to each other.

Conventions
-----------
* A trajectory is ``stamps`` of shape (N,) in seconds and ``poses`` of shape (N, 7), one row
  ``tx ty tz qx qy qz qw`` per pose: camera-to-world, translation in metres, unit Hamilton
  quaternion with the scalar LAST (the TUM file order).
* TUM lines are ``timestamp tx ty tz qx qy qz qw``; ``#`` starts a comment, blank lines are
  skipped, commas and tabs count as white space.
* Alignment maps the estimate onto the ground truth: ``gt ~ s R est + t``. It is estimated on all
  associated position pairs. ``align='none'`` compares the raw positions.
* ATE: per associated pose, ``|gt_position - (s R est_position + t)|`` in metres.
* RPE: for pose pairs (i, j) of the associated sequence, with G the ground truth and P the
  estimate, ``E = (G_i^-1 G_j)^-1 (P_i^-1 P_j)``; the translation error is ``|trans(E)|`` in
  metres and the rotation error the angle of ``rot(E)`` in degrees. ``trans_rmse`` and
  ``rot_rmse`` are errors PER DELTA (per pair of poses ``delta`` apart); ``trans_rmse_per_s``
  (m/s) and ``rot_rmse_per_s`` (deg/s) are the same RMSEs divided by the mean time span of the
  pairs, i.e. errors PER SECOND. RPE is invariant to a rigid alignment, so it is computed on the
  raw estimate unless a caller applies a Sim(3) alignment first (``evaluate_trajectory`` does,
  so that a monocular estimate is compared at the right scale).
* Statistics follow evo: ``std`` is the population standard deviation (``np.std``).
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from lsdflow.errors import InputError, ParamError
from lsdflow.datasets.associate import associate
from lsdflow.io import write_text
from lsdflow.lie import quat_to_rot, rot_to_quat

ALIGN_MODES = ("se3", "sim3", "none")
DELTA_UNITS = ("frames", "seconds")

_ZERO_QUAT_NORM = 1e-6
_TUM_FIELDS = 8


# ----------------------------------------------------------------------------------------------
# Pose matrices (the quaternion conversions are lsdflow.lie's, the project's only ones)
# ----------------------------------------------------------------------------------------------

def poses_to_matrices(poses: np.ndarray) -> np.ndarray:
    """(N, 7) ``tx ty tz qx qy qz qw`` rows -> (N, 4, 4) homogeneous camera-to-world matrices."""
    poses = _check_poses(poses, "poses")
    mats = np.zeros((poses.shape[0], 4, 4))
    mats[:, :3, :3] = quat_to_rot(poses[:, 3:7])
    mats[:, :3, 3] = poses[:, :3]
    mats[:, 3, 3] = 1.0
    return mats


def matrices_to_poses(mats: np.ndarray) -> np.ndarray:
    """(N, 4, 4) rigid matrices -> (N, 7) ``tx ty tz qx qy qz qw`` rows (quaternions with w >= 0)."""
    mats = np.asarray(mats, dtype=np.float64)
    poses = np.empty((mats.shape[0], 7))
    poses[:, :3] = mats[:, :3, 3]
    poses[:, 3:7] = rot_to_quat(mats[:, :3, :3])
    return poses


def transform_trajectory(poses: np.ndarray, r: np.ndarray, t: np.ndarray, s: float = 1.0) -> np.ndarray:
    """Apply ``x -> s R x + t`` to a trajectory: positions are mapped, orientations rotated by R.

    Used to bring an estimate into the ground-truth frame with the result of :func:`umeyama`
    (e.g. to plot the aligned estimate). Returns new (N, 7) poses.
    """
    poses = _check_poses(poses, "poses")
    r = np.asarray(r, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t, dtype=np.float64).reshape(3)
    out = np.empty_like(poses)
    out[:, :3] = s * poses[:, :3] @ r.T + t
    rot = r @ quat_to_rot(poses[:, 3:7])
    out[:, 3:7] = rot_to_quat(rot)
    return out


def _rigid_inverse(mats: np.ndarray) -> np.ndarray:
    inv = np.zeros_like(mats)
    rt = np.swapaxes(mats[..., :3, :3], -1, -2)
    inv[..., :3, :3] = rt
    inv[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, mats[..., :3, 3])
    inv[..., 3, 3] = 1.0
    return inv


def _rotation_angle(rot: np.ndarray) -> np.ndarray:
    """Angle (radians, in [0, pi]) of rotation matrices (..., 3, 3), accurate also near 0 and pi."""
    sin_vec = 0.5 * np.stack(
        (rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0], rot[..., 1, 0] - rot[..., 0, 1]),
        axis=-1,
    )
    cos = 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(sin_vec, axis=-1), cos)


def _check_poses(poses: np.ndarray, name: str) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 7:
        raise ValueError(f"{name} must have shape (N, 7), got {poses.shape}")
    return poses


def _check_stamps(stamps: np.ndarray, poses: np.ndarray, name: str) -> np.ndarray:
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if stamps.shape[0] != poses.shape[0]:
        raise ValueError(f"{name}: {stamps.shape[0]} stamps but {poses.shape[0]} poses")
    return stamps


# ----------------------------------------------------------------------------------------------
# TUM trajectory files
# ----------------------------------------------------------------------------------------------

def read_tum_trajectory(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory file; return ``stamps`` (N,) and ``poses`` (N, 7).

    Quaternions are normalised (a writer's rounding leaves them slightly off unit length).
    Raises :class:`InputError` naming the file and line for a line that does not have 8 fields,
    has a non-numeric or non-finite field, or has a zero quaternion; and for a missing file or a
    file without any pose.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: trajectory file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read trajectory file ({exc})") from None

    stamps: list[float] = []
    rows: list[list[float]] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].replace(",", " ").replace("\t", " ").strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) != _TUM_FIELDS:
            raise InputError(
                f"{path}:{lineno}: expected {_TUM_FIELDS} fields "
                f"'timestamp tx ty tz qx qy qz qw', found {len(fields)}"
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_float(f))
            raise InputError(f"{path}:{lineno}: field {bad!r} is not a number") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{path}:{lineno}: non-finite value (nan or inf)")
        q = np.asarray(values[4:8])
        norm = float(np.linalg.norm(q))
        if norm < _ZERO_QUAT_NORM:
            raise InputError(f"{path}:{lineno}: zero quaternion (qx qy qz qw all ~0)")
        stamps.append(values[0])
        rows.append(values[1:4] + list(q / norm))

    if not rows:
        raise InputError(f"{path}: no poses in trajectory file")
    return np.asarray(stamps, dtype=np.float64), np.asarray(rows, dtype=np.float64)


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def write_tum_trajectory(path: str | os.PathLike, stamps: np.ndarray, poses: np.ndarray) -> None:
    """Write a TUM trajectory atomically: stamps with 6 decimals, values with 9 significant digits."""
    poses = _check_poses(poses, "poses")
    stamps = _check_stamps(stamps, poses, "write_tum_trajectory")
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for stamp, row in zip(stamps, poses):
        lines.append(f"{stamp:.6f} " + " ".join(f"{v:.9g}" for v in row))
    write_text(path, "\n".join(lines) + "\n")


# ----------------------------------------------------------------------------------------------
# Alignment (association: lsdflow.datasets.associate)
# ----------------------------------------------------------------------------------------------

def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity (Umeyama 1991): ``(R, t, s)`` minimising ``sum |dst - (s R src + t)|^2``.

    ``R`` is a proper rotation (det +1) also when the best orthogonal fit would be a reflection
    (the sign of the smallest singular direction is flipped). ``s`` is 1 when ``with_scale`` is
    false. Raises :class:`InputError` for no points, or when a scale is asked for but the source
    points all coincide.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"umeyama: src and dst must both be (N, 3), got {src.shape} and {dst.shape}")
    n = src.shape[0]
    if n == 0:
        raise InputError("umeyama: no point pairs to align")
    mean_src = src.mean(axis=0)
    mean_dst = dst.mean(axis=0)
    src_c = src - mean_src
    dst_c = dst - mean_dst
    cov = dst_c.T @ src_c / n
    u, d, vt = np.linalg.svd(cov)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    r = u @ sign @ vt
    if with_scale:
        var_src = float(np.sum(src_c * src_c) / n)
        if var_src <= 1e-24:
            raise InputError("umeyama: the estimated positions all coincide; a scale cannot be aligned")
        s = float(np.sum(d * np.diag(sign)) / var_src)
    else:
        s = 1.0
    t = mean_dst - s * r @ mean_src
    return r, t, s


def _associated(
    est_stamps: np.ndarray, est_poses: np.ndarray, gt_stamps: np.ndarray, gt_poses: np.ndarray, max_dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Associate and return (est stamps, est poses, gt poses) of the pairs, in estimate time order."""
    est_poses = _check_poses(est_poses, "est_poses")
    gt_poses = _check_poses(gt_poses, "gt_poses")
    est_stamps = _check_stamps(est_stamps, est_poses, "estimate")
    gt_stamps = _check_stamps(gt_stamps, gt_poses, "ground truth")
    pairs = associate(est_stamps, gt_stamps, max_dt)
    if pairs.shape[0] < 2:
        raise InputError(
            f"only {pairs.shape[0]} estimated pose(s) have a ground-truth pose within "
            f"{max_dt} s ({est_stamps.size} estimated, {gt_stamps.size} ground truth); need at least 2"
        )
    order = np.argsort(est_stamps[pairs[:, 0]], kind="stable")
    pairs = pairs[order]
    return est_stamps[pairs[:, 0]], est_poses[pairs[:, 0]], gt_poses[pairs[:, 1]]


def _stats(err: np.ndarray) -> dict[str, float]:
    return {
        "rmse": float(np.sqrt(np.mean(err * err))),
        "mean": float(np.mean(err)),
        "median": float(np.median(err)),
        "std": float(np.std(err)),
        "min": float(np.min(err)),
        "max": float(np.max(err)),
    }


# ----------------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------------

def ate(
    est_stamps: np.ndarray,
    est_poses: np.ndarray,
    gt_stamps: np.ndarray,
    gt_poses: np.ndarray,
    align: str = "se3",
    max_dt: float = 0.02,
) -> dict[str, Any]:
    """Absolute trajectory error of the positions, in metres.

    Returns ``rmse, mean, median, std, min, max`` (metres), ``n_pairs``, ``scale`` (1 unless
    ``align='sim3'``), ``align`` and ``alignment``: the 4x4 matrix ``[[s R, t], [0, 1]]`` (as
    nested lists) that maps estimated positions onto ground truth.
    """
    if align not in ALIGN_MODES:
        raise ParamError(f"ate: align must be one of {ALIGN_MODES}, got {align!r}")
    _, est, gt = _associated(est_stamps, est_poses, gt_stamps, gt_poses, max_dt)
    p_est, p_gt = est[:, :3], gt[:, :3]
    if align == "none":
        r, t, s = np.eye(3), np.zeros(3), 1.0
    else:
        r, t, s = umeyama(p_est, p_gt, with_scale=(align == "sim3"))
    err = np.linalg.norm(p_gt - (s * p_est @ r.T + t), axis=1)
    alignment = np.eye(4)
    alignment[:3, :3] = s * r
    alignment[:3, 3] = t
    result: dict[str, Any] = _stats(err)
    result.update(
        n_pairs=int(err.size),
        scale=float(s),
        align=align,
        alignment=[[float(v) for v in row] for row in alignment],
    )
    return result


def _pairs_frames(n: int, delta: int, all_pairs: bool) -> np.ndarray:
    if all_pairs:
        i = np.arange(n - delta)
    else:
        i = np.arange(0, n - delta, delta)
    return np.stack((i, i + delta), axis=1)


def _pairs_seconds(stamps: np.ndarray, delta: float, all_pairs: bool) -> np.ndarray:
    """Pairs (i, j), j > i the pose closest to ``t_i + delta``, accepted within half the median
    frame period (so pairs whose target lies past the end, or in a gap, are left out)."""
    n = stamps.size
    period = float(np.median(np.diff(stamps)))
    tol = 0.5 * period

    def partner(i: int) -> int | None:
        target = stamps[i] + delta
        k = int(np.searchsorted(stamps, target))
        best = None
        for j in (k - 1, k):
            if i < j < n and (best is None or abs(stamps[j] - target) < abs(stamps[best] - target)):
                best = j
        if best is None or abs(stamps[best] - target) > tol + 1e-9:
            return None
        return best

    pairs: list[tuple[int, int]] = []
    if all_pairs:
        for i in range(n - 1):
            j = partner(i)
            if j is not None:
                pairs.append((i, j))
    else:
        i = 0
        while i < n - 1:
            j = partner(i)
            if j is None:
                i += 1
                continue
            pairs.append((i, j))
            i = j
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def rpe(
    est_stamps: np.ndarray,
    est_poses: np.ndarray,
    gt_stamps: np.ndarray,
    gt_poses: np.ndarray,
    delta: float = 1,
    delta_unit: str = "frames",
    max_dt: float = 0.02,
    all_pairs: bool = True,
) -> dict[str, Any]:
    """Relative pose error over pose pairs ``delta`` apart in the associated sequence.

    ``delta_unit='frames'``: pairs (i, i + delta) of the associated poses; ``'seconds'``: j is the
    pose closest to ``t_i + delta``, accepted within half the median frame period. ``all_pairs=True`` uses every start pose i (overlapping pairs, as TUM's
    ``evaluate_rpe.py`` and ``evo_rpe --all_pairs``); ``False`` chains non-overlapping pairs
    (0, d), (d, 2d), ... as ``evo_rpe`` does by default.

    A delta longer than the associated sequence falls back to the whole sequence (``n - 1`` frames
    or its time span); a delta in seconds shorter than one median frame period is raised to one
    period. The delta actually used is returned as ``delta_used`` (in ``delta_unit``).

    Returns ``trans_rmse, trans_mean, trans_median`` (metres PER DELTA), ``rot_rmse, rot_mean,
    rot_median`` (degrees PER DELTA), ``trans_rmse_per_s`` (m/s) and ``rot_rmse_per_s`` (deg/s):
    the RMSEs divided by ``mean_span_s``, the mean time span of the pairs; and ``n_pairs``,
    ``delta``, ``delta_used``, ``delta_unit``, ``all_pairs``.
    Raises :class:`InputError` when fewer than 2 poses associate or no pair can be formed.
    """
    if delta_unit not in DELTA_UNITS:
        raise ParamError(f"rpe: delta_unit must be one of {DELTA_UNITS}, got {delta_unit!r}")
    if not (delta > 0 and math.isfinite(delta)):
        raise ParamError(f"rpe: delta must be a finite number > 0, got {delta}")
    stamps, est, gt = _associated(est_stamps, est_poses, gt_stamps, gt_poses, max_dt)
    n = stamps.size
    if np.any(np.diff(stamps) <= 0):
        raise InputError("rpe: the associated estimate timestamps are not strictly increasing")

    delta_used: float | int
    if delta_unit == "frames":
        if delta != int(delta):
            raise ParamError(f"rpe: a delta in frames must be a whole number, got {delta}")
        delta_used = min(int(delta), n - 1)
        pairs = _pairs_frames(n, delta_used, all_pairs)
    else:
        span = float(stamps[-1] - stamps[0])
        period = float(np.median(np.diff(stamps)))
        delta_used = float(min(max(float(delta), period), span))
        pairs = _pairs_seconds(stamps, delta_used, all_pairs)
    if pairs.shape[0] == 0:
        raise InputError(
            f"rpe: no pose pair {delta_used} {delta_unit} apart in the {n} associated poses "
            "(gaps in the timestamps?)"
        )

    g = poses_to_matrices(gt)
    p = poses_to_matrices(est)
    i, j = pairs[:, 0], pairs[:, 1]
    rel_g = _rigid_inverse(g[i]) @ g[j]
    rel_p = _rigid_inverse(p[i]) @ p[j]
    e = _rigid_inverse(rel_g) @ rel_p
    trans_err = np.linalg.norm(e[:, :3, 3], axis=1)
    rot_err = np.degrees(_rotation_angle(e[:, :3, :3]))
    mean_span = float(np.mean(stamps[j] - stamps[i]))

    trans = _stats(trans_err)
    rot = _stats(rot_err)
    return {
        "trans_rmse": trans["rmse"],
        "trans_mean": trans["mean"],
        "trans_median": trans["median"],
        "rot_rmse": rot["rmse"],
        "rot_mean": rot["mean"],
        "rot_median": rot["median"],
        "trans_rmse_per_s": trans["rmse"] / mean_span,
        "rot_rmse_per_s": rot["rmse"] / mean_span,
        "mean_span_s": mean_span,
        "n_pairs": int(pairs.shape[0]),
        "delta": float(delta) if delta_unit == "seconds" else int(delta),
        "delta_used": delta_used,
        "delta_unit": delta_unit,
        "all_pairs": bool(all_pairs),
    }


def evaluate_trajectory(
    est_stamps: np.ndarray,
    est_poses: np.ndarray,
    gt_stamps: np.ndarray,
    gt_poses: np.ndarray,
    align: str = "se3",
    rpe_delta_s: float = 1.0,
    max_dt: float = 0.02,
) -> dict[str, Any]:
    """ATE and RPE of an estimate against ground truth, as one flat JSON-ready dict.

    The RPE delta is given in seconds and converted to a frame delta,
    ``rpe_delta_frames = max(1, round(rpe_delta_s / median frame period of the estimate))``, so
    that the numbers match evo's frame-delta RPE (``evo_rpe --delta N --delta_unit f
    --all_pairs``). RPE is computed on the estimate after the ATE alignment, so with
    ``align='sim3'`` it is at ground-truth scale (a rigid alignment does not change RPE).

    Keys: ``n_est``, ``n_gt_matched``; ``ate_rmse, ate_mean, ate_median, ate_std, ate_min,
    ate_max`` (m), ``ate_scale``, ``ate_alignment`` (4x4 nested lists); ``rpe_delta_s``,
    ``rpe_delta_frames`` (requested), ``rpe_delta_frames_used``, ``rpe_n_pairs``,
    ``rpe_trans_rmse, rpe_trans_mean, rpe_trans_median`` (m per delta), ``rpe_rot_rmse,
    rpe_rot_mean, rpe_rot_median`` (deg per delta), ``rpe_trans_rmse_per_s`` (m/s),
    ``rpe_rot_rmse_per_s`` (deg/s), ``rpe_mean_span_s``. Every value is a Python int or float
    (or the nested list of floats).
    """
    est_poses = _check_poses(est_poses, "est_poses")
    est_stamps = _check_stamps(est_stamps, est_poses, "estimate")
    if not (rpe_delta_s > 0 and math.isfinite(rpe_delta_s)):
        raise ParamError(f"evaluate_trajectory: rpe_delta_s must be a finite number > 0, got {rpe_delta_s}")
    a = ate(est_stamps, est_poses, gt_stamps, gt_poses, align=align, max_dt=max_dt)

    sorted_stamps = np.sort(est_stamps)
    period = float(np.median(np.diff(sorted_stamps))) if sorted_stamps.size > 1 else 0.0
    if not period > 0:
        raise InputError("evaluate_trajectory: the estimate timestamps do not increase (median frame period 0)")
    delta_frames = max(1, int(round(rpe_delta_s / period)))

    m = np.asarray(a["alignment"])
    scale = a["scale"]
    aligned = transform_trajectory(est_poses, m[:3, :3] / scale, m[:3, 3], scale)
    r = rpe(est_stamps, aligned, gt_stamps, gt_poses, delta=delta_frames, delta_unit="frames", max_dt=max_dt)

    out: dict[str, Any] = {"n_est": int(est_stamps.size), "n_gt_matched": a["n_pairs"]}
    for key in ("rmse", "mean", "median", "std", "min", "max", "scale", "alignment"):
        out[f"ate_{key}"] = a[key]
    out["rpe_delta_s"] = float(rpe_delta_s)
    out["rpe_delta_frames"] = delta_frames
    out["rpe_delta_frames_used"] = int(r["delta_used"])
    for key in (
        "n_pairs", "trans_rmse", "trans_mean", "trans_median", "rot_rmse", "rot_mean", "rot_median",
        "trans_rmse_per_s", "rot_rmse_per_s", "mean_span_s",
    ):
        out[f"rpe_{key}"] = r[key]
    return out
