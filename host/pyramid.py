"""Image pyramids and keyframe references, built on the device (kernels/pyramid/).

* :class:`FramePyramid`: one frame's grey image at levels 0..4 (2x2 means), the Q8.8 copies the
  tracking core's fixed-point frame cache reads, and on demand the gradient magnitude and the
  3x3 max-gradient of a level (facts 3).
* :class:`TrackingReference`: a keyframe as the tracker sees it: its inverse-depth pyramid
  (variance-weighted, facts 3) and, per level, the keypoints in the tracking core's blocked
  layout (facts 4.1), plus ``mean_idepth`` (facts 3, for the keyframe-distance score).

Launch cost matters little here (once per frame or keyframe), so kernels are called the plain
pyopencl way. Reference: host/reference/pyramid.py. Test: tests/test_pyramid.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from . import constants as C
from .cltypes import camera_arg
from .opencl import Runtime
from .tracking.pipeline import LevelKeypoints, blocks_per_cu

MF = cl.mem_flags


class _Kernels:
    """The pyramid kernels of one runtime, retrieved once."""

    def __init__(self, rt: Runtime):
        img = rt.program("pyramid/image.cl")
        kf = rt.program("pyramid/keyframe.cl")
        names_img = ("pyramid_from_u8", "pyramid_downsample", "pyramid_to_fixed",
                     "pyramid_gradient", "pyramid_max_gradient")
        names_kf = ("idepth_from_depth", "idepth_downsample", "keypoints_build")
        for n in names_img:
            setattr(self, n, cl.Kernel(img, n))
        for n in names_kf:
            setattr(self, n, cl.Kernel(kf, n))

    @classmethod
    def of(cls, rt: Runtime) -> "_Kernels":
        k = getattr(rt, "_pyramid_kernels", None)
        if k is None:
            k = cls(rt)
            rt._pyramid_kernels = k
        return k


def _run(rt: Runtime, kernel: cl.Kernel, size: tuple[int, int], *args) -> None:
    for i, a in enumerate(args):
        kernel.set_arg(i, a)
    cl.enqueue_nd_range_kernel(rt.queue, kernel, size, None)


class FramePyramid:
    """The device pyramid of one grey frame (see module docstring)."""

    def __init__(self, rt: Runtime, camera, levels: int = C.PYRAMID_LEVELS, fixed_point: bool = True):
        if camera.width % (1 << (levels - 1)) or camera.height % (1 << (levels - 1)):
            raise ValueError(f"{camera.width}x{camera.height} is not divisible by {1 << (levels - 1)}")
        self.rt = rt
        self.levels = levels
        self.cameras = [camera.level(l) if hasattr(camera, "level") else _level_camera(camera, l)
                        for l in range(levels)]
        self.fixed_point = fixed_point
        ctx = rt.context
        self.image = [cl.Buffer(ctx, MF.READ_WRITE, 4 * c.width * c.height) for c in self.cameras]
        self.fixed = ([cl.Buffer(ctx, MF.READ_WRITE, 2 * c.width * c.height) for c in self.cameras]
                      if fixed_point else None)
        self._u8 = cl.Buffer(ctx, MF.READ_ONLY, camera.width * camera.height)
        self._grad: dict[int, cl.Buffer] = {}
        self._maxgrad: dict[int, cl.Buffer] = {}
        self._k = _Kernels.of(rt)

    def load(self, image: np.ndarray) -> "FramePyramid":
        """Upload an 8-bit (or integral float) grey image and build every level."""
        c0 = self.cameras[0]
        img = np.asarray(image)
        if img.shape != (c0.height, c0.width):
            raise ValueError(f"image is {img.shape[1]}x{img.shape[0]}, pyramid expects {c0.width}x{c0.height}")
        if img.dtype == np.uint8:  # the usual case: no host-side conversion (it cost ~5 ms)
            u8 = np.ascontiguousarray(img)
        else:
            u8 = np.ascontiguousarray(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        q = self.rt.queue
        cl.enqueue_copy(q, self._u8, u8, is_blocking=False)
        k = self._k
        _run(self.rt, k.pyramid_from_u8, (c0.width, c0.height), self._u8, self.image[0])
        for l in range(1, self.levels):
            c = self.cameras[l]
            _run(self.rt, k.pyramid_downsample, (c.width, c.height), self.image[l - 1],
                 np.int32(self.cameras[l - 1].width), self.image[l])
        if self.fixed_point:
            for l in range(self.levels):
                c = self.cameras[l]
                _run(self.rt, k.pyramid_to_fixed, (c.width, c.height), self.image[l], self.fixed[l])
        self._grad.clear()
        self._maxgrad.clear()
        self._u8_host = u8
        return self

    @classmethod
    def for_frame(cls, rt: Runtime, frame, fixed_point: bool = True) -> "FramePyramid":
        """The pyramid of an input frame (:class:`lsdflow.datasets.frame.Frame`) on ``rt``'s
        queue, finished: from ``frame.grey`` (uint8, kept by the reader thread: no host
        conversion here) or ``frame.image``.

        Measured and not kept (docs/performance.md, "System speed"): building it ahead in the
        reader thread on a queue of its own took it off the tracking path but made tracking on
        PoCL's pthread device about 2x slower in the system bench."""
        grey = getattr(frame, "grey", None)
        pyramid = cls(rt, frame.camera, fixed_point=fixed_point).load(
            grey if grey is not None else frame.image)
        rt.queue.finish()
        return pyramid

    def tracking_frame(self, level: int, fixed_point: bool) -> cl.Buffer:
        """The frame-cache image of ``level`` in the pixel format the tracking core expects."""
        if fixed_point:
            if not self.fixed_point:
                raise ValueError("this pyramid was built without Q8.8 levels")
            return self.fixed[level]
        return self.image[level]

    def gradient(self, level: int = 0) -> cl.Buffer:
        """|grad I| of ``level`` (half central differences; 0 on the border), built on demand."""
        if level not in self._grad:
            c = self.cameras[level]
            buf = cl.Buffer(self.rt.context, MF.READ_WRITE, 4 * c.width * c.height)
            _run(self.rt, self._k.pyramid_gradient, (c.width, c.height), self.image[level], buf)
            self._grad[level] = buf
        return self._grad[level]

    def max_gradient(self, level: int = 0) -> cl.Buffer:
        """maxGradients of ``level``: the 3x3 maximum of |grad I| (0 on the border)."""
        if level not in self._maxgrad:
            c = self.cameras[level]
            buf = cl.Buffer(self.rt.context, MF.READ_WRITE, 4 * c.width * c.height)
            _run(self.rt, self._k.pyramid_max_gradient, (c.width, c.height), self.gradient(level), buf)
            self._maxgrad[level] = buf
        return self._maxgrad[level]

    def to_host(self, buf: cl.Buffer, level: int, dtype=np.float32) -> np.ndarray:
        c = self.cameras[level]
        out = np.empty((c.height, c.width), dtype)
        cl.enqueue_copy(self.rt.queue, out, buf, is_blocking=True)
        return out

    def host_image(self, level: int = 0) -> np.ndarray:
        return self.to_host(self.image[level], level)

    def host_fixed(self, level: int) -> np.ndarray:
        return self.to_host(self.fixed[level], level, np.uint16)


