"""map_depth alone (kernels/mapping/depth.cl) against host/reference/mapping/depth.py.

Input: a (H, W) bypass image of map_epl built here (epipolar runs concurrently elsewhere) and one
match per scan pixel:
* realistic scan pixels: tests/mapping/_fast.py scan_jobs on the rendered pair, their matches
  from the reference fast part (generate, fetch, subpixel, lpu) on the reference frame;
* pixels without a scan interleaved everywhere: every action, and create / update pixels whose
  epipolar code is EPL, OOB or ARITH (they keep their code);
* crafted lanes (:data:`CRAFTED`) that force every branch: not found before and after sub-pixel
  refinement (also only because refinement raised the error), ambiguous (non-adjacent second),
  an adjacent or absent second best, every sub-pixel case, vertical epipolar lines.
Compute unit c gets the blocks of its rows at depth 1 and the matches of the scan pixels among
them, in row-major order (lane order within a block). Every field agrees bit for bit, rho and
var_obs (divisions and a square root) included: PoCL's division and sqrt are correctly rounded
and the kernel does the reference's float32 operations in the same order.
"""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from lsdflow.mapping.codes import (ACT_CREATE, ACT_UPDATE, CODE_ARITH, CODE_EPL, CODE_FAILED,
                                CODE_NONE, CODE_NOT_FOUND, CODE_OK, CODE_OOB, CODE_SCAN)
from lsdflow.mapping.depth import MapDepth
from lsdflow.mapping.layout import band_rows, bands
from lsdflow.mapping.types import MAP_MATCH, POINT, from_blocks, records_to_hyp, to_blocks
from lsdflow.reference.mapping import depth as ref
from lsdflow.reference.mapping.depth import depth_trace, map_depth

from ._fast import (assert_same, bands_buffer, fast_chain, mapping_defines, raw_gradients,
                    run_stage, scan_jobs)

f32 = np.float32

#: crafted lanes: (name, match fields, epl fields, (expected stop, expected sub-pixel case)).
#: Unless overridden: err_best 100, err_second 1000, i_best 5, i_second 6, err_pre = err_post
#: = 150, diff_pre = 50, diff_post = 150 (gpp = -100, gpt = +50, gqt = +50, gqq = 0: PRE), n 12;
#: the epipolar fields of a realistic, mostly horizontal scan pixel.
CRAFTED = [
    ("not_found", {"err_best": 6000}, {}, (ref.STOP_NOT_FOUND, None)),
    ("no_best_nan", {"err_best": np.inf, "err_second": np.inf, "i_best": -1, "i_second": -1,
                     "err_pre": -1, "err_post": -1, "diff_pre": -1, "diff_post": -1}, {},
     (ref.STOP_NOT_FOUND, None)),
    ("ambiguous", {"i_second": 9, "err_second": 120}, {}, (ref.STOP_FAILED, None)),
    ("far_second_clear", {"i_second": 9, "err_second": 200, "err_pre": 40, "err_post": 200}, {},
     (ref.STOP_OK, ref.SUB_FLAT)),
    ("adjacent_second_close", {"i_second": 4, "err_second": 101}, {},
     (ref.STOP_OK, ref.SUB_PRE)),
    ("no_second", {"i_best": 0, "i_second": -1, "err_second": np.inf, "err_pre": -1,
                   "diff_pre": -1, "err_post": -1, "diff_post": -1, "n": 1}, {},
     (ref.STOP_OK, ref.SUB_END)),
    ("best_first", {"i_best": 0, "i_second": 1, "err_pre": -1, "diff_pre": -1}, {},
     (ref.STOP_OK, ref.SUB_END)),
    ("best_last", {"i_best": 11, "i_second": 10, "err_post": -1, "diff_post": -1}, {},
     (ref.STOP_OK, ref.SUB_END)),
    ("slope", {"diff_post": 50}, {}, (ref.STOP_OK, ref.SUB_SLOPE)),
    ("two_crossings", {"err_pre": 80, "err_post": 120}, {}, (ref.STOP_OK, ref.SUB_TWO)),
    ("pre", {"err_pre": 80, "err_post": 200}, {}, (ref.STOP_OK, ref.SUB_PRE)),
    ("post", {"err_pre": 40, "err_post": 120}, {}, (ref.STOP_OK, ref.SUB_POST)),
    ("no_crossing", {"err_pre": 40, "err_post": 200}, {}, (ref.STOP_OK, ref.SUB_FLAT)),
    ("not_found_subpixel", {"err_best": 3000, "err_pre": -1, "diff_pre": -1}, {"grad_along": 100},
     (ref.STOP_NOT_FOUND_SUB, ref.SUB_END)),
    # gpt = -100, gpp = +50, gqt = -100, gqq = -50: PRE raises E from 1400 to 1466.7 > 1440
    ("not_found_after_refinement", {"err_best": 1400, "diff_pre": 1500, "err_pre": 1450,
                                    "diff_post": 1300, "err_post": 1250, "err_second": 5000},
     {"grad_along": 49}, (ref.STOP_NOT_FOUND_SUB, ref.SUB_PRE)),
    ("vertical", {}, {"swap_steps": True}, (ref.STOP_OK, ref.SUB_PRE)),
    ("vertical_no_crossing", {"err_pre": 40, "err_post": 200}, {"swap_steps": True},
     (ref.STOP_OK, ref.SUB_FLAT)),
    ("vertical_post", {"err_pre": 40, "err_post": 120}, {"swap_steps": True},
     (ref.STOP_OK, ref.SUB_POST)),
]
_BASE_MATCH = {"err_best": 100, "err_second": 1000, "err_pre": 150, "err_post": 150,
               "diff_pre": 50, "diff_post": 150, "i_best": 5, "i_second": 6, "n": 12}
