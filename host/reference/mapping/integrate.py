"""Reference of kernels/mapping/integrate.cl: depth integration (facts 7.7, 7.8).

Per pixel, float32, in the kernel's operation order (the head comment of the kernel file states
the rules). Works on (H, W) per-pixel arrays of the one-lane structs of host/mapping/types.py:
``map_obs`` in, ``map_px`` out. Every branch is evaluated for every pixel and the result chosen
with masks, as the kernel's lanes do; the arithmetic of an unchosen branch may overflow or be
NaN, which is why warnings are silenced.
"""
from __future__ import annotations

import numpy as np

from ... import constants as C
from ...mapping import codes as K
from ...mapping.types import POINT

f32 = np.float32
EPS = f32(C.DIVISION_EPS)


def unzero(v: np.ndarray) -> np.ndarray:
    """UNZERO (facts 1.5): values in (-1e-10, 1e-10) pushed to -+1e-10 keeping the sign
    (0 becomes +1e-10), as map_unzero in kernels/mapping/common.h."""
    v = np.asarray(v, f32)
    return np.where(v < 0, np.where(v > -EPS, -EPS, v), np.where(v < EPS, EPS, v)).astype(f32)


def skip_increment_base(u) -> np.float32:
    """max(3, frames_tracked / (frames_mapped + 5)) in float32, once per update."""
    inc = f32(u["frames_tracked"]) / (f32(u["frames_mapped"]) + f32(C.SKIP_MAPPED_OFFSET))
    return f32(C.SKIP_INC_MIN) if inc < f32(C.SKIP_INC_MIN) else f32(inc)


def map_integrate(obs: np.ndarray, u) -> np.ndarray:
    """(H, W) map_obs and the update's map_update -> (H, W) map_px."""
    h = obs["h"]
    act, code = obs["action"], obs["code"]
    rho, var_obs, epl = obs["rho"], obs["var_obs"], obs["epl_length"]
    create = act == K.ACT_CREATE
    update = act == K.ACT_UPDATE
    no_line = code <= K.CODE_EPL
    failed = (code < K.CODE_OK) & ~no_line
    success = code >= K.CODE_OK
    max_var = f32(C.MAX_VAR)

    with np.errstate(all="ignore"):
        # create
        c_blacklist = create & ((code == K.CODE_FAILED) | (code == K.CODE_NOT_FOUND))
        too_uncertain = var_obs > max_var
        c_new = create & success & ~too_uncertain
        c_op = np.where(no_line, K.OP["create_epl"],
                        np.where(failed, K.OP["create_oob"] + (K.CODE_OOB - code),
                                 np.where(too_uncertain, K.OP["create_var"], K.OP["created"])))
        # update, failure -2
        u_fail = update & (code == K.CODE_FAILED)
        var_up = h["var"] * f32(C.FAIL_VAR_INC_FAC)
        var_out = var_up > max_var
        dec = h["validity"] - C.VALIDITY_COUNTER_DEC
        validity_fail = np.where(dec < 0, 0, dec)
        # update, success
        diff = rho - h["sidepth"]
        inconsistent = (diff * diff) > (var_obs + h["svar"])
        u_incons = update & success & inconsistent
        u_fuse = update & success & ~inconsistent
        idv = h["var"] * f32(C.SUCC_VAR_INC_FAC)
        w = var_obs / (var_obs + idv)
        idepth_fused = unzero((f32(1) - w) * rho + w * h["idepth"])
        idv = idv * w
        var_fused = np.where(idv < h["var"], idv, h["var"])
        inc5 = h["validity"] + C.VALIDITY_COUNTER_INC
        cap = f32(C.VALIDITY_COUNTER_MAX) + ((obs["maxgrad"] * f32(C.VALIDITY_COUNTER_MAX_VARIABLE))
                                             / f32(C.VALIDITY_COUNTER_GRAD_NORM))
        validity_fused = np.where(inc5.astype(f32) > cap, _trunc_int(cap), inc5)
        # C's % (the sign of the dividend)
        parity = np.fmod(_trunc_int(epl * f32(C.SKIP_PARITY_SCALE)), 2).astype(f32)
        inc = skip_increment_base(u) + parity
        inc = np.where(epl < f32(C.SKIP_SHORT_EPL_LENGTH), inc * f32(C.SKIP_SHORT_EPL_FAC), inc)
        next_fused = np.where(epl < f32(C.MIN_EPL_LENGTH_CROP), f32(u["ref_id"]) + inc, h["next_stereo"])
        u_op = np.where(no_line, K.OP["update_epl"],
                        np.where(failed, K.OP["update_oob"] + (K.CODE_OOB - code),
                                 np.where(inconsistent, K.OP["update_inconsistent"], K.OP["updated"])))

    invalidate = act == K.ACT_INVALIDATE
    skip = (act >= K.ACT_SKIP_GRAD) & (act <= K.ACT_SKIP_TRACKING)
    op = np.full(act.shape, K.OP["none"], np.int32)
    op = np.where(invalidate, K.OP["invalidated_grad"], op)
    op = np.where(skip, K.OP["skip_grad"] + (act - K.ACT_SKIP_GRAD), op)
    op = np.where(create, c_op, op)
    op = np.where(update, u_op, op)

    removed = invalidate | ((u_fail | u_incons) & var_out)
    out = np.zeros(obs.shape, POINT["map_px"])
    o = out["h"]
    o["valid"] = np.where(c_new, 1, np.where(removed, 0, h["valid"]))
    o["blacklisted"] = np.where(c_new, 0, h["blacklisted"] - (c_blacklist | (u_fail & var_out)))
    o["validity"] = np.where(c_new, C.VALIDITY_COUNTER_INITIAL_OBSERVE,
                             np.where(u_fuse, validity_fused,
                                      np.where(u_fail, validity_fail, h["validity"])))
    o["opcode"] = op
    o["next_stereo"] = np.where(u_fuse, next_fused,
                                np.where(u_fail | c_new, f32(0), h["next_stereo"]))
    o["idepth"] = np.where(c_new, unzero(rho), np.where(u_fuse, idepth_fused, h["idepth"]))
    o["var"] = np.where(c_new, var_obs, np.where(u_fuse, var_fused,
                                                 np.where(u_fail | u_incons, var_up, h["var"])))
    o["sidepth"] = np.where(c_new, f32(-1), h["sidepth"])
    o["svar"] = np.where(c_new, f32(-1), h["svar"])
    out["maxgrad"] = obs["maxgrad"]
    out["steps"] = obs["steps"]
    return out


def _trunc_int(v: np.ndarray) -> np.ndarray:
    """C's (int) of a float32: truncation toward zero (finite, in range; other lanes unused)."""
    v = np.asarray(v, f32)
    return np.trunc(np.where(np.isfinite(v), np.clip(v, -2.0 ** 31, 2.0 ** 31 - 128), 0)).astype(np.int32)
