"""Reference of kernels/mapping/check.cl: the keypoint and gradient check (facts 7.2, 7.3).

Per pixel of the keyframe: maxgrad (the 3x3 maximum of the half-difference gradient magnitude,
as host/reference/pyramid.py computes it, 0 on the one-pixel border), the raw central
differences gx, gy (0 on the border) and the dispatch decision (MAP_ACT_*, the first rule that
applies, see the kernel's head comment). float32 throughout; decisions compare exactly as the
kernel does. Arrays are (H, W) per-pixel structs (:data:`lsdflow.mapping.types.POINT`).
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping.codes import (ACT_CREATE, ACT_INVALIDATE, ACT_PASS, ACT_SKIP_BLACKLIST,
                              ACT_SKIP_GOOD, ACT_SKIP_GRAD, ACT_SKIP_TRACKING, ACT_UPDATE)
from ...mapping.types import POINT
from ..pyramid import gradient_magnitude, max_gradient

f32 = np.float32


def central_differences(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw differences I(x+1,y) - I(x-1,y) and I(x,y+1) - I(x,y-1), 0 on the one-pixel border."""
    img = np.asarray(img, f32)
    gx = np.zeros_like(img)
    gy = np.zeros_like(img)
    gx[1:-1, 1:-1] = img[1:-1, 2:] - img[1:-1, :-2]
    gy[1:-1, 1:-1] = img[2:, 1:-1] - img[:-2, 1:-1]
    return gx, gy


def check_actions(h: np.ndarray, maxgrad: np.ndarray, u: np.void,
                  tracking_flags: np.ndarray | None) -> np.ndarray:
    """(H, W) int32 dispatch decision from the hypotheses ``h`` (POINT['map_hyp']) and maxgrad."""
    H, W = maxgrad.shape
    ys, xs = np.mgrid[0:H, 0:W]
    passed = (int(u["observe"]) == 0) | (xs < 3) | (xs >= W - 3) | (ys < 3) | (ys >= H - 3)
    valid = h["valid"] != 0
    low = maxgrad < f32(C.MIN_USE_GRAD)
    # C truncation of the float next_stereo and ref_id
    due = (h["next_stereo"].astype(f32).astype(np.int32) - np.int32(int(f32(u["ref_id"])))) >= 1
    if int(u["use_tracking_flags"]):
        if tracking_flags is None:
            raise ValueError("u.use_tracking_flags is set but no tracking_flags were given")
        bad_flag = _bad_flags(np.asarray(tracking_flags), xs, ys, passed)
    else:
        bad_flag = np.zeros((H, W), bool)
    act = np.where(valid, ACT_UPDATE, ACT_CREATE)
    act = np.where(bad_flag, ACT_SKIP_TRACKING, act)
    act = np.where(valid & (int(u["reactivated"]) == 0) & due, ACT_SKIP_GOOD, act)
    act = np.where(h["blacklisted"] < C.MIN_BLACKLIST, ACT_SKIP_BLACKLIST, act)
    act = np.where(low, ACT_SKIP_GRAD, act)
    act = np.where(valid & low, ACT_INVALIDATE, act)
    act = np.where(passed, ACT_PASS, act)
    return act.astype(np.int32)


def _bad_flags(flags: np.ndarray, xs: np.ndarray, ys: np.ndarray, passed: np.ndarray) -> np.ndarray:
    """refPixelWasGood == 0 at (x >> 1, y >> 1); looked up, as in the kernel, only where the
    pixel is not PASS (so an odd width or height never indexes past the grid)."""
    out = np.zeros(xs.shape, bool)
    sel = ~passed
    out[sel] = flags[ys[sel] >> 1, xs[sel] >> 1] == 0
    return out


def map_check(unpacked: np.ndarray, u: np.void, tracking_flags: np.ndarray | None = None
              ) -> np.ndarray:
    """(H, W) POINT['map_unpacked'] -> (H, W) POINT['map_checked'] (see the module docstring).

    ``tracking_flags``: (H/2, W/2) uint8 refPixelWasGood, needed when ``u.use_tracking_flags``.
    """
    img = unpacked["intensity"].astype(f32)
    out = np.zeros(unpacked.shape, POINT["map_checked"])
    out["h"] = unpacked["h"]
    maxgrad = max_gradient(gradient_magnitude(img))
    gx, gy = central_differences(img)
    out["maxgrad"] = maxgrad
    out["gx"] = gx
    out["gy"] = gy
    out["action"] = check_actions(unpacked["h"], maxgrad, u, tracking_flags)
    return out