#: where the crafted lanes go: (row, first column, column stride). The rows lie in compute unit
#: 0 only, in both (the overlap of the depth-1 rows of 2 CUs) and in compute unit 1 only; a
#: stride of 2 interleaves non-scan lanes, 1 packs whole blocks with scans.
_PLACES = [(20, 16, 2), (119, 64, 1), (200, 97, 3)]


def _crafted_pixels() -> list[tuple[int, int, int]]:
    """(case index, y, x) of every crafted lane."""
    return [(i, y, x0 + stride * i) for y, x0, stride in _PLACES for i in range(len(CRAFTED))]


def _subset(scans, keep: np.ndarray):
    """The scans at indices ``keep`` (every per-scan array of the ScanSet indexed)."""
    return replace(scans, **{f.name: getattr(scans, f.name)[keep] for f in fields(scans)})


def build_inputs(pair, state, update, seed: int = 3) -> tuple[np.ndarray, np.ndarray, object]:
    """(epl (H, W) map_epl, match image (H, W) MAP_MATCH (used at scan pixels), the realistic
    scans, without those at crafted pixels)."""
    rng = np.random.default_rng(seed)
    h, w = pair.kf_image.shape
    crafted = _crafted_pixels()
    scans = scan_jobs(pair, update, pair.kf_image, fraction=0.2, seed=seed)
    taken = {(y, x) for _, y, x in crafted}
    scans = _subset(scans, np.array([(int(y), int(x)) not in taken
                                     for y, x in zip(scans.y, scans.x)]))
    matches = fast_chain(scans.jobs, pair.ref_image, 8)["ch_lpu_to_depth"]
    gx, gy = raw_gradients(pair.kf_image)
    epl = np.zeros((h, w), POINT["map_epl"])
    epl["h"] = records_to_hyp(state)
    epl["maxgrad"] = pair.maxgrad
    epl["gx"], epl["gy"] = gx, gy
    # pixels without a scan: any action; create / update ones failed in the epipolar stage
    epl["action"] = rng.integers(0, 8, (h, w))
    attempted = (epl["action"] == ACT_CREATE) | (epl["action"] == ACT_UPDATE)
    epl["code"] = np.where(attempted, rng.choice([CODE_EPL, CODE_OOB, CODE_ARITH], (h, w)),
                           CODE_NONE)
    ys, xs = scans.y, scans.x
    epl["action"][ys, xs] = np.where(epl["h"]["valid"][ys, xs] != 0, ACT_UPDATE, ACT_CREATE)
    epl["code"][ys, xs] = CODE_SCAN
    for field, value in [("epx", scans.epx), ("epy", scans.epy), ("lambda", scans.lam),
                         ("epl_length", scans.epl_length), ("sx", scans.jobs["sx"]),
                         ("sy", scans.jobs["sy"]), ("grad_along", scans.grad_along)]:
        epl[field][ys, xs] = value
    match_img = np.zeros((h, w), MAP_MATCH)
    match_img[ys, xs] = matches
    # crafted lanes copy the geometry of a realistic scan pixel whose line is clearly horizontal
    t = int(np.flatnonzero(np.abs(scans.jobs["sx"]) > 2 * np.abs(scans.jobs["sy"]))[0])
    template_e = epl[ys[t], xs[t]:xs[t] + 1].copy()
    template_m = matches[t:t + 1].copy()
    for i, y, x in crafted:
        _, m_over, e_over, _ = CRAFTED[i]
        e = template_e.copy()
        e["action"] = ACT_CREATE if epl["h"]["valid"][y, x] == 0 else ACT_UPDATE
        e["h"], e["maxgrad"] = epl["h"][y, x], epl["maxgrad"][y, x]
        e["gx"], e["gy"] = gx[y, x], gy[y, x]
        for field, value in e_over.items():
            if field == "swap_steps":
                e["sx"], e["sy"] = template_e["sy"], template_e["sx"]
            else:
                e[field] = value
        epl[y, x] = e[0]
        m = template_m.copy()
        for field, value in {**_BASE_MATCH, **m_over}.items():
            m[field] = value
        match_img[y, x] = m[0]
    return epl, match_img, scans


