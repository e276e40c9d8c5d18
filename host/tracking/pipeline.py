"""The tracking core as the host sees it: keypoints + frame + pose in, the 6x6 system out.

``TrackingPipeline.evaluate`` runs one pass of the streaming core (thesis Fig. 4.2) over the
keypoints of one keyframe level for one pose estimate, in either variant:

* ``dataflow``: the five stage kernels of kernels/tracking/pipeline.cl, enqueued in order on one
  in-order queue and joined by the emulated channels of :data:`tracking_graph`;
* ``fused``: kernels/tracking/fused.cl, the same stage functions in one kernel.

Both run ``TRACK_CU`` compute units, each over a contiguous partition of the keypoints; their
sums are added on the host in compute-unit order (float64), so results are deterministic.

Keypoint layout (:class:`LevelKeypoints`): blocks of ``TRACK_UNROLL`` keypoints, structure of
arrays within a block (x, y, z, idepth lanes; intensity, variance lanes). ``n`` keypoints fill
blocks 0 .. ceil(n / U) - 1 in order; compute unit ``c`` takes blocks [c n_blk, (c + 1) n_blk)
with ``n_blk = blocks_per_cu(n)``; everything past keypoint n is zero, i.e. idepth == 0 padding
that flows through as invalid lanes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import pyopencl as cl

from ..channels import HOST, Channel, ChannelGraph, Fifos
from ..cltypes import camera_arg, pose_arg
from ..opencl import Runtime
from .accumulate import TrackAccumulate
from .fused import TrackFused
from .interp import TrackInterp
from .params import TRACKING_PARAMS
from .project import TrackProject
from .read import TrackRead
from .residual import TrackResidual
from .types import NSUM, TRIU, block_dtypes


#: (channel, producer, consumer, element struct, hardware depth) of kernels/tracking/pipeline.cl
CHANNELS = [
    ("ch_read_to_project", "track_read", "track_project", "track_point", 64),
    ("ch_read_to_residual", "track_read", "track_residual", "track_attr", 512),
    ("ch_project_to_interp", "track_project", "track_interp", "track_uv", 64),
    ("ch_project_to_residual", "track_project", "track_residual", "track_warped", 256),
    ("ch_interp_to_residual", "track_interp", "track_residual", "track_sample", 64),
    ("ch_residual_to_accumulate", "track_residual", "track_accumulate", "track_term", 64),
]


def tracking_graph(compute_units: int, unroll: int) -> ChannelGraph:
    """The channels of kernels/tracking/pipeline.cl; elements are blocks of ``unroll`` lanes."""
    dt = block_dtypes(unroll)
    return ChannelGraph("tracking", [Channel(n, p, c, dt[e], d) for n, p, c, e, d in CHANNELS],
                        compute_units)


def stage_graph(stage: str, compute_units: int, unroll: int) -> ChannelGraph:
    """The tracking graph with the host standing in for every neighbour of ``stage``.

    Per-stage tests use it to feed one stage kernel and drain its outputs directly.
    """
    chans = []
    for c in tracking_graph(compute_units, unroll).channels.values():
        if stage in (c.producer, c.consumer):
            chans.append(Channel(c.name, c.producer if c.producer == stage else HOST,
                                 c.consumer if c.consumer == stage else HOST, c.dtype, c.depth))
    return ChannelGraph(f"tracking[{stage}]", chans, compute_units)


def sums_to_system(sums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpack the 21 + 6 raw sums into (A_sum 6x6 symmetric, g_sum 6)."""
    A = np.zeros((6, 6))
    for k, (i, j) in enumerate(TRIU):
        A[i, j] = A[j, i] = sums[k]
    return A, np.asarray(sums[21:27], np.float64).copy()


@dataclass
class TrackResult:
    """One evaluation of the tracking core at one pose (facts 4.3-4.5 normalisations).

    ``A = sum(w J J^T) / N`` and ``b = -sum(w r J) / N`` with N the number of in-bounds points; the
    LM step solves ``(A + lambda diag(A)) delta = -b``. ``error = sum(w r^2) / N``.
    """

    A: np.ndarray
    b: np.ndarray
    error: float
    n_in: int
    good: int
    bad: int
    usage_sum: float
    n_ref: int
    sums: np.ndarray = field(repr=False)

    @property
    def usage(self) -> float:
        """pointUsage: sum over in-bounds points of min(1, z/z') divided by ALL reference points."""
        return self.usage_sum / self.n_ref if self.n_ref else 0.0

    @classmethod
    def from_sums(cls, sums: np.ndarray, n_ref: int) -> "TrackResult":
        sums = np.asarray(sums, np.float64)
        A, g = sums_to_system(sums)
        n_in = int(round(sums[29]))
        if n_in > 0:
            A, b, err = A / n_in, -g / n_in, float(sums[27] / n_in)
        else:
            A, b, err = np.zeros((6, 6)), np.zeros(6), float("inf")
        return cls(A=A, b=b, error=err, n_in=n_in, good=int(round(sums[30])),
                   bad=int(round(sums[31])), usage_sum=float(sums[28]), n_ref=n_ref, sums=sums)


