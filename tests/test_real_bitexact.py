"""Real images, byte for byte: one tracked frame and one mapping update of TUM RGB-D fr1/xyz.

The stage tests and the whole-pipeline tests hold the kernels to their NumPy references on
synthetic renders and seeded noise; this file does the same on the real frames shipped in
``../shared/datasets/tum-fr1-xyz-head37`` (skips cleanly without them), where sensor noise,
saturation, invalid depth and a real camera's motion make other values and branches occur.

* Tracking: keyframe = frame 0 with its depth image (``TrackingReference.from_depth``), frame =
  frame 4. The pyramids and keypoints are compared with host/reference/pyramid.py; then the
  whole LM tracking of the frame runs on the device (levels 4..1, every pass recorded), and every
  pass is replayed on the host: the reference chain (read .. residual) for every slot and the
  kernel's fixed-order float32 sums (tests/tracking/conftest.banked_sums) must give the device's
  flags and per-compute-unit sums bit for bit. Two design points (TRACK_POINTS).
* Mapping, as ``--depth-source dataset`` does it: keyframe 0's records from its depth image
  (map_init_depth, compared with the reference too), then updates with frames 1, 2 at the poses
  the tracker finds on that depth. The last update's inputs are captured (the records read back
  from the device, the caches, the update record) and it runs on the default parameters and
  two more design points (MAP_POINTS: fused, other unrolls, MAP_CU and gather); all are compared
  with the reference update (host/reference/mapping.update) byte for byte: records, tracking
  depth, statistics, heat map.
"""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.datasets import open_sequence
from lsdflow.lie import SE3
from lsdflow.mapping.layout import sum_rows
from lsdflow.mapping.lifecycle import MapLifecycle
from lsdflow.mapping.pipeline import MappingPipeline
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.mapping.update import make_update
from lsdflow.opencl import Runtime
from lsdflow.pyramid import FramePyramid, TrackingReference
from lsdflow.reference import pyramid as ref_pyramid
from lsdflow.reference.mapping import update as reference_update
from lsdflow.reference.mapping.lifecycle import map_init_depth
from lsdflow.tracker import DeviceEvaluator, ReferenceEvaluator, SE3Tracker
from lsdflow.tracking.pipeline import TrackingPipeline
from lsdflow.tracking.types import NSUM

from bitexact import assert_bitexact
from tracking.conftest import SUM_NAMES, banked_sums, pad_slots, reference_chain

KEYFRAME, FRAME = 0, 4
MAP_FRAMES = 3
LEVELS = 5

#: tracking design points: the defaults, and one compute unit of 4 lanes with two lane-bank
#: sets and the float frame cache, in the fused kernel
TRACK_POINTS = {
    "default": {},
    "cu1-u4-b8-fp0-fused": {"TRACK_CU": 1, "TRACK_UNROLL": 4, "TRACK_BANKS": 8,
                            "TRACK_FIXED_POINT": 0, "TRACK_VARIANT": "fused"},
}
#: mapping design points the captured update is replayed on (the capture runs the defaults)
MAP_POINTS = {
    "u16-fu4-cu3-fused": {"MAP_UNROLL": 16, "MAP_FAST_UNROLL": 4, "MAP_CU": 3,
                          "MAP_VARIANT": "fused", "MAP_GATHER": 1},
    "u1-fu16-cu1-dataflow": {"MAP_UNROLL": 1, "MAP_FAST_UNROLL": 16, "MAP_CU": 1,
                             "MAP_VARIANT": "dataflow", "MAP_GATHER": 0},
}


@pytest.fixture(scope="module")
def rt() -> Runtime:
    return Runtime()


@pytest.fixture(scope="module")
def seq(tum_xyz):
    return open_sequence(tum_xyz, camera="tum1", max_frames=max(FRAME, MAP_FRAMES) + 1)


# ------------------------------------------------------------------------------ tracking ----
class RecordingEvaluator(DeviceEvaluator):
    """DeviceEvaluator that keeps every pass: (level, R, t, per-CU sums, flags)."""

    def __init__(self, *args):
        super().__init__(*args)
        self.passes: list[tuple] = []

    def evaluate(self, level, R, t):
        res = super().evaluate(level, R, t)
        self.passes.append((level, np.array(R, np.float32), np.array(t, np.float32),
                            self.pipeline.result_host.copy(), self.pipeline.last_flags().copy(),
                            np.asarray(res.sums, np.float64).copy()))
        return res


