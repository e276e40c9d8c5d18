"""Outputs of the mapping modes: keyframe depth maps, their evaluation, statistics and plots.

Files (all written through host/io.py, i.e. atomically):

* ``keyframes.txt``: one line per keyframe, ``id timestamp tx ty tz qx qy qz qw`` (camera-to-world;
  for a Sim(3) keyframe pose the translation is the scaled one);
* ``keyframes/<id>_idepth.npy`` / ``<id>_var.npy``: float32, image size, NaN where the keyframe has
  no estimate (the smoothed inverse depth and its variance that tracking uses, LSD-SLAM's setDepth);
* ``keyframes/<id>_idepth.png``: the inverse depth colour-coded (near = red, far = blue) over the
  grey keyframe image;
* ``scan_heatmap.png``: how often each keyframe pixel needed an epipolar scan over the run
  (thesis Fig. 5.10), accumulated on the device.

Depth evaluation against a depth image: share of pixels with an estimate, and the median and
90th percentile of |rho - rho_gt| / rho_gt over pixels that have both.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .io import save_npy, write_image, write_text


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


def colourise(idepth: np.ndarray, image: np.ndarray) -> np.ndarray:
    """BGR image: grey keyframe with valid inverse depths colour-coded by a jet map."""
    grey = np.clip(np.asarray(image, np.float32), 0, 255).astype(np.uint8)
    out = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    has = np.isfinite(idepth)
    if np.any(has):
        v = idepth[has]
        lo, hi = np.percentile(v, 2), np.percentile(v, 98)
        t = np.clip((idepth - lo) / max(hi - lo, 1e-9), 0, 1)
        t = np.where(has, t, 0)
        jet = cv2.applyColorMap((t * 255).astype(np.uint8), cv2.COLORMAP_JET)
        out[has] = jet[has]
    return out


def heatmap_image(counts: np.ndarray) -> np.ndarray:
    """Scan counts per pixel as a colour image with a scale bar (log-ish normalisation)."""
    c = np.asarray(counts, np.float64)
    top = max(float(c.max()), 1.0)
    t = np.sqrt(c / top)
    img = cv2.applyColorMap((t * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    h, w = c.shape
    bar = np.zeros((28, w, 3), np.uint8)
    ramp = cv2.applyColorMap(np.tile(np.linspace(0, 255, w).astype(np.uint8), (12, 1)), cv2.COLORMAP_INFERNO)
    bar[2:14] = ramp
    cv2.putText(bar, "0", (2, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    label = f"{int(top)} scans"
    cv2.putText(bar, label, (w - 8 * len(label), 26), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    return np.vstack([img, bar])


def write_keyframe(folder: Path, kf_id: int, idepth: np.ndarray, var: np.ndarray,
                   image: np.ndarray) -> None:
    folder = Path(folder)
    save_npy(folder / f"{kf_id}_idepth.npy", np.asarray(idepth, np.float32))
    save_npy(folder / f"{kf_id}_var.npy", np.asarray(var, np.float32))
    write_image(folder / f"{kf_id}_idepth.png", colourise(idepth, image))


def write_keyframe_list(path: Path, rows: list[tuple[int, float, np.ndarray]]) -> None:
    """rows: (id, timestamp, pose7 = tx ty tz qx qy qz qw)."""
    lines = ["# id timestamp tx ty tz qx qy qz qw (camera-to-world)"]
    for kf_id, stamp, p in rows:
        lines.append(f"{kf_id} {stamp:.6f} " + " ".join(f"{v:.9g}" for v in p))
    write_text(path, "\n".join(lines) + "\n")