@dataclass
class _LevelCamera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


def _level_camera(camera, level: int) -> _LevelCamera:
    s = 1 << level
    return _LevelCamera(camera.width // s, camera.height // s, camera.fx / s, camera.fy / s,
                        (camera.cx + 0.5) / s - 0.5, (camera.cy + 0.5) / s - 0.5)


class TrackingReference:
    """A keyframe for the tracker: inverse-depth pyramid and per-level keypoints on the device.

    ``idepth0``/``var0`` are the level-0 inverse depth and variance (host arrays, -1 where
    invalid; a pixel is valid iff var > 0). Levels 1.. are built on the device.
    """

    def __init__(self, rt: Runtime, pyramid: FramePyramid, idepth0: np.ndarray | cl.Buffer,
                 var0: np.ndarray | cl.Buffer, compute_units: int, unroll: int,
                 levels: range = range(C.SE3_TRACKING_MIN_LEVEL, C.SE3_TRACKING_MAX_LEVEL)):
        self.rt = rt
        self.pyramid = pyramid
        self.cameras = pyramid.cameras
        ctx, q = rt.context, rt.queue
        k = _Kernels.of(rt)
        c0 = self.cameras[0]
        if isinstance(idepth0, np.ndarray):
            idepth0 = cl.Buffer(ctx, MF.READ_ONLY | MF.COPY_HOST_PTR,
                                hostbuf=np.ascontiguousarray(idepth0, np.float32))
            var0 = cl.Buffer(ctx, MF.READ_ONLY | MF.COPY_HOST_PTR,
                             hostbuf=np.ascontiguousarray(var0, np.float32))
        self.idepth = [idepth0]
        self.var = [var0]
        for l in range(1, pyramid.levels):
            c = self.cameras[l]
            d = cl.Buffer(ctx, MF.READ_WRITE, 4 * c.width * c.height)
            v = cl.Buffer(ctx, MF.READ_WRITE, 4 * c.width * c.height)
            _run(rt, k.idepth_downsample, (c.width, c.height), self.idepth[l - 1], self.var[l - 1],
                 np.int32(self.cameras[l - 1].width), d, v)
            self.idepth.append(d)
            self.var.append(v)
        self.keypoints: dict[int, LevelKeypoints] = {}
        count = cl.Buffer(ctx, MF.READ_WRITE, 4)
        for l in levels:
            c = self.cameras[l]
            max_n = (c.width - 2) * (c.height - 2)
            n_blk = blocks_per_cu(max_n, compute_units, unroll)
            capacity = compute_units * n_blk * unroll
            xyzd = cl.Buffer(ctx, MF.READ_WRITE, 16 * capacity)
            iv = cl.Buffer(ctx, MF.READ_WRITE, 8 * capacity)
            pix = cl.Buffer(ctx, MF.READ_WRITE, 4 * max_n)
            kern = k.keypoints_build
            for i, a in enumerate((self.idepth[l], self.var[l], pyramid.image[l], camera_arg(c),
                                   np.int32(unroll), np.uint32(capacity), xyzd, iv, pix, count)):
                kern.set_arg(i, a)
            cl.enqueue_nd_range_kernel(q, kern, (1,), (1,))
            n = np.zeros(1, np.uint32)
            cl.enqueue_copy(q, n, count, is_blocking=True)
            n = int(n[0])
            pixel = np.empty(max(n, 1), np.int32)
            cl.enqueue_copy(q, pixel, pix, is_blocking=True)
            self.keypoints[l] = LevelKeypoints(l, n, blocks_per_cu(n, compute_units, unroll),
                                               compute_units, unroll, xyzd, iv, pixel[:n])
        d0 = np.empty((c0.height, c0.width), np.float32)
        v0 = np.empty_like(d0)
        cl.enqueue_copy(q, d0, self.idepth[0], is_blocking=False)
        cl.enqueue_copy(q, v0, self.var[0], is_blocking=True)
        self.idepth0_host, self.var0_host = d0, v0
        valid = v0 > 0
        self.n_valid0 = int(np.count_nonzero(valid))
        self.mean_idepth = float(np.mean(d0[valid], dtype=np.float64)) if self.n_valid0 else 1.0

    def level(self, l: int) -> LevelKeypoints:
        return self.keypoints[l]

    @classmethod
    def from_depth(cls, rt: Runtime, pyramid: FramePyramid, depth: np.ndarray, compute_units: int,
                   unroll: int, min_grad: float = C.MIN_USE_GRAD,
                   var_init: float = C.VAR_GT_INIT_INITIAL) -> "TrackingReference":
        """Depth-source keyframe: idepth = 1/depth where depth > 0 and maxGrad >= min_grad."""
        c0 = pyramid.cameras[0]
        depth = np.ascontiguousarray(np.nan_to_num(depth, nan=0.0, posinf=0.0), np.float32)
        if depth.shape != (c0.height, c0.width):
            raise ValueError(f"depth is {depth.shape[1]}x{depth.shape[0]}, expected {c0.width}x{c0.height}")
        ctx = rt.context
        dbuf = cl.Buffer(ctx, MF.READ_ONLY | MF.COPY_HOST_PTR, hostbuf=depth)
        idepth = cl.Buffer(ctx, MF.READ_WRITE, depth.nbytes)
        var = cl.Buffer(ctx, MF.READ_WRITE, depth.nbytes)
        k = _Kernels.of(rt)
        _run(rt, k.idepth_from_depth, (c0.width, c0.height), dbuf, pyramid.max_gradient(0),
             np.float32(min_grad), np.float32(var_init), idepth, var)
        return cls(rt, pyramid, idepth, var, compute_units, unroll)
