"""The Sim(3) alignment pipeline as the host sees it: one keyframe's points, the other keyframe's
image and inverse depth, a Sim(3) estimate in, the 7x7 system out.

``Sim3Pipeline.evaluate`` runs one pass of the streaming core over the keypoints of one
reference-keyframe level for one estimate S = (s, R, t) reference -> target (facts 5), in either
variant:

* ``dataflow``: the six stage kernels of kernels/sim3/pipeline.cl, enqueued in order on one
  in-order queue and joined by the emulated channels of :func:`sim3_graph`;
* ``fused``: kernels/sim3/fused.cl, the same stage functions in one kernel.

Both run ``SIM3_CU`` compute units, each over a contiguous partition of the keypoints; their sums
are added on the host in compute-unit order (float64), so results are deterministic.

Keypoint layout (:class:`Sim3Keypoints`): the tracking core's blocked layout
(host/tracking/pipeline.py) with a third array, the reference keyframe's half-central-difference
gradient (gx, gy) at each keypoint's pixel.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import pyopencl as cl

from ..channels import HOST, Channel, ChannelGraph, Fifos
from ..cltypes import camera_arg, pose_arg
from ..opencl import Runtime
from ..tracking.pipeline import blocks_per_cu, to_block_layout
from .accumulate import Sim3Accumulate
from .depth import Sim3Depth
from .fused import Sim3Fused
from .interp import Sim3Interp
from .params import SIM3_PARAMS
from .project import Sim3Project
from .read import Sim3Read
from .residual import Sim3Residual
from .types import (BAD, ERR_D, ERR_P, G0, GOOD, N_D, N_P, NSUM, TRIU, USAGE, block_dtypes,
                    roll_arg)

#: (channel, producer, consumer, element struct, hardware depth) of kernels/sim3/pipeline.cl
CHANNELS = [
    ("ch_read_to_project", "sim3_read", "sim3_project", "track_point", 64),
    ("ch_read_to_residual", "sim3_read", "sim3_residual", "sim3_attr", 512),
    ("ch_project_to_interp", "sim3_project", "sim3_interp", "track_uv", 64),
    ("ch_project_to_depth", "sim3_project", "sim3_depth", "track_uv", 64),
    ("ch_project_to_residual", "sim3_project", "sim3_residual", "track_warped", 256),
    ("ch_interp_to_residual", "sim3_interp", "sim3_residual", "track_sample", 64),
    ("ch_depth_to_residual", "sim3_depth", "sim3_residual", "sim3_target", 64),
    ("ch_residual_to_accumulate", "sim3_residual", "sim3_accumulate", "sim3_term", 64),
]
LAUNCHERS = (Sim3Read, Sim3Project, Sim3Interp, Sim3Depth, Sim3Residual, Sim3Accumulate)


def sim3_graph(compute_units: int, unroll: int) -> ChannelGraph:
    """The channels of kernels/sim3/pipeline.cl; elements are blocks of ``unroll`` lanes."""
    dt = block_dtypes(unroll)
    return ChannelGraph("sim3", [Channel(n, p, c, dt[e], d) for n, p, c, e, d in CHANNELS],
                        compute_units)


def stage_graph(stage: str, compute_units: int, unroll: int) -> ChannelGraph:
    """The Sim(3) graph with the host standing in for every neighbour of ``stage``."""
    chans = []
    for c in sim3_graph(compute_units, unroll).channels.values():
        if stage in (c.producer, c.consumer):
            chans.append(Channel(c.name, c.producer if c.producer == stage else HOST,
                                 c.consumer if c.consumer == stage else HOST, c.dtype, c.depth))
    return ChannelGraph(f"sim3[{stage}]", chans, compute_units)


def sums_to_system(sums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpack the 28 + 7 raw sums into (A_sum 7x7 symmetric, g_sum 7)."""
    A = np.zeros((7, 7))
    for k, (i, j) in enumerate(TRIU):
        A[i, j] = A[j, i] = sums[k]
    return A, np.asarray(sums[G0:G0 + 7], np.float64).copy()


def roll_block(R: np.ndarray) -> np.ndarray:
    """Q: the 2x2 upper-left block of R_q R (facts 5), R_q the shortest rotation that takes
    R (0, 0, -1) back to (0, 0, -1): the in-plane (roll) part of the rotation R."""
    R = np.asarray(R, np.float64)
    back = np.array([0.0, 0.0, -1.0])
    f = R @ back
    axis = np.cross(f, back)
    s, c = np.linalg.norm(axis), float(f @ back)
    if s < 1e-12:
        Rq = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        Rq = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return (Rq @ R)[:2, :2]


