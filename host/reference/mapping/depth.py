"""Reference of kernels/mapping/depth.cl: depth observations from the scan matches.

LSD-SLAM's doLineStereo after the scan (facts 7.5 steps 7-12 and 7.6) for every pixel whose
epipolar code is CODE_SCAN, with the match of that pixel (matches are in row-major order of the
scan pixels), float32 in the kernel's operation order (design 3.8). :func:`depth_trace` exposes
which branch each scan pixel took, so tests can check that their inputs reach every branch.
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping.codes import CODE_FAILED, CODE_NOT_FOUND, CODE_OK, CODE_SCAN
from ...mapping.types import POINT

f32 = np.float32

# sub-pixel refinement cases (step 3), in the order the decision chain tests them
SUB_END = 0        #: none: the best step is the first or the last (err_pre or err_post < 0)
SUB_SLOPE = 1      #: none: the half-derivatives on the two sides of the best differ in sign
SUB_TWO = 2        #: none: both neighbouring intervals have a crossing
SUB_PRE = 3        #: interpolated towards the previous step
SUB_POST = 4       #: interpolated towards the next step
SUB_FLAT = 5       #: none: no crossing on either side
SUB_NAMES = ("end", "slope", "two_crossings", "pre", "post", "no_crossing")

# where a scan pixel's evaluation stopped
STOP_NOT_FOUND = 0     #: step 1: err_best > 4 MAX_ERROR_STEREO
STOP_FAILED = 1        #: step 2: ambiguous, non-adjacent second best
STOP_NOT_FOUND_SUB = 2  #: step 4: the (refined) error against the gradient along the line
STOP_OK = 3
STOP_NAMES = ("not_found", "failed", "not_found_subpixel", "ok")


def _differ(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a < 0) != (b < 0)


def subpixel_case(err_pre, err_post, gpp, gpt, gqt, gqq) -> np.ndarray:
    """The SUB_* case of each lane (design 3.8 step 3, LSD-SLAM's debug-build chain)."""
    pre, post = _differ(gpp, gpt), _differ(gqq, gqt)
    return np.select(
        [(err_pre < 0) | (err_post < 0), _differ(gqt, gpt), pre & post, pre, post],
        [SUB_END, SUB_SLOPE, SUB_TWO, SUB_PRE, SUB_POST], SUB_FLAT)


def depth_trace(epl: np.ndarray, matches: np.ndarray, u) -> dict[str, np.ndarray]:
    """Per scan pixel (row-major order, like ``matches``): its coordinates and every
    intermediate of the depth calculation.

    Keys: ``y``, ``x``, ``stop`` (STOP_*), ``sub`` (SUB_*), ``horizontal`` (sx^2 > sy^2),
    ``code``, ``rho``, ``var_obs``, ``err`` (after refinement), ``bx``, ``by``.
    """
    ys, xs = np.nonzero(epl["code"] == CODE_SCAN)
    if len(ys) != len(matches):
        raise ValueError(f"map_depth: {len(ys)} scan pixels but {len(matches)} matches")
    e = epl[ys, xs]
    m = matches
    sx, sy = e["sx"], e["sy"]
    E = m["err_best"].astype(f32)
    bx, by = m["bx"].astype(f32), m["by"].astype(f32)
    with np.errstate(all="ignore"):
        # 1, 2
        not_found = E > f32(C.MAX_ERROR_STEREO_PRE_FAC * C.MAX_ERROR_STEREO)
        di = m["i_best"].astype(np.int64) - m["i_second"]
        failed = (np.abs(di) > 1) & (f32(C.MIN_DISTANCE_ERROR_STEREO) * E > m["err_second"])
        # 3: sub-pixel refinement
        err_pre, err_post = m["err_pre"], m["err_post"]
        gpp = -(err_pre - m["diff_pre"])
        gpt = +(E - m["diff_pre"])
        gqt = -(E - m["diff_post"])
        gqq = +(err_post - m["diff_post"])
        sub = subpixel_case(err_pre, err_post, gpp, gpt, gqt, gqq)
        pre, post = sub == SUB_PRE, sub == SUB_POST
        d_pre = gpt / (gpt - gpp)
        d_post = gqt / (gqt - gqq)
        two = f32(2)
        bx = np.where(pre, bx - d_pre * sx, np.where(post, bx + d_post * sx, bx))
        by = np.where(pre, by - d_pre * sy, np.where(post, by + d_post * sy, by))
        E = np.where(pre, (E - (two * d_pre) * gpt) - ((gpp - gpt) * d_pre) * d_pre,
                     np.where(post, (E + (two * d_post) * gqt) + ((gqq - gqt) * d_post) * d_post,
                              E)).astype(f32)
        did = pre | post
        # 4
        not_found_sub = E > (f32(C.MAX_ERROR_STEREO)
                             + np.sqrt(e["grad_along"]) * f32(C.MAX_ERROR_STEREO_GRAD_FAC))
        # 5: inverse depth along the dominant axis of the line (q2 = 1)
        q0 = f32(u["fxi"]) * xs.astype(f32) + f32(u["cxi"])
        q1 = f32(u["fyi"]) * ys.astype(f32) + f32(u["cyi"])
        r = {k: f32(u[k]) for k in ("r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
                                     "t0", "t1", "t2", "fxi", "fyi", "cxi", "cyi")}
        dot0 = (q0 * r["r00"] + q1 * r["r01"]) + r["r02"]
        dot1 = (q0 * r["r10"] + q1 * r["r11"]) + r["r12"]
        dot2 = (q0 * r["r20"] + q1 * r["r21"]) + r["r22"]
        old_x = r["fxi"] * bx + r["cxi"]
        nom_x = old_x * r["t2"] - r["t0"]
        rho_x = (dot0 - old_x * dot2) / nom_x
        alpha_x = ((sx * r["fxi"]) * (dot0 * r["t2"] - dot2 * r["t0"])) / (nom_x * nom_x)
        old_y = r["fyi"] * by + r["cyi"]
        nom_y = old_y * r["t2"] - r["t1"]
        rho_y = (dot1 - old_y * dot2) / nom_y
        alpha_y = ((sy * r["fyi"]) * (dot1 * r["t2"] - dot2 * r["t1"])) / (nom_y * nom_y)
        horizontal = sx * sx > sy * sy
        rho = np.where(horizontal, rho_x, rho_y).astype(f32)
        alpha = np.where(horizontal, alpha_x, alpha_y).astype(f32)
        # 6: observation variance
        photo = (f32(C.PHOTO_DISPARITY_FAC * C.CAMERA_PIXEL_NOISE2)
                 / (e["grad_along"] + f32(C.DIVISION_EPS)))
        tau = f32(C.GEO_DISPARITY_TAU_FAC) * (f32(1) + f32(u["tracking_residual"]))
        gix, giy = f32(0.5) * e["gx"], f32(0.5) * e["gy"]
        geo = (gix * e["epx"] + giy * e["epy"]) + f32(C.DIVISION_EPS)
        geo = ((tau * tau) * (gix * gix + giy * giy)) / (geo * geo)
        disc = np.where(did, f32(C.DISCRETIZATION_VAR_SUBPIXEL),
                        f32(C.DISCRETIZATION_VAR)).astype(f32)
        lam = e["lambda"]
        var_obs = ((alpha * alpha) * (((disc * lam) * lam + geo) + photo)).astype(f32)
    stop = np.select([not_found, failed, not_found_sub], [STOP_NOT_FOUND, STOP_FAILED,
                                                          STOP_NOT_FOUND_SUB], STOP_OK)
    code = np.array([CODE_NOT_FOUND, CODE_FAILED, CODE_NOT_FOUND, CODE_OK], np.int32)[stop]
    return {"y": ys, "x": xs, "stop": stop, "sub": sub, "horizontal": horizontal, "code": code,
            "rho": rho, "var_obs": var_obs, "err": E, "bx": bx, "by": by}


def map_depth(epl: np.ndarray, matches: np.ndarray, u) -> np.ndarray:
    """epl (H, W) map_epl, matches (J,) MAP_MATCH of the scan pixels (row-major) and the update
    -> (H, W) map_obs."""
    t = depth_trace(epl, matches, u)
    obs = np.zeros(epl.shape, POINT["map_obs"])
    obs["h"] = epl["h"]
    obs["maxgrad"] = epl["maxgrad"]
    obs["action"] = epl["action"]
    obs["code"] = epl["code"]
    obs["epl_length"] = epl["epl_length"]
    ys, xs = t["y"], t["x"]
    ok = t["code"] == CODE_OK
    obs["code"][ys, xs] = t["code"]
    obs["rho"][ys, xs] = np.where(ok, t["rho"], f32(0))
    obs["var_obs"][ys, xs] = np.where(ok, t["var_obs"], f32(0))
    obs["steps"][ys, xs] = matches["n"]
    return obs
