"""Reference of kernels/mapping/epipolar.cl: epipolar line, search segment and 5-point samples.

Vectorised over all pixels of the keyframe, float32, every operation in the kernel's order (see
the kernel's head comment and the design, section 3.3), so codes and jobs agree exactly.

:func:`map_epipolar` is the stage (epl blocks and jobs); :func:`map_epipolar_trace` also returns
*why* each pixel ended as it did (:data:`TRACE`: the failing test, and for scans whether the
segment was cropped, padded or slid), which the tests use to show that every branch is hit.
:func:`interp_cache` is map_interp_cache (kernels/mapping/common.h) for float or Q8.8 caches.
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping.codes import (ACT_CREATE, ACT_UPDATE, CODE_ARITH, CODE_EPL, CODE_NONE,
                              CODE_OOB, CODE_SCAN, MAX_STEPS)
from ...mapping.types import MAP_JOB, POINT

f32 = np.float32

#: the largest inverse depth searched, 1 / MIN_DEPTH = 20 (the kernel's LSD_MAX_IDEPTH_SEARCH)
MAX_IDEPTH = f32(C.MAX_IDEPTH_SEARCH)

# --- causes (the trace) ------------------------------------------------------------------------
CAUSE_NONE = 0            #: no stereo attempted (CODE_NONE)
CAUSE_SCAN = 1            #: a job was emitted (CODE_SCAN)
EPL_NAN = 10              #: epipolar direction NaN
EPL_SHORT = 11            #: |e|^2 < 1 (pixel at the epipole)
EPL_GRAD = 12             #: (g.e)^2 / |e|^2 < 4
EPL_ANGLE = 13            #: ... / |g|^2 < 0.09
OOB_SAMPLES = 20          #: a keyframe sample point x +- 2 lambda e out of (0, w-2) x (0, h-2)
OOB_LAMBDA = 21           #: lambda not in (0.7, 1.4)
OOB_FAR_BEHIND = 22       #: pFar_z < 0.001
OOB_MAX_LT_MIN = 23       #: max idepth < min idepth
OOB_FAR_BORDER = 24       #: pFar not inside the 7-px box
OOB_CLOSE_OUT = 25        #: pClose still outside after sliding
OOB_CLOSE_SHORT = 26      #: pClose slid, new length < 8
ARITH_NAN = 30            #: pFarX + pCloseX is NaN
ARITH_LENGTH = 31         #: L not > 0 (0 or NaN) or infinite
ARITH_STEPS = 32          #: more than MAX_STEPS scan steps

CAUSE_CODE = {CAUSE_NONE: CODE_NONE, CAUSE_SCAN: CODE_SCAN, EPL_NAN: CODE_EPL, EPL_SHORT: CODE_EPL,
              EPL_GRAD: CODE_EPL, EPL_ANGLE: CODE_EPL, OOB_SAMPLES: CODE_OOB, OOB_LAMBDA: CODE_OOB,
              OOB_FAR_BEHIND: CODE_OOB, OOB_MAX_LT_MIN: CODE_OOB, OOB_FAR_BORDER: CODE_OOB,
              OOB_CLOSE_OUT: CODE_OOB, OOB_CLOSE_SHORT: CODE_OOB, ARITH_NAN: CODE_ARITH,
              ARITH_LENGTH: CODE_ARITH, ARITH_STEPS: CODE_ARITH}

#: per pixel: the cause, and for every pixel that got that far: L > 30 (cropped), L < 3 (padded),
#: pClose outside the box before sliding (slid), pClose_z < 0.001 (near end moved in front)
TRACE = np.dtype([("cause", "i4"), ("cropped", "?"), ("padded", "?"), ("slid", "?"),
                  ("close_moved", "?")])

_U_FLOATS = ("fx fy cx cy fxi fyi cxi cyi kr00 kr01 kr02 kr10 kr11 kr12 kr20 kr21 kr22 "
             "kt0 kt1 kt2 c0 c1 c2 aff_a aff_b").split()


def interp_cache(cache: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """map_interp_cache at float32 positions (x, y >= 0, (x+1, y+1) inside): the LSD-SLAM
    bilinear formula on a float32 cache, or the Q8.8 fixed-point one on a uint16 cache."""
    x = np.asarray(x, f32)
    y = np.asarray(y, f32)
    ix = x.astype(np.int64)  # C truncation (x >= 0)
    iy = y.astype(np.int64)
    dx = (x - ix.astype(f32)).astype(f32)
    dy = (y - iy.astype(f32)).astype(f32)
    p00, p01 = cache[iy, ix], cache[iy, ix + 1]
    p10, p11 = cache[iy + 1, ix], cache[iy + 1, ix + 1]
    if cache.dtype == np.uint16:
        ax = (dx * f32(256)).astype(np.int64)
        ay = (dy * f32(256)).astype(np.int64)
        h0 = (256 - ax) * p00.astype(np.int64) + ax * p01.astype(np.int64)
        h1 = (256 - ax) * p10.astype(np.int64) + ax * p11.astype(np.int64)
        return (((256 - ay).astype(f32) * h0.astype(f32) + ay.astype(f32) * h1.astype(f32))
                * f32(1.0 / 16777216.0))
    if cache.dtype != np.float32:
        raise TypeError(f"cache must be float32 or uint16 (Q8.8), got {cache.dtype}")
    dxdy = dx * dy
    return (dxdy * p11 + (dy - dxdy) * p10 + (dx - dxdy) * p01
            + (((f32(1) - dx) - dy) + dxdy) * p00)


def map_epipolar(checked: np.ndarray, u: np.void, kf_cache: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) POINT['map_checked'] -> ((H, W) POINT['map_epl'], (J,) MAP_JOB in row-major pixel
    order of the CODE_SCAN pixels, without the end job). ``kf_cache``: (H, W) float32 or Q8.8."""
    epl, jobs, _ = map_epipolar_trace(checked, u, kf_cache)
    return epl, jobs