@dataclass
class Sim3Result:
    """One evaluation of the Sim(3) core at one estimate (facts 5 normalisations).

    With N = n_p + n_d (photometric plus depth residuals): ``A = sum(W J J^T) / N``,
    ``b = -sum(W r J) / N``, ``error = (sum W_p r_p^2 + sum W_d r_d^2) / N``; the LM step solves
    ``(A + lambda diag(A)) delta = -b``. ``information`` is the un-normalised 7x7 sum (the
    Hessian LSD-SLAM hands to the pose graph). ``n_in`` = n_p (the points in bounds).
    """

    A: np.ndarray
    b: np.ndarray
    error: float
    information: np.ndarray
    n_in: int
    n_depth: int
    good: int
    bad: int
    usage_sum: float
    n_ref: int
    mean_photometric: float
    mean_depth: float
    sums: np.ndarray = field(repr=False)

    @property
    def usage(self) -> float:
        """pointUsage: sum over in-bounds points of min(1, z/z') divided by ALL reference points."""
        return self.usage_sum / self.n_ref if self.n_ref else 0.0

    @classmethod
    def from_sums(cls, sums: np.ndarray, n_ref: int) -> "Sim3Result":
        sums = np.asarray(sums, np.float64)
        A_sum, g = sums_to_system(sums)
        n_p, n_d = int(round(sums[N_P])), int(round(sums[N_D]))
        n = n_p + n_d
        if n > 0:
            A, b, err = A_sum / n, -g / n, float((sums[ERR_D] + sums[ERR_P]) / n)
        else:
            A, b, err = np.zeros((7, 7)), np.zeros(7), float("inf")
        return cls(A=A, b=b, error=err, information=A_sum, n_in=n_p, n_depth=n_d,
                   good=int(round(sums[GOOD])), bad=int(round(sums[BAD])),
                   usage_sum=float(sums[USAGE]), n_ref=n_ref,
                   mean_photometric=float(sums[ERR_P] / n_p) if n_p else float("inf"),
                   mean_depth=float(sums[ERR_D] / n_d) if n_d else 0.0, sums=sums)


@dataclass
class Sim3Keypoints:
    """The keypoints of one reference-keyframe level on the device (layout: module docstring)."""

    level: int
    n: int
    n_blk: int
    compute_units: int
    unroll: int
    xyzd: cl.Buffer
    iv: cl.Buffer
    grad: cl.Buffer

    @property
    def n_slots(self) -> int:
        return self.compute_units * self.n_blk * self.unroll

    @classmethod
    def upload(cls, context: cl.Context, level: int, xyzd: np.ndarray, iv: np.ndarray,
               grad: np.ndarray, compute_units: int, unroll: int) -> "Sim3Keypoints":
        """From host arrays (n,4) (x, y, z, idepth), (n,2) (intensity, var), (n,2) (gx, gy)."""
        n = len(xyzd)
        n_blk = blocks_per_cu(n, compute_units, unroll)
        total = compute_units * n_blk * unroll
        mf = cl.mem_flags
        bufs = [cl.Buffer(context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                          hostbuf=to_block_layout(np.asarray(a, np.float32).reshape(-1, nf),
                                                  total, unroll))
                for a, nf in ((xyzd, 4), (iv, 2), (grad, 2))]
        return cls(level, n, n_blk, compute_units, unroll, *bufs)


@dataclass
class Sim3Target:
    """What the pipeline reads of the target keyframe at one level: its image in the frame-cache
    format, its inverse depth and variance (float32, var <= 0 where it has no depth)."""

    frame: cl.Buffer
    idepth: cl.Buffer
    var: cl.Buffer
    camera: Any


