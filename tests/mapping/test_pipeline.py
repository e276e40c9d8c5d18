"""The whole mapping update through host/mapping/pipeline.MappingPipeline, against the composed
NumPy reference host/reference/mapping.update, and a whole keyframe change through
host/depthmap.DepthMap.create_keyframe against the reference chain.

Inputs: the conftest's rendered 320x240 keyframe / reference pair and its mapped state (every
branch of the per-pixel state machine occurs). Both variants (``dataflow``: twelve stage kernels
joined by emulated channels; ``fused``: the same stage functions in one kernel) are held to the
reference BYTE FOR BYTE (on PoCL, whose float32 division and sqrt are correctly rounded):
records, tracking depth (depth_idepth, depth_var), the integer statistics and the float sums
(per row float32, summed in row order as float64). The settings
are a small grid in which every value of MAP_UNROLL {1, 8, 16}, MAP_FAST_UNROLL {1, 8, 16},
MAP_CU {1, 2, 3}, MAP_FIXED_POINT {0, 1} and MAP_GATHER {0, 1} occurs, not the full product.

Also: the result does not depend on MAP_CU; tracking flags on / off; the observe / fill /
regularise switches; the fast-part FIFOs growing after an overflow (rerun, heat map counted
once); the heat map accumulating over updates; aliasing and image-size errors; the whole
keyframe change (propagate, filter passes, scale) byte for byte against the reference chain at
design points like an update's (KF_CASES: both variants, every MAP_CU, unroll, fixed point and
gather value).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.camera import Camera
from lsdflow.depthmap import DepthMap
from lsdflow.errors import InputError
from lsdflow.keyframes import Keyframe
from lsdflow.lie import SE3, Sim3
from lsdflow.mapping import codes as K
from lsdflow.mapping.layout import bands, sum_rows
from lsdflow.mapping.lifecycle import MapLifecycle
from lsdflow.mapping.pipeline import _FAST_GROUPS, _JOBS, MappingPipeline, MapUpdateResult
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.mapping.update import make_update
from lsdflow.pyramid import FramePyramid
from lsdflow.reference.mapping import update as reference_update
from lsdflow.reference.mapping.lifecycle import map_propagate, map_scale

from .conftest import H, W, to_q88, tracking_flags, update_for

from bitexact import assert_bitexact

#: (MAP_UNROLL, MAP_FAST_UNROLL, MAP_CU, MAP_FIXED_POINT, MAP_GATHER): each value of each
#: parameter occurs. The other tests reuse these and DEFAULT, so that few programs are built
#: (cold PoCL cache).
SETTINGS = [(1, 1, 1, 0, 0), (8, 16, 2, 1, 1), (16, 8, 3, 0, 1), (16, 1, 2, 1, 0), (8, 8, 3, 0, 1),
            (16, 16, 2, 0, 1)]
VARIANTS = ["dataflow", "fused"]
DEFAULT = (8, 8, 2, 0, 0)


def _params(setting, variant: str) -> dict:
    unroll, fast, cu, fp, gather = setting
    return {"MAP_UNROLL": unroll, "MAP_FAST_UNROLL": fast, "MAP_CU": cu, "MAP_FIXED_POINT": fp,
            "MAP_GATHER": gather, "MAP_VARIANT": variant}


def _setting_id(s) -> str:
    return "u%d-fu%d-cu%d-fp%d-g%d" % s


# ------------------------------------------------------------------------------- helpers ----
def _buf(runtime, a: np.ndarray) -> cl.Buffer:
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_WRITE | mf.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(a))


def _caches(pair, fixed_point: bool) -> tuple[np.ndarray, np.ndarray]:
    """(kf_cache, ref_cache) host arrays in the caches' format."""
    if fixed_point:
        return to_q88(pair.kf_image), to_q88(pair.ref_image)
    return pair.kf_image, pair.ref_image


@dataclass
class Run:
    """What one pipeline update produced, read back."""

    records: np.ndarray
    depth_idepth: np.ndarray
    depth_var: np.ndarray
    heat: np.ndarray
    result: MapUpdateResult


