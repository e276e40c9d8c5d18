"""Readable NumPy references of the Sim(3) alignment stages, same inputs and outputs as the kernels.

Each module mirrors one kernel file of kernels/sim3/ (read, project, interp, depth, residual,
accumulate) and works on the structured arrays that flow through the channels
(host/sim3/types.py). The stages that the pipeline shares with the tracking core (read,
projection, interpolation) call the tracking references. Per-point arithmetic is float32 in the
kernel's operation order; :func:`~.accumulate.sim3_accumulate` reproduces the banked float32 sums
too, so on PoCL the whole pipeline is held to these references byte for byte.

:func:`evaluate` composes them: the whole pipeline for one Sim(3) estimate.
"""
from __future__ import annotations

import numpy as np

from .accumulate import sim3_accumulate, sim3_accumulate_exact, sim3_jacobians
from .depth import sim3_depth
from .interp import sim3_interp
from .project import sim3_project
from .read import sim3_read
from .residual import sim3_residual


def chain(kp_xyzd, kp_iv, kp_grad, frame, tgt_idepth, tgt_var, sR, t, Q, camera,
          fixed_point: bool) -> dict[str, np.ndarray]:
    """Every channel's contents for one pass, keyed by channel name (the stage outputs)."""
    points, attrs = sim3_read(kp_xyzd, kp_iv, kp_grad)
    uv, uv_depth, warped = sim3_project(points, sR, t, camera)
    samples = sim3_interp(frame, uv, fixed_point)
    target = sim3_depth(tgt_idepth, tgt_var, uv_depth)
    terms = sim3_residual(attrs, warped, samples, target, t, Q, camera)
    return {"ch_read_to_project": points, "ch_read_to_residual": attrs,
            "ch_project_to_interp": uv, "ch_project_to_depth": uv_depth,
            "ch_project_to_residual": warped, "ch_interp_to_residual": samples,
            "ch_depth_to_residual": target, "ch_residual_to_accumulate": terms}


def evaluate(kp_xyzd, kp_iv, kp_grad, frame, tgt_idepth, tgt_var, sR, t, Q, camera,
             fixed_point: bool, compute_units: int, unroll: int, banks: int
             ) -> tuple[np.ndarray, np.ndarray]:
    """All six stages for keypoints laid out in CU * n_blk * unroll slots (padding rows zero).

    ``frame`` (H, W) uint16 Q8.8 or float32, ``tgt_idepth``/``tgt_var`` (H, W) float32, the
    estimate as float32 (s R, t) and the roll block Q. Returns (per-compute-unit sums
    (CU, 42) float32, flags (slots,) uint8), as the kernel writes them.
    """
    terms = chain(kp_xyzd, kp_iv, kp_grad, frame, tgt_idepth, tgt_var, sR, t, Q, camera,
                  fixed_point)["ch_residual_to_accumulate"]
    return sim3_accumulate(terms, compute_units, unroll, banks)


__all__ = ["chain", "evaluate", "sim3_read", "sim3_project", "sim3_interp", "sim3_depth",
           "sim3_residual", "sim3_accumulate", "sim3_accumulate_exact", "sim3_jacobians"]
