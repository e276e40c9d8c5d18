"""The keyframe life-cycle kernels (kernels/mapping/lifecycle.cl, run through
host/mapping/lifecycle.MapLifecycle) against host/reference/mapping/lifecycle.py.

Every output is compared bit for bit (the records' bytes). Propagation runs on the conftest's
keyframe state for the rendered pair's pose, and for a crafted pose that moves the camera
0.6 m back, so that several old pixels land on one new pixel: the test asserts that
collisions merge, drop an occluded source and replace an occluded target, all resolved in the
scan order, with the photometric test and with tracking flags.

Design points: lifecycle.cl uses no MAP_* parameter (one work-item per pixel, or one
sequential scan for propagation), so one build covers every setting here; the whole keyframe
change (propagation, the filter passes on the mapping pipeline, scale) is compared byte for
byte at the mapping pipeline's design points in tests/mapping/test_pipeline.py (KF_CASES).
"""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from lsdflow import synth
from lsdflow.lie import SE3, so3_exp
from lsdflow.mapping.lifecycle import MapLifecycle
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.reference.mapping.lifecycle import (map_init_depth, map_init_random, map_propagate,
                                              map_scale)
from lsdflow.reference.pyramid import gradient_magnitude, max_gradient

from .conftest import H, W, tracking_flags

from bitexact import assert_bitexact


@pytest.fixture(scope="module")
def lc(runtime) -> MapLifecycle:
    return MapLifecycle(runtime)


def _buf(runtime, a: np.ndarray) -> cl.Buffer:
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))


def _records_buf(runtime) -> cl.Buffer:
    return _buf(runtime, np.full(H * W * MAP_RECORD.itemsize, 0xCD, np.uint8))


def _read_records(runtime, buf: cl.Buffer) -> np.ndarray:
    out = np.empty(H * W, MAP_RECORD)
    cl.enqueue_copy(runtime.queue, out, buf)
    return out.reshape(H, W)


