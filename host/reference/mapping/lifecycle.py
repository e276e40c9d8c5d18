"""Reference of kernels/mapping/lifecycle.cl: keyframe initialisation, propagation, scaling.

Same names, same float32 operations in the same order as the kernels (their head comment states
the formulas). Records are (H, W) MAP_RECORD arrays.

Propagation is a scatter whose collisions are resolved in row-major scan order. The per-source
prediction (projection, bounds, photometric / tracking-flag test, predicted variance) does not
depend on the order and is vectorised; the scatter itself runs in scan order over the surviving
sources, as a Python loop over float32 scalars only where two or more sources share a target
(a target hit once is simply written).
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping.types import MAP_RECORD

f32 = np.float32
U32 = np.uint32


def map_hash(seed: int, idx: np.ndarray) -> np.ndarray:
    """The kernel's 32-bit counter hash of (seed, idx), uint32 wrap-around."""
    h = (np.asarray(idx, U32) * U32(0x9E3779B1)) ^ U32(seed & 0xFFFFFFFF)
    h ^= h >> U32(16)
    h *= U32(0x85EBCA6B)
    h ^= h >> U32(13)
    h *= U32(0xC2B2AE35)
    h ^= h >> U32(16)
    return h


def _init(mask: np.ndarray, idepth: np.ndarray, var: float) -> np.ndarray:
    rec = np.zeros(mask.shape, MAP_RECORD)
    rec["valid"] = mask
    rec["validity"] = np.where(mask, 20, 0)
    for f in ("idepth", "sidepth"):
        rec[f] = np.where(mask, idepth, f32(0))
    for f in ("var", "svar"):
        rec[f] = np.where(mask, f32(var), f32(0))
    return rec


def map_init_random(maxgrad: np.ndarray, seed: int) -> np.ndarray:
    """(H, W) maxGradients -> records: random idepth on [0.5, 1.5] (steps of 1e-5) where
    1 <= x <= w-2, 1 <= y <= h-2 and maxgrad > 5; all-zero elsewhere (facts 8.7)."""
    h, w = maxgrad.shape
    y, x = np.mgrid[0:h, 0:w]
    mask = ((x >= 1) & (x <= w - 2) & (y >= 1) & (y <= h - 2)
            & (np.asarray(maxgrad, f32) > f32(C.MIN_USE_GRAD)))
    idx = (y.astype(U32) * U32(w) + x.astype(U32))
    idepth = f32(0.5) + (map_hash(seed, idx) % U32(100001)).astype(f32) / f32(100000)
    return _init(mask, idepth, C.VAR_RANDOM_INIT_INITIAL)


