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

Keypoint layout (:class:`Sim3Keypoints`): the blocked layout of host/reduction.py with the
tracking core's two arrays and a third, the reference keyframe's half-central-difference gradient
(gx, gy) at each keypoint's pixel. What the pipeline does beyond its kernels and values is the
shared :class:`~lsdflow.reduction.ReductionPipeline`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyopencl as cl

from ..cltypes import camera_arg, pose_arg
from ..reduction import BlockedKeypoints, ReductionPipeline, UsageMixin, blocks_per_cu
from ..reduction import sums_to_system as _sums_to_system
from .accumulate import Sim3Accumulate
from .depth import Sim3Depth
from .fused import Sim3Fused
from .interp import Sim3Interp
from .params import SIM3_PARAMS
from .project import Sim3Project
from .read import Sim3Read
from .residual import Sim3Residual
from .types import BAD, ERR_D, ERR_P, GOOD, N_D, N_P, NSUM, TYPES, USAGE, roll_arg

__all__ = ["CHANNELS", "LAUNCHERS", "Sim3Keypoints", "Sim3Pipeline", "Sim3Result", "Sim3Target",
           "blocks_per_cu", "roll_block", "sim3_graph", "stage_graph", "sums_to_system"]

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


def sums_to_system(sums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpack the 28 + 7 raw sums into (A_sum 7x7 symmetric, g_sum 7)."""
    return _sums_to_system(sums, 7)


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
class Sim3Result(UsageMixin):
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
class Sim3Keypoints(BlockedKeypoints):
    """The keypoints of one reference-keyframe level on the device (layout: module docstring)."""

    xyzd: cl.Buffer
    iv: cl.Buffer
    grad: cl.Buffer

    @classmethod
    def upload(cls, context: cl.Context, level: int, xyzd: np.ndarray, iv: np.ndarray,
               grad: np.ndarray, compute_units: int, unroll: int) -> "Sim3Keypoints":
        """From host arrays (n,4) (x, y, z, idepth), (n,2) (intensity, var), (n,2) (gx, gy)."""
        n, n_blk, bufs = cls.blocked_buffers(context, ((xyzd, 4), (iv, 2), (grad, 2)),
                                             compute_units, unroll)
        return cls(level, n, n_blk, compute_units, unroll, *bufs)


@dataclass
class Sim3Target:
    """What the pipeline reads of the target keyframe at one level: its image in the frame-cache
    format, its inverse depth and variance (float32, var <= 0 where it has no depth)."""

    frame: cl.Buffer
    idepth: cl.Buffer
    var: cl.Buffer
    camera: Any


class Sim3Pipeline(ReductionPipeline):
    """Build once, then ``evaluate`` many times (see module docstring)."""

    table = SIM3_PARAMS
    prefix = "SIM3"
    folder = "sim3"
    nsum = NSUM
    launchers = LAUNCHERS
    fused_launcher = Sim3Fused
    channels = CHANNELS
    types = TYPES

    @staticmethod
    def kernel_pose(R: np.ndarray, t: np.ndarray, s: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The float32 kernel arguments of an estimate: (s R, t, Q)."""
        sR = (float(s) * np.asarray(R, np.float64)).astype(np.float32)
        return sR, np.asarray(t, np.float32), roll_block(R).astype(np.float32)

    def enqueue(self, kps: Sim3Keypoints, target: Sim3Target, R: np.ndarray, t: np.ndarray,
                s: float) -> None:
        """Enqueue one pass (no wait) at the estimate (R, t, s), reference -> target."""
        c = target.camera
        key = (id(kps), kps.xyzd.int_ptr, id(target), target.frame.int_ptr, target.idepth.int_ptr,
               c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        sR, t32, Q = self.kernel_pose(R, t, s)
        self._enqueue(kps, key, lambda: dict(kp_xyzd=kps.xyzd, kp_iv=kps.iv, kp_grad=kps.grad,
                                             cam=camera_arg(c), frame=target.frame,
                                             tgt_idepth=target.idepth, tgt_var=target.var,
                                             width=np.int32(c.width)),
                      {"T": pose_arg(sR, t32), "Q": roll_arg(Q)})

    def evaluate(self, kps: Sim3Keypoints, target: Sim3Target, R: np.ndarray, t: np.ndarray,
                 s: float) -> Sim3Result:
        """One pass at the estimate (R, t, s); blocks until the sums are back."""
        self.enqueue(kps, target, R, t, s)
        return Sim3Result.from_sums(self._sums(), kps.n)


#: the channels of kernels/sim3/pipeline.cl, (compute_units, unroll) -> ChannelGraph
sim3_graph = Sim3Pipeline.channel_graph
#: (stage, compute_units, unroll) -> the graph with the host around ``stage``
stage_graph = Sim3Pipeline.stage_graph
