"""NumPy mirrors of kernels/mapping/types.h, and conversions between pixels and blocks.

Slow-part elements are blocks of ``unroll`` pixels (every field an (unroll,) array; nested
``h`` holds the hypothesis), fast-part groups hold ``fast_unroll`` samples. With one lane the
dtypes are the per-pixel structs the references use (:data:`POINT`).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

MAP_RECORD = np.dtype([("valid", "u1"), ("blacklisted", "i1"), ("validity", "u1"), ("opcode", "u1"),
                       ("next_stereo", "f4"), ("idepth", "f4"), ("var", "f4"), ("sidepth", "f4"),
                       ("svar", "f4")])
assert MAP_RECORD.itemsize == 24

_UPDATE_FLOATS = ("fx fy cx cy fxi fyi cxi cyi r00 r01 r02 r10 r11 r12 r20 r21 r22 t0 t1 t2 "
                  "kr00 kr01 kr02 kr10 kr11 kr12 kr20 kr21 kr22 kt0 kt1 kt2 c0 c1 c2 "
                  "tracking_residual ref_id frames_tracked frames_mapped aff_a aff_b").split()
_UPDATE_INTS = ("width height observe fill regularize remove_occlusions use_tracking_flags "
                "reactivated").split()
MAP_UPDATE = np.dtype([(n, "f4") for n in _UPDATE_FLOATS] + [(n, "i4") for n in _UPDATE_INTS])

_HYP = [("valid", "i4"), ("blacklisted", "i4"), ("validity", "i4"), ("opcode", "i4"),
        ("next_stereo", "f4"), ("idepth", "f4"), ("var", "f4"), ("sidepth", "f4"), ("svar", "f4")]

_SLOW = {
    "map_unpacked": [("intensity", "f4")],
    "map_checked": [("maxgrad", "f4"), ("gx", "f4"), ("gy", "f4"), ("action", "i4")],
    "map_epl": [("maxgrad", "f4"), ("gx", "f4"), ("gy", "f4"), ("action", "i4"), ("code", "i4"),
                ("epx", "f4"), ("epy", "f4"), ("lambda", "f4"), ("epl_length", "f4"),
                ("sx", "f4"), ("sy", "f4"), ("grad_along", "f4")],
    "map_obs": [("maxgrad", "f4"), ("action", "i4"), ("code", "i4"), ("rho", "f4"),
                ("var_obs", "f4"), ("epl_length", "f4"), ("steps", "i4")],
    "map_px": [("maxgrad", "f4"), ("steps", "i4")],
}

MAP_JOB = np.dtype([("px", "f4"), ("py", "f4"), ("sx", "f4"), ("sy", "f4"), ("k", "f4", (5,)),
                    ("n", "i4")])
MAP_MATCH = np.dtype([("err_best", "f4"), ("err_second", "f4"), ("err_pre", "f4"),
                      ("err_post", "f4"), ("diff_pre", "f4"), ("diff_post", "f4"), ("bx", "f4"),
                      ("by", "f4"), ("i_best", "i4"), ("i_second", "i4"), ("n", "i4"),
                      ("pad", "i4")])
assert MAP_JOB.itemsize == 40 and MAP_MATCH.itemsize == 48


def _lanes(fields, n):
    return [(f, t, (n,)) if n > 1 else (f, t) for f, t in fields]


@lru_cache(maxsize=None)
def slow_dtypes(unroll: int) -> dict[str, np.dtype]:
    """map_hyp and the slow-part channel elements for ``unroll`` lanes."""
    hyp = np.dtype(_lanes(_HYP, unroll))
    out = {"map_hyp": hyp}
    for name, fields in _SLOW.items():
        out[name] = np.dtype([("h", hyp)] + _lanes(fields, unroll))
    return out


@lru_cache(maxsize=None)
def fast_dtypes(fast_unroll: int, fixed_point: bool) -> dict[str, np.dtype]:
    """The fast-part channel elements for ``fast_unroll`` lanes."""
    n = fast_unroll
    wp = "i4" if fixed_point else "f4"
    return {
        "map_points": np.dtype(_lanes([("x", "f4"), ("y", "f4"), ("valid", "i4")], n)),
        "map_window": np.dtype(_lanes([("p00", wp), ("p01", wp), ("p10", wp), ("p11", wp),
                                       ("fx", wp), ("fy", wp), ("valid", "i4")], n)),
        "map_samples": np.dtype(_lanes([("value", "f4"), ("valid", "i4")], n)),
        "map_job": MAP_JOB,
        "map_match": MAP_MATCH,
    }


#: per-pixel (one-lane) slow structs, as the references use them
POINT = slow_dtypes(1)


def to_blocks(pixels: np.ndarray, unroll: int) -> np.ndarray:
    """Per-pixel structured array (length a multiple of ``unroll``) -> blocks of ``unroll``."""
    if unroll == 1:
        return pixels.copy()
    name = next(k for k, v in POINT.items() if v == pixels.dtype)
    bdt = slow_dtypes(unroll)[name]
    if len(pixels) % unroll:
        raise ValueError(f"{len(pixels)} pixels are not a multiple of {unroll} lanes")
    out = np.zeros(len(pixels) // unroll, bdt)
    _copy_fields(pixels, out, unroll, to_lanes=True)
    return out


def from_blocks(blocks: np.ndarray, name: str, unroll: int) -> np.ndarray:
    """Blocks of ``unroll`` lanes -> per-pixel structured array."""
    if unroll == 1:
        return blocks.copy()
    out = np.zeros(len(blocks) * unroll, POINT[name])
    _copy_fields(out, blocks, unroll, to_lanes=False)
    return out


def _copy_fields(pixels: np.ndarray, blocks: np.ndarray, unroll: int, to_lanes: bool) -> None:
    for f in pixels.dtype.names:
        if pixels.dtype[f].names:
            _copy_fields(pixels[f], blocks[f], unroll, to_lanes)
        elif to_lanes:
            blocks[f] = pixels[f].reshape(-1, unroll)
        else:
            pixels[f] = blocks[f].reshape(-1)


def records_to_hyp(records: np.ndarray) -> np.ndarray:
    """map_record array -> per-pixel map_hyp array (widening the 8-bit fields)."""
    h = np.zeros(records.shape, POINT["map_hyp"])
    for f in MAP_RECORD.names:
        h[f] = records[f]
    return h


def hyp_to_records(h: np.ndarray) -> np.ndarray:
    """map_hyp -> map_record, as the pack stage narrows: blacklisted clamped to -128..127,
    validity to 0..255, opcode to 0..255."""
    r = np.zeros(h.shape, MAP_RECORD)
    r["valid"] = h["valid"] != 0
    r["blacklisted"] = np.clip(h["blacklisted"], -128, 127)
    r["validity"] = np.clip(h["validity"], 0, 255)
    r["opcode"] = np.clip(h["opcode"], 0, 255)
    for f in ("next_stereo", "idepth", "var", "sidepth", "svar"):
        r[f] = h[f]
    return r