def map_init_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) metric depth -> records: idepth 1/depth, var 1e-4 where depth > 0 and finite."""
    depth = np.asarray(depth, f32)
    mask = (depth > 0) & np.isfinite(depth)
    with np.errstate(divide="ignore", invalid="ignore"):
        idepth = f32(1) / depth
    return _init(mask, idepth, C.VAR_GT_INIT_INITIAL)


def interp(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """LSD-SLAM bilinear interpolation (map_interp in kernels/mapping/common.h), vectorised."""
    img = np.asarray(img, f32)
    ix, iy = x.astype(np.int32), y.astype(np.int32)
    dx, dy = x - ix.astype(f32), y - iy.astype(f32)
    dxdy = dx * dy
    p00, p01 = img[iy, ix], img[iy, ix + 1]
    p10, p11 = img[iy + 1, ix], img[iy + 1, ix + 1]
    return (dxdy * p11 + (dy - dxdy) * p10) + (dx - dxdy) * p01 + (((f32(1) - dx) - dy) + dxdy) * p00


def propagation_predictions(records: np.ndarray, old_image: np.ndarray, new_image: np.ndarray,
                            new_maxgrad: np.ndarray, u, tracking_flags: np.ndarray | None,
                            counts: dict | None = None):
    """Per surviving source, in scan order: (source index, target index, nid, nv, validity).

    ``counts`` (optional) receives the number of valid sources and of those dropped outside the
    image ("out_of_bounds") and by the flag or photometric test ("rejected")."""
    h, w = records.shape
    flat = records.reshape(-1)
    src = np.flatnonzero(flat["valid"] != 0)
    y, x = (src // w).astype(np.int32), (src % w).astype(np.int32)
    rec = flat[src]
    d, var = rec["sidepth"], rec["var"]
    def g(name: str) -> np.float32:  # a float32 field of the update
        return f32(u[name])

    with np.errstate(all="ignore"):
        q0 = g("fxi") * x.astype(f32) + g("cxi")
        q1 = g("fyi") * y.astype(f32) + g("cyi")
        p = [((g(f"r{i}0") * q0 + g(f"r{i}1") * q1) + g(f"r{i}2")) / d + g(f"t{i}") for i in range(3)]
        nid = f32(1) / p[2]
        un = (p[0] * nid) * g("fx") + g("cx")
        vn = (p[1] * nid) * g("fy") + g("cy")
        lo, hi = f32(C.PROPAGATE_BORDER_LO), f32(C.PROPAGATE_BORDER_HI)
        keep = (un > lo) & (vn > lo) & (un < f32(w) - hi) & (vn < f32(h) - hi)
    if counts is not None:
        counts["sources"] = counts.get("sources", 0) + len(src)
        counts["out_of_bounds"] = counts.get("out_of_bounds", 0) + int(np.count_nonzero(~keep))
    src, x, y, rec, d, var, nid, un, vn = (a[keep] for a in (src, x, y, rec, d, var, nid, un, vn))
    n = (un + f32(0.5)).astype(np.int32) + (vn + f32(0.5)).astype(np.int32) * w
    grad = np.asarray(new_maxgrad, f32).reshape(-1)[n]
    min_grad = f32(C.MIN_USE_GRAD)
    if tracking_flags is not None:
        flags = np.asarray(tracking_flags).reshape(-1)
        keep = (flags[(x >> 1) + (w >> 1) * (y >> 1)] != 0) & ~(grad < min_grad)
    else:
        with np.errstate(all="ignore"):
            r = interp(new_image, un, vn) - np.asarray(old_image, f32).reshape(-1)[src]
            denom = f32(C.MAX_DIFF_CONSTANT) + f32(C.MAX_DIFF_GRAD_MULT) * grad * grad
            keep = ~(((r * r) / denom > f32(1)) | (grad < min_grad))
    if counts is not None:
        counts["rejected"] = counts.get("rejected", 0) + int(np.count_nonzero(~keep))
    with np.errstate(all="ignore"):
        r4 = nid / d
        r4 = r4 * r4
        r4 = r4 * r4
        nv = r4 * var
    return src[keep], n[keep], nid[keep], nv[keep], rec["validity"][keep]


def map_propagate(records: np.ndarray, old_image: np.ndarray, new_image: np.ndarray,
                  new_maxgrad: np.ndarray, u, tracking_flags: np.ndarray | None = None,
                  counts: dict | None = None) -> np.ndarray:
    """Old keyframe records -> new keyframe records (facts 8.3), ``u`` from
    make_update(camera, T_old_to_new). With ``tracking_flags`` ((H/2, W/2) refPixelWasGood of
    the new keyframe tracked on the old one) the flag test replaces the photometric test; the
    kernel follows ``u["use_tracking_flags"]``, so build ``u`` to agree.

    ``counts`` (optional) receives how often each path was taken: "sources", "out_of_bounds",
    "rejected" (see :func:`propagation_predictions`) and, per surviving source, "written"
    (into an invalid target), "merged", "occluded" (dropped behind a valid target) and
    "replaced" (the target it occludes is invalidated and overwritten)."""
    h, w = records.shape
    counts = {} if counts is None else counts
    src, n, nid, nv, validity = propagation_predictions(records, old_image, new_image,
                                                        new_maxgrad, u, tracking_flags, counts)
    out = np.zeros(h * w, MAP_RECORD)
    hits = np.bincount(n, minlength=h * w)
    single = hits[n] == 1
    # a target hit once: the source is written into an empty (invalid) target
    t = n[single]
    out["valid"][t] = 1
    out["validity"][t] = validity[single]
    out["idepth"][t] = nid[single]
    out["var"][t] = nv[single]
    out["sidepth"][t] = f32(-1)
    out["svar"][t] = f32(-1)
    counts["written"] = counts.get("written", 0) + int(np.count_nonzero(single))
    # targets hit several times: the collision rule, in scan order
    for k in np.flatnonzero(~single):
        path = _scatter(out, int(n[k]), nid[k], nv[k], int(validity[k]))
        counts[path] = counts.get(path, 0) + 1
    return out.reshape(h, w)


def _scatter(out: np.ndarray, n: int, nid: np.float32, nv: np.float32, validity: int) -> str:
    """One source into target n of the new records (float32 scalars, the kernel's order);
    returns the path taken."""
    t = out[n]
    t_valid = bool(t["valid"])
    t_idepth, t_var = f32(t["idepth"]), f32(t["var"])
    path = "written"
    with np.errstate(all="ignore"):
        if t_valid:
            diff = t_idepth - nid
            if diff * diff > nv + t_var:
                if nid < t_idepth:
                    return "occluded"
                t_valid = False
                path = "replaced"
        if not t_valid:
            out[n] = (1, 0, validity, 0, 0.0, nid, nv, -1.0, -1.0)
            return path
        wt = nv / (t_var + nv)
        idepth = wt * t_idepth + (f32(1) - wt) * nid
        var = f32(1) / (f32(1) / t_var + f32(1) / nv)
    out[n] = (1, 0, min(255, validity + int(t["validity"])), int(t["opcode"]), 0.0, idepth, var,
              -1.0, -1.0)
    return "merged"


def map_scale(records: np.ndarray, f: float) -> np.ndarray:
    """Valid pixels: idepth, sidepth times f; var, svar times f*f (float32)."""
    out = records.copy()
    f = f32(f)
    f2 = f * f
    valid = out["valid"] != 0
    for name, k in (("idepth", f), ("sidepth", f), ("var", f2), ("svar", f2)):
        out[name] = np.where(valid, out[name] * k, out[name])
    return out
