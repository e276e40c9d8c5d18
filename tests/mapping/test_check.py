"""Stage 3.2 alone (kernels/mapping/check.cl) against host/reference/mapping/check.py.

The host writes each compute unit's depth-0 rows of map_unpacked blocks (what map_unpack sends)
and reads back its depth-1 rows of map_checked blocks; the window's row bookkeeping must read
and write exactly those counts (Fifos.check). Inputs:

* realistic: the conftest's rendered keyframe and mapped state, tracking flags in use;
* crafted (64 x 48): bands of an intensity ramp whose gradient magnitude is exactly 5
  (= MIN_USE_GRAD, so not "low"), a ramp of 4.99, a flat band and noise, random hypotheses, and
  planted pixels whose action is known (blacklisted -1 vs -2, next_stereo truncation with a
  non-integer reference id, invalid pixels never "good", flag cells), under three updates:
  tracking flags on, re-activated keyframe without flags, and observation off.

maxgrad, gx, gy and the hypothesis must agree bit for bit, actions exactly.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.camera import Camera
from lsdflow.mapping.check import MapCheck
from lsdflow.mapping.codes import (ACT_CREATE, ACT_INVALIDATE, ACT_PASS, ACT_SKIP_BLACKLIST,
                                ACT_SKIP_GOOD, ACT_SKIP_GRAD, ACT_SKIP_TRACKING, ACT_UPDATE)
from lsdflow.mapping.layout import DEPTH_INPUT, DEPTH_OBSERVE, bands
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.mapping.update import make_update
from lsdflow.reference.mapping.check import map_check
from lsdflow.reference.mapping.unpack import map_unpack
from lsdflow.reference.pyramid import gradient_magnitude, max_gradient

from ._front import (assert_fields, cu_blocks, cu_rows, device_buffer, pixel_namer, run_stage,
                     stage_program, unblock)
from .conftest import tracking_flags, update_for

CW, CH = 64, 48
REF_ID = 10.7
ALL_ACTIONS = {ACT_PASS, ACT_INVALIDATE, ACT_SKIP_GRAD, ACT_SKIP_BLACKLIST, ACT_SKIP_GOOD,
               ACT_SKIP_TRACKING, ACT_CREATE, ACT_UPDATE}

#: (valid, blacklisted, next_stereo, flag, action with flags on, action re-activated w/o flags),
#: planted at row 6, x = 6, 10, 14, ... where maxgrad is exactly 5
PLANTED = [
    (1, 0, 0.0, 1, ACT_UPDATE, ACT_UPDATE),
    (0, 0, 0.0, 1, ACT_CREATE, ACT_CREATE),
    (1, -1, 0.0, 1, ACT_UPDATE, ACT_UPDATE),           # -1 is not < MIN_BLACKLIST
    (0, -2, 0.0, 1, ACT_SKIP_BLACKLIST, ACT_SKIP_BLACKLIST),
    (1, 0, 11.0, 1, ACT_SKIP_GOOD, ACT_UPDATE),        # (int)11 - (int)10.7 = 1
    (1, 0, 11.99, 1, ACT_SKIP_GOOD, ACT_UPDATE),
    (1, 0, 10.99, 1, ACT_UPDATE, ACT_UPDATE),          # 10 - 10 = 0
    (1, 0, -0.9, 1, ACT_UPDATE, ACT_UPDATE),           # truncation towards 0
    (0, 0, 20.0, 1, ACT_CREATE, ACT_CREATE),           # an invalid pixel is never "good"
    (1, 0, 0.0, 0, ACT_SKIP_TRACKING, ACT_UPDATE),
    (0, 0, 0.0, 0, ACT_SKIP_TRACKING, ACT_CREATE),
    (1, 0, 12.0, 0, ACT_SKIP_GOOD, ACT_UPDATE),        # good is tested before tracking
]
#: planted at row 18, x = 6, 10 (maxgrad 4.99): low gradient wins over everything but PASS
PLANTED_LOW = [
    (1, -5, 12.0, 0, ACT_INVALIDATE, ACT_INVALIDATE),
    (0, -5, 12.0, 0, ACT_SKIP_GRAD, ACT_SKIP_GRAD),
]


def crafted_image() -> np.ndarray:
    """64 x 48: rows 0-11 ramp 5/px (|grad| exactly 5), 12-23 ramp 4.99/px, 24-35 flat, 36-47
    uniform noise; the ramps stop at x = 50."""
    x = np.minimum(np.arange(CW), 50).astype(np.float32)
    img = np.empty((CH, CW), np.float32)
    img[0:12] = np.float32(5.0) * x
    img[12:24] = np.float32(4.99) * x
    img[24:36] = 100.0
    img[36:48] = np.random.default_rng(3).integers(0, 256, (12, CW))
    return img


def crafted_state(seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(records (48, 64), tracking flags (24, 32)) with random hypotheses and the planted pixels."""
    rng = np.random.default_rng(seed)
    rec = np.zeros((CH, CW), MAP_RECORD)
    rec["valid"] = rng.integers(0, 2, (CH, CW))
    rec["blacklisted"] = rng.choice([-3, -2, -1, 0, 0, 0], (CH, CW))
    rec["next_stereo"] = rng.choice([0.0, 9.7, 10.9, 11.0, 11.5, -0.5, 20.0], (CH, CW))
    rec["idepth"] = rng.uniform(0.2, 2, (CH, CW))
    rec["var"] = rng.uniform(1e-4, 0.1, (CH, CW))
    rec["sidepth"], rec["svar"] = rec["idepth"], rec["var"]
    rec["validity"] = rng.integers(0, 100, (CH, CW))
    flags = (rng.random((CH // 2, CW // 2)) > 0.25).astype(np.uint8)
    for row, table in ((6, PLANTED), (18, PLANTED_LOW)):
        for i, (valid, bl, nxt, flag, _, _) in enumerate(table):
            x = 6 + 4 * i
            rec[row, x]["valid"], rec[row, x]["blacklisted"] = valid, bl
            rec[row, x]["next_stereo"] = nxt
            flags[row >> 1, x >> 1] = flag
    return rec, flags


def crafted_update(variant: str) -> np.void:
    cam = Camera(CW, CH, 60.0, 60.0, 31.5, 23.5)
    kw = {"flags": dict(use_tracking_flags=True),
          "reactivated": dict(reactivated=True),
          "no_observe": dict(observe=False, use_tracking_flags=True)}[variant]
    return make_update(cam, np.eye(4), ref_id=REF_ID, **kw)


def scenario(name: str, pair, state):
    """(unpacked (H, W), u, tracking flags) of a named input."""
    if name == "realistic":
        return (map_unpack(state, pair.kf_image), update_for(pair, use_tracking_flags=True),
                tracking_flags(pair))
    rec, flags = crafted_state()
    return map_unpack(rec, crafted_image()), crafted_update(name.split("-", 1)[1]), flags


SCENARIOS = ["realistic", "crafted-flags", "crafted-reactivated", "crafted-no_observe"]


def run_check(runtime, unpacked, u, flags, unroll, cu) -> list[np.ndarray]:
    """The kernel's map_checked output per compute unit (per-pixel arrays of its depth-1 rows)."""
    h, w = unpacked.shape
    program = stage_program(runtime, "check", unroll, cu)
    blocks = cu_blocks(unpacked, cu, DEPTH_INPUT, unroll)
    out_cap = max((r1 - r0) * w // unroll for r0, r1 in cu_rows(h, cu, DEPTH_OBSERVE))
    out = run_stage(runtime, MapCheck, program, cu, unroll, {"ch_unpack_to_check": blocks},
                    {"u": u, "bands": device_buffer(runtime, bands(h, cu)),
                     "tracking_flags": device_buffer(runtime, flags)},
                    {"ch_unpack_to_check": max(len(b) for b in blocks),
                     "ch_check_to_epipolar": out_cap})
    return [unblock(b, "map_checked", unroll) for b in out["ch_check_to_epipolar"]]


def whole_image(per_cu: list[np.ndarray], h: int, w: int) -> np.ndarray:
    """Per-CU depth-1 rows -> (H, W); overlapping rows must agree (they are compared separately)."""
    cu = len(per_cu)
    out = np.zeros((h, w), per_cu[0].dtype)
    for c, (r0, r1) in enumerate(cu_rows(h, cu, DEPTH_OBSERVE)):
        out[r0:r1] = per_cu[c].reshape(r1 - r0, w)
    return out


@pytest.mark.parametrize("name", SCENARIOS)
#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_check_matches_reference_per_compute_unit(runtime, pair, state, name, unroll, cu):
    unpacked, u, flags = scenario(name, pair, state)
    got = run_check(runtime, unpacked, u, flags, unroll, cu)
    ref = map_check(unpacked, u, flags)
    h, w = unpacked.shape
    for c, (r0, r1) in enumerate(cu_rows(h, cu, DEPTH_OBSERVE)):
        assert_fields(got[c], ref[r0:r1].reshape(-1), f"{name}: check CU {c} rows [{r0}, {r1})",
                      pixel_namer(r0, w))


def test_check_maxgrad_equals_pyramid_max_gradient(runtime, pair, state):
    unpacked, u, flags = scenario("realistic", pair, state)
    h, w = unpacked.shape
    got = whole_image(run_check(runtime, unpacked, u, flags, 8, 2), h, w)
    expected = max_gradient(gradient_magnitude(pair.kf_image))
    assert np.array_equal(got["maxgrad"].view(np.uint32), expected.view(np.uint32))
    assert np.all(got["maxgrad"][[0, -1], :] == 0) and np.all(got["maxgrad"][:, [0, -1]] == 0)
    assert np.count_nonzero(got["maxgrad"][1:-1, 1:-1]) > 0.9 * (h - 2) * (w - 2)


@pytest.mark.parametrize("variant", ["flags", "reactivated"])
def test_check_planted_pixels_get_the_expected_action(runtime, pair, state, variant):
    unpacked, u, flags = scenario(f"crafted-{variant}", pair, state)
    got = whole_image(run_check(runtime, unpacked, u, flags, 8, 2), CH, CW)
    column = 4 if variant == "flags" else 5
    for row, table in ((6, PLANTED), (18, PLANTED_LOW)):
        for i, entry in enumerate(table):
            x = 6 + 4 * i
            assert got[row, x]["action"] == entry[column], (
                f"pixel (y={row}, x={x}) {entry[:4]}: action {got[row, x]['action']},"
                f" expected {entry[column]}")
    assert np.all(got["maxgrad"][4:9, 4:48] == np.float32(5.0))
    assert np.all(got["maxgrad"][16:21, 4:48] < np.float32(5.0))


def test_check_crafted_flags_case_hits_every_action(runtime, pair, state):
    unpacked, u, flags = scenario("crafted-flags", pair, state)
    got = run_check(runtime, unpacked, u, flags, 8, 2)
    assert set(np.concatenate(got)["action"].tolist()) == ALL_ACTIONS


def test_check_without_observation_passes_every_pixel(runtime, pair, state):
    unpacked, u, flags = scenario("crafted-no_observe", pair, state)
    got = run_check(runtime, unpacked, u, flags, 8, 2)
    assert np.all(np.concatenate(got)["action"] == ACT_PASS)


def test_check_passes_the_three_pixel_border(runtime, pair, state):
    unpacked, u, flags = scenario("realistic", pair, state)
    h, w = unpacked.shape
    act = whole_image(run_check(runtime, unpacked, u, flags, 8, 2), h, w)["action"]
    border = np.ones((h, w), bool)
    border[3:h - 3, 3:w - 3] = False
    assert np.all(act[border] == ACT_PASS)
    assert not np.any(act[~border] == ACT_PASS)