class Sim3Pipeline:
    """Build once, then ``evaluate`` many times (see module docstring)."""

    def __init__(self, runtime: Runtime, params: Mapping[str, Any] | None = None):
        self.rt = runtime
        self.params = SIM3_PARAMS.resolve(params or {})
        self.compute_units = int(self.params["SIM3_CU"])
        self.unroll = int(self.params["SIM3_UNROLL"])
        self.banks = int(self.params["SIM3_BANKS"])
        self.fixed_point = bool(self.params["SIM3_FIXED_POINT"])
        self.variant = str(self.params["SIM3_VARIANT"])
        defines = SIM3_PARAMS.defines(self.params)
        if self.variant == "dataflow":
            self.program = runtime.program("sim3/pipeline.cl", defines)
            self.graph = sim3_graph(self.compute_units, self.unroll)
        else:
            self.program = runtime.program("sim3/fused.cl", defines)
            self.graph = None
        self.fifos: Fifos | None = None
        self.stages: list = []
        self.fused: Sim3Fused | None = None
        self._capacity = 0
        self.result_host = np.zeros(self.compute_units * NSUM, np.float32)
        self.result = cl.Buffer(runtime.context, cl.mem_flags.READ_WRITE, self.result_host.nbytes)
        self.flags: cl.Buffer | None = None
        self._bound: tuple | None = None
        self._last_kps: Sim3Keypoints | None = None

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
            self.stages = [cls(self.program, self.fifos) for cls in LAUNCHERS]
        else:
            self.fused = Sim3Fused(self.program)
        self._capacity = cap
        self._bound = None

    def _bind(self, kps: Sim3Keypoints, target: Sim3Target) -> None:
        c = target.camera
        key = (id(kps), kps.xyzd.int_ptr, id(target), target.frame.int_ptr, target.idepth.int_ptr,
               c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        if key == self._bound:
            return
        if (kps.compute_units, kps.unroll) != (self.compute_units, self.unroll):
            raise ValueError("keypoints were laid out for another compute-unit/unroll setting")
        n_blk = np.uint32(kps.n_blk)
        cam = camera_arg(c)
        width = np.int32(c.width)
        if self.variant == "dataflow":
            read, project, interp, depth, residual, accumulate = self.stages
            read.set(n_blk=n_blk, kp_xyzd=kps.xyzd, kp_iv=kps.iv, kp_grad=kps.grad)
            project.set(n_blk=n_blk, cam=cam)
            interp.set(n_blk=n_blk, frame=target.frame, width=width)
            depth.set(n_blk=n_blk, tgt_idepth=target.idepth, tgt_var=target.var, width=width)
            residual.set(n_blk=n_blk, cam=cam)
            accumulate.set(n_blk=n_blk, result=self.result, flags=self.flags)
        else:
            self.fused.set(n_blk=n_blk, kp_xyzd=kps.xyzd, kp_iv=kps.iv, kp_grad=kps.grad, cam=cam,
                           frame=target.frame, tgt_idepth=target.idepth, tgt_var=target.var,
                           result=self.result, flags=self.flags)
        self._bound = key

    @staticmethod
    def kernel_pose(R: np.ndarray, t: np.ndarray, s: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The float32 kernel arguments of an estimate: (s R, t, Q)."""
        sR = (float(s) * np.asarray(R, np.float64)).astype(np.float32)
        return sR, np.asarray(t, np.float32), roll_block(R).astype(np.float32)

    def enqueue(self, kps: Sim3Keypoints, target: Sim3Target, R: np.ndarray, t: np.ndarray,
                s: float) -> None:
        """Enqueue one pass (no wait) at the estimate (R, t, s), reference -> target."""
        self._ensure_capacity(kps.n_blk)
        self._bind(kps, target)
        sR, t32, Q = self.kernel_pose(R, t, s)
        T = pose_arg(sR, t32)
        Qa = roll_arg(Q)
        q = self.rt.queue
        if self.variant == "dataflow":
            self.fifos.reset(q)
            project, residual = self.stages[1], self.stages[4]
            project.set(T=T)
            residual.set(T=T, Q=Qa)
            for st in self.stages:
                st.enqueue(q, self.compute_units)
        else:
            self.fused.set(T=T, Q=Qa)
            self.fused.enqueue(q, self.compute_units)
        self._last_kps = kps

    def evaluate(self, kps: Sim3Keypoints, target: Sim3Target, R: np.ndarray, t: np.ndarray,
                 s: float) -> Sim3Result:
        """One pass at the estimate (R, t, s); blocks until the sums are back."""
        self.enqueue(kps, target, R, t, s)
        q = self.rt.queue
        if self.variant == "dataflow":
            cl.enqueue_copy(q, self.result_host, self.result, is_blocking=False)
            self.fifos.check(self.fifos.fetch_status(q, blocking=True))
        else:
            cl.enqueue_copy(q, self.result_host, self.result, is_blocking=True)
        sums = self.result_host.reshape(self.compute_units, NSUM).astype(np.float64).sum(axis=0)
        return Sim3Result.from_sums(sums, kps.n)

    def last_flags(self) -> np.ndarray:
        """Per-keypoint flags (bit 0 in bounds, 1 good, 2 depth) of the last evaluation, (n,)."""
        kps = self._last_kps
        if kps is None:
            raise RuntimeError("no evaluation has run yet")
        out = np.empty(kps.n_slots, np.uint8)
        cl.enqueue_copy(self.rt.queue, out, self.flags, is_blocking=True)
        return out[:kps.n].copy()
