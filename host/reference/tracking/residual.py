"""Reference of kernels/tracking/residual.cl: residual, good test, variance and Huber weights."""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...tracking.types import FLAG_GOOD, FLAG_IN_BOUNDS, TRACK_TERM

f32 = np.float32


def track_residual(attrs: np.ndarray, warped: np.ndarray, samples: np.ndarray, R: np.ndarray,
                   t: np.ndarray, camera, affine: tuple[float, float] = (1.0, 0.0)) -> np.ndarray:
    """TRACK_ATTR, TRACK_WARPED, TRACK_SAMPLE, pose keyframe -> frame, camera, the frame's
    brightness (a, b) against the keyframe -> TRACK_TERM.

    Formulas in the kernel's head comment (facts 4.3-4.4): r = (a I_keyframe + b) - I_frame;
    out-of-bounds points are zeros (z = 1).
    """
    t = np.asarray(t, f32)
    a, b = f32(affine[0]), f32(affine[1])
    valid = samples["valid"] != 0
    x, y, z = warped["x"], warped["y"], warped["z"]
    with np.errstate(all="ignore"):
        r = (a * attrs["intensity"] + b) - samples["intensity"]
        grad2 = samples["gx"] * samples["gx"] + samples["gy"] * samples["gy"]
        good = (r * r) < (f32(C.MAX_DIFF_CONSTANT) + f32(C.MAX_DIFF_GRAD_MULT) * grad2)
        Gx = f32(camera.fx) * samples["gx"]
        Gy = f32(camera.fy) * samples["gy"]
        zzd = z * z * attrs["idepth"]
        g0 = (t[0] * z - t[2] * x) / zzd
        g1 = (t[1] * z - t[2] * y) / zzd
        drdd = Gx * g0 + Gy * g1
        wp = f32(1) / (f32(C.CAMERA_PIXEL_NOISE2) + f32(C.VAR_WEIGHT) * attrs["var"] * (drdd * drdd))
        e = np.abs(r) * np.sqrt(wp)
        wh = np.where(e < f32(C.HUBER_D_SE3), f32(1), f32(C.HUBER_D_SE3) / e)
    terms = np.zeros(len(attrs), TRACK_TERM)
    for name, value in (("x", x), ("y", y), ("z", z), ("gx", Gx), ("gy", Gy), ("r", r),
                        ("w", wh * wp), ("usage", warped["usage"]), ("iref", attrs["intensity"]),
                        ("inew", samples["intensity"])):
        terms[name] = np.where(valid, value, f32(1) if name == "z" else f32(0))
    terms["flags"] = np.where(valid, FLAG_IN_BOUNDS | np.where(good, FLAG_GOOD, 0), 0)
    return terms
