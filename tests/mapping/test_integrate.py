"""Stage 3.9 alone (kernels/mapping/integrate.cl) against host/reference/mapping/integrate.py.

Inputs: the conftest's keyframe state turned into realistic observations (tests/mapping/_back.py
realistic_obs) with crafted pixels for every action x code combination written over the first
pixels of row 5: the validity cap, the skip increment (L < 3, L < 1.5, both parities, both
increment bases), the MAX_VAR removals, UNZERO of created and fused inverse depths. Each
compute unit gets its band's rows at depth 1 through the emulated FIFO; every field must agree
bit for bit (same float32 operations in the same order, FP_CONTRACT OFF).
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.mapping import codes as K
from lsdflow.mapping.integrate import MapIntegrate
from lsdflow.mapping.types import POINT
from lsdflow.reference.mapping.integrate import map_integrate, skip_increment_base

from ._back import compare_run, mapping_defines, realistic_obs, run_stage
from .conftest import update_for

OPS = K.OP
VALID = dict(valid=1, blacklisted=0, validity=20, opcode=3, next_stereo=0.0, idepth=0.5,
             var=0.01, sidepth=0.5, svar=0.01)
INVALID = dict(valid=0, blacklisted=-1, validity=0, opcode=3, next_stereo=0.0, idepth=0.0,
               var=0.0, sidepth=0.0, svar=0.0)


def _case(name, action, code, expect, hyp=None, maxgrad=50.0, rho=0.0, var_obs=0.0, epl=10.0,
          **h):
    return {"name": name, "action": action, "code": code, "expect": OPS[expect],
            "h": {**(hyp or (VALID if action != K.ACT_CREATE else INVALID)), **h},
            "maxgrad": maxgrad, "rho": rho, "var_obs": var_obs, "epl_length": epl}


A, C = K.ACT_CREATE, K.ACT_UPDATE
#: every action x code combination and the numeric corner cases, with the expected outcome
CASES = [
    _case("pass", K.ACT_PASS, K.CODE_NONE, "none"),
    _case("inv", K.ACT_INVALIDATE, K.CODE_NONE, "invalidated_grad"),
    _case("sg", K.ACT_SKIP_GRAD, K.CODE_NONE, "skip_grad", hyp=INVALID),
    _case("sb", K.ACT_SKIP_BLACKLIST, K.CODE_NONE, "skip_blacklist", blacklisted=-3),
    _case("sgood", K.ACT_SKIP_GOOD, K.CODE_NONE, "skip_good", next_stereo=13.0),
    _case("st", K.ACT_SKIP_TRACKING, K.CODE_NONE, "skip_tracking"),
    _case("c_epl", A, K.CODE_EPL, "create_epl"),
    _case("c_none", A, K.CODE_NONE, "create_epl"),
    _case("c_oob", A, K.CODE_OOB, "create_oob"),
    _case("c_fail", A, K.CODE_FAILED, "create_failed"),
    _case("c_nf", A, K.CODE_NOT_FOUND, "create_not_found"),
    _case("c_ar", A, K.CODE_ARITH, "create_arith"),
    _case("c_ok", A, K.CODE_OK, "created", rho=0.4, var_obs=0.01),
    _case("c_var", A, K.CODE_OK, "create_var", rho=0.4, var_obs=0.3),
    _case("c_eq", A, K.CODE_OK, "created", rho=0.4, var_obs=0.25),            # == MAX_VAR is kept
    _case("c_z", A, K.CODE_OK, "created", rho=0.0, var_obs=0.01),            # UNZERO -> +1e-10
    _case("c_nz", A, K.CODE_OK, "created", rho=-1e-12, var_obs=0.01),         # UNZERO -> -1e-10
    _case("c_neg", A, K.CODE_OK, "created", rho=-0.3, var_obs=0.01),           # negative idepth allowed
    _case("u_epl", C, K.CODE_EPL, "update_epl"),
    _case("u_none", C, K.CODE_NONE, "update_epl"),
    _case("u_oob", C, K.CODE_OOB, "update_oob"),
    _case("u_fail", C, K.CODE_FAILED, "update_failed"),                         # var 0.011, kept
    _case("u_fail_rm", C, K.CODE_FAILED, "update_failed", var=0.24),              # 0.264 > MAX_VAR: removed
    _case("u_fail_v3", C, K.CODE_FAILED, "update_failed", validity=3),            # validity clamped at 0
    _case("u_nf", C, K.CODE_NOT_FOUND, "update_not_found"),
    _case("u_ar", C, K.CODE_ARITH, "update_arith"),
    _case("u_inc", C, K.CODE_OK, "update_inconsistent", rho=0.9, var_obs=0.01),
    _case("u_inc_rm", C, K.CODE_OK, "update_inconsistent", rho=0.9, var_obs=0.01, var=0.24),  # removed
    _case("u_ok", C, K.CODE_OK, "updated", rho=0.52, var_obs=0.01, epl=10.0),
    _case("u_L2", C, K.CODE_OK, "updated", rho=0.52, var_obs=0.01, epl=2.0),     # L < 3: skip, even
    _case("u_L2odd", C, K.CODE_OK, "updated", rho=0.52, var_obs=0.01, epl=2.00015),  # odd parity
    _case("u_L1", C, K.CODE_OK, "updated", rho=0.52, var_obs=0.01, epl=1.0),     # L < 1.5: inc * 3
    _case("u_cap", C, K.CODE_OK, "updated", rho=0.52, var_obs=0.01, maxgrad=10.0, validity=12),  # cap
    _case("u_nocap", C, K.CODE_OK, "updated", rho=0.52, var_obs=0.01, maxgrad=100.0, validity=10),
    _case("u_var", C, K.CODE_OK, "updated", rho=0.5, var_obs=0.2, var=1e-6),  # fused var not smaller
    _case("u_z", C, K.CODE_OK, "updated", rho=0.0, var_obs=0.01, idepth=0.0, sidepth=0.0),  # UNZERO
]
CRAFT_ROW, CRAFT_X0 = 5, 4


def crafted_obs() -> np.ndarray:
    obs = np.zeros(len(CASES), POINT["map_obs"])
    for i, c in enumerate(CASES):
        for k, v in c["h"].items():
            obs["h"][k][i] = v
        for k in ("action", "code", "maxgrad", "rho", "var_obs", "epl_length"):
            obs[k][i] = c[k]
        obs["steps"][i] = 7 if c["code"] == K.CODE_OK else 0
    return obs


def obs_image(pair, state, u) -> np.ndarray:
    obs = realistic_obs(pair, state, u, seed=3)
    obs[CRAFT_ROW, CRAFT_X0:CRAFT_X0 + len(CASES)] = crafted_obs()
    return obs


UPDATES = {"inc_base_3": {}, "inc_base_12.5": {"frames_tracked": 100, "frames_mapped": 3}}


@pytest.fixture(scope="module", params=sorted(UPDATES))
def scenario(request, pair, state):
    u = update_for(pair, **UPDATES[request.param])
    obs = obs_image(pair, state, u)
    return request.param, u, obs, map_integrate(obs, u)


#: (lanes, compute units): the full 2 x 2 grid of 1 / 8 lanes and 1 / 2 units, plus 16 lanes on
#: three units (a middle band with halos on both sides)
@pytest.mark.parametrize("unroll, cu", [(1, 1), (1, 2), (8, 1), (8, 2), (16, 3)],
                         ids=lambda v: str(v))
def test_integrate_matches_reference(runtime, scenario, unroll, cu):
    name, u, obs, expected = scenario
    program = runtime.program("mapping/integrate.cl", mapping_defines(unroll, cu))
    run = run_stage(runtime, MapIntegrate, program, cu, unroll,
                    {"ch_depth_to_integrate": (obs, 1)}, {"ch_integrate_to_fill": 1}, {"u": u})
    compare_run(run, "ch_integrate_to_fill", expected, f"integrate[{name}]")


def test_crafted_cases_take_their_branch(update):
    out = map_integrate(crafted_obs(), update)
    got = out["h"]["opcode"]
    bad = [(c["name"], K.OP_NAMES[g], K.OP_NAMES[c["expect"]]) for g, c in zip(got, CASES)
           if g != c["expect"]]
    assert not bad, f"crafted cases with the wrong outcome (name, got, expected): {bad}"


def test_crafted_state_changes(update):
    """The field changes of the crafted cases, against the formulas of design 3.9."""
    obs = crafted_obs()
    o = map_integrate(obs, update)["h"]
    i = {c["name"]: n for n, c in enumerate(CASES)}
    assert len(i) == len(CASES), "case names are unique"
    assert o["valid"][i["inv"]] == 0
    assert [o["blacklisted"][i[k]] for k in ("c_oob", "c_fail", "c_nf", "c_ar")] == [-1, -2, -2, -1]
    assert (o["valid"][i["c_ok"]], o["validity"][i["c_ok"]], o["blacklisted"][i["c_ok"]]) == (1, 5, 0)
    assert o["sidepth"][i["c_ok"]] == -1 and o["svar"][i["c_ok"]] == -1
    assert o["idepth"][i["c_z"]] == np.float32(1e-10) and o["idepth"][i["c_nz"]] == np.float32(-1e-10)
    assert o["idepth"][i["c_neg"]] == np.float32(-0.3)
    assert (o["valid"][i["u_fail"]], o["validity"][i["u_fail"]]) == (1, 15)
    assert o["var"][i["u_fail"]] == np.float32(0.01) * np.float32(1.1)
    assert (o["valid"][i["u_fail_rm"]], o["blacklisted"][i["u_fail_rm"]]) == (0, -1)
    assert o["validity"][i["u_fail_v3"]] == 0
    assert (o["valid"][i["u_inc"]], o["valid"][i["u_inc_rm"]], o["blacklisted"][i["u_inc_rm"]]) == (1, 0, 0)
    ref = np.float32(update["ref_id"])
    assert o["next_stereo"][i["u_ok"]] == 0                      # L >= 3: unchanged
    assert o["next_stereo"][i["u_L2"]] == ref + np.float32(3)     # max(3, 12 / 8) + 0
    assert o["next_stereo"][i["u_L2odd"]] == ref + np.float32(4)  # + (20001 % 2)
    assert o["next_stereo"][i["u_L1"]] == ref + np.float32(9)     # (3 + 0) * 3
    assert o["validity"][i["u_cap"]] == 14                        # (int)(5 + 10 * 250 / 255)
    assert o["validity"][i["u_nocap"]] == 15
    assert o["var"][i["u_var"]] == np.float32(1e-6) and o["var"][i["u_ok"]] < np.float32(0.01)
    assert o["idepth"][i["u_z"]] == np.float32(1e-10)


def test_skip_increment_bases(pair):
    assert skip_increment_base(update_for(pair)) == np.float32(3)
    assert skip_increment_base(update_for(pair, frames_tracked=100, frames_mapped=3)) == np.float32(12.5)


def test_inputs_hit_every_branch(scenario):
    _, _, obs, out = scenario
    op = out["h"]["opcode"]
    hin, hout = obs["h"], out["h"]
    counts = np.bincount(op.reshape(-1), minlength=K.OP_OUTCOMES)
    assert np.all(counts[:K.OP_OUTCOMES] > 0), f"outcomes never hit: {np.flatnonzero(counts == 0)}"
    realistic = np.ones(op.shape, bool)
    realistic[CRAFT_ROW, CRAFT_X0:CRAFT_X0 + len(CASES)] = False
    assert np.all(np.bincount(op[realistic], minlength=K.OP_OUTCOMES) > 0), \
        "the realistic observations alone hit every outcome"
    fused = op == OPS["updated"]
    epl = obs["epl_length"]
    hits = {
        "create blacklist decrement": np.isin(op, [OPS["create_failed"], OPS["create_not_found"]])
        & (hout["blacklisted"] == hin["blacklisted"] - 1),
        "update -2 removal": (op == OPS["update_failed"]) & (hout["valid"] == 0),
        "update -2 kept": (op == OPS["update_failed"]) & (hout["valid"] == 1),
        "inconsistent removal": (op == OPS["update_inconsistent"]) & (hout["valid"] == 0),
        "inconsistent kept": (op == OPS["update_inconsistent"]) & (hout["valid"] == 1),
        "validity cap": fused & (hout["validity"] < hin["validity"] + 5),
        "no validity cap": fused & (hout["validity"] == hin["validity"] + 5),
        "fused variance smaller": fused & (hout["var"] < hin["var"]),
        "fused variance kept": fused & (hout["var"] == hin["var"]),
        "skip 1.5 <= L < 3": fused & (epl < 3) & (epl >= 1.5),
        "skip L < 1.5": fused & (epl < 1.5),
        "no skip L >= 3": fused & (epl >= 3),
        "parity 1": fused & (epl < 3) & (np.fmod((epl * np.float32(10000)).astype(np.int32), 2) == 1),
    }
    missing = [k for k, v in hits.items() if not np.any(v)]
    assert not missing, f"branches never hit: {missing}"