class Device:
    """Inputs of the pair on the device, for one cache format."""

    def __init__(self, runtime, pair, fixed_point: bool):
        kf_cache, ref_cache = _caches(pair, fixed_point)
        self.kf_image = _buf(runtime, pair.kf_image)
        self.kf_cache = _buf(runtime, kf_cache)
        self.ref_cache = _buf(runtime, ref_cache)
        self.flags = _buf(runtime, tracking_flags(pair))


def run_update(runtime, pipe: MappingPipeline, dev: Device, records: np.ndarray, u,
               flags: bool = False) -> Run:
    """One update of ``records`` (host array) on ``pipe``; the output buffer starts as garbage."""
    rin = _buf(runtime, records)
    rout = _buf(runtime, np.full(records.nbytes, 0xA5, np.uint8))
    res = pipe.update(rin, rout, dev.kf_image, dev.kf_cache, dev.ref_cache,
                      dev.flags if flags else None, u)
    d, v = pipe.read_depth()
    return Run(pipe.read_records(rout), d, v, pipe.read_heat(), res)


def _pixel(i: int) -> str:
    return f"(y {i // W}, x {i % W})"


def assert_records_equal(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    assert_bitexact(actual.reshape(-1), expected.reshape(-1), f"{what}: records", where=_pixel)
    assert actual.tobytes() == expected.tobytes(), f"{what}: records differ byte for byte"


def assert_image_equal(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    a, e = np.asarray(actual).reshape(-1), np.asarray(expected).reshape(-1)
    assert a.size == e.size == H * W, f"{what}: {a.size} pixels, expected {H * W}"
    assert_bitexact(a, e, what, where=_pixel)


def assert_stats_equal(res: MapUpdateResult, ref: dict, what: str) -> None:
    want = ref["stats"].astype(np.int64).sum(axis=0)
    bad = np.flatnonzero(res.stats != want)
    assert bad.size == 0, (f"{what}: stats bins {bad.tolist()} = {res.stats[bad].tolist()}, "
                           f"expected {want[bad].tolist()}")
    want_f = sum_rows(ref["fstats"])
    assert res.fstats.tobytes() == want_f.tobytes(), f"{what}: fstats {res.fstats} != {want_f}"


def assert_matches_reference(run: Run, ref: dict, what: str) -> None:
    assert_records_equal(run.records, ref["records"], what)
    assert_image_equal(run.depth_idepth, ref["depth_idepth"], f"{what}: depth_idepth")
    assert_image_equal(run.depth_var, ref["depth_var"], f"{what}: depth_var")
    assert_stats_equal(run.result, ref, what)


def assert_runs_equal(a: Run, b: Run, what: str, fstats: bool = True) -> None:
    assert_records_equal(a.records, b.records, what)
    assert_image_equal(a.depth_idepth, b.depth_idepth, f"{what}: depth_idepth")
    assert_image_equal(a.depth_var, b.depth_var, f"{what}: depth_var")
    assert np.array_equal(a.result.stats, b.result.stats), f"{what}: stats"
    if fstats:
        assert a.result.fstats.tobytes() == b.result.fstats.tobytes(), f"{what}: fstats"


# ------------------------------------------------------------------------------ fixtures ----
@pytest.fixture(scope="module")
def exact(runtime) -> None:
    """Byte-for-byte agreement with the NumPy reference needs correctly rounded float32 division
    and sqrt, which PoCL has (both drivers); other devices still run the variant and MAP_CU
    comparisons, which hold on any device."""
    if "portable computing language" not in runtime.device.platform.name.lower():
        pytest.skip("byte-for-byte agreement with the reference needs PoCL's correctly rounded "
                    "division and sqrt")


@pytest.fixture(scope="module")
def pipes(runtime, pair):
    """MappingPipeline per parameter set, built once (heat map reset before each use)."""
    cache: dict = {}

    def get(setting, variant: str) -> MappingPipeline:
        key = (tuple(setting), variant)
        if key not in cache:
            cache[key] = MappingPipeline(runtime, pair.camera, _params(setting, variant))
        cache[key].reset_heat()
        return cache[key]

    return get


@pytest.fixture
def camera_pipe(runtime, pair):
    """A fresh MappingPipeline (heat map zero) for the pair's camera."""
    return lambda params: MappingPipeline(runtime, pair.camera, params)


@pytest.fixture(scope="module")
def devices(runtime, pair):
    return {fp: Device(runtime, pair, fp) for fp in (False, True)}


@pytest.fixture(scope="module")
def reference(pair, state):
    """reference(cu, fixed_point, flags=False, **update_kw) -> reference update dict (cached)."""
    cache: dict = {}

    def get(cu: int, fixed_point: bool, flags: bool = False, records=None, key=None, **kw):
        k = (cu, fixed_point, flags, key, tuple(sorted(kw.items())))
        if k not in cache:
            kf_cache, ref_cache = _caches(pair, fixed_point)
            u = update_for(pair, use_tracking_flags=flags, **kw)
            flag_grid = tracking_flags(pair) if flags else None
            cache[k] = reference_update(state if records is None else records, pair.kf_image,
                                        kf_cache, ref_cache, flag_grid, u, bands(H, cu))
        return cache[k]

    return get


# ------------------------------------------------------------------------ the whole update ----
@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("setting", SETTINGS, ids=_setting_id)
def test_update_matches_reference_byte_for_byte(exact, runtime, pair, state, pipes, devices,
                                                reference, setting, variant):
    pipe = pipes(setting, variant)
    run = run_update(runtime, pipe, devices[pipe.fixed_point], state, update_for(pair))
    ref = reference(pipe.compute_units, pipe.fixed_point)
    assert_matches_reference(run, ref, f"{variant} {_setting_id(setting)}")
    assert np.array_equal(run.heat, ref["scanned"]), "heat map = pixels scanned in this update"


def test_reference_update_exercises_every_filter(pair, reference):
    """The conftest state makes the update create, update, fill and remove hypotheses, with
    short and long scans, so the byte-for-byte comparisons above cover every path."""
    ref = reference(2, False)
    stats = ref["stats"].sum(axis=0)
    for name in ("created", "updated", "update_failed", "update_inconsistent", "create_var",
                 "skip_good", "skip_blacklist", "invalidated_grad", "create_epl", "create_oob"):
        assert stats[K.STAT_OUTCOME + K.OP[name]] > 0, name
    assert stats[K.STAT_FILLED] > 1000 and stats[K.STAT_REG_REMOVED] > 0
    steps = stats[K.STAT_STEPS:K.STAT_STEPS + K.MAX_STEPS + 1]
    lengths = np.flatnonzero(steps)
    assert len(lengths) >= 10 and lengths[1] < 8 and lengths[-1] > 30, \
        f"scan lengths that occur: {lengths}"


@pytest.mark.parametrize("setting", SETTINGS, ids=_setting_id)
def test_dataflow_and_fused_are_identical(runtime, pair, state, pipes, devices, setting):
    u = update_for(pair)
    df = run_update(runtime, pipes(setting, "dataflow"), devices[bool(setting[3])], state, u)
    fu = run_update(runtime, pipes(setting, "fused"), devices[bool(setting[3])], state, u)
    assert_runs_equal(fu, df, f"fused vs dataflow {_setting_id(setting)}")
    assert np.array_equal(fu.heat, df.heat), "heat map"


@pytest.mark.parametrize("variant", VARIANTS)
def test_result_does_not_depend_on_compute_units(runtime, pair, state, pipes, devices, variant):
    """Records, tracking depth and every statistic (the float sums are per row) are identical
    for 1, 2 and 3 bands."""
    u = update_for(pair)
    runs = {cu: run_update(runtime, pipes((8, 8, cu, 0, 0), variant), devices[False], state, u)
            for cu in (1, 2, 3)}
    for cu in (2, 3):
        assert_runs_equal(runs[cu], runs[1], f"{variant}: MAP_CU={cu} vs 1")


# ------------------------------------------------------------------------ update switches ----
@pytest.mark.parametrize("variant", VARIANTS)
def test_tracking_flags_skip_pixels_and_match_reference(exact, runtime, pair, state, pipes, devices,
                                                        reference, variant):
    pipe = pipes(DEFAULT, variant)
    run = run_update(runtime, pipe, devices[False], state,
                     update_for(pair, use_tracking_flags=True), flags=True)
    ref = reference(2, False, flags=True)
    assert_matches_reference(run, ref, f"{variant} with tracking flags")
    assert run.result.outcomes["skip_tracking"] > 500


@pytest.mark.parametrize("variant", VARIANTS)
def test_tracking_flags_buffer_is_ignored_when_the_update_says_so(exact, runtime, pair, state,
                                                                  pipes, devices, reference,
                                                                  variant):
    pipe = pipes(DEFAULT, variant)
    run = run_update(runtime, pipe, devices[False], state, update_for(pair), flags=True)
    assert_matches_reference(run, reference(2, False), f"{variant}, flags given but off")
    assert run.result.outcomes["skip_tracking"] == 0


SWITCHES = [{"observe": False}, {"fill": False}, {"regularize": False},
            {"remove_occlusions": True}, {"fill": False, "regularize": False}]


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("switch", SWITCHES,
                         ids=lambda s: "-".join(f"{k}={v}" for k, v in s.items()))
def test_update_switches_match_reference(exact, runtime, pair, state, pipes, devices, reference,
                                         switch, variant):
    pipe = pipes(DEFAULT, variant)
    run = run_update(runtime, pipe, devices[False], state, update_for(pair, **switch))
    ref = reference(2, False, **switch)
    assert_matches_reference(run, ref, f"{variant} {switch}")
    s = run.result.summary()
    op = run.records["opcode"]
    if switch.get("observe") is False:
        assert s["pixels_checked"] == 0 and s["scanned"] == 0 and not run.heat.any()
        assert np.all((op & K.OP_OUTCOME_MASK) == K.OP["none"])
    if switch.get("fill") is False:
        assert s["filled"] == 0 and not np.any(op & K.OP_FILLED)
    else:
        assert s["filled"] > 0
    if switch.get("regularize") is False:
        assert s["regularize_removed"] == 0 and s["occluded"] == 0
        assert not np.any(op & (K.OP_REG_REMOVED | K.OP_OCCLUDED))
    if switch.get("remove_occlusions"):
        assert s["occluded"] > 0
    else:
        assert s["occluded"] == 0


# ----------------------------------------------------------------------- FIFOs, heat map ----
@pytest.mark.parametrize("setting", [DEFAULT, (16, 1, 2, 1, 0)], ids=_setting_id)
def test_fast_part_fifos_grow_and_the_update_reruns(exact, runtime, pair, camera_pipe, devices,
                                                    reference, state, setting):
    """With fast-part FIFOs far too small the first pass overflows; the pipeline grows them and
    reruns on the unchanged input: the result is the reference's and the heat map counts each
    scanned pixel once."""
    pipe = camera_pipe(_params(setting, "dataflow"))
    for ch in _FAST_GROUPS + _JOBS:
        pipe._capacity[ch] = 16
    pipe._allocate()
    u = update_for(pair)
    run = run_update(runtime, pipe, devices[pipe.fixed_point], state, u)
    ref = reference(pipe.compute_units, pipe.fixed_point)
    assert run.result.reruns > 0
    assert all(pipe._capacity[ch] > 16 for ch in _FAST_GROUPS + _JOBS), pipe._capacity
    assert_matches_reference(run, ref, "after FIFO growth")
    assert np.array_equal(run.heat, ref["scanned"]), "heat map counted more than once"
    again = run_update(runtime, pipe, devices[pipe.fixed_point], state, u)
    assert again.result.reruns == 0, "the grown FIFOs hold the same update"
    assert np.array_equal(again.heat, 2 * ref["scanned"])


@pytest.mark.parametrize("variant", VARIANTS)
def test_heat_map_accumulates_over_updates(exact, runtime, pair, state, camera_pipe, devices,
                                           reference, variant):
    pipe = camera_pipe(_params(DEFAULT, variant))
    first = run_update(runtime, pipe, devices[False], state, update_for(pair))
    ref1 = reference(2, False)
    u2 = update_for(pair, ref_id=11.0, frames_mapped=4)
    second = run_update(runtime, pipe, devices[False], first.records, u2)
    ref2 = reference(2, False, records=ref1["records"], key="second", ref_id=11.0,
                     frames_mapped=4)
    assert_matches_reference(second, ref2, f"{variant}: second update")
    assert ref2["scanned"].sum() > 1000
    assert np.array_equal(second.heat, ref1["scanned"] + ref2["scanned"])
    pipe.reset_heat()
    assert not pipe.read_heat().any()


# ---------------------------------------------------------------------------- bad input ----
@pytest.mark.parametrize("variant", VARIANTS)
def test_records_out_aliasing_records_in_is_refused(runtime, pair, state, pipes, devices, variant):
    pipe = pipes(DEFAULT, variant)
    dev = devices[False]
    records = _buf(runtime, state)
    with pytest.raises(ValueError, match="alias"):
        pipe.update(records, records, dev.kf_image, dev.kf_cache, dev.ref_cache, None,
                    update_for(pair))


def test_update_of_another_image_size_is_refused(runtime, pair, state, pipes, devices):
    pipe = pipes(DEFAULT, "dataflow")
    dev = devices[False]
    u = update_for(pair)
    u["width"] = W // 2
    with pytest.raises(ValueError, match="size"):
        pipe.update(_buf(runtime, state), _buf(runtime, state), dev.kf_image, dev.kf_cache,
                    dev.ref_cache, None, u)


def test_width_not_a_multiple_of_the_unroll_is_an_input_error(runtime):
    camera = Camera(328, 240, 300.0, 300.0, 163.5, 119.5)
    with pytest.raises(InputError, match="328") as err:
        MappingPipeline(runtime, camera, {"MAP_UNROLL": 16})
    assert "MAP_UNROLL=16" in str(err.value)


@pytest.mark.parametrize("width, max_width", [(656, 640), (320, 256)])
def test_width_above_the_row_buffers_is_an_input_error(runtime, width, max_width):
    camera = Camera(width, 240, 300.0, 300.0, width / 2 - 0.5, 119.5)
    with pytest.raises(InputError, match=f"MAP_MAX_WIDTH={max_width}") as err:
        MappingPipeline(runtime, camera, {"MAP_MAX_WIDTH": max_width})
    assert str(width) in str(err.value)


# ----------------------------------------------------------------------- keyframe change ----
#: (setting, variant, with_flags, normalize) of the keyframe changes compared with the reference
#: chain. One design point runs all four (flags, normalisation) cases; the others run the case
#: with every pass (tracking flags, normalisation: propagate, two filter passes, scale, a third
#: pass) so that, as for an update, both variants, MAP_CU 1 / 2 / 3, MAP_UNROLL and
#: MAP_FAST_UNROLL 1 / 8 / 16, MAP_FIXED_POINT 0 / 1 and MAP_GATHER 0 / 1 all occur, and
#: dataflow and fused meet at one setting.
KF_DEFAULT = (16, 1, 2, 1, 0)
KF_CASES = ([(KF_DEFAULT, "dataflow", f, n) for f in (False, True) for n in (False, True)]
            + [(KF_DEFAULT, "fused", True, True), ((1, 1, 1, 0, 0), "dataflow", True, True),
               ((8, 16, 2, 1, 1), "fused", True, True), ((8, 8, 3, 0, 1), "fused", True, True)])


def _kf_case_id(case) -> str:
    setting, variant, with_flags, normalize = case
    return (f"{_setting_id(setting)}-{variant}-{'flags' if with_flags else 'photometric'}-"
            f"{'normalised' if normalize else 'metric'}")


@pytest.fixture(scope="module")
def keyframe_change(runtime, pair):
    """(the two keyframes' pyramids, with Q8.8 levels), and a DepthMap per (setting, variant)."""
    old = FramePyramid(runtime, pair.camera, fixed_point=True).load(pair.kf_image)
    new = FramePyramid(runtime, pair.camera, fixed_point=True).load(pair.ref_image)
    maps: dict = {}

    def depth_map(setting, variant: str) -> DepthMap:
        key = (tuple(setting), variant)
        if key not in maps:
            maps[key] = DepthMap(runtime, pair.camera, _params(setting, variant))
        return maps[key]

    return old, new, depth_map


def _filter_pass(pair, records, image, cache, band, **switches) -> dict:
    u = make_update(pair.camera, SE3(), observe=False, **switches)
    return reference_update(records, image, cache, cache, None, u, band)


def reference_keyframe_change(pair, state, old_pyr, new_pyr, band, frame_to_old, flags,
                              normalize: bool, fixed_point: bool = True) -> tuple[dict, float]:
    """propagate -> regularise with occlusion removal -> fill + regularise -> scale -> pack."""
    old_image, new_image = old_pyr.host_image(0), new_pyr.host_image(0)
    new_mg = new_pyr.to_host(new_pyr.max_gradient(0), 0)
    cache = new_pyr.host_fixed(0) if fixed_point else new_image
    u = MapLifecycle.propagation_update(pair.camera, frame_to_old.inverse(), flags is not None)
    rec = map_propagate(state, old_image, new_image, new_mg, u, flags)
    out = _filter_pass(pair, rec, new_image, cache, band, fill=False, regularize=True,
                       remove_occlusions=True)
    out = _filter_pass(pair, out["records"], new_image, cache, band, fill=True, regularize=True)
    scale = 1.0
    if normalize:
        n_valid = float(out["stats"][:, K.STAT_VALID].sum())
        s = float(sum_rows(out["fstats"])[K.FSTAT_SIDEPTH_VALID])
        scale = n_valid / s
        out = _filter_pass(pair, map_scale(out["records"], scale), new_image, cache, band,
                           fill=False, regularize=False)
    return out, scale


@pytest.fixture(scope="module")
def kf_reference(pair, state, keyframe_change):
    """reference_keyframe_change per (MAP_CU, fixed point, flags, normalise), cached: it does not
    depend on the variant or the unrolls."""
    old_pyr, new_pyr, _ = keyframe_change
    cache: dict = {}

    def get(cu: int, fixed_point: bool, with_flags: bool, normalize: bool):
        k = (cu, fixed_point, with_flags, normalize)
        if k not in cache:
            flags = tracking_flags(pair) if with_flags else None
            frame_to_old = pair.kf_pose.inverse() @ pair.ref_pose
            cache[k] = reference_keyframe_change(pair, state, old_pyr, new_pyr, bands(H, cu),
                                                 frame_to_old, flags, normalize, fixed_point)
        return cache[k]

    return get


@pytest.mark.parametrize("case", KF_CASES, ids=_kf_case_id)
def test_keyframe_change_matches_reference_chain(exact, runtime, pair, state, keyframe_change,
                                                 kf_reference, case):
    """The whole keyframe change byte for byte: records, tracking depth, statistics and the
    scale factor, at the design points of KF_CASES."""
    setting, variant, with_flags, normalize = case
    old_pyr, new_pyr, depth_map = keyframe_change
    dm = depth_map(setting, variant)
    dm.keyframe = Keyframe(0, 0, 0.0, Sim3(), old_pyr)
    cl.enqueue_copy(runtime.queue, dm.current, state, is_blocking=True)
    flags = tracking_flags(pair) if with_flags else None
    frame_to_old = pair.kf_pose.inverse() @ pair.ref_pose
    new = Keyframe(1, 3, 0.1, Sim3.from_se3(pair.ref_pose), new_pyr)
    scale, passes = dm.create_keyframe(new, frame_to_old, flags, normalize_scale=normalize)
    assert np.array_equal(dm.pipe.band, bands(H, dm.pipe.compute_units))
    want, want_scale = kf_reference(dm.pipe.compute_units, dm.pipe.fixed_point, with_flags,
                                    normalize)
    what = f"keyframe change ({_kf_case_id(case)})"
    assert dm.keyframe is new
    assert scale == want_scale, f"{what}: scale {scale!r} vs {want_scale!r}"
    assert len(passes) == (3 if normalize else 2)
    assert_records_equal(dm.host_records(), want["records"], what)
    d, v = dm.pipe.read_depth()
    assert_image_equal(d, want["depth_idepth"], f"{what}: depth_idepth")
    assert_image_equal(v, want["depth_var"], f"{what}: depth_var")
    assert_stats_equal(passes[-1], want, what)
    valid = want["records"]["valid"] != 0
    assert np.count_nonzero(valid) > 20000, "most of the map survives the change"
    if normalize:
        assert scale != 1.0
        mean = want["fstats"][:, K.FSTAT_SIDEPTH_VALID].astype(np.float64).sum() / valid.sum()
        assert abs(mean - 1.0) < 1e-4, f"mean smoothed inverse depth {mean} after normalisation"