def blocks_per_cu(n: int, compute_units: int, unroll: int) -> int:
    """Blocks of ``unroll`` keypoints per compute unit for ``n`` keypoints (at least 1)."""
    blocks = -(-max(n, 1) // unroll)
    return -(-blocks // compute_units)


def to_block_layout(columns: np.ndarray, n_total: int, unroll: int) -> np.ndarray:
    """(n, F) per-keypoint columns -> flat float32 blocked layout with zero padding."""
    n, nf = columns.shape
    lanes = np.zeros((n_total, nf), np.float32)
    lanes[:n] = columns
    return np.ascontiguousarray(lanes.reshape(-1, unroll, nf).transpose(0, 2, 1)).reshape(-1)


def from_block_layout(flat: np.ndarray, n_fields: int, unroll: int) -> np.ndarray:
    """Inverse of :func:`to_block_layout`: flat blocked layout -> (n_slots, F) columns."""
    return np.ascontiguousarray(flat.reshape(-1, n_fields, unroll).transpose(0, 2, 1)).reshape(-1, n_fields)


@dataclass
class LevelKeypoints:
    """The keypoints of one keyframe pyramid level on the device (layout: module docstring)."""

    level: int
    n: int
    n_blk: int
    compute_units: int
    unroll: int
    xyzd: cl.Buffer
    iv: cl.Buffer
    pixel: np.ndarray  #: (n,) pixel index y * width + x of each keypoint at this level

    @property
    def n_slots(self) -> int:
        """Keypoint slots including padding: CU * n_blk * unroll."""
        return self.compute_units * self.n_blk * self.unroll

    @classmethod
    def upload(cls, context: cl.Context, level: int, xyzd: np.ndarray, iv: np.ndarray,
               pixel: np.ndarray, compute_units: int, unroll: int) -> "LevelKeypoints":
        """From host arrays (n,4) (x, y, z, idepth) and (n,2) (intensity, var)."""
        n = len(xyzd)
        n_blk = blocks_per_cu(n, compute_units, unroll)
        total = compute_units * n_blk * unroll
        mf = cl.mem_flags
        a = to_block_layout(np.asarray(xyzd, np.float32).reshape(-1, 4), total, unroll)
        b = to_block_layout(np.asarray(iv, np.float32).reshape(-1, 2), total, unroll)
        return cls(level, n, n_blk, compute_units, unroll,
                   cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a),
                   cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=b),
                   np.asarray(pixel, np.int32))


