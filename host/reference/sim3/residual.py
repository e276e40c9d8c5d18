"""Reference of kernels/sim3/residual.cl: photometric + depth residuals and the Sim(3) weights."""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...sim3.types import FLAG_DEPTH, FLAG_GOOD, FLAG_IN_BOUNDS, SIM3_TERM

f32 = np.float32
#: huber_d for Sim(3) (facts 1.2, 5): the full width, not SE3's half
HUBER_D_SIM3 = 3.0


def sim3_residual(attrs: np.ndarray, warped: np.ndarray, samples: np.ndarray,
                  target: np.ndarray, t: np.ndarray, Q: np.ndarray, camera) -> np.ndarray:
    """SIM3_ATTR, TRACK_WARPED, TRACK_SAMPLE, SIM3_TARGET, translation t and roll block Q of the
    estimate (float32, as the kernel arguments), camera -> SIM3_TERM.

    Formulas in the kernel's head comment (facts 5); out-of-bounds points are zeros (z = 1).
    """
    t = np.asarray(t, f32)
    Q = np.asarray(Q, f32)
    valid = samples["valid"] != 0
    has_depth = valid & (target["valid"] != 0)
    x, y, z = warped["x"], warped["y"], warped["z"]
    with np.errstate(all="ignore"):
        rp = attrs["intensity"] - samples["intensity"]
        grad2 = samples["gx"] * samples["gx"] + samples["gy"] * samples["gy"]
        good = (rp * rp) < (f32(C.MAX_DIFF_CONSTANT) + f32(C.MAX_DIFF_GRAD_MULT) * grad2)
        ex = f32(0.5) * (samples["gx"] + (Q[0, 0] * attrs["gx"] + Q[0, 1] * attrs["gy"]))
        ey = f32(0.5) * (samples["gy"] + (Q[1, 0] * attrs["gx"] + Q[1, 1] * attrs["gy"]))
        Gx = f32(camera.fx) * ex
        Gy = f32(camera.fy) * ey
        zzd = z * z * attrs["idepth"]
        g0 = (t[0] * z - t[2] * x) / zzd
        g1 = (t[1] * z - t[2] * y) / zzd
        g2 = (z - t[2]) / zzd
        sd = f32(C.VAR_WEIGHT) * attrs["var"]
        drpdd = Gx * g0 + Gy * g1
        wp = f32(1) / (f32(C.CAMERA_PIXEL_NOISE2) + sd * (drpdd * drpdd))
        rd = f32(1) / z - target["idepth"]
        wd = f32(1) / (target["var"] + (g2 * g2) * sd)
        e = np.abs(rp) * np.sqrt(wp) + np.where(has_depth, np.abs(rd) * np.sqrt(wd), f32(0))
        wh = np.where(e < f32(HUBER_D_SIM3), f32(1), f32(HUBER_D_SIM3) / e)
    terms = np.zeros(len(attrs), SIM3_TERM)
    for name, value in (("x", x), ("y", y), ("z", z), ("gx", Gx), ("gy", Gy), ("rp", rp),
                        ("wp", wh * wp), ("usage", warped["usage"])):
        terms[name] = np.where(valid, value, f32(1) if name == "z" else f32(0))
    terms["rd"] = np.where(has_depth, rd, f32(0))
    terms["wd"] = np.where(has_depth, wh * wd, f32(0))
    terms["flags"] = (np.where(valid, FLAG_IN_BOUNDS, 0) | np.where(valid & good, FLAG_GOOD, 0)
                      | np.where(has_depth, FLAG_DEPTH, 0))
    return terms
