"""Stage 3.12 alone (kernels/mapping/pack.cl) against host/reference/mapping/pack.py.

Input: the regularise reference's output for the conftest's keyframe (through integrate and
fill; regularised with occlusion removal), with crafted pixels that need narrowing (blacklisted beyond -128..127, validity and
opcode beyond 0..255, valid = 2), the tracking-depth threshold sidepth = -0.05 on both sides,
steps beyond MAX_STEPS and negative. Each compute unit gets its own rows (depth 3). Records,
tracking depth and heat map must equal the reference bit for bit (they are copies and
selections); every statistics bin of every compute unit exactly; the per-row float sums bit for
bit too, because kernel and reference add the same float32 values in the same (pixel) order.
"""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.mapping import codes as K
from lsdflow.mapping.layout import bands
from lsdflow.mapping.pack import MapPack
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.reference.mapping.fill import map_fill
from lsdflow.reference.mapping.pack import map_pack, pixel_stats
from lsdflow.reference.mapping.regularize import map_regularize

from ._back import mapping_defines, realistic_px, run_stage
from .conftest import H, W, update_for

#: (y, x, fields) of the crafted pixels
CRAFTED = [
    (10, 10, {"blacklisted": -130}), (10, 11, {"blacklisted": 200}),
    (10, 12, {"validity": 300}), (10, 13, {"validity": -4}),
    (10, 14, {"opcode": 300}), (10, 15, {"opcode": K.OP_OUTCOMES | K.OP_FILLED}),
    (10, 16, {"valid": 2, "sidepth": 0.8}),
    (10, 17, {"valid": 1, "sidepth": -0.05, "svar": 0.3}),
    (10, 18, {"valid": 1, "sidepth": np.nextafter(np.float32(-0.05), np.float32(-1))}),
    (10, 19, {"valid": 0, "sidepth": 0.9}),
    (10, 20, {"steps": 50}), (10, 21, {"steps": -1}),
]


def pack_input(pair, state) -> np.ndarray:
    u = update_for(pair, remove_occlusions=True)  # so that every flag occurs
    px = map_regularize(map_fill(realistic_px(pair, state, u), u), u)
    for y, x, fields in CRAFTED:
        for k, v in fields.items():
            (px if k == "steps" else px["h"])[k][y, x] = v
    return px


@pytest.fixture(scope="module")
def px(pair, state):
    return pack_input(pair, state)


def _buffer(runtime, host: np.ndarray) -> cl.Buffer:
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=host)


@pytest.mark.parametrize("cu", [1, 2])
@pytest.mark.parametrize("unroll", [1, 4, 8, 16])
def test_pack_matches_reference(runtime, pair, px, unroll, cu):
    u = update_for(pair)
    band = bands(H, cu)
    expected = map_pack(px, u, band)
    rng = np.random.default_rng(5)
    heat0 = rng.integers(0, 1000, H * W).astype(np.int32)
    host = {"records_out": np.full(H * W * MAP_RECORD.itemsize, 0xAB, np.uint8),
            "depth_idepth": np.full(H * W, 7.0, np.float32), "depth_var": np.full(H * W, 7.0, np.float32),
            "stats": np.full(cu * K.STATS, -1, np.int32), "fstats": np.full(H * K.FSTATS, 7.0, np.float32),
            "heat": heat0.copy()}
    bufs = {k: _buffer(runtime, v) for k, v in host.items()}
    program = runtime.program("mapping/pack.cl", mapping_defines(unroll, cu))
    run_stage(runtime, MapPack, program, cu, unroll, {"ch_regularize_to_pack": (px, 3)}, {},
              {"u": u, **bufs}, band)
    for k, b in bufs.items():
        cl.enqueue_copy(runtime.queue, host[k], b)
    runtime.queue.finish()
    records = host["records_out"].view(MAP_RECORD).reshape(H, W)
    for f in MAP_RECORD.names:
        bad = np.argwhere(records[f] != expected["records"][f])
        assert bad.size == 0, (f"records.{f} differs at (y, x) {bad[:5].tolist()}: "
                               f"{records[f][tuple(bad[0])]!r} vs {expected['records'][f][tuple(bad[0])]!r}")
    assert records.tobytes() == expected["records"].tobytes(), "records differ bit for bit"
    assert host["depth_idepth"].tobytes() == expected["depth_idepth"].tobytes(), "depth_idepth"
    assert host["depth_var"].tobytes() == expected["depth_var"].tobytes(), "depth_var"
    assert np.array_equal(host["heat"], heat0 + expected["scanned"].reshape(-1)), "heat"
    stats = host["stats"].reshape(cu, K.STATS)
    for c in range(cu):
        bad = np.flatnonzero(stats[c] != expected["stats"][c])
        assert bad.size == 0, (f"compute unit {c}: stats bins {bad.tolist()} = {stats[c][bad].tolist()},"
                               f" expected {expected['stats'][c][bad].tolist()}")
    fstats = host["fstats"].reshape(H, K.FSTATS)
    bad = np.flatnonzero((fstats != expected["fstats"]).any(axis=1))
    assert bad.size == 0, (f"fstats rows {bad[:5].tolist()}: {fstats[bad[:5]].tolist()} != "
                           f"{expected['fstats'][bad[:5]].tolist()}")
    assert fstats.tobytes() == expected["fstats"].tobytes()


