"""The tracking core as the host sees it: keypoints + frame + pose in, the 6x6 system out.

``TrackingPipeline.evaluate`` runs one pass of the streaming core (thesis Fig. 4.2) over the
keypoints of one keyframe level for one pose estimate, in either variant:

* ``dataflow``: the five stage kernels of kernels/tracking/pipeline.cl, enqueued in order on one
  in-order queue and joined by the emulated channels of :data:`tracking_graph`;
* ``fused``: kernels/tracking/fused.cl, the same stage functions in one kernel.

Both run ``TRACK_CU`` compute units, each over a contiguous partition of the keypoints; their
sums are added on the host in compute-unit order (float64), so results are deterministic.

Keypoint layout (:class:`LevelKeypoints`): the blocked layout of host/reduction.py, two arrays
(x, y, z, idepth lanes; intensity, variance lanes). What the pipeline does beyond its kernels
and values is the shared :class:`~lsdflow.reduction.ReductionPipeline`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyopencl as cl

from ..cltypes import camera_arg, pose_arg
from ..reduction import (BlockedKeypoints, ReductionPipeline, UsageMixin, blocks_per_cu,
                         from_block_layout, to_block_layout)
from ..reduction import sums_to_system as _sums_to_system
from .accumulate import TrackAccumulate
from .fused import TrackFused
from .interp import TrackInterp
from .params import TRACKING_PARAMS
from .project import TrackProject
from .read import TrackRead
from .residual import TrackResidual
from .types import NSUM, TYPES

__all__ = ["CHANNELS", "LevelKeypoints", "TrackResult", "TrackingPipeline", "blocks_per_cu",
           "from_block_layout", "stage_graph", "sums_to_system", "to_block_layout",
           "tracking_graph"]

#: (channel, producer, consumer, element struct, hardware depth) of kernels/tracking/pipeline.cl
CHANNELS = [
    ("ch_read_to_project", "track_read", "track_project", "track_point", 64),
    ("ch_read_to_residual", "track_read", "track_residual", "track_attr", 512),
    ("ch_project_to_interp", "track_project", "track_interp", "track_uv", 64),
    ("ch_project_to_residual", "track_project", "track_residual", "track_warped", 256),
    ("ch_interp_to_residual", "track_interp", "track_residual", "track_sample", 64),
    ("ch_residual_to_accumulate", "track_residual", "track_accumulate", "track_term", 64),
]


def sums_to_system(sums: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpack the 21 + 6 raw sums into (A_sum 6x6 symmetric, g_sum 6)."""
    return _sums_to_system(sums, 6)


@dataclass
class TrackResult(UsageMixin):
    """One evaluation of the tracking core at one pose (facts 4.3-4.5 normalisations).

    ``A = sum(w J J^T) / N`` and ``b = -sum(w r J) / N`` with N the number of in-bounds points; the
    LM step solves ``(A + lambda diag(A)) delta = -b``. ``error = sum(w r^2) / N``. ``sums`` keeps
    the raw sums, the brightness fit's five among them (host/tracking/affine.py).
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


@dataclass
class LevelKeypoints(BlockedKeypoints):
    """The keypoints of one keyframe pyramid level on the device (layout: module docstring)."""

    xyzd: cl.Buffer
    iv: cl.Buffer
    pixel: np.ndarray  #: (n,) pixel index y * width + x of each keypoint at this level

    @classmethod
    def upload(cls, context: cl.Context, level: int, xyzd: np.ndarray, iv: np.ndarray,
               pixel: np.ndarray, compute_units: int, unroll: int) -> "LevelKeypoints":
        """From host arrays (n,4) (x, y, z, idepth) and (n,2) (intensity, var)."""
        n, n_blk, bufs = cls.blocked_buffers(context, ((xyzd, 4), (iv, 2)), compute_units, unroll)
        return cls(level, n, n_blk, compute_units, unroll, *bufs, np.asarray(pixel, np.int32))


class TrackingPipeline(ReductionPipeline):
    """Build once, then ``evaluate`` many times (see module docstring)."""

    table = TRACKING_PARAMS
    prefix = "TRACK"
    folder = "tracking"
    nsum = NSUM
    launchers = (TrackRead, TrackProject, TrackInterp, TrackResidual, TrackAccumulate)
    fused_launcher = TrackFused
    channels = CHANNELS
    types = TYPES

    def enqueue(self, kps: LevelKeypoints, frame: cl.Buffer, camera, R: np.ndarray,
                t: np.ndarray, affine: tuple[float, float] = (1.0, 0.0)) -> None:
        """Enqueue one pass (no wait). ``R, t``: the pose keyframe -> frame; ``affine``: the
        frame's brightness (a, b) against the keyframe (host/tracking/affine.py; (1, 0) is
        LSD-SLAM's residual, bit for bit)."""
        key = (id(kps), kps.xyzd.int_ptr, id(frame), frame.int_ptr, camera.width, camera.height,
               camera.fx, camera.fy, camera.cx, camera.cy)
        self._enqueue(kps, key, lambda: dict(kp_xyzd=kps.xyzd, kp_iv=kps.iv,
                                             cam=camera_arg(camera), frame=frame,
                                             width=np.int32(camera.width)),
                      {"T": pose_arg(R, t), "aff_a": np.float32(affine[0]),
                       "aff_b": np.float32(affine[1])})

    def evaluate(self, kps: LevelKeypoints, frame: cl.Buffer, camera, R: np.ndarray,
                 t: np.ndarray, affine: tuple[float, float] = (1.0, 0.0)) -> TrackResult:
        """One pass at pose (R, t) (keyframe -> frame) and brightness ``affine``; blocks until
        the sums are back."""
        self.enqueue(kps, frame, camera, R, t, affine)
        return TrackResult.from_sums(self._sums(), kps.n)


#: the channels of kernels/tracking/pipeline.cl, (compute_units, unroll) -> ChannelGraph
tracking_graph = TrackingPipeline.channel_graph
#: (stage, compute_units, unroll) -> the graph with the host around ``stage``
stage_graph = TrackingPipeline.stage_graph
