"""Stage 3.10 alone (kernels/mapping/fill.cl) against host/reference/mapping/fill.py.

Input: the integrate reference's output for the conftest's keyframe (realistic holes) with
crafted 5x5 neighbourhoods (tests/mapping/_back.py Patch) for every rule: V = 30 / 31 / 100 /
101 with blacklisted 0, -1, -2, the gradient threshold, a valid centre, the window's outer ring
and the first cells outside it, the border ranges x, y in {2, 3, w-3 / h-3, w-2 / h-2} and
windows across the compute units' band edge. Each compute unit gets its band's rows at depth 1
and emits its rows at depth 2 (two rows of halo at each inner band edge); every emitted row must
equal the whole-image reference bit for bit in every field (same float32 operations in the
same order, FP_CONTRACT OFF).
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.errors import ChannelError
from lsdflow.mapping import codes as K
from lsdflow.mapping.fill import MapFill
from lsdflow.reference.mapping.fill import filled_range, map_fill, validity_sum

from ._back import Patch, compare_run, mapping_defines, place, realistic_px, ring, run_stage
from .conftest import H, W, update_for

CENTRE = {"valid": 0, "blacklisted": 0, "maxgrad": 20.0, "opcode": K.OP["create_oob"]}


def _vals(*validities, **fields):
    return [{"validity": v, "idepth": 0.4 + 0.05 * i, "var": 0.01 * (i + 1), **fields}
            for i, v in enumerate(validities)]


#: (name, y, x, centre fields, neighbours, filled?)
PATCHES = [
    ("V=30", 20, 20, {}, ring(_vals(10, 10, 10), [(-1, 0), (0, 1), (1, 1)]), False),
    ("V=31", 20, 40, {}, ring(_vals(10, 10, 11), [(-1, 0), (0, 1), (1, 1)]), True),
    ("V=31 blacklisted -1", 20, 60, {"blacklisted": -1}, ring(_vals(10, 10, 11), [(-1, 0), (0, 1), (1, 1)]), True),
    ("V=31 blacklisted -2", 20, 80, {"blacklisted": -2}, ring(_vals(10, 10, 11), [(-1, 0), (0, 1), (1, 1)]), False),
    ("V=100 blacklisted -2", 20, 100, {"blacklisted": -2}, ring(_vals(25, 25, 25, 25), [(-2, -2), (-1, 2), (2, 0), (1, -1)]), False),
    ("V=101 blacklisted -2", 20, 120, {"blacklisted": -2}, ring(_vals(25, 25, 25, 26), [(-2, -2), (-1, 2), (2, 0), (1, -1)]), True),
    ("V=101 blacklisted -9", 20, 140, {"blacklisted": -9}, ring(_vals(25, 25, 25, 26), [(-2, -2), (-1, 2), (2, 0), (1, -1)]), True),
    ("V=101 blacklisted 0", 20, 160, {}, ring(_vals(25, 25, 25, 26), [(-2, -2), (-1, 2), (2, 0), (1, -1)]), True),
    ("maxgrad 4.99", 20, 180, {"maxgrad": 4.99}, ring(_vals(*[10] * 8)), False),
    ("maxgrad 5", 20, 200, {"maxgrad": 5.0}, ring(_vals(*[10] * 8)), True),
    ("valid centre", 20, 220, {"valid": 1, "validity": 3}, ring(_vals(*[10] * 8)), False),
    ("outer ring of the window", 20, 240, {}, ring(_vals(10, 10, 10, 10), [(-2, -2), (-2, 2), (2, -2), (2, 2)]), True),
    ("cells outside the window", 20, 260, {}, ring(_vals(50, 50, 50, 50), [(-3, 0), (0, 3), (3, 3), (0, -3)]), False),
    ("negative idepth mean", 40, 20, {}, ring(_vals(20, 20, idepth=-0.3), [(0, -1), (0, 1)]), True),
    ("x = 2", 60, 2, {}, ring(_vals(*[10] * 8)), False),
    ("x = 3", 80, 3, {}, ring(_vals(*[10] * 8)), True),
    ("x = w-3", 60, W - 3, {}, ring(_vals(*[10] * 8)), True),
    ("x = w-2", 80, W - 2, {}, ring(_vals(*[10] * 8)), False),
    ("y = 2", 2, 50, {}, ring(_vals(*[10] * 8)), False),
    ("y = 3", 3, 70, {}, ring(_vals(*[10] * 8)), True),
    ("y = h-3", H - 3, 50, {}, ring(_vals(*[10] * 8)), True),
    ("y = h-2", H - 2, 70, {}, ring(_vals(*[10] * 8)), False),
    ("band edge - 2", 118, 100, {}, ring(_vals(*[10] * 8)), True),
    ("band edge - 1", 119, 120, {}, ring(_vals(*[10] * 8)), True),
    ("band edge", 120, 140, {}, ring(_vals(*[10] * 8)), True),
    ("band edge + 1", 121, 160, {}, ring(_vals(*[10] * 8)), True),
]


def crafted_px(pair, state, u) -> np.ndarray:
    px = realistic_px(pair, state, u)
    for _, y, x, centre, neighbours, _ in PATCHES:
        place(px, Patch(y, x, {**CENTRE, **centre}, neighbours))
    return px


@pytest.fixture(scope="module")
def fill_input(pair, state):
    u = update_for(pair)
    return crafted_px(pair, state, u)


@pytest.mark.parametrize("fill", [True, False])
#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_fill_matches_reference(runtime, pair, fill_input, unroll, cu, fill):
    u = update_for(pair, fill=fill)
    expected = map_fill(fill_input, u)
    program = runtime.program("mapping/fill.cl", mapping_defines(unroll, cu))
    run = run_stage(runtime, MapFill, program, cu, unroll, {"ch_integrate_to_fill": (fill_input, 1)},
                    {"ch_fill_to_regularize": 2}, {"u": u})
    compare_run(run, "ch_fill_to_regularize", expected, f"fill[fill={fill}]")


def test_fill_off_passes_everything_through(pair, fill_input):
    out = map_fill(fill_input, update_for(pair, fill=False))
    assert out.tobytes() == fill_input.tobytes()


def test_crafted_patches_are_filled_as_the_rules_say(pair, fill_input):
    out = map_fill(fill_input, update_for(pair))
    filled = (out["h"]["opcode"] & K.OP_FILLED) != 0
    wrong = [(name, bool(filled[y, x])) for name, y, x, _, _, want in PATCHES
             if bool(filled[y, x]) != want]
    assert not wrong, f"patches with the wrong outcome (name, filled): {wrong}"
    for name, y, x, _, _, want in PATCHES:
        o = out["h"][y, x]
        if not want:
            assert o.tobytes() == fill_input["h"][y, x].tobytes(), f"{name}: changed"
        else:
            assert (o["validity"], o["blacklisted"], o["next_stereo"]) == (0, 0, 0), name
            assert o["var"] == np.float32(0.125) and o["sidepth"] == -1 and o["svar"] == -1, name
            assert o["opcode"] == K.OP["create_oob"] | K.OP_FILLED, name


def test_filled_idepth_is_the_inverse_variance_mean(pair, fill_input):
    """The V = 31 patch: sum(idepth / var) / sum(1 / var) over its three neighbours (float64)."""
    out = map_fill(fill_input, update_for(pair))
    v = _vals(10, 10, 11)
    d = np.array([n["idepth"] for n in v], np.float64)
    var = np.array([n["var"] for n in v], np.float64)
    expect = np.sum(d / var) / np.sum(1 / var)
    assert abs(out["h"]["idepth"][20, 40] - expect) < 1e-6 * expect


def test_inputs_hit_every_rule(pair, fill_input):
    u = update_for(pair)
    out = map_fill(fill_input, u)
    hyp = fill_input["h"]
    v = validity_sum(fill_input)
    candidate = (hyp["valid"] == 0) & (fill_input["maxgrad"] >= 5)
    filled = (out["h"]["opcode"] & K.OP_FILLED) != 0
    ok_bl = hyp["blacklisted"] >= -1
    inside = filled_range(H, W)
    y, x = np.mgrid[0:H, 0:W]
    cases = {
        "filled, not blacklisted, 30 < V <= 100": filled & ok_bl & (v > 30) & (v <= 100),
        "filled, not blacklisted, V > 100": filled & ok_bl & (v > 100),
        "filled, blacklisted, V > 100": filled & ~ok_bl & (v > 100),
        "kept, V = 30": inside & candidate & (v == 30) & ~filled,
        "kept, blacklisted, 30 < V <= 100": inside & candidate & ~ok_bl & (v > 30) & (v <= 100) & ~filled,
        "kept, low gradient": inside & (hyp["valid"] == 0) & (fill_input["maxgrad"] < 5) & ok_bl & (v > 30),
        "filled at x = 3": filled & (x == 3), "filled at x = w-3": filled & (x == W - 3),
        "filled at y = 3": filled & (y == 3), "filled at y = h-3": filled & (y == H - 3),
        "kept at x = 2": candidate & ok_bl & (x == 2) & (v > 30),
        "kept at x = w-2": candidate & ok_bl & (x == W - 2) & (v > 30),
        "kept at y = 2": candidate & ok_bl & (y == 2) & (v > 30),
        "kept at y = h-2": candidate & ok_bl & (y == H - 2) & (v > 30),
        "filled next to the band edge": filled & (y >= 118) & (y <= 121),
    }
    missing = [k for k, m in cases.items() if not np.any(m)]
    assert not missing, f"rules never exercised: {missing}"
    assert not np.any(filled & ~inside), "filled outside 3 <= x < w-2, 3 <= y < h-2"
    assert np.count_nonzero(filled) > 100, "realistic holes filled"


def test_too_wide_an_image_is_refused(runtime, pair, fill_input):
    """MAP_MAX_WIDTH below the width: the kernel reads nothing instead of overrunning its row
    buffers, and the channel check reports the unread input."""
    program = runtime.program("mapping/fill.cl", mapping_defines(8, 1, MAP_MAX_WIDTH=64))
    with pytest.raises(ChannelError, match="left unread"):
        run_stage(runtime, MapFill, program, 1, 8, {"ch_integrate_to_fill": (fill_input, 1)},
                  {"ch_fill_to_regularize": 2}, {"u": update_for(pair)})
