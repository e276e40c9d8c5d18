"""The keyframe life-cycle kernels (kernels/mapping/lifecycle.cl) as one small host class.

Buffers in, buffers out, on a given :class:`~lsdflow.opencl.Runtime`; every method enqueues one
kernel on the runtime's in-order queue and returns its event (nothing is read back). Records
are W*H ``map_record`` buffers (host/mapping/types.py MAP_RECORD), images and gradients W*H
float32, tracking flags (W/2)*(H/2) uint8.

    lc = MapLifecycle(runtime)
    lc.init_random(maxgrad, records, width, height, seed)
    lc.init_depth(depth, records, width, height)
    lc.propagate(old_records, old_image, new_image, new_maxgrad, new_records, camera,
                 T_old_to_new, tracking_flags=None)
    lc.scale(records, width, height, factor)

Reference: host/reference/mapping/lifecycle.py. Test: tests/mapping/test_lifecycle.py.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import pyopencl as cl

from ..opencl import Runtime
from .params import MAPPING_PARAMS
from .update import make_update


class MapLifecycle:
    """map_init_random, map_init_depth, map_propagate and map_scale on one runtime."""

    SOURCE = "mapping/lifecycle.cl"

    def __init__(self, runtime: Runtime, params: Mapping[str, Any] | None = None):
        self.runtime = runtime
        defines = MAPPING_PARAMS.defines(MAPPING_PARAMS.resolve(params or {}))
        program = runtime.program(self.SOURCE, defines)
        self._init_random = cl.Kernel(program, "map_init_random")
        self._init_depth = cl.Kernel(program, "map_init_depth")
        self._propagate = cl.Kernel(program, "map_propagate")
        self._scale = cl.Kernel(program, "map_scale")
        self._no_flags = cl.Buffer(runtime.context, cl.mem_flags.READ_ONLY, 1)

    @property
    def queue(self) -> cl.CommandQueue:
        return self.runtime.queue

    def init_random(self, maxgrad: cl.Buffer, records: cl.Buffer, width: int, height: int,
                    seed: int) -> cl.Event:
        """records <- random initialisation where maxgrad > 5 inside the 1-pixel border."""
        self._init_random.set_args(maxgrad, np.uint32(seed & 0xFFFFFFFF), records)
        return cl.enqueue_nd_range_kernel(self.queue, self._init_random, (width, height), None)

    def init_depth(self, depth: cl.Buffer, records: cl.Buffer, width: int,
                   height: int) -> cl.Event:
        """records <- 1 / depth (variance 1e-4) where the metric depth is > 0 and finite."""
        self._init_depth.set_args(depth, records)
        return cl.enqueue_nd_range_kernel(self.queue, self._init_depth, (width, height), None)

    @staticmethod
    def propagation_update(camera, T_old_to_new, use_tracking_flags: bool) -> np.void:
        """The map_update map_propagate takes: intrinsics of ``camera``,
        rotation and translation = old keyframe -> new keyframe."""
        return make_update(camera, T_old_to_new, use_tracking_flags=use_tracking_flags)

    def propagate(self, old_records: cl.Buffer, old_image: cl.Buffer, new_image: cl.Buffer,
                  new_maxgrad: cl.Buffer, new_records: cl.Buffer, camera, T_old_to_new,
                  tracking_flags: cl.Buffer | None = None) -> cl.Event:
        """new_records <- the old keyframe's depth propagated into the new keyframe.

        ``T_old_to_new`` (SE3 or 4x4) maps old-keyframe points into the new keyframe's camera;
        ``tracking_flags`` is the new keyframe's refPixelWasGood grid from tracking on the old
        one (None: the photometric test is used instead). ``new_records`` must not alias
        ``old_records``.
        """
        u = self.propagation_update(camera, T_old_to_new, tracking_flags is not None)
        flags = self._no_flags if tracking_flags is None else tracking_flags
        self._propagate.set_args(u, old_records, old_image, new_image, new_maxgrad, flags,
                                 new_records)
        return cl.enqueue_nd_range_kernel(self.queue, self._propagate, (1,), (1,))

    def scale(self, records: cl.Buffer, width: int, height: int, factor: float) -> cl.Event:
        """Valid pixels: idepth, sidepth *= factor; var, svar *= factor^2 (in place)."""
        self._scale.set_args(np.float32(factor), records)
        return cl.enqueue_nd_range_kernel(self.queue, self._scale, (width, height), None)
