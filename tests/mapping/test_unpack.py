"""Stage 3.1 alone (kernels/mapping/unpack.cl) against host/reference/mapping/unpack.py.

The kernel reads the records and the keyframe image from memory and writes, per compute unit,
the blocks of its depth-0 rows. Inputs: the conftest's mapped state on the rendered keyframe,
and records with every 8-bit field at its extremes (sign extension of blacklisted, 255 in the
unsigned fields, special float values). Everything must agree bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from lsdflow.mapping.layout import DEPTH_INPUT, bands
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.mapping.unpack import MapUnpack
from lsdflow.reference.mapping.unpack import map_unpack

from ._front import (assert_fields, cu_rows, device_buffer, pixel_namer, run_stage,
                     stage_program, unblock)
from .conftest import update_for


def extreme_records(shape: tuple[int, int], seed: int = 5) -> np.ndarray:
    """Records with random bytes over the full ranges and special floats (NaN, inf, -0, tiny)."""
    rng = np.random.default_rng(seed)
    rec = np.zeros(shape, MAP_RECORD)
    rec["valid"] = rng.integers(0, 2, shape)
    rec["blacklisted"] = rng.integers(-128, 128, shape)
    rec["validity"] = rng.integers(0, 256, shape)
    rec["opcode"] = rng.integers(0, 256, shape)
    specials = np.array([np.nan, np.inf, -np.inf, -0.0, 1e-45, -1.0, 3.4e38], np.float32)
    for f in ("next_stereo", "idepth", "var", "sidepth", "svar"):
        v = rng.normal(0, 10, shape).astype(np.float32)
        pick = rng.random(shape) < 0.1
        v[pick] = rng.choice(specials, int(pick.sum()))
        rec[f] = v
    rec.reshape(-1)[:4]["blacklisted"] = [-128, -1, 127, 0]
    rec.reshape(-1)[:4]["validity"] = [255, 0, 128, 1]
    return rec


def _run_unpack(runtime, pair, records, unroll, cu):
    h, w = records.shape
    u = update_for(pair)
    program = stage_program(runtime, "unpack", unroll, cu)
    rows = cu_rows(h, cu, DEPTH_INPUT)
    cap = max((r1 - r0) * w // unroll for r0, r1 in rows)
    out = run_stage(runtime, MapUnpack, program, cu, unroll, {},
                    {"u": u, "bands": device_buffer(runtime, bands(h, cu)),
                     "records": device_buffer(runtime, records),
                     "kf_image": device_buffer(runtime, pair.kf_image)},
                    {"ch_unpack_to_check": cap})
    return [unblock(b, "map_unpacked", unroll) for b in out["ch_unpack_to_check"]], rows


@pytest.mark.parametrize("records_kind", ["mapped", "extreme"])
@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 8, 16])
def test_unpack_matches_reference_per_compute_unit(runtime, pair, state, unroll, cu, records_kind):
    records = state if records_kind == "mapped" else extreme_records(state.shape)
    got, rows = _run_unpack(runtime, pair, records, unroll, cu)
    ref = map_unpack(records, pair.kf_image)
    w = records.shape[1]
    for c, (r0, r1) in enumerate(rows):
        assert_fields(got[c], ref[r0:r1].reshape(-1), f"unpack CU {c} rows [{r0}, {r1})",
                      pixel_namer(r0, w))


def test_unpack_widens_bytes_with_sign_of_blacklisted_only(runtime, pair, state):
    records = extreme_records(state.shape)
    got, _ = _run_unpack(runtime, pair, records, 8, 1)
    h = got[0]["h"][:4]
    assert h["blacklisted"].tolist() == [-128, -1, 127, 0]
    assert h["validity"].tolist() == [255, 0, 128, 1]
    assert np.array_equal(got[0]["intensity"], pair.kf_image.reshape(-1))