def scan_matches(epl: np.ndarray, match_img: np.ndarray) -> np.ndarray:
    """The matches of the scan pixels of ``epl`` in row-major order (as the LPU emits them)."""
    return match_img[epl["code"] == CODE_SCAN]


@pytest.fixture(scope="module")
def inputs(pair, state, update):
    return build_inputs(pair, state, update)


def _run(runtime, update, epl, match_img, cu, unroll):
    h, w = epl.shape
    band = bands(h, cu)
    feeds_epl, feeds_match, rows = [], [], []
    for c in range(cu):
        r0, r1 = band_rows(band, c, 1, h)
        rows.append((r0, r1))
        feeds_epl.append(to_blocks(epl[r0:r1].reshape(-1), unroll))
        feeds_match.append(scan_matches(epl[r0:r1], match_img[r0:r1]))
    program = runtime.program("mapping/depth.cl", mapping_defines(unroll=unroll, compute_units=cu))
    out = run_stage(runtime, MapDepth, program, cu, unroll, 8, 0,
                    {"ch_epipolar_to_depth": feeds_epl, "ch_lpu_to_depth": feeds_match},
                    {"u": update, "bands": bands_buffer(runtime, h, cu)},
                    {"ch_depth_to_integrate": [len(f) for f in feeds_epl]})
    return [(r0, r1, from_blocks(o, "map_obs", unroll))
            for (r0, r1), o in zip(rows, out["ch_depth_to_integrate"])]


#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_depth_matches_reference(runtime, update, inputs, unroll, cu):
    epl, match_img, _ = inputs
    h, w = epl.shape
    expected = map_depth(epl, scan_matches(epl, match_img), update)
    for r0, r1, got in _run(runtime, update, epl, match_img, cu, unroll):
        want = expected[r0:r1].reshape(-1)
        what = f"rows [{r0}, {r1}) (element i is pixel (y, x) = ({r0} + i // {w}, i % {w}))"
        # every field bit for bit, rho and var_obs included (PoCL's division and sqrt are
        # correctly rounded, and the kernel does the reference's float32 operations in order)
        assert_same(got, want, what)


def test_depth_consumes_one_match_per_scan_lane_in_lane_order(runtime, update, inputs):
    """Each match carries a distinct n; it must come out as the steps of its own pixel."""
    epl, match_img, _ = inputs
    tagged = match_img.copy()
    ys, xs = np.nonzero(epl["code"] == CODE_SCAN)
    tagged["n"][ys, xs] = 1000 + np.arange(len(ys))
    for r0, r1, got in _run(runtime, update, epl, tagged, 2, 8):
        steps = got["steps"].reshape(r1 - r0, -1)
        inside = (ys >= r0) & (ys < r1)
        np.testing.assert_array_equal(steps[ys[inside] - r0, xs[inside]],
                                      1000 + np.flatnonzero(inside))
        no_scan = epl["code"][r0:r1] != CODE_SCAN
        assert np.all(steps[no_scan] == 0)


def test_crafted_lanes_take_their_intended_branch(update, inputs):
    epl, match_img, _ = inputs
    t = depth_trace(epl, scan_matches(epl, match_img), update)
    where = {(int(y), int(x)): k for k, (y, x) in enumerate(zip(t["y"], t["x"]))}
    for i, y, x in _crafted_pixels():
        name, _, e_over, (stop, sub) = CRAFTED[i]
        k = where[(y, x)]
        assert t["stop"][k] == stop, f"{name} at ({y}, {x}): stop {ref.STOP_NAMES[t['stop'][k]]}"
        if sub is not None:
            assert t["sub"][k] == sub, \
                f"{name} at ({y}, {x}): sub-pixel {ref.SUB_NAMES[t['sub'][k]]}"
        assert bool(t["horizontal"][k]) != ("swap_steps" in e_over), f"{name}: line direction"