@pytest.mark.parametrize("point", sorted(TRACK_POINTS))
def test_one_real_frame_tracks_bit_for_bit(rt, seq, point):
    pipe = TrackingPipeline(rt, TRACK_POINTS[point])
    kf, fr = seq[KEYFRAME], seq[FRAME]
    kf_pyr = FramePyramid(rt, seq.camera).load(kf.image)
    fr_pyr = FramePyramid(rt, seq.camera).load(fr.image)
    tref = TrackingReference.from_depth(rt, kf_pyr, kf.depth, pipe.compute_units, pipe.unroll)

    # the pyramids and keypoints on a real image
    images = ref_pyramid.image_pyramid(np.clip(np.rint(fr.image), 0, 255).astype(np.uint8), LEVELS)
    for level in range(LEVELS):
        assert_bitexact(fr_pyr.host_image(level), images[level], f"frame level {level}")
        assert_bitexact(fr_pyr.host_fixed(level), ref_pyramid.to_fixed(images[level]),
                        f"frame Q8.8 level {level}")
    host = ReferenceEvaluator.from_device(tref, fr_pyr, pipe.fixed_point)
    kf_images = ref_pyramid.image_pyramid(np.clip(np.rint(kf.image), 0, 255).astype(np.uint8),
                                          LEVELS)
    idv = [(tref.idepth0_host, tref.var0_host)]
    for _ in range(1, LEVELS):
        idv.append(ref_pyramid.idepth_downsample(*idv[-1]))
    for level, (xyzd, iv) in host.keypoints.items():
        want_xyzd, want_iv, _ = ref_pyramid.keypoints(*idv[level], kf_images[level],
                                                      tref.cameras[level])
        assert_bitexact(xyzd, want_xyzd, f"keypoints level {level}: xyzd")
        assert_bitexact(iv, want_iv, f"keypoints level {level}: intensity/var")

    # the whole LM tracking of the frame on the device, every pass recorded
    ev = RecordingEvaluator(pipe, tref, fr_pyr)
    out = SE3Tracker().track(ev, SE3())
    assert not out.diverged and out.good, "frame 4 tracks against frame 0 on its depth"
    assert len(ev.passes) >= 8 and {p[0] for p in ev.passes} >= {1, 2, 3}

    # every pass replayed: reference chain for every slot, then the kernel's float32 sum order
    cu, unroll, banks = pipe.compute_units, pipe.unroll, int(pipe.params["TRACK_BANKS"])
    for k, (level, R, t, per_cu, flags, total) in enumerate(ev.passes):
        xyzd, iv = host.keypoints[level]
        px, pv, n_blk = pad_slots(xyzd, iv, cu, unroll)
        terms = reference_chain(px, pv, host.frames[level], R, t, host.cameras[level],
                                pipe.fixed_point)
        what = f"{point}: pass {k} (level {level})"
        assert_bitexact(flags, terms["flags"][:len(xyzd)], f"{what}: flags")
        want = banked_sums(terms["ch_residual_to_accumulate"], cu, n_blk, unroll, banks)
        assert_bitexact(per_cu.reshape(cu, NSUM), want, f"{what}: per-CU sums",
                        where=lambda i: f"CU {i // NSUM} sum {SUM_NAMES[i % NSUM]}")
        host_total = want[0].astype(np.float64)
        for c in range(1, cu):
            host_total = host_total + want[c].astype(np.float64)
        assert_bitexact(total, host_total, f"{what}: host total", where=lambda i: SUM_NAMES[i])


# ------------------------------------------------------------------------------- mapping ----
def _buf(rt, a: np.ndarray) -> cl.Buffer:
    return cl.Buffer(rt.context, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(a))


def _update_args(rt, records: np.ndarray, inputs: dict) -> tuple:
    """MappingPipeline.update arguments for host ``records`` and captured ``inputs``; the output
    buffer starts as garbage."""
    return (_buf(rt, records), _buf(rt, np.full(records.nbytes, 0xA5, np.uint8)),
            _buf(rt, inputs["kf_image"]), _buf(rt, inputs["kf_cache"]),
            _buf(rt, inputs["ref_cache"]), None, inputs["u"])


def _run(rt, pipe: MappingPipeline, records: np.ndarray, inputs: dict) -> dict:
    args = _update_args(rt, records, inputs)
    pipe.reset_heat()
    res = pipe.update(*args)
    d, v = pipe.read_depth()
    return {"records": pipe.read_records(args[1]), "depth_idepth": d, "depth_var": v,
            "result": res, "heat": pipe.read_heat()}


