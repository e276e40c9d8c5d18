"""The mapping core as the host sees it: one keyframe update = one pass of the pipeline.

``MappingPipeline.update`` runs observe (stereo on the reference frame) -> fill holes ->
regularise -> setDepth for a whole keyframe, in either variant:

* ``dataflow``: the twelve stage kernels of kernels/mapping/pipeline.cl, enqueued in order on one
  in-order queue, joined by the emulated channels of :func:`~lsdflow.mapping.graph.mapping_graph`;
* ``fused``: kernels/mapping/fused.cl, the same stage functions in one kernel per compute unit.

Compute units are bands of image rows (host/mapping/layout.py), each with the halo rows its
three 5x5 windows need; every band writes only its own rows and the float sums are per row, so
no result depends on MAP_CU or on where the bands split.

The fast part's streams have data-dependent lengths (a keypoint needs 0 to ~40 scan steps). The
emulated FIFOs are sized from the band and a guess for the samples; when a run overflows one
(the channel layer drops the excess and counts it), the capacity grows and the update is rerun
on the unchanged input, so the result is always complete.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import pyopencl as cl

from ..channels import Fifos
from ..errors import ChannelError, InputError
from ..opencl import Runtime
from . import codes
from . import layout
from .check import MapCheck
from .depth import MapDepth
from .epipolar import MapEpipolar
from .fetch import MapFetch
from .fill import MapFill
from .generate import MapGenerate
from .graph import CHANNELS, mapping_graph
from .integrate import MapIntegrate
from .lpu import MapLpu
from .pack import MapPack
from .params import MAPPING_PARAMS
from .regularize import MapRegularize
from .subpixel import MapSubpixel
from .types import MAP_RECORD
from .unpack import MapUnpack

MF = cl.mem_flags

#: window depth of the rows each slow channel carries (host/mapping/layout.py)
_SLOW_DEPTH = {"ch_unpack_to_check": 0, "ch_check_to_epipolar": 1, "ch_epipolar_to_depth": 1,
               "ch_depth_to_integrate": 1, "ch_integrate_to_fill": 1, "ch_fill_to_regularize": 2,
               "ch_regularize_to_pack": 3}
_FAST_GROUPS = ("ch_generate_to_fetch", "ch_fetch_to_subpixel", "ch_subpixel_to_lpu")
_JOBS = ("ch_epipolar_to_generate", "ch_generate_to_lpu", "ch_lpu_to_depth")


@dataclass
class MapUpdateResult:
    """Statistics of one update (summed over compute units in CU order)."""

    stats: np.ndarray            #: codes.STATS ints
    fstats: np.ndarray           #: codes.FSTATS floats (float64 sums of the per-row float32 sums)
    ms: float                    #: wall time of the pass (kernels and the statistics read-back)
    reruns: int = 0              #: passes repeated after a fast-part FIFO grew

    @property
    def outcomes(self) -> dict[str, int]:
        return {name: int(self.stats[codes.STAT_OUTCOME + i]) for i, name in enumerate(codes.OP_NAMES)}

    @property
    def steps_histogram(self) -> list[int]:
        return [int(v) for v in self.stats[codes.STAT_STEPS:codes.STAT_STEPS + codes.MAX_STEPS + 1]]

    def summary(self) -> dict:
        o = self.outcomes
        scanned = int(sum(self.steps_histogram[1:]))
        steps = np.arange(codes.MAX_STEPS + 1)
        hist = np.array(self.steps_histogram)
        created_or_updated = o["created"] + o["updated"]
        attempted = sum(v for k, v in o.items() if k.startswith(("create", "update")))
        return {
            "ms": self.ms,
            "pixels_checked": int(sum(v for k, v in o.items() if k != "none")),
            "stereo_attempted": int(attempted),
            "scanned": scanned,
            "scan_steps_total": int((hist * steps).sum()),
            "scan_steps_mean": float((hist * steps).sum() / scanned) if scanned else 0.0,
            "scan_steps_histogram": self.steps_histogram,
            "successes": int(created_or_updated),
            "outcomes": o,
            "filled": int(self.stats[codes.STAT_FILLED]),
            "regularize_removed": int(self.stats[codes.STAT_REG_REMOVED]),
            "occluded": int(self.stats[codes.STAT_OCCLUDED]),
            "valid_after": int(self.stats[codes.STAT_VALID]),
            "depth_set": int(self.stats[codes.STAT_DEPTH_SET]),
            "reruns": self.reruns,
        }


def _local_use(runtime: Runtime, source: str, defines, kernel_dir) -> tuple[int, str]:
    """(bytes, kernel) of the program's kernel that needs the most __local memory."""
    prg = runtime.program(source, defines, kernel_dir)
    best = (0, "")
    for k in prg.all_kernels():
        use = int(k.get_work_group_info(cl.kernel_work_group_info.LOCAL_MEM_SIZE, runtime.device))
        best = max(best, (use, k.function_name))
    return best