class TrackingPipeline:
    """Build once, then ``evaluate`` many times (see module docstring)."""

    def __init__(self, runtime: Runtime, params: Mapping[str, Any] | None = None):
        self.rt = runtime
        self.params = TRACKING_PARAMS.resolve(params or {})
        self.compute_units = int(self.params["TRACK_CU"])
        self.unroll = int(self.params["TRACK_UNROLL"])
        self.fixed_point = bool(self.params["TRACK_FIXED_POINT"])
        self.variant = str(self.params["TRACK_VARIANT"])
        defines = TRACKING_PARAMS.defines(self.params)
        ctx = runtime.context
        if self.variant == "dataflow":
            self.program = runtime.program("tracking/pipeline.cl", defines)
            self.graph = tracking_graph(self.compute_units, self.unroll)
        else:
            self.program = runtime.program("tracking/fused.cl", defines)
            self.graph = None
        self.fifos: Fifos | None = None
        self.stages: list = []
        self.fused: TrackFused | None = None
        self._capacity = 0
        self.result_host = np.zeros(self.compute_units * NSUM, np.float32)
        self.result = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, self.result_host.nbytes)
        self.flags: cl.Buffer | None = None
        self._bound: tuple | None = None
        self._last_kps: LevelKeypoints | None = None

    # --- layout -------------------------------------------------------------------------------
    @property
    def frame_dtype(self) -> np.dtype:
        """Pixel type the frame cache expects: uint16 Q8.8 or float32."""
        return np.dtype(np.uint16 if self.fixed_point else np.float32)

    def blocks_per_cu(self, n: int) -> int:
        return blocks_per_cu(n, self.compute_units, self.unroll)

    def _ensure_capacity(self, n_blk: int) -> None:
        if n_blk <= self._capacity:
            return
        cap = max(n_blk, 2 * self._capacity)
        ctx = self.rt.context
        self.flags = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, self.compute_units * cap * self.unroll)
        if self.variant == "dataflow":
            self.fifos = self.graph.allocate(ctx, cap)
            self.stages = [TrackRead(self.program, self.fifos), TrackProject(self.program, self.fifos),
                           TrackInterp(self.program, self.fifos), TrackResidual(self.program, self.fifos),
                           TrackAccumulate(self.program, self.fifos)]
        else:
            self.fused = TrackFused(self.program)
        self._capacity = cap
        self._bound = None

    def _bind(self, kps: LevelKeypoints, frame: cl.Buffer, camera) -> None:
        key = (id(kps), kps.xyzd.int_ptr, id(frame), frame.int_ptr, camera.width, camera.height,
               camera.fx, camera.fy, camera.cx, camera.cy)
        if key == self._bound:
            return
        if (kps.compute_units, kps.unroll) != (self.compute_units, self.unroll):
            raise ValueError("keypoints were laid out for another compute-unit/unroll setting")
        n_blk = np.uint32(kps.n_blk)
        cam = camera_arg(camera)
        if self.variant == "dataflow":
            read, project, interp, residual, accumulate = self.stages
            read.set(kp_xyzd=kps.xyzd, kp_iv=kps.iv, n_blk=n_blk)
            project.set(n_blk=n_blk, cam=cam)
            interp.set(n_blk=n_blk, frame=frame, width=np.int32(camera.width))
            residual.set(n_blk=n_blk, cam=cam)
            accumulate.set(n_blk=n_blk, result=self.result, flags=self.flags)
        else:
            self.fused.set(kp_xyzd=kps.xyzd, kp_iv=kps.iv, n_blk=n_blk, cam=cam, frame=frame,
                           result=self.result, flags=self.flags)
        self._bound = key

    # --- running ------------------------------------------------------------------------------
    def enqueue(self, kps: LevelKeypoints, frame: cl.Buffer, camera, R: np.ndarray,
                t: np.ndarray) -> None:
        """Enqueue one pass (no wait). ``R, t``: the pose keyframe -> frame."""
        self._ensure_capacity(kps.n_blk)
        self._bind(kps, frame, camera)
        T = pose_arg(R, t)
        q = self.rt.queue
        if self.variant == "dataflow":
            read, project, interp, residual, accumulate = self.stages
            self.fifos.reset(q)  # a stage that failed to run must not look healthy
            project.set(T=T)
            residual.set(T=T)
            for s in self.stages:
                s.enqueue(q, self.compute_units)
        else:
            self.fused.set(T=T)
            self.fused.enqueue(q, self.compute_units)
        self._last_kps = kps

    def evaluate(self, kps: LevelKeypoints, frame: cl.Buffer, camera, R: np.ndarray,
                 t: np.ndarray) -> TrackResult:
        """One pass at pose (R, t) (keyframe -> frame); blocks until the sums are back."""
        self.enqueue(kps, frame, camera, R, t)
        q = self.rt.queue
        if self.variant == "dataflow":
            cl.enqueue_copy(q, self.result_host, self.result, is_blocking=False)
            status = self.fifos.fetch_status(q, blocking=True)
            self.fifos.check(status)
        else:
            cl.enqueue_copy(q, self.result_host, self.result, is_blocking=True)
        sums = self.result_host.reshape(self.compute_units, NSUM).astype(np.float64).sum(axis=0)
        return TrackResult.from_sums(sums, kps.n)

    def last_flags(self) -> np.ndarray:
        """Per-keypoint flags (bit 0 in bounds, bit 1 good) of the last evaluation, (n,) uint8."""
        kps = self._last_kps
        if kps is None:
            raise RuntimeError("no evaluation has run yet")
        out = np.empty(kps.n_slots, np.uint8)
        cl.enqueue_copy(self.rt.queue, out, self.flags, is_blocking=True)
        return out[:kps.n].copy()