@pytest.fixture(scope="module")
def captured(rt, seq):
    """Metric mapping of keyframe 0 as ``--depth-source dataset`` starts it: records from its
    depth image (map_init_depth), then updates with frames 1 .. MAP_FRAMES - 1 at the poses
    the tracker finds on that depth. Returns the pipeline, the records before the last update
    (read back from the device), that update's inputs (host arrays) and the records the depth
    image gave."""
    pipe = MappingPipeline(rt, seq.camera)
    cam = seq.camera
    kf = seq[KEYFRAME]
    kf_pyr = FramePyramid(rt, cam).load(kf.image)
    cache = (lambda p: p.host_fixed(0)) if pipe.fixed_point else (lambda p: p.host_image(0))
    life = MapLifecycle(rt, pipe.params)
    init = _buf(rt, np.zeros(cam.width * cam.height * MAP_RECORD.itemsize, np.uint8))
    life.init_depth(_buf(rt, kf.depth), init, cam.width, cam.height)
    records = pipe.read_records(init)
    init_records = records.copy()
    tracking = TrackingPipeline(rt)
    tref = TrackingReference.from_depth(rt, kf_pyr, kf.depth, tracking.compute_units,
                                        tracking.unroll)
    T = SE3()
    inputs = None
    for k in range(1, MAP_FRAMES):
        fr_pyr = FramePyramid(rt, cam).load(seq[k].image)
        out = SE3Tracker().track(DeviceEvaluator(tracking, tref, fr_pyr), T)
        assert not out.diverged and out.good, f"frame {k} tracks on the keyframe's depth"
        T = out.T
        u = make_update(cam, T, tracking_residual=out.last_residual, ref_id=float(k),
                        frames_tracked=k, frames_mapped=k - 1)
        inputs = {"kf_image": kf_pyr.host_image(0), "kf_cache": cache(kf_pyr),
                  "ref_cache": cache(fr_pyr), "u": u}
        if k < MAP_FRAMES - 1:
            records = _run(rt, pipe, records, inputs)["records"]
    return pipe, records, inputs, init_records


def test_real_depth_image_initialises_the_records_like_the_reference(seq, captured):
    _, _, _, init_records = captured
    want = map_init_depth(seq[KEYFRAME].depth)
    width = seq.camera.width
    assert_bitexact(init_records.reshape(-1), want.reshape(-1), "init_depth on the real depth",
                    where=lambda i: f"(y {i // width}, x {i % width})")
    valid = want["valid"] != 0
    assert 0.3 < valid.mean() < 1.0, "the Kinect depth has holes"


def _assert_update(got: dict, want: dict, what: str, width: int) -> None:
    def pixel(i):
        return f"(y {i // width}, x {i % width})"

    assert_bitexact(got["records"].reshape(-1), want["records"].reshape(-1), f"{what}: records",
                    where=pixel)
    assert got["records"].tobytes() == want["records"].tobytes(), f"{what}: record bytes"
    for name in ("depth_idepth", "depth_var"):
        assert_bitexact(np.asarray(got[name]).reshape(-1), want[name].reshape(-1),
                        f"{what}: {name}", where=pixel)
    stats = want["stats"].astype(np.int64).sum(axis=0)
    assert_bitexact(got["result"].stats.astype(np.int64), stats, f"{what}: stats")
    assert_bitexact(got["result"].fstats, sum_rows(want["fstats"]), f"{what}: fstats")
    assert_bitexact(got["heat"].reshape(-1).astype(np.int64),
                    want["scanned"].reshape(-1).astype(np.int64), f"{what}: heat", where=pixel)


@pytest.fixture(scope="module")
def captured_reference(captured):
    pipe, records, inputs, _ = captured
    return reference_update(records, inputs["kf_image"], inputs["kf_cache"], inputs["ref_cache"],
                            None, inputs["u"], pipe.band)


@pytest.mark.parametrize("point", ["captured"] + sorted(MAP_POINTS))
def test_one_real_update_is_bit_for_bit_the_reference(rt, seq, captured, captured_reference,
                                                      point):
    """MAP_CU changes only how the rows are split into bands; no output depends on it (tested in
    tests/mapping/test_pipeline.py), so one reference serves every design point."""
    pipe, records, inputs, _ = captured
    if point != "captured":
        params = dict(pipe.params)
        params.update(MAP_POINTS[point])
        pipe = MappingPipeline(rt, seq.camera, params)
    got = _run(rt, pipe, records, inputs)
    _assert_update(got, captured_reference, f"real update, {point}", seq.camera.width)
    s = got["result"].summary()
    assert s["scanned"] > 5000 and s["successes"] > 1000 and s["filled"] > 0, s