def test_band_stats_add_up_to_the_image(pair, px):
    u = update_for(pair)
    whole = pixel_stats(px)
    for cu in (1, 2, 3):
        per_band = map_pack(px, u, bands(H, cu))["stats"]
        assert np.array_equal(per_band.sum(axis=0), whole), f"{cu} bands"
    assert whole[K.STAT_OUTCOME:K.STAT_OUTCOME + K.OP_OUTCOMES].sum() == H * W - 1  # opcode 52
    assert whole[K.STAT_STEPS:].sum() == H * W


def test_row_fstats_are_banked_sums_and_do_not_depend_on_bands(pair, px):
    """Each row: 16 banks (bank k adds x = k, k + 16, ... in order), then the banks in order."""
    u = update_for(pair)
    out = map_pack(px, u, bands(H, 2))
    assert np.array_equal(out["fstats"], map_pack(px, u, bands(H, 3))["fstats"])
    valid = px["h"]["valid"] != 0
    for y in (0, 10, 57, H - 1):
        v = np.where(valid[y], px["h"]["sidepth"][y], np.float32(0))
        banks = [np.float32(0)] * 16
        for x, value in enumerate(v):
            banks[x % 16] = np.float32(banks[x % 16] + value)
        s = np.float32(0)
        for b in banks:
            s = np.float32(s + b)
        assert out["fstats"][y, K.FSTAT_SIDEPTH_VALID] == s
        exact = np.sum(px["h"]["sidepth"][y][valid[y]], dtype=np.float64)
        assert abs(float(s) - exact) <= 1e-5 * max(abs(exact), 1.0), "float32 sum near the exact one"


def test_crafted_pixels_are_narrowed_and_thresholded(pair, px):
    out = map_pack(px, update_for(pair))
    r = out["records"]
    assert (r["blacklisted"][10, 10], r["blacklisted"][10, 11]) == (-128, 127)
    assert (r["validity"][10, 12], r["validity"][10, 13]) == (255, 0)
    assert (r["opcode"][10, 14], r["opcode"][10, 15]) == (255, K.OP_OUTCOMES | K.OP_FILLED)
    assert r["valid"][10, 16] == 1
    assert (out["depth_idepth"][10, 17], out["depth_var"][10, 17]) == (np.float32(-0.05), np.float32(0.3))
    assert (out["depth_idepth"][10, 18], out["depth_var"][10, 18]) == (-1, -1)
    assert out["depth_idepth"][10, 19] == -1
    assert (out["scanned"][10, 20], out["scanned"][10, 21]) == (1, 0)


def test_inputs_fill_every_statistics_bin(px):
    s = pixel_stats(px)
    empty = [k for k in range(K.STATS) if s[k] == 0]
    assert not empty, f"statistics bins never hit: {empty}"
    steps = np.clip(px["steps"], 0, K.MAX_STEPS)
    assert s[K.STAT_STEPS + K.MAX_STEPS] == np.count_nonzero(steps == K.MAX_STEPS) >= 2
