"""Stage 3.11 alone (kernels/mapping/regularize.cl) against host/reference/mapping/regularize.py.

Input: the fill reference's output for the conftest's keyframe with crafted neighbourhoods
(tests/mapping/_back.py Patch): the validity sum at 15 and 24, outliers that occlude (closer)
and that do not (farther), occlusion majority and tie, removal taking precedence over
occlusion, an invalid centre, distance weights, the border ranges x, y in {1, 2, w-3 / h-3,
w-2 / h-2} and windows across the band edge. Each compute unit gets its band's rows at depth 2
and emits its own rows (depth 3); every field must agree bit for bit (same float32 operations
in the same order, FP_CONTRACT OFF). Parametrised over regularisation off / on / on with occlusion removal.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.mapping import codes as K
from lsdflow.mapping.regularize import MapRegularize
from lsdflow.reference.mapping.fill import map_fill
from lsdflow.reference.mapping.regularize import map_regularize, regularize_sums, regularized_range

from ._back import Patch, compare_run, mapping_defines, place, realistic_px, ring, run_stage
from .conftest import H, W, update_for

CENTRE = {"valid": 1, "blacklisted": 0, "validity": 10, "idepth": 0.5, "var": 0.01,
          "sidepth": 0.7, "svar": 0.2, "maxgrad": 20.0, "opcode": K.OP["updated"]}
CLOSER = {"validity": 50, "idepth": 2.0, "var": 0.001}   # (2 - 0.5)^2 > 0.011: an occluder
FARTHER = {"validity": 50, "idepth": 0.1, "var": 0.001}  # (0.1 - 0.5)^2 > 0.011, behind
INLIER = {"validity": 10}
SIDES = [(-1, 0), (0, 1), (1, 0), (0, -1), (-1, -1)]
WEIGHTED = [(0, 2, {"idepth": 0.52, "var": 0.02}), (-1, -1, {"idepth": 0.49, "var": 0.005}),
            (2, -2, {"idepth": 0.51, "var": 0.01, "validity": 7})]
ALONE = {"validity": 5}

#: (name, y, x, centre, neighbours, outcome without / with occlusion removal)
PATCHES = [
    ("val_sum 15", 20, 20, {"validity": 5}, ring([{"validity": 5}] * 2, SIDES[:2]), ("removed",) * 2),
    ("val_sum 24", 20, 40, {"validity": 8}, ring([{"validity": 8}] * 2, SIDES[:2]), ("smoothed",) * 2),
    ("occluders tie", 20, 60, {}, ring([INLIER] * 2 + [CLOSER] * 3, SIDES), ("smoothed",) * 2),
    ("occluded", 20, 80, {"validity": 30}, ring([CLOSER] * 2, SIDES[:2]), ("smoothed", "occluded")),
    ("farther outliers", 20, 100, {"validity": 30}, ring([FARTHER] * 3, SIDES[:3]), ("smoothed",) * 2),
    ("removal before occlusion", 20, 120, {"validity": 5}, ring([CLOSER] * 3, SIDES[:3]), ("removed",) * 2),
    ("invalid centre", 20, 140, {"valid": 0}, ring([INLIER] * 4, SIDES[:4]), ("unchanged",) * 2),
    ("distance weights", 20, 160, {"validity": 30}, WEIGHTED, ("smoothed",) * 2),
    ("x = 1", 50, 1, ALONE, (), ("unchanged",) * 2),
    ("x = 2", 70, 2, ALONE, (), ("removed",) * 2),
    ("x = w-3", 50, W - 3, ALONE, (), ("removed",) * 2),
    ("x = w-2", 70, W - 2, ALONE, (), ("unchanged",) * 2),
    ("y = 1", 1, 50, ALONE, (), ("unchanged",) * 2),
    ("y = 2", 2, 70, ALONE, (), ("removed",) * 2),
    ("y = h-3", H - 3, 50, ALONE, (), ("removed",) * 2),
    ("y = h-2", H - 2, 70, ALONE, (), ("unchanged",) * 2),
    ("band edge - 1", 119, 100, ALONE, (), ("removed",) * 2),
    ("band edge", 120, 120, {"validity": 30}, WEIGHTED, ("smoothed",) * 2),
    ("band edge + 1", 121, 140, {"validity": 30}, ring([CLOSER] * 2, SIDES[:2]), ("smoothed", "occluded")),
]

MODES = {"off": {"regularize": False}, "on": {"regularize": True},
         "occlusions": {"regularize": True, "remove_occlusions": True}}


def crafted_px(pair, state) -> np.ndarray:
    u = update_for(pair)
    px = map_fill(realistic_px(pair, state, u), u)
    for _, y, x, centre, neighbours, _ in PATCHES:
        place(px, Patch(y, x, {**CENTRE, **centre}, neighbours))
    return px


@pytest.fixture(scope="module")
def reg_input(pair, state):
    return crafted_px(pair, state)


@pytest.mark.parametrize("mode", sorted(MODES))
#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_regularize_matches_reference(runtime, pair, reg_input, unroll, cu, mode):
    u = update_for(pair, **MODES[mode])
    expected = map_regularize(reg_input, u)
    program = runtime.program("mapping/regularize.cl", mapping_defines(unroll, cu))
    run = run_stage(runtime, MapRegularize, program, cu, unroll,
                    {"ch_fill_to_regularize": (reg_input, 2)}, {"ch_regularize_to_pack": 3},
                    {"u": u})
    compare_run(run, "ch_regularize_to_pack", expected, f"regularize[{mode}]")


def test_regularize_off_passes_everything_through(pair, reg_input):
    out = map_regularize(reg_input, update_for(pair, regularize=False))
    assert out.tobytes() == reg_input.tobytes()


def _outcome(before, after) -> str:
    if before.tobytes() == after.tobytes():
        return "unchanged"
    if after["opcode"] & K.OP_REG_REMOVED:
        return "removed"
    if after["opcode"] & K.OP_OCCLUDED:
        return "occluded"
    return "smoothed"


@pytest.mark.parametrize("occlusions", [False, True])
def test_crafted_patches_take_their_branch(pair, reg_input, occlusions):
    mode = "occlusions" if occlusions else "on"
    out = map_regularize(reg_input, update_for(pair, **MODES[mode]))
    got = [(name, _outcome(reg_input["h"][y, x], out["h"][y, x]), want[int(occlusions)])
           for name, y, x, _, _, want in PATCHES]
    wrong = [g for g in got if g[1] != g[2]]
    assert not wrong, f"patches with the wrong outcome (name, got, expected): {wrong}"
    for name, y, x, _, _, want in PATCHES:
        b, a = reg_input["h"][y, x], out["h"][y, x]
        if want[int(occlusions)] == "removed":
            assert (a["valid"], a["blacklisted"]) == (0, b["blacklisted"] - 1), name
        elif want[int(occlusions)] == "occluded":
            assert (a["valid"], a["blacklisted"]) == (0, b["blacklisted"]), name
        elif want[int(occlusions)] == "smoothed":
            assert (a["idepth"], a["var"], a["valid"]) == (b["idepth"], b["var"], 1), name


def test_smoothed_idepth_is_the_distance_weighted_mean(pair, reg_input):
    """The 'distance weights' patch: weights 1 / (var + (dx^2 + dy^2) 0.075^2) (float64)."""
    out = map_regularize(reg_input, update_for(pair))
    cells = [(0, 0, 0.5, 0.01)] + [(dy, dx, f["idepth"], f["var"]) for dy, dx, f in WEIGHTED]
    wts = np.array([1 / (var + (dx * dx + dy * dy) * 0.075 ** 2) for dy, dx, _, var in cells])
    ids = np.array([d for _, _, d, _ in cells])
    assert abs(out["h"]["sidepth"][20, 160] - np.sum(wts * ids) / np.sum(wts)) < 1e-6
    assert abs(out["h"]["svar"][20, 160] - 1 / np.sum(wts)) < 1e-6 / np.sum(wts)


def test_inputs_hit_every_branch(pair, reg_input):
    s = regularize_sums(reg_input)
    hyp = reg_input["h"]
    inside = regularized_range(H, W) & (hyp["valid"] != 0)
    plain = map_regularize(reg_input, update_for(pair))
    occl = map_regularize(reg_input, update_for(pair, **MODES["occlusions"]))
    removed = (plain["h"]["opcode"] & K.OP_REG_REMOVED) != 0
    occluded = (occl["h"]["opcode"] & K.OP_OCCLUDED) != 0
    y, x = np.mgrid[0:H, 0:W]
    cases = {
        "removed (val_sum < 24)": removed,
        "smoothed with val_sum exactly 24": inside & (s["val_sum"] == 24) & ~removed,
        "outliers in a kept window": inside & ~removed & (s["n_occ"] > 0),
        "occluded": occluded,
        "occluders in a kept, not occluded window": inside & ~removed & ~occluded & (s["n_occ"] > 0),
        "removed at x = 2 / w-3": removed & ((x == 2) | (x == W - 3)),
        "removed at y = 2 / h-3": removed & ((y == 2) | (y == H - 3)),
        "valid pixels left alone on the border": (hyp["valid"] != 0) & ~regularized_range(H, W),
    }
    missing = [k for k, m in cases.items() if not np.any(m)]
    assert not missing, f"branches never exercised: {missing}"
    assert np.count_nonzero(removed) > 50 and np.count_nonzero(occluded) > 5, "realistic cases too"