def _assert_records(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    assert_bitexact(actual.reshape(-1), expected.reshape(-1), what,
                    where=lambda i: f"(y {i // W}, x {i % W})")
    assert actual.tobytes() == expected.tobytes(), f"{what}: records differ bit for bit"


# ------------------------------------------------------------------------------ init ----------
def _init_maxgrad(pair) -> np.ndarray:
    mg = pair.maxgrad.copy()
    mg[50, 50:60] = 5.0                  # not strictly above the threshold
    mg[50, 60:70] = np.nextafter(np.float32(5), np.float32(6))
    mg[0, :], mg[:, W - 1] = 50.0, 50.0  # border pixels are never initialised
    return mg


def _run_random(runtime, lc, mg, seed) -> np.ndarray:
    out = _records_buf(runtime)
    lc.init_random(_buf(runtime, mg), out, W, H, seed)
    return _read_records(runtime, out)


def test_init_random_matches_reference(runtime, lc, pair):
    mg = _init_maxgrad(pair)
    _assert_records(_run_random(runtime, lc, mg, 12345), map_init_random(mg, 12345), "init_random")


def test_init_random_is_deterministic_and_seeded(runtime, lc, pair):
    mg = _init_maxgrad(pair)
    a, b = _run_random(runtime, lc, mg, 7), _run_random(runtime, lc, mg, 7)
    c = _run_random(runtime, lc, mg, 8)
    assert a.tobytes() == b.tobytes()
    v = a["valid"] == 1
    assert np.array_equal(v, c["valid"] == 1)
    assert np.mean(a["idepth"][v] != c["idepth"][v]) > 0.99, "another seed, other values"


def test_init_random_values_and_pixels(pair):
    mg = _init_maxgrad(pair)
    rec = map_init_random(mg, 3)
    y, x = np.mgrid[0:H, 0:W]
    want = (x >= 1) & (x <= W - 2) & (y >= 1) & (y <= H - 2) & (mg > 5)
    assert np.array_equal(rec["valid"] == 1, want)
    assert not rec["valid"][50, 50:60].any() and rec["valid"][50, 60:70].all()
    v = rec[want]
    assert np.all(v["idepth"] >= 0.5) and np.all(v["idepth"] <= 1.5)
    steps = (v["idepth"].astype(np.float64) - 0.5) * 1e5  # multiples of 1e-5 (float32-rounded)
    assert np.max(np.abs(steps - np.round(steps))) < 0.02
    assert abs(np.mean(v["idepth"]) - 1.0) < 0.01, "uniform on [0.5, 1.5]"
    assert np.array_equal(v["sidepth"], v["idepth"])
    assert np.all(v["var"] == np.float32(0.125)) and np.all(v["svar"] == np.float32(0.125))
    assert np.all(v["validity"] == 20) and np.all(v["blacklisted"] == 0)
    assert rec[~want].tobytes() == np.zeros(np.count_nonzero(~want), MAP_RECORD).tobytes()


def test_init_depth_matches_reference(runtime, lc, pair):
    depth = pair.kf_depth.copy()
    depth[10, 10:14] = [0.0, -1.0, np.inf, np.nan]
    out = _records_buf(runtime)
    lc.init_depth(_buf(runtime, depth), out, W, H)
    got = _read_records(runtime, out)
    ref = map_init_depth(depth)
    _assert_records(got, ref, "init_depth")
    assert not ref["valid"][10, 10:14].any() and ref["valid"][10, 14]
    assert ref["var"][10, 14] == np.float32(1e-4) and ref["idepth"][10, 14] == np.float32(1) / depth[10, 14]


# ------------------------------------------------------------------------- propagate ---------
def _zoom_out(pair):
    """(T_old_to_new, new image, new maxgrad): the camera 0.6 m back and slightly turned."""
    T = SE3(so3_exp([0.01, -0.015, 0.005]), [0.02, -0.01, 0.6])
    c2w_new = pair.kf_pose.matrix() @ np.linalg.inv(T.matrix())
    pc = synth.default_camera(W, H)
    img, _ = synth.render(synth.make_scene(0), c2w_new, pc, supersample=2)
    img = np.clip(np.rint(img), 0, 255).astype(np.float32)
    return T, img, max_gradient(gradient_magnitude(img))


@pytest.fixture(scope="module")
def poses(pair):
    ref_mg = max_gradient(gradient_magnitude(pair.ref_image))
    return {"pair": (pair.kf_to_ref, pair.ref_image, ref_mg), "zoom_out": _zoom_out(pair)}


def _propagate(runtime, lc, pair, state, old_image, T, new_image, new_mg, flags):
    out = _records_buf(runtime)
    lc.propagate(_buf(runtime, state), _buf(runtime, old_image), _buf(runtime, new_image),
                 _buf(runtime, new_mg), out, pair.camera, T,
                 None if flags is None else _buf(runtime, flags))
    return _read_records(runtime, out)


@pytest.mark.parametrize("use_flags", [False, True])
@pytest.mark.parametrize("pose", ["pair", "zoom_out"])
def test_propagate_matches_reference(runtime, lc, pair, state, poses, pose, use_flags):
    T, new_image, new_mg = poses[pose]
    flags = tracking_flags(pair) if use_flags else None
    got = _propagate(runtime, lc, pair, state, pair.kf_image, T, new_image, new_mg, flags)
    u = MapLifecycle.propagation_update(pair.camera, T, use_flags)
    counts: dict = {}
    ref = map_propagate(state, pair.kf_image, new_image, new_mg, u, flags, counts)
    _assert_records(got, ref, f"propagate[{pose}, flags={use_flags}]")
    assert counts["written"] > 1000, counts
    assert counts["rejected"] > 0, counts
    if pose == "zoom_out":
        for path in ("merged", "occluded", "replaced"):
            assert counts.get(path, 0) > 0, f"collision path {path!r} never taken: {counts}"
    else:  # the pair's baseline moves the image border pixels out
        assert counts["out_of_bounds"] > 0, counts


def test_propagated_hypotheses_follow_the_rules(pair, state, poses):
    T, new_image, new_mg = poses["zoom_out"]
    u = MapLifecycle.propagation_update(pair.camera, T, False)
    ref = map_propagate(state, pair.kf_image, new_image, new_mg, u)
    v = ref["valid"] == 1
    assert np.all(ref["sidepth"][v] == -1) and np.all(ref["svar"][v] == -1)
    assert np.all(ref["blacklisted"] == 0) and np.all(ref["next_stereo"] == 0)
    assert np.all(new_mg[v] >= 5), "targets have gradient"
    # moving back, inverse depths shrink: 1 / (z + 0.6) < 1 / z for the scene's 1.6 - 4 m
    assert np.median(ref["idepth"][v]) < np.median(state["sidepth"][state["valid"] == 1])
    assert np.count_nonzero(ref["validity"][v] > 80) > 0, "merged validities add up"


def test_collisions_resolve_in_scan_order(runtime, lc, pair):
    """A patch at inverse depth 1 seen from 2 m further back shrinks 3x about the principal
    point, so about nine old pixels land on each new pixel and merge; a strip of nearer pixels
    (inverse depth 3) inside it lands among them and replaces or hides their targets, depending
    on which comes first in the scan."""
    rec = np.zeros((H, W), MAP_RECORD)
    ys, xs = np.mgrid[90:150, 120:200]
    rec["valid"][ys, xs] = 1
    rec["idepth"][ys, xs] = rec["sidepth"][ys, xs] = 1.0
    rec["var"][ys, xs] = 0.01 + 0.001 * ((ys * 7 + xs * 3) % 11)
    rec["validity"][ys, xs] = 20 + (xs % 7)
    # nearer strips: above the centre they come first in the scan and hide the later sources,
    # below it they come after the sources that map to the same pixels and replace them
    for rows in (slice(100, 103), slice(140, 143)):
        rec["idepth"][rows, 130:140] = rec["sidepth"][rows, 130:140] = 3.0
    T = SE3(np.eye(3), [0.0, 0.0, 2.0])  # z: 1 -> 3, image shrinks 3x about the centre
    mg = np.full((H, W), 20.0, np.float32)
    img = np.full((H, W), 100.0, np.float32)
    got = _propagate(runtime, lc, pair, rec, img, T, img, mg, None)
    counts: dict = {}
    ref = map_propagate(rec, img, img, mg, MapLifecycle.propagation_update(pair.camera, T, False),
                        None, counts)
    _assert_records(got, ref, "propagate[3x zoom-out]")
    assert counts["merged"] > 1000, counts
    assert counts.get("occluded", 0) > 0 and counts.get("replaced", 0) > 0, counts
    assert np.max(ref["validity"]) >= 3 * 20, "three or more sources merged into one target"


# ----------------------------------------------------------------------------- scale ---------
def test_scale_matches_reference_and_normalises(runtime, lc, state):
    v = state["valid"] == 1
    f = float(np.count_nonzero(v) / np.sum(state["sidepth"][v], dtype=np.float64))
    buf = _buf(runtime, state)
    lc.scale(buf, W, H, f)
    got = _read_records(runtime, buf)
    ref = map_scale(state, f)
    _assert_records(got, ref, "scale")
    assert abs(np.mean(ref["sidepth"][v], dtype=np.float64) - 1.0) < 1e-5
    f32 = np.float32
    assert np.array_equal(ref["var"][v], state["var"][v] * (f32(f) * f32(f)))
    assert ref[~v].tobytes() == state[~v].tobytes(), "invalid pixels untouched"
