"""Outputs of the mapping modes: keyframe depth maps, their evaluation, statistics and plots.

Files (all written through host/io.py, i.e. atomically):

* ``keyframes.txt``: one line per keyframe, ``id timestamp tx ty tz qx qy qz qw`` (camera-to-world;
  for a Sim(3) keyframe pose the translation is the scaled one);
* ``keyframes/<id>_idepth.npy`` / ``<id>_var.npy``: float32, image size, NaN where the keyframe has
  no estimate (the smoothed inverse depth and its variance that tracking uses, LSD-SLAM's setDepth);
* ``keyframes/<id>_idepth.png``: the inverse depth colour-coded (near = red, far = blue) over the
  grey keyframe image, with a colour bar in 1/m (metric maps) or the monocular map's units; grey
  pixels have no estimate (:func:`lsdflow.plots.plot_inverse_depth`);
* ``scan_heatmap.png``: how often each keyframe pixel needed an epipolar scan over the run
  (thesis Fig. 5.10), accumulated on the device (:func:`lsdflow.plots.plot_scan_heatmap`).

Depth evaluation against a depth image: share of pixels with an estimate, and the median and
90th percentile of |rho - rho_gt| / rho_gt over pixels that have both.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .io import save_npy, write_text


def depth_error_stats(idepth: np.ndarray, depth_gt: np.ndarray | None, scale: float = 1.0) -> dict:
    """Coverage and relative inverse-depth error of one estimate (NaN = no estimate).

    ``scale`` multiplies the estimate first (1 for metric maps; the alignment for monocular ones).
    """
    est = np.asarray(idepth, np.float64) * scale
    has = np.isfinite(est)
    out = {"pixels": int(est.size), "estimated": int(np.count_nonzero(has)),
           "coverage": float(np.count_nonzero(has) / est.size)}
    if depth_gt is None:
        out.update(evaluated=0, rel_err_median=None, rel_err_p90=None)
        return out
    gt = np.asarray(depth_gt, np.float64)
    ok = has & (gt > 0) & np.isfinite(gt)
    if not np.any(ok):
        out.update(evaluated=0, rel_err_median=None, rel_err_p90=None)
        return out
    rho_gt = 1.0 / gt[ok]
    rel = np.abs(est[ok] - rho_gt) / rho_gt
    out.update(evaluated=int(ok.sum()), rel_err_median=float(np.median(rel)),
               rel_err_p90=float(np.percentile(rel, 90)),
               share_within_10pct=float(np.mean(rel < 0.1)))
    return out


def write_keyframe(folder: Path, kf_id: int, idepth: np.ndarray, var: np.ndarray,
                   image: np.ndarray, metric: bool = False) -> None:
    """The keyframe's ``.npy`` files and its inverse-depth plot (:func:`lsdflow.plots.
    plot_inverse_depth`: colour bar in 1/m when ``metric``, else in the monocular map's units)."""
    from .plots import plot_inverse_depth

    folder = Path(folder)
    save_npy(folder / f"{kf_id}_idepth.npy", np.asarray(idepth, np.float32))
    save_npy(folder / f"{kf_id}_var.npy", np.asarray(var, np.float32))
    plot_inverse_depth(folder / f"{kf_id}_idepth.png", idepth, image, metric,
                       f"keyframe {kf_id}: inverse depth" + ("" if metric else " (monocular scale)"))


def write_keyframe_list(path: Path, rows: list[tuple[int, float, np.ndarray]]) -> None:
    """rows: (id, timestamp, pose7 = tx ty tz qx qy qz qw)."""
    lines = ["# id timestamp tx ty tz qx qy qz qw (camera-to-world)"]
    for kf_id, stamp, p in rows:
        lines.append(f"{kf_id} {stamp:.6f} " + " ".join(f"{v:.9g}" for v in p))
    write_text(path, "\n".join(lines) + "\n")