def test_depth_inputs_reach_every_branch(update, inputs):
    epl, match_img, _ = inputs
    t = depth_trace(epl, scan_matches(epl, match_img), update)
    obs = map_depth(epl, scan_matches(epl, match_img), update)
    for s, name in enumerate(ref.STOP_NAMES):
        assert np.count_nonzero(t["stop"] == s) >= 3, f"stop {name}"
    reached = t["stop"] >= ref.STOP_NOT_FOUND_SUB           # sub-pixel refinement evaluated
    for s, name in enumerate(ref.SUB_NAMES):
        assert np.count_nonzero(reached & (t["sub"] == s)) >= 3, f"sub-pixel case {name}"
    ok = t["stop"] == ref.STOP_OK
    assert np.count_nonzero(ok & t["horizontal"]) > 1000, "mostly horizontal lines"
    assert np.count_nonzero(ok & ~t["horizontal"]) >= 3, "mostly vertical lines"
    assert np.count_nonzero(ok & (t["rho"] < 0)) >= 3, "negative inverse depths"
    codes = {c: np.count_nonzero(obs["code"] == c) for c in
             (CODE_OK, CODE_FAILED, CODE_NOT_FOUND, CODE_EPL, CODE_OOB, CODE_ARITH, CODE_NONE)}
    assert all(v > 0 for v in codes.values()), codes
    blocks = (epl["code"] == CODE_SCAN).reshape(-1, 8).sum(axis=1)
    assert np.any(blocks == 8) and np.count_nonzero((blocks > 0) & (blocks < 8)) > 500, \
        "blocks full of scans and blocks that mix scan and non-scan lanes"


def test_non_scan_lanes_keep_their_code_and_get_no_observation(update, inputs):
    epl, match_img, _ = inputs
    obs = map_depth(epl, scan_matches(epl, match_img), update)
    no_scan = epl["code"] != CODE_SCAN
    np.testing.assert_array_equal(obs["code"][no_scan], epl["code"][no_scan])
    assert not np.any(obs["rho"][no_scan]) and not np.any(obs["var_obs"][no_scan])
    assert not np.any(obs["steps"][no_scan])
    np.testing.assert_array_equal(obs["epl_length"], epl["epl_length"])
    failed = (epl["code"] == CODE_SCAN) & (obs["code"] != CODE_OK)
    assert not np.any(obs["rho"][failed]) and np.all(obs["steps"][failed] > 0)


def test_depth_at_the_true_match_is_the_rendered_inverse_depth(update, inputs):
    """Known answer: with the match moved to the true position (no refinement), the x formula
    (these lines are mostly horizontal) gives 1 / rendered depth to 1e-4, and so does the
    y formula (steps swapped) where the line's small y extent allows (float32 positions)."""
    epl, match_img, scans = inputs
    ys, xs = scans.y, scans.x
    matches = match_img.copy()
    matches["bx"][ys, xs] = scans.jobs["px"] + scans.true_step * scans.jobs["sx"]
    matches["by"][ys, xs] = scans.jobs["py"] + scans.true_step * scans.jobs["sy"]
    matches["err_best"][ys, xs], matches["err_pre"][ys, xs] = 0, -1
    matches["i_second"][ys, xs] = matches["i_best"][ys, xs]
    for swap in (False, True):
        e = epl.copy()
        if swap:
            e["sx"][ys, xs], e["sy"][ys, xs] = epl["sy"][ys, xs], epl["sx"][ys, xs]
        t = depth_trace(e, scan_matches(e, matches), update)
        index = {(int(y), int(x)): k for k, (y, x) in enumerate(zip(t["y"], t["x"]))}
        k = np.array([index[(int(y), int(x))] for y, x in zip(ys, xs)])
        assert np.all(t["horizontal"][k] != swap)
        rel = np.abs(t["rho"][k] - scans.true_idepth) / scans.true_idepth
        if not swap:
            assert rel.max() < 1e-4, f"x formula: worst relative error {rel.max():.3g}"
        else:  # ill-conditioned on these nearly horizontal lines: the reason for the x formula
            assert np.median(rel) < 1e-4 and np.percentile(rel, 99) < 1e-2, \
                f"y formula: median {np.median(rel):.3g}, 99th pct {np.percentile(rel, 99):.3g}"


def test_depth_of_realistic_scans_is_near_the_rendered_depth(update, inputs):
    """The refined matches are within a fraction of a pixel on the ~2 px disparity of this pair:
    the median inverse-depth error is under 12 % and 98 % lie within 2 sigma_obs."""
    epl, match_img, scans = inputs
    obs = map_depth(epl, scan_matches(epl, match_img), update)
    ok = obs["code"][scans.y, scans.x] == CODE_OK
    rho = obs["rho"][scans.y, scans.x][ok]
    sd = np.sqrt(obs["var_obs"][scans.y, scans.x][ok])
    true = scans.true_idepth[ok]
    assert np.mean(ok) > 0.9
    assert np.median(np.abs(rho - true) / true) < 0.12
    assert np.mean(np.abs(rho - true) < 2 * sd) > 0.98