def local_memory_fits(runtime: Runtime, source: str, defines, kernel_dir=None) -> bool:
    """Whether every kernel of ``source`` built with ``defines`` fits the device's __local memory.

    The window stages keep MAP_MAX_WIDTH-long row rings in __local memory (about 290 bytes per
    pixel of row for the regularise stage, 630 for the fused kernel). PoCL's CPU drivers do not
    refuse a kernel that needs more than CL_DEVICE_LOCAL_MEM_SIZE (their per-thread region, the
    size of the L2 cache: 512 KiB on the AMD EPYC of the CI machine) but overrun the heap and
    crash (the old segfault of MAP_MAX_WIDTH 1088-2048), so the host checks first and, where
    they do not fit, builds the kernels with their row rings in __global memory."""
    return _local_use(runtime, source, defines, kernel_dir)[0] <= int(runtime.device.local_mem_size)


class MappingPipeline:
    """Build once per image size, then ``update`` per reference frame (see module docstring)."""

    def __init__(self, runtime: Runtime, camera, params: Mapping[str, Any] | None = None,
                 kernel_dir=None):
        self.rt = runtime
        self.params = MAPPING_PARAMS.resolve(params or {})
        p = self.params
        self.compute_units = int(p["MAP_CU"])
        self.unroll = int(p["MAP_UNROLL"])
        self.fast_unroll = int(p["MAP_FAST_UNROLL"])
        self.fixed_point = bool(p["MAP_FIXED_POINT"])
        self.variant = str(p["MAP_VARIANT"])
        self.width, self.height = int(camera.width), int(camera.height)
        if self.width % self.unroll:
            raise InputError(f"image width {self.width} is not a multiple of MAP_UNROLL={self.unroll}")
        if self.width > int(p["MAP_MAX_WIDTH"]):
            raise InputError(f"image width {self.width} exceeds MAP_MAX_WIDTH={p['MAP_MAX_WIDTH']}; "
                             "rebuild with a larger --map-param MAP_MAX_WIDTH")
        try:
            self.band = layout.bands(self.height, self.compute_units)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        ctx = runtime.context
        defines = MAPPING_PARAMS.defines(p)
        self.bands = cl.Buffer(ctx, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=self.band)
        n = self.width * self.height
        self.depth_idepth = cl.Buffer(ctx, MF.READ_WRITE, 4 * n)
        self.depth_var = cl.Buffer(ctx, MF.READ_WRITE, 4 * n)
        self.heat = cl.Buffer(ctx, MF.READ_WRITE, 4 * n)
        self._heat_backup = cl.Buffer(ctx, MF.READ_WRITE, 4 * n)
        cl.enqueue_fill_buffer(runtime.queue, self.heat, np.int32(0), 0, 4 * n)
        self._stats_host = np.zeros(self.compute_units * codes.STATS, np.int32)
        self._fstats_host = np.zeros((self.height, codes.FSTATS), np.float32)
        self.stats = cl.Buffer(ctx, MF.READ_WRITE, self._stats_host.nbytes)
        self.fstats = cl.Buffer(ctx, MF.READ_WRITE, self._fstats_host.nbytes)
        self._no_flags = cl.Buffer(ctx, MF.READ_ONLY, max(1, (self.width // 2) * (self.height // 2)))
        source = "mapping/pipeline.cl" if self.variant == "dataflow" else "mapping/fused.cl"
        options: tuple[str, ...] = ()
        #: where the window stages' row rings live (kernels/mapping/common.h): __local memory,
        #: or __global when the device's __local memory cannot hold them (the same results)
        self.rows_global = not local_memory_fits(runtime, source, defines, kernel_dir)
        if self.rows_global:
            defines = {**defines, "MAP_ROWS_GLOBAL": 1}
            # program-scope __global state (OpenCL C 2.0) without common/vector.h's generic
            # accessors, which PoCL 3.0 refuses in 2.0 mode
            options = ("-cl-std=CL2.0", "-DLSD_NO_GENERIC_ACCESSORS=1")
        if self.variant == "dataflow":
            self.program = runtime.program("mapping/pipeline.cl", defines, kernel_dir, options)
            self.graph = mapping_graph(self.compute_units, self.unroll, self.fast_unroll, self.fixed_point)
            slow = {}
            for ch, d in _SLOW_DEPTH.items():
                slow[ch] = max(layout.blocks_per_cu(self.band, self.compute_units, d, self.height,
                                                    self.width, self.unroll))
            pixels = max(layout.blocks_per_cu(self.band, self.compute_units, 1, self.height,
                                              self.width, 1))
            self._capacity = dict(slow)
            for ch in _JOBS:
                self._capacity[ch] = pixels + 1
            # a first guess: a quarter of the pixels scanned, 16 samples each; grows on overflow
            guess = (pixels // 4) * -(-16 // self.fast_unroll) + 1
            for ch in _FAST_GROUPS:
                self._capacity[ch] = guess
            self._allocate()
        else:
            from .fused import MapFused

            self.program = runtime.program("mapping/fused.cl", defines, kernel_dir, options)
            self.graph = None
            self.fused = MapFused(self.program)
        self._bound: tuple | None = None

    # --- channels -----------------------------------------------------------------------------
    def _allocate(self) -> None:
        self.fifos: Fifos = self.graph.allocate(self.rt.context, self._capacity)
        f = self.fifos
        self.stages = [MapUnpack(self.program, f), MapCheck(self.program, f),
                       MapEpipolar(self.program, f), MapGenerate(self.program, f),
                       MapFetch(self.program, f), MapSubpixel(self.program, f),
                       MapLpu(self.program, f), MapDepth(self.program, f),
                       MapIntegrate(self.program, f), MapFill(self.program, f),
                       MapRegularize(self.program, f), MapPack(self.program, f)]
        self._bound = None

    def _grow(self, status: np.ndarray) -> bool:
        """Enlarge every fast-part FIFO that overflowed; True if any did."""
        grew = False
        for ch in _FAST_GROUPS + _JOBS:
            written, _ = self.fifos.counts(ch, status)
            need = int(written.max())
            if need > self._capacity[ch]:
                self._capacity[ch] = int(need * 1.25) + 16
                grew = True
        if grew:
            self._allocate()
        return grew

    # --- running ------------------------------------------------------------------------------
    def _bind(self, records_in, records_out, kf_image, kf_cache, ref_cache, flags, u) -> None:
        key = tuple(b.int_ptr for b in (records_in, records_out, kf_image, kf_cache, ref_cache, flags))
        if self.variant == "dataflow":
            for s in self.stages:
                s.set(u=u, bands=self.bands)
            if key != self._bound:
                (unpack, check, epipolar, generate, fetch, subpixel, lpu, depth, integrate, fill,
                 regularize, pack) = self.stages
                unpack.set(records=records_in, kf_image=kf_image)
                check.set(tracking_flags=flags)
                epipolar.set(kf_cache=kf_cache)
                fetch.set(ref_cache=ref_cache)
                pack.set(records_out=records_out, depth_idepth=self.depth_idepth,
                         depth_var=self.depth_var, stats=self.stats, fstats=self.fstats, heat=self.heat)
        else:
            self.fused.set(u=u, bands=self.bands)
            if key != self._bound:
                self.fused.set(records=records_in, kf_image=kf_image, tracking_flags=flags,
                               kf_cache=kf_cache, ref_cache=ref_cache, records_out=records_out,
                               depth_idepth=self.depth_idepth, depth_var=self.depth_var,
                               stats=self.stats, fstats=self.fstats, heat=self.heat)
        self._bound = key

    def update(self, records_in: cl.Buffer, records_out: cl.Buffer, kf_image: cl.Buffer,
               kf_cache: cl.Buffer, ref_cache: cl.Buffer, tracking_flags: cl.Buffer | None,
               u: np.void) -> MapUpdateResult:
        """One keyframe update; ``records_out`` must not alias ``records_in``.

        kf_image: keyframe level 0, float32; kf_cache / ref_cache: keyframe and reference frame
        level 0 in the caches' format (float32, or Q8.8 uint16 with MAP_FIXED_POINT);
        tracking_flags: the reference frame's refPixelWasGood grid (or None); u: map_update.
        """
        if records_in.int_ptr == records_out.int_ptr:
            raise ValueError("records_out must not alias records_in (bands read halo rows)")
        if int(u["width"]) != self.width or int(u["height"]) != self.height:
            raise ValueError("map_update size differs from the pipeline's")
        flags = self._no_flags if tracking_flags is None else tracking_flags
        q = self.rt.queue
        q.finish()  # the time below is this update's alone, not earlier work still queued
        t0 = time.perf_counter()
        reruns = 0
        while True:
            self._bind(records_in, records_out, kf_image, kf_cache, ref_cache, flags, u)
            if self.variant == "dataflow":
                cl.enqueue_copy(q, self._heat_backup, self.heat)
                self.fifos.reset(q)
                for s in self.stages:
                    s.enqueue(q, self.compute_units)
                cl.enqueue_copy(q, self._stats_host, self.stats, is_blocking=False)
                cl.enqueue_copy(q, self._fstats_host, self.fstats, is_blocking=False)
                status = self.fifos.fetch_status(q, blocking=True)
                if self._grow(status):
                    cl.enqueue_copy(q, self.heat, self._heat_backup)
                    reruns += 1
                    continue
                self.fifos.check(status)
            else:
                self.fused.enqueue(q, self.compute_units)
                cl.enqueue_copy(q, self._stats_host, self.stats, is_blocking=False)
                cl.enqueue_copy(q, self._fstats_host, self.fstats, is_blocking=True)
            break
        ms = (time.perf_counter() - t0) * 1e3
        stats = self._stats_host.reshape(self.compute_units, codes.STATS).astype(np.int64).sum(axis=0)
        fstats = layout.sum_rows(self._fstats_host)
        return MapUpdateResult(stats=stats, fstats=fstats, ms=ms, reruns=reruns)

    # --- host copies --------------------------------------------------------------------------
    def read_records(self, records: cl.Buffer) -> np.ndarray:
        out = np.empty((self.height, self.width), MAP_RECORD)
        cl.enqueue_copy(self.rt.queue, out, records, is_blocking=True)
        return out

    def read_depth(self) -> tuple[np.ndarray, np.ndarray]:
        d = np.empty((self.height, self.width), np.float32)
        v = np.empty_like(d)
        cl.enqueue_copy(self.rt.queue, d, self.depth_idepth, is_blocking=False)
        cl.enqueue_copy(self.rt.queue, v, self.depth_var, is_blocking=True)
        return d, v

    def read_heat(self) -> np.ndarray:
        out = np.empty((self.height, self.width), np.int32)
        cl.enqueue_copy(self.rt.queue, out, self.heat, is_blocking=True)
        return out

    def reset_heat(self) -> None:
        cl.enqueue_fill_buffer(self.rt.queue, self.heat, np.int32(0), 0, 4 * self.width * self.height)