def map_epipolar_trace(checked: np.ndarray, u: np.void, kf_cache: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`map_epipolar` plus the (H, W) :data:`TRACE` of every pixel."""
    H, W = checked.shape
    with np.errstate(all="ignore"):
        return _epipolar(checked.reshape(-1), u, np.asarray(kf_cache), H, W)


def _epipolar(c: np.ndarray, u: np.void, cache: np.ndarray, H: int, W: int):
    p = {name: f32(u[name]) for name in _U_FLOATS}
    ys, xs = np.divmod(np.arange(H * W), W)
    xf, yf = xs.astype(f32), ys.astype(f32)
    act = c["action"]
    pending = (act == ACT_CREATE) | (act == ACT_UPDATE)
    cause = np.where(pending, CAUSE_SCAN, CAUSE_NONE).astype(np.int32)
    trace = np.zeros(H * W, TRACE)

    def fail(cond: np.ndarray, why: int) -> None:
        f = pending & cond
        cause[f] = why
        pending[f] = False

    gx, gy = c["gx"].astype(f32), c["gy"].astype(f32)
    # 1. makeAndCheckEPL
    epx = -p["fx"] * p["c0"] + p["c2"] * (xf - p["cx"])
    epy = -p["fy"] * p["c1"] + p["c2"] * (yf - p["cy"])
    fail(np.isnan(epx + epy), EPL_NAN)
    lsq = epx * epx + epy * epy
    fail(lsq < f32(C.MIN_EPL_LENGTH_SQUARED), EPL_SHORT)
    g = gx * epx + gy * epy
    g = g * g / lsq
    fail(g < f32(C.MIN_EPL_GRAD_SQUARED), EPL_GRAD)
    fail(g / (gx * gx + gy * gy) < f32(C.MIN_EPL_ANGLE_SQUARED), EPL_ANGLE)
    fac = f32(C.GRADIENT_SAMPLE_DIST) / np.sqrt(lsq)
    epx = epx * fac
    epy = epy * fac

    # 2. inverse-depth interval
    create = act == ACT_CREATE
    sidepth = c["h"]["sidepth"].astype(f32)
    sv = np.sqrt(c["h"]["svar"].astype(f32))
    mn = sidepth - sv * f32(C.STEREO_EPL_VAR_FAC)
    mx = sidepth + sv * f32(C.STEREO_EPL_VAR_FAC)
    mn = np.where(mn < 0, f32(0), mn)
    mx = np.where(mx > MAX_IDEPTH, MAX_IDEPTH, mx)
    mn = np.where(create, f32(0), mn)
    mx = np.where(create, MAX_IDEPTH, mx)
    prior = np.where(create, f32(1), sidepth)

    # 3. point at infinity, rescale factor
    q0 = p["fxi"] * xf + p["cxi"]
    q1 = p["fyi"] * yf + p["cyi"]
    one = f32(1)
    pinf0 = (p["kr00"] * q0 + p["kr01"] * q1) + p["kr02"] * one
    pinf1 = (p["kr10"] * q0 + p["kr11"] * q1) + p["kr12"] * one
    pinf2 = (p["kr20"] * q0 + p["kr21"] * q1) + p["kr22"] * one
    lam = (pinf2 / prior + p["kt2"]) * prior

    # 4. keyframe sample points in bounds, rescale factor in range
    ex2, ey2 = f32(2) * epx, f32(2) * epy
    first_x, first_y = xf - ex2 * lam, yf - ey2 * lam
    last_x, last_y = xf + ex2 * lam, yf + ey2 * lam
    wb, hb = f32(W - 2), f32(H - 2)
    fail((first_x <= 0) | (first_x >= wb) | (first_y <= 0) | (first_y >= hb)
         | (last_x <= 0) | (last_x >= wb) | (last_y <= 0) | (last_y >= hb), OOB_SAMPLES)
    fail(~((lam > f32(C.MIN_EPL_LAMBDA)) & (lam < f32(C.MAX_EPL_LAMBDA))), OOB_LAMBDA)

    # 5. keyframe samples K_-2 .. K_+2
    ex1, ey1 = epx * lam, epy * lam
    positions = [(first_x, first_y), (xf - ex1, yf - ey1), (xf, yf), (xf + ex1, yf + ey1),
                 (last_x, last_y)]
    k = np.zeros((5, H * W), f32)
    s = pending.copy()
    for m, (px, py) in enumerate(positions):
        k[m, s] = interp_cache(cache, px[s], py[s])
    km2, km1, k0, kp1, kp2 = k

    # 6. near and far end
    pc2 = pinf2 + p["kt2"] * mx
    moved = pc2 < f32(C.MIN_EPL_POINT_DEPTH)
    mx = np.where(moved, (f32(C.MIN_EPL_POINT_DEPTH) - pinf2) / p["kt2"], mx)
    trace["close_moved"] = moved
    pc0 = pinf0 + p["kt0"] * mx
    pc1 = pinf1 + p["kt1"] * mx
    pc2 = pinf2 + p["kt2"] * mx
    pcx, pcy = pc0 / pc2, pc1 / pc2
    pf0 = pinf0 + p["kt0"] * mn
    pf1 = pinf1 + p["kt1"] * mn
    pf2 = pinf2 + p["kt2"] * mn
    fail(pf2 < f32(C.MIN_EPL_POINT_DEPTH), OOB_FAR_BEHIND)
    fail(mx < mn, OOB_MAX_LT_MIN)
    pfx, pfy = pf0 / pf2, pf1 / pf2
    fail(np.isnan(pfx + pcx), ARITH_NAN)

    # 7. length, crop, unit step, extension, padding
    incx, incy = pcx - pfx, pcy - pfy
    length = np.sqrt(incx * incx + incy * incy)
    fail(~(length > 0) | np.isinf(length), ARITH_LENGTH)
    crop = length > f32(C.MAX_EPL_LENGTH_CROP)
    trace["cropped"] = crop
    pcx = np.where(crop, pfx + incx * f32(C.MAX_EPL_LENGTH_CROP) / length, pcx)
    pcy = np.where(crop, pfy + incy * f32(C.MAX_EPL_LENGTH_CROP) / length, pcy)
    step = f32(C.GRADIENT_SAMPLE_DIST) / length
    incx, incy = incx * step, incy * step
    pfx, pfy = pfx - incx, pfy - incy
    pcx, pcy = pcx + incx, pcy + incy
    short = length < f32(C.MIN_EPL_LENGTH_CROP)
    trace["padded"] = short
    pad = (f32(C.MIN_EPL_LENGTH_CROP) - length) / f32(2)
    pfx = np.where(short, pfx - incx * pad, pfx)
    pfy = np.where(short, pfy - incy * pad, pfy)
    pcx = np.where(short, pcx + incx * pad, pcx)
    pcy = np.where(short, pcy + incy * pad, pcy)

    # 8. the 7-px box; the near end slides back onto it
    border = C.SAMPLE_POINT_TO_BORDER
    lo, hx, hy = f32(border), f32(W - border), f32(H - border)

    def outside(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x <= lo) | (x >= hx) | (y <= lo) | (y >= hy)

    fail(outside(pfx, pfy), OOB_FAR_BORDER)
    close_out = outside(pcx, pcy)
    trace["slid"] = close_out
    xlo, xhi = pcx <= lo, pcx >= hx
    tx = np.where(xlo, (lo - pcx) / incx, (hx - pcx) / incx)
    slide = xlo | xhi
    pcx, pcy = np.where(slide, pcx + tx * incx, pcx), np.where(slide, pcy + tx * incy, pcy)
    ylo, yhi = pcy <= lo, pcy >= hy
    ty = np.where(ylo, (lo - pcy) / incy, (hy - pcy) / incy)
    slide = ylo | yhi
    pcx, pcy = np.where(slide, pcx + ty * incx, pcx), np.where(slide, pcy + ty * incy, pcy)
    fx, fy = pcx - pfx, pcy - pfy
    new_length = np.sqrt(fx * fx + fy * fy)
    still_out = outside(pcx, pcy)
    fail(close_out & still_out, OOB_CLOSE_OUT)
    fail(close_out & (new_length < f32(C.MIN_EPL_LENGTH_CLIPPED)), OOB_CLOSE_SHORT)

    # 9. scan length (positions computed, not accumulated)
    neg_x, neg_y = incx < 0, incy < 0
    alive = pending.copy()
    n = np.ones(H * W, np.int32)
    for i in range(1, MAX_STEPS + 1):
        fi = f32(i)
        cx, cy = pfx + fi * incx, pfy + fi * incy
        alive &= (neg_x == (cx > pcx)) & (neg_y == (cy > pcy))
        n += alive
    fail(n > MAX_STEPS, ARITH_STEPS)

    # 10. squared keyframe gradient along the line
    grad = (kp2 - kp1) * (kp2 - kp1)
    grad = grad + (kp1 - k0) * (kp1 - k0)
    grad = grad + (k0 - km1) * (k0 - km1)
    grad = grad + (km1 - km2) * (km1 - km2)
    grad = grad / (lam * lam)

    # 11. outputs
    scan = pending
    code = np.zeros(H * W, np.int32)
    for why, cd in CAUSE_CODE.items():
        code[cause == why] = cd
    trace["cause"] = cause
    epl = np.zeros(H * W, POINT["map_epl"])
    for name in ("h", "maxgrad", "gx", "gy", "action"):
        epl[name] = c[name]
    epl["code"] = code
    zero = f32(0)
    for name, value in (("epx", epx), ("epy", epy), ("lambda", lam), ("epl_length", length),
                        ("sx", incx), ("sy", incy), ("grad_along", grad)):
        epl[name] = np.where(scan, value, zero)
    jobs = np.zeros(int(np.count_nonzero(scan)), MAP_JOB)
    jobs["px"], jobs["py"] = pfx[scan], pfy[scan]
    jobs["sx"], jobs["sy"] = incx[scan], incy[scan]
    # the samples in the reference frame's brightness, a K + b (1, 0: unchanged, bit for bit)
    jobs["k"] = (p["aff_a"] * k[:, scan] + p["aff_b"]).T
    jobs["n"] = n[scan]
    return epl.reshape(H, W), jobs, trace.reshape(H, W)
