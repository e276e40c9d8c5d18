"""Synthetic camera sequences with exact depth and poses: the project's own test renderer.

What it renders
    A closed, procedurally textured "room" (back wall, floor, ceiling, left/right walls and a front
    wall behind the camera) plus a few axis-aligned boxes standing in front of the back wall at
    different depths, so that the image has occlusion edges. Scene depth is about 1.6-4 m from a
    camera near the origin looking along +z. Every face carries its own texture, defined in the
    face's 2-D coordinates (metres): multi-scale smooth value noise overlaid with sharp-edged
    rectangles, discs, rings and stripe patches of distinct grey levels, some flat and some
    textured. Shading is view-independent (each face has its own brightness), so the brightness
    constancy that direct tracking assumes holds exactly up to anti-aliasing and 8-bit rounding.

Conventions
    * Frames: camera x right, y down, z forward (as TUM / LSD-SLAM). The world frame is the first
      camera of a trajectory; the floor is at y = +1.3 m, the ceiling at y = -1.3 m.
    * Poses are camera-to-world 4x4 float64 matrices (``T_wc``); ``p_world = R p_cam + t``.
    * Pinhole camera with integer pixel centres: pixel (x, y) has its centre at (x, y) and sees
      the ray ``((x - cx) / fx, (y - cy) / fy, 1)`` (default 640x480, fx = fy = 525,
      cx = 319.5, cy = 239.5). The camera is duck-typed: anything with ``width, height, fx, fy,
      cx, cy`` works.
    * Intensities are grey levels 0..255. :func:`render` returns them unquantised (float32);
      :func:`render_sequence` rounds them to 8 bit like a real camera.
    * Depth is z-depth in the camera frame (not ray length) at pixel centres, float32 metres,
      exact for the geometry (it is cast from the centre ray in float64, never supersampled).
    * Textures are sampled bilinearly on a fine texel grid (4 mm on the room, 2 mm on the boxes)
      and every pixel averages ``supersample x supersample`` rays, so the image is a smooth
      function of the pose. The texture detail is sized for 640x480; for much smaller images
      raise ``supersample`` to keep aliasing down.
    * Everything is deterministic from ``seed`` (``np.random.default_rng`` seeded with the seed
      and a fixed per-use key, so nothing depends on call order).

On-disk layout written by :func:`render_sequence` (TUM RGB-D style)::

    rgb/<stamp>.png      8-bit grey stored as 3-channel BGR (R = G = B), like TUM
    depth/<stamp>.png    16-bit, 5000 units per metre, 0 = invalid
    rgb.txt, depth.txt   "timestamp filename" lists with TUM's "#" header lines
    groundtruth.txt      "timestamp tx ty tz qx qy qz qw", camera-to-world, exact
    camera.txt           LSD-SLAM pre-rectified pinhole calibration (4 lines)
    README.md            what the folder is, seed, motion
    exposure.txt         only with ``exposure_jitter > 0``: "timestamp gain offset" per frame

Camera effects of :func:`render_sequence` (all off by default, and then the output is exactly
what it was before they existed), applied in this order to the unquantised render:

    * motion blur (``blur = N > 1``): the image is the mean of N renders at the times
      ``(i - 1 + k / N) / fps``, k = 1..N, i.e. spread over the whole frame interval ending at
      this frame's pose (the shutter is open from the previous frame to this one; frame 0 uses
      the motion before t = 0). Depth and ground truth stay those of the frame's own pose.
    * exposure (``exposure_jitter = G > 0``): ``gain * image + offset`` with per-frame
      ``gain = exp(N(0, G))`` and ``offset = N(0, 4 G)`` grey levels, from a generator seeded by
      (seed, frame index); written to ``exposure.txt``.
    * sensor noise (``noise_sigma``): Gaussian, from a generator seeded by (seed, frame index).
    * 8-bit quantisation: rounded and clipped to 0..255.

Timestamps are ``1000000000.0 + i / fps`` printed with 6 decimals.
"""
from __future__ import annotations

import functools
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from lsdflow.errors import InputError
from lsdflow.io import _terminate_raises, write_image, write_text
from lsdflow.lie import rot_to_quat

#: Valid ``motion`` names for :func:`trajectory` and :func:`render_sequence`.
#: duration of one lap of the ``loop`` motion (s)
LOOP_PERIOD_S = 8.0
MOTIONS: tuple[str, ...] = ("xyz", "circle", "forward", "rotate", "static", "loop", "fast-rotate")

#: Peak yaw rate of the ``fast-rotate`` motion (degrees per second, at any frame rate).
FAST_ROTATE_RATE_DEG_S = 90.0

#: First timestamp of a rendered sequence (seconds); frame i is at ``TIME_ORIGIN + i / fps``.
TIME_ORIGIN = 1_000_000_000.0

#: Depth PNG scale, as in TUM RGB-D: stored value = metres * DEPTH_SCALE.
DEPTH_SCALE = 5000.0

#: Room bounds in the world frame (metres): x left/right walls, y ceiling/floor, z front/back wall.
ROOM_LO = (-2.0, -1.3, -1.5)
ROOM_HI = (2.0, 1.3, 4.0)

ROOM_TEXEL = 0.004  # texel pitch on the room faces (m)
FRONT_WALL_TEXEL = 0.01  # the wall behind the camera is seen only when turning round
BOX_TEXEL = 0.002  # texel pitch on the box faces (m)

_SEED_KEY_FACE = 1  # rng keys, so that each use of the seed draws from its own stream
_SEED_KEY_LAYOUT = 2
_SEED_KEY_TRAJECTORY = 3
_SEED_KEY_NOISE = 4
_SEED_KEY_EXPOSURE = 5

_CHUNK_SAMPLES = 1 << 16  # rays cast per vectorised block (keeps the working set in cache)


# --------------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PinholeCamera:
    """Minimal pinhole camera (pixel centres at integer coordinates)."""

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5


def default_camera(width: int = 640, height: int = 480) -> PinholeCamera:
    """The synthetic camera for an image size: square pixels with fx = fy = 525 * width / 640
    (the horizontal field of view of the 640x480 default) and the principal point at the image
    centre, ((width - 1) / 2, (height - 1) / 2)."""
    f = 525.0 * width / 640.0
    return PinholeCamera(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)


# --------------------------------------------------------------------------------------------
# Scene
# --------------------------------------------------------------------------------------------
@dataclass
class Face:
    """One textured axis-aligned rectangle.

    The face lies in the plane ``p[axis] == offset``; its texture coordinates are the two other
    world coordinates ``(u, v) = (p[u_axis], p[v_axis])`` (``u_axis < v_axis``), covering
    ``[lo[0], hi[0]] x [lo[1], hi[1]]``. Texel (row i, column j) sits at
    ``(lo[0] + j * texel, lo[1] + i * texel)``; the texture is sampled bilinearly.
    """

    name: str
    axis: int
    offset: float
    u_axis: int
    v_axis: int
    lo: tuple[float, float]
    hi: tuple[float, float]
    texel: float
    texture: np.ndarray  # (rows along v, columns along u) float32 grey levels

    def contains(self, point: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether ``point`` (3,) lies inside the rectangle's extent (ignoring the plane)."""
        u, v = point[self.u_axis], point[self.v_axis]
        return bool(self.lo[0] - tol <= u <= self.hi[0] + tol and self.lo[1] - tol <= v <= self.hi[1] + tol)


@dataclass
class Box:
    """An axis-aligned solid box ``lo <= p <= hi`` (world metres)."""

    lo: np.ndarray
    hi: np.ndarray


@dataclass
class Scene:
    """A room (camera inside) with boxes in it, and one textured :class:`Face` per box side.

    ``faces[6 * k + 2 * axis + side]`` is the face of object k (0 = the room, k >= 1 = box k - 1)
    normal to ``axis`` at its low (side 0) or high (side 1) bound; the renderer relies on this
    order. A flat texture atlas and per-face lookup tables are derived from ``faces`` in
    ``__post_init__`` for vectorised sampling; treat a Scene as read-only.
    """

    seed: int
    room: Box
    boxes: list[Box]
    faces: list[Face]
    _atlas: np.ndarray = field(init=False, repr=False)
    _table: dict[str, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.faces) != 6 * (1 + len(self.boxes)):
            raise ValueError("a Scene needs exactly 6 faces per object (room first, then boxes)")
        sizes = [f.texture.size for f in self.faces]
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self._atlas = np.concatenate([f.texture.ravel() for f in self.faces]).astype(np.float32)
        if self._atlas.size >= 2**31:
            raise ValueError("texture atlas too large for 32-bit indices")
        for k, f in enumerate(self.faces):
            if f.axis != (k % 6) // 2 or (f.u_axis, f.v_axis) != _other_axes(f.axis) or min(f.texture.shape) < 2:
                raise ValueError(f"face {k} ({f.name}): order, texture axes or size not as documented")
        # Texel coordinates are clipped just inside the last texel so that (i + 1, j + 1) exists.
        self._table = {
            "inv_texel": np.array([1.0 / f.texel for f in self.faces], np.float32),
            "u0_texels": np.array([f.lo[0] / f.texel for f in self.faces], np.float32),
            "v0_texels": np.array([f.lo[1] / f.texel for f in self.faces], np.float32),
            "u_max": np.array([f.texture.shape[1] - 1.001 for f in self.faces], np.float32),
            "v_max": np.array([f.texture.shape[0] - 1.001 for f in self.faces], np.float32),
            "cols": np.array([f.texture.shape[1] for f in self.faces], np.int32),
            "offset": offsets.astype(np.int32),
        }

    def face_index(self, obj: int, axis: int, side: int) -> int:
        """Index into ``faces`` of object ``obj`` (0 = room), normal ``axis``, ``side`` 0/1."""
        return 6 * obj + 2 * axis + side


def _other_axes(axis: int) -> tuple[int, int]:
    u, v = (a for a in range(3) if a != axis)
    return u, v


def _noise_weights(n_nodes: int, texel: float, wavelength: float, phase: float) -> tuple[np.ndarray, int]:
    """Interpolation matrix (n_nodes x lattice) of 1-D value noise with quintic fade."""
    q = np.arange(n_nodes) * (texel / wavelength) + phase
    k = np.floor(q).astype(np.int64)
    f = q - k
    s = f * f * f * (f * (f * 6.0 - 15.0) + 10.0)
    n_lattice = int(k.max()) + 2
    w = np.zeros((n_nodes, n_lattice))
    rows = np.arange(n_nodes)
    w[rows, k] = 1.0 - s
    w[rows, k + 1] = s
    return w, n_lattice


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], texel: float, wavelength: float) -> np.ndarray:
    """Smooth (C2) value noise in about [-1, 1] on a (rows, cols) texel grid."""
    rows, cols = shape
    wv, nv = _noise_weights(rows, texel, wavelength, rng.uniform())
    wu, nu = _noise_weights(cols, texel, wavelength, rng.uniform())
    lattice = rng.uniform(-1.0, 1.0, size=(nv, nu))
    return (wv @ lattice @ wu.T).astype(np.float32)


def _coverage(sd: np.ndarray, texel: float) -> np.ndarray:
    """Anti-aliased coverage of a shape from its signed distance (negative inside), 1-texel ramp."""
    cov = sd * np.float32(-1.0 / texel)
    cov += np.float32(0.5)
    return np.clip(cov, 0.0, 1.0, out=cov)


def _draw_shapes(tex: np.ndarray, rng: np.random.Generator, extent: tuple[float, float], texel: float,
                 detail: np.ndarray, count: int) -> None:
    """Overlay ``count`` sharp-edged shapes of random grey levels onto ``tex`` in place."""
    rows, cols = tex.shape
    eu, ev = extent
    max_size = max(0.04, min(0.45, 0.6 * min(eu, ev)))
    for _ in range(count):
        kind = rng.choice(4, p=[0.4, 0.25, 0.15, 0.2])  # rect, disc, ring, stripes
        size = math.exp(rng.uniform(math.log(0.03), math.log(max_size)))
        cu, cv = rng.uniform(0.0, eu), rng.uniform(0.0, ev)
        aspect = math.exp(rng.uniform(-0.8, 0.8))
        hu, hv = 0.5 * size * aspect, 0.5 * size / aspect
        angle = rng.uniform(0.0, math.pi) if rng.uniform() < 0.5 else 0.0
        level = rng.uniform(15.0, 240.0)
        level_b = rng.uniform(15.0, 240.0)
        textured = rng.uniform() < 0.5
        period = rng.uniform(0.04, 0.10)
        ring_width = rng.uniform(0.15, 0.4) * size
        reach = math.hypot(hu, hv) + 2.0 * texel
        j0, j1 = max(0, int((cu - reach) / texel)), min(cols, int((cu + reach) / texel) + 2)
        i0, i1 = max(0, int((cv - reach) / texel)), min(rows, int((cv + reach) / texel) + 2)
        if j0 >= j1 or i0 >= i1:
            continue
        du = (np.arange(j0, j1) * texel - cu).astype(np.float32)[None, :]
        dv = (np.arange(i0, i1) * texel - cv).astype(np.float32)[:, None]
        ca, sa = math.cos(angle), math.sin(angle)
        a = du * ca + dv * sa
        b = -du * sa + dv * ca
        if kind == 1:
            sd = np.hypot(du, dv) - 0.5 * size
        elif kind == 2:
            sd = np.abs(np.hypot(du, dv) - 0.5 * size) - 0.5 * ring_width
        else:
            sd = np.maximum(np.abs(a) - hu, np.abs(b) - hv)
        cov = _coverage(sd, texel)
        if kind == 3:
            stripe = np.clip(0.5 + np.sin(a * (2.0 * math.pi / period)) * (period / (2.0 * math.pi * texel)), 0.0, 1.0)
            value = level * stripe + level_b * (1.0 - stripe)
        else:
            value = np.full(cov.shape, level, np.float32)
        if textured:
            value = value + 0.6 * detail[i0:i1, j0:j1]
        window = tex[i0:i1, j0:j1]
        window += cov * (value - window)


def _make_texture(rng: np.random.Generator, extent: tuple[float, float], texel: float) -> np.ndarray:
    """Procedural texture for a face of ``extent`` (u, v metres): smooth multi-scale value noise
    plus sharp shapes; grey levels clipped to [5, 250]."""
    eu, ev = extent
    shape = (int(math.ceil(ev / texel)) + 1, int(math.ceil(eu / texel)) + 1)
    base = rng.uniform(90.0, 165.0)
    tex = np.full(shape, base, np.float32)
    for wavelength, amplitude in ((0.9, 30.0), (0.3, 22.0), (0.1, 22.0), (0.04, 16.0)):
        tex += amplitude * _value_noise(rng, shape, texel, wavelength)
    detail = 20.0 * _value_noise(rng, shape, texel, 0.05) + 12.0 * _value_noise(rng, shape, texel, 0.03)
    count = max(6, int(round(20.0 * eu * ev)))
    _draw_shapes(tex, rng, extent, texel, detail, count)
    return np.clip(tex, 5.0, 250.0).astype(np.float32)


def _box_faces(name: str, box: Box, texel: float, seed: int, first_index: int) -> list[Face]:
    faces = []
    for axis in range(3):
        u, v = _other_axes(axis)
        for side in range(2):
            index = first_index + 2 * axis + side
            rng = np.random.default_rng([seed, _SEED_KEY_FACE, index])
            lo = (float(box.lo[u]), float(box.lo[v]))
            hi = (float(box.hi[u]), float(box.hi[v]))
            texture = _make_texture(rng, (hi[0] - lo[0], hi[1] - lo[1]), texel)
            texture = np.clip(texture + rng.uniform(-20.0, 20.0), 5.0, 250.0).astype(np.float32)
            offset = float(box.hi[axis] if side else box.lo[axis])
            label = f"{name} {'xyz'[axis]}={'hi' if side else 'lo'}"
            faces.append(Face(label, axis, offset, u, v, lo, hi, texel, texture))
    return faces


def _layout_boxes(seed: int) -> list[Box]:
    """Four non-overlapping boxes in front of the back wall (two on the floor, two floating)."""
    rng = np.random.default_rng([seed, _SEED_KEY_LAYOUT])
    floor = ROOM_HI[1]
    boxes = []
    # Left, standing on the floor.
    w, h, d = rng.uniform(0.5, 0.7), rng.uniform(0.6, 0.9), rng.uniform(0.4, 0.6)
    x, z = rng.uniform(-1.2, -0.8), rng.uniform(2.3, 2.7)
    boxes.append(Box(np.array([x - w / 2, floor - h, z]), np.array([x + w / 2, floor, z + d])))
    # Centre, floating, nearest to the camera.
    s, y = rng.uniform(0.35, 0.5), rng.uniform(-0.2, 0.1)
    x, z = rng.uniform(-0.2, 0.2), rng.uniform(1.6, 1.9)
    boxes.append(Box(np.array([x - s / 2, y - s / 2, z]), np.array([x + s / 2, y + s / 2, z + s])))
    # Right, a tall block on the floor.
    w, h, d = rng.uniform(0.4, 0.6), rng.uniform(0.9, 1.3), rng.uniform(0.3, 0.5)
    x, z = rng.uniform(0.6, 1.0), rng.uniform(2.8, 3.3)
    boxes.append(Box(np.array([x - w / 2, floor - h, z]), np.array([x + w / 2, floor, z + d])))
    # Upper left, floating, far.
    s, y = rng.uniform(0.3, 0.4), rng.uniform(-0.7, -0.5)
    x, z = rng.uniform(-0.9, -0.5), rng.uniform(3.0, 3.4)
    boxes.append(Box(np.array([x - s / 2, y - s / 2, z]), np.array([x + s / 2, y + s / 2, z + s])))
    return boxes


def make_scene(seed: int = 0) -> Scene:
    """Build the textured room with boxes; deterministic in ``seed`` (under 1 s, ~30 MB of texture)."""
    seed = int(seed)
    room = Box(np.array(ROOM_LO, float), np.array(ROOM_HI, float))
    boxes = _layout_boxes(seed)
    faces: list[Face] = []
    room_names = {(0, 0): "left wall", (0, 1): "right wall", (1, 0): "ceiling", (1, 1): "floor",
                  (2, 0): "front wall", (2, 1): "back wall"}
    for axis in range(3):
        u, v = _other_axes(axis)
        for side in range(2):
            rng = np.random.default_rng([seed, _SEED_KEY_FACE, 2 * axis + side])
            lo = (float(room.lo[u]), float(room.lo[v]))
            hi = (float(room.hi[u]), float(room.hi[v]))
            texel = FRONT_WALL_TEXEL if (axis, side) == (2, 0) else ROOM_TEXEL
            texture = _make_texture(rng, (hi[0] - lo[0], hi[1] - lo[1]), texel)
            offset = float(room.hi[axis] if side else room.lo[axis])
            faces.append(Face(room_names[axis, side], axis, offset, u, v, lo, hi, texel, texture))
    for k, box in enumerate(boxes):
        faces.extend(_box_faces(f"box {k}", box, BOX_TEXEL, seed, 6 * (k + 1)))
    return Scene(seed, room, boxes, faces)


@functools.lru_cache(maxsize=2)
def _shared_scene(seed: int) -> Scene:
    """``make_scene(seed)`` kept for repeated :func:`render_sequence` calls (read-only use)."""
    return make_scene(seed)


# --------------------------------------------------------------------------------------------
# Ray casting
# --------------------------------------------------------------------------------------------
def _pose_matrix(pose: Any) -> np.ndarray:
    m = pose.matrix() if hasattr(pose, "matrix") else pose
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"pose must be a 4x4 camera-to-world matrix, got shape {m.shape}")
    return m


def _box_windows(scene: Scene, pose: np.ndarray, camera: Any) -> list[tuple[float, float, float, float] | None]:
    """Per box, the image rectangle (x0, x1, y0, y1) in pixels, 1 pixel margin, that holds its
    projection, or None where a corner is not in front of the camera (then every ray is tested).

    A box is convex, so its image lies inside the convex hull of its projected corners."""
    rotation, centre = pose[:3, :3], pose[:3, 3]
    windows: list[tuple[float, float, float, float] | None] = []
    for box in scene.boxes:
        corners = np.array([[x, y, z] for x in (box.lo[0], box.hi[0]) for y in (box.lo[1], box.hi[1])
                            for z in (box.lo[2], box.hi[2])])
        cam = (corners - centre) @ rotation  # rows: R^T (X - c)
        if np.any(cam[:, 2] <= 1e-3):
            windows.append(None)
            continue
        x = camera.fx * cam[:, 0] / cam[:, 2] + camera.cx
        y = camera.fy * cam[:, 1] / cam[:, 2] + camera.cy
        windows.append((x.min() - 1.0, x.max() + 1.0, y.min() - 1.0, y.max() + 1.0))
    return windows


def _cast(scene: Scene, origin: np.ndarray, d: np.ndarray, xs: np.ndarray, ys: np.ndarray,
          windows: list[tuple[float, float, float, float] | None]) -> tuple[np.ndarray, np.ndarray]:
    """First hit of the rays ``origin + t d`` on a grid (d: (3, len(ys), len(xs)), the rays of
    pixel coordinates ``xs`` x ``ys``, both increasing). Returns (t, face index), each (rows, cols).

    The room is entered from inside, so every ray leaves it through the face of its smallest
    exit distance. Each box is then tested with the slab method on the rays inside its image
    window (:func:`_box_windows`) and wins where it is nearer.
    """
    dtype = d.dtype
    o = origin.astype(dtype)[:, None, None]
    inv = np.where(d == 0, np.asarray(1e-30, dtype), d)
    np.divide(1.0, inv, out=inv)

    def slabs(box: Box, inv_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (box.lo.astype(dtype)[:, None, None] - o) * inv_d, (box.hi.astype(dtype)[:, None, None] - o) * inv_d

    t_lo, t_hi = slabs(scene.room, inv)
    t_exit_axes = np.maximum(t_lo, t_hi)
    axis = np.argmin(t_exit_axes, axis=0)
    t = np.take_along_axis(t_exit_axes, axis[None], axis=0)[0]
    face = 2 * axis + (np.take_along_axis(d, axis[None], axis=0)[0] > 0)

    for k, (box, window) in enumerate(zip(scene.boxes, windows), start=1):
        if window is None:
            r0, r1, c0, c1 = 0, len(ys), 0, len(xs)
        else:
            c0, c1 = np.searchsorted(xs, window[:2])
            r0, r1 = np.searchsorted(ys, window[2:])
            if r0 >= r1 or c0 >= c1:
                continue
        sub_d, sub_t = d[:, r0:r1, c0:c1], t[r0:r1, c0:c1]
        t_lo, t_hi = slabs(box, inv[:, r0:r1, c0:c1])
        t_near_axes = np.minimum(t_lo, t_hi)
        t_far_axes = np.maximum(t_lo, t_hi)
        t_near = np.maximum(np.maximum(t_near_axes[0], t_near_axes[1]), t_near_axes[2])
        t_far = np.minimum(np.minimum(t_far_axes[0], t_far_axes[1]), t_far_axes[2])
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < sub_t)
        if not hit.any():
            continue
        hit_axis = np.argmax(t_near_axes[:, hit], axis=0)
        sub_t[hit] = t_near[hit]
        entering_hi = sub_d[:, hit][hit_axis, np.arange(hit_axis.size)] < 0
        face[r0:r1, c0:c1][hit] = 6 * k + 2 * hit_axis + entering_hi
    return t, face


def _shade(scene: Scene, origin: np.ndarray, d: np.ndarray, t: np.ndarray, face: np.ndarray) -> np.ndarray:
    """Bilinear texture lookup at the hit points ``origin + t d`` (d: (3, n)) on faces ``face``."""
    tab = scene._table
    o = origin.astype(d.dtype)
    px, py, pz = (o[k] + t * d[k] for k in range(3))
    axis = (face % 6) // 2
    u = np.where(axis == 0, py, px)  # the two coordinates other than the normal, in order
    v = np.where(axis == 2, py, pz)
    inv_texel = tab["inv_texel"][face]
    fu = u * inv_texel - tab["u0_texels"][face]
    fv = v * inv_texel - tab["v0_texels"][face]
    np.clip(fu, 0.0, tab["u_max"][face], out=fu)
    np.clip(fv, 0.0, tab["v_max"][face], out=fv)
    j = fu.astype(np.int32)  # fu >= 0, so truncation is floor
    i = fv.astype(np.int32)
    a = fu - j
    b = fv - i
    width = tab["cols"][face]
    idx = tab["offset"][face] + i * width + j
    idx_down = idx + width
    atlas = scene._atlas
    p00, p01 = atlas[idx], atlas[idx + 1]
    p10, p11 = atlas[idx_down], atlas[idx_down + 1]
    top = p00 + a * (p01 - p00)
    bottom = p10 + a * (p11 - p10)
    return top + b * (bottom - top)


def _camera_rays(camera: Any, xs: np.ndarray, ys: np.ndarray, rotation: np.ndarray, dtype: type) -> np.ndarray:
    """World directions (3, len(ys), len(xs)) of pixel coordinates xs x ys, with camera-frame
    z = 1 (so the ray parameter t is the z-depth)."""
    rx = ((xs - camera.cx) / camera.fx).astype(np.float64)
    ry = ((ys - camera.cy) / camera.fy).astype(np.float64)
    d_cam = np.empty((3, ry.size, rx.size))
    d_cam[0] = rx[None, :]
    d_cam[1] = ry[:, None]
    d_cam[2] = 1.0
    return (rotation @ d_cam.reshape(3, -1)).astype(dtype, copy=False).reshape(3, ry.size, rx.size)


def render_depth(scene: Scene, pose_c2w: Any, camera: Any) -> np.ndarray:
    """Exact z-depth (float32 metres, HxW) at the pixel centres, cast in float64."""
    m = _pose_matrix(pose_c2w)
    w, h = int(camera.width), int(camera.height)
    depth = np.empty((h, w), np.float32)
    windows = _box_windows(scene, m, camera)
    xs = np.arange(w, dtype=np.float64)
    rows = max(1, _CHUNK_SAMPLES // w)
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        ys = np.arange(r0, r1, dtype=np.float64)
        d = _camera_rays(camera, xs, ys, m[:3, :3], np.float64)
        t, _ = _cast(scene, m[:3, 3], d, xs, ys, windows)
        depth[r0:r1] = t
    return depth


def render_image(scene: Scene, pose_c2w: Any, camera: Any, supersample: int = 2) -> np.ndarray:
    """Anti-aliased grey image (float32 HxW, 0..255, unquantised): each pixel averages a
    ``supersample x supersample`` grid of rays at offsets ``(k + 0.5) / s - 0.5``."""
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    m = _pose_matrix(pose_c2w)
    w, h = int(camera.width), int(camera.height)
    sub = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(w)[:, None] + sub[None, :]).ravel()
    image = np.empty((h, w), np.float32)
    windows = _box_windows(scene, m, camera)
    rows = max(1, _CHUNK_SAMPLES // (w * s * s))
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        ys = (np.arange(r0, r1)[:, None] + sub[None, :]).ravel()
        d = _camera_rays(camera, xs, ys, m[:3, :3], np.float32)
        t, face = _cast(scene, m[:3, 3], d, xs, ys, windows)
        values = _shade(scene, m[:3, 3], d.reshape(3, -1), t.ravel(), face.ravel())
        image[r0:r1] = values.reshape(r1 - r0, s, w, s).mean(axis=(1, 3))
    return image


def render(scene: Scene, pose_c2w: Any, camera: Any, supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Render (image, depth) of ``scene`` seen from camera-to-world ``pose_c2w``.

    ``pose_c2w`` is a 4x4 matrix or any object with a ``.matrix()`` method; ``camera`` any object
    with ``width, height, fx, fy, cx, cy``. Returns the anti-aliased grey image (float32, 0..255,
    not quantised) and the exact z-depth at pixel centres (float32 metres).
    """
    return render_image(scene, pose_c2w, camera, supersample), render_depth(scene, pose_c2w, camera)


# --------------------------------------------------------------------------------------------
# Rotations and trajectories
# --------------------------------------------------------------------------------------------
def rotation_from_vector(w: Sequence[float]) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (axis * angle, radians), Rodrigues' formula.
    Exactly the identity for w = 0."""
    w = np.asarray(w, dtype=np.float64)
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + (math.sin(theta) / theta) * k + ((1.0 - math.cos(theta)) / theta**2) * (k @ k)


#: Unit quaternion (qx, qy, qz, qw), qw >= 0, of a rotation matrix: lsdflow.lie's conversion
#: (the project's only one), under the name this module has always offered.
rotation_to_quaternion = rot_to_quat


def _look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world rotation of a camera at ``position`` looking at ``target``, with its y axis
    ("down") kept in the plane of world +y (no roll)."""
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _se3(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def _wobble(t: float, amplitudes: np.ndarray, omegas: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """Per-axis ``A (sin(w t + phi) - sin(phi))``: smooth, zero at t = 0."""
    return amplitudes * (np.sin(omegas * t + phases) - np.sin(phases))


def _motion_function(motion: str, seed: int) -> Callable[[float], np.ndarray]:
    """Camera-to-world pose as a smooth function of time (s), identity at t = 0."""
    _check_motion(motion)
    rng = np.random.default_rng([seed, _SEED_KEY_TRAJECTORY, MOTIONS.index(motion)])
    two_pi = 2.0 * math.pi
    if motion == "static":
        return lambda t: np.eye(4)
    if motion == "xyz":
        # Handheld-like translation along all three axes (peak speed <= ~0.37 m/s) and a little rotation.
        amp = np.array([0.06, 0.04, 0.05]) * rng.uniform(0.9, 1.0, 3)
        om = two_pi * np.array([0.7, 0.8, 0.5]) * rng.uniform(0.9, 1.0, 3)
        ph = rng.uniform(0.0, two_pi, 3)
        rot_amp = np.radians([2.0, 2.0, 1.0]) * rng.uniform(0.7, 1.0, 3)
        rot_om = two_pi * rng.uniform(0.3, 0.6, 3)
        rot_ph = rng.uniform(0.0, two_pi, 3)
        return lambda t: _se3(rotation_from_vector(_wobble(t, rot_amp, rot_om, rot_ph)), _wobble(t, amp, om, ph))
    if motion == "circle":
        # Horizontal circle of radius 0.15 m centred 0.15 m behind the start, looking at a point ahead.
        radius, target = 0.15, np.array([0.0, 0.0, 2.8])
        omega = rng.choice([-1.0, 1.0]) * two_pi / rng.uniform(3.5, 4.5)

        def circle(t: float) -> np.ndarray:
            if t == 0.0:
                return np.eye(4)
            a = omega * t
            position = np.array([radius * math.sin(a), 0.0, radius * (math.cos(a) - 1.0)])
            return _se3(_look_at(position, target), position)

        return circle
    if motion == "forward":
        # Dolly 0.3 m forward and back (1 - cos ramp, half period ~2 s) with a slight sway.
        depth, half_period = 0.3, rng.uniform(1.8, 2.2)
        sway_amp = np.array([0.02, 0.01, 0.0])
        sway_om = two_pi * np.array([rng.uniform(0.5, 0.7), rng.uniform(0.4, 0.6), 0.0])
        sway_ph = rng.uniform(0.0, two_pi, 3)
        rot_amp = np.radians([1.0, 1.0, 0.5])
        rot_om = two_pi * rng.uniform(0.3, 0.5, 3)
        rot_ph = rng.uniform(0.0, two_pi, 3)

        def forward(t: float) -> np.ndarray:
            p = _wobble(t, sway_amp, sway_om, sway_ph)
            p[2] += 0.5 * depth * (1.0 - math.cos(math.pi * t / half_period))
            return _se3(rotation_from_vector(_wobble(t, rot_amp, rot_om, rot_ph)), p)

        return forward
    if motion == "rotate":
        # Panning +-10 degrees about a pivot 5 cm behind the camera (a few mm of parallax), small tilt.
        pan_amp = math.radians(rng.uniform(9.0, 10.0)) * rng.choice([-1.0, 1.0])
        pan_om = two_pi / rng.uniform(2.8, 3.5)
        tilt_amp, tilt_om, tilt_ph = math.radians(2.0), two_pi * rng.uniform(0.2, 0.4), rng.uniform(0.0, two_pi)
        pivot = np.array([0.0, 0.0, -0.05])

        def rotate(t: float) -> np.ndarray:
            pan = pan_amp * math.sin(pan_om * t)
            tilt = tilt_amp * (math.sin(tilt_om * t + tilt_ph) - math.sin(tilt_ph))
            r = rotation_from_vector([0.0, pan, 0.0]) @ rotation_from_vector([tilt, 0.0, 0.0])
            return _se3(r, pivot - r @ pivot)

        return rotate
    if motion == "loop":
        # A closed loop for loop closure: a horizontal circle of radius 0.4 m (2.5 m of path)
        # centred 0.4 m behind the start, with a slow vertical bob, always looking at a point
        # 2.8 m ahead; one lap takes LOOP_PERIOD_S seconds and ends exactly at the start.
        radius, target, bob = 0.4, np.array([0.0, 0.0, 2.8]), 0.05
        omega = rng.choice([-1.0, 1.0]) * two_pi / LOOP_PERIOD_S

        def loop(t: float) -> np.ndarray:
            if t == 0.0:
                return np.eye(4)
            a = omega * t
            position = np.array([radius * math.sin(a), bob * math.sin(2.0 * a),
                                 radius * (math.cos(a) - 1.0)])
            return _se3(_look_at(position, target), position)

        return loop
    if motion == "fast-rotate":
        # A fast yaw sweep back and forth, yaw(t) = A sin(w t) with A = 40-50 degrees and
        # A w = FAST_ROTATE_RATE_DEG_S (so the rate peaks at 90 deg/s when crossing the start
        # heading, ~3 degrees per frame at 30 fps), about a pivot 5 cm behind the camera.
        amp = math.radians(rng.uniform(40.0, 50.0)) * rng.choice([-1.0, 1.0])
        om = math.radians(FAST_ROTATE_RATE_DEG_S) / abs(amp)
        pivot = np.array([0.0, 0.0, -0.05])

        def fast_rotate(t: float) -> np.ndarray:
            r = rotation_from_vector([0.0, amp * math.sin(om * t), 0.0])
            return _se3(r, pivot - r @ pivot)

        return fast_rotate
    raise AssertionError(f"motion {motion!r} is listed in MOTIONS but has no definition")


def _check_motion(motion: str) -> None:
    if motion not in MOTIONS:
        raise InputError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")


def trajectory(motion: str, frames: int, fps: float = 30.0, seed: int = 0) -> list[np.ndarray]:
    """Camera-to-world poses (4x4 float64) of ``frames`` frames at ``fps``; the first is the
    identity. Motions (all smooth in time, < ~1.5 cm and < ~1 degree per frame at 30 fps, except
    ``fast-rotate``):

    * ``xyz``: handheld-like translations of a few cm along x, y and z with a little rotation
      (like TUM fr1/xyz, ~0.2-0.3 m/s).
    * ``circle``: a horizontal circle of radius 0.15 m, always looking at a point 2.8 m ahead.
    * ``forward``: a slow dolly 0.3 m forward (and back), with a slight sway.
    * ``rotate``: panning +-10 degrees (with a little tilt and a few mm of parallax).
    * ``static``: the identity throughout.
    * ``loop``: one lap of a horizontal circle of radius 0.4 m (with a 5 cm vertical bob) in
      ``LOOP_PERIOD_S`` seconds, looking at a point 2.8 m ahead, back at the start at the end
      (``frames = LOOP_PERIOD_S * fps + 1`` closes the loop exactly).
    * ``fast-rotate``: a yaw sweep of +-40-50 degrees back and forth whose rate peaks at
      ``FAST_ROTATE_RATE_DEG_S`` (90 deg/s, ~3 degrees per frame at 30 fps).
    """
    _check_motion(motion)
    if int(frames) != frames or frames < 1:
        raise InputError(f"frames must be a positive integer, got {frames!r}")
    if not fps > 0:
        raise InputError(f"fps must be positive, got {fps!r}")
    pose_at = _motion_function(motion, int(seed))
    return [pose_at(i / float(fps)) for i in range(int(frames))]


# --------------------------------------------------------------------------------------------
# Sequence folder
# --------------------------------------------------------------------------------------------
def _stamp(i: int, fps: float) -> str:
    return f"{TIME_ORIGIN + i / fps:.6f}"


def _camera_txt(camera: Any) -> str:
    w, h = int(camera.width), int(camera.height)
    rel = (camera.fx / w, camera.fy / h, (camera.cx + 0.5) / w, (camera.cy + 0.5) / h)
    return " ".join(repr(float(v)) for v in rel) + " 0\n" + f"{w} {h}\nnone\n{w} {h}\n"


def _groundtruth_txt(stamps: list[str], poses: list[np.ndarray], source: str) -> str:
    lines = ["# ground truth trajectory", f"# file: '{source}'", "# timestamp tx ty tz qx qy qz qw"]
    for stamp, pose in zip(stamps, poses):
        q = rotation_to_quaternion(pose[:3, :3])
        values = " ".join(f"{v:.9f}" for v in (*pose[:3, 3], *q))
        lines.append(f"{stamp} {values}")
    return "\n".join(lines) + "\n"


def _list_txt(title: str, folder: str, stamps: list[str], source: str) -> str:
    lines = [f"# {title}", f"# file: '{source}'", "# timestamp filename"]
    lines += [f"{s} {folder}/{s}.png" for s in stamps]
    return "\n".join(lines) + "\n"


def _readme(seed: int, motion: str, frames: int, fps: float, camera: Any, noise_sigma: float,
            exposure_jitter: float = 0.0, blur: int = 1) -> str:
    effects = ""  # only when on, so that default sequences keep their README byte for byte
    if exposure_jitter > 0:
        effects += (f"- exposure jitter: {exposure_jitter:g} (gain exp(N(0, {exposure_jitter:g})), "
                    f"offset N(0, {4 * exposure_jitter:g}) grey levels; per frame in `exposure.txt`)\n")
    if blur > 1:
        effects += f"- motion blur: mean of {blur} renders over each frame interval\n"
    return (
        "# Synthetic sequence\n\n"
        "Generated by lsdflow (`host/synth.py`): a procedurally textured room with boxes, rendered\n"
        "with exact depth and exact camera poses, in the TUM RGB-D folder layout.\n\n"
        f"- seed: {seed}\n- motion: {motion}\n- frames: {frames} at {fps:g} fps\n"
        f"- image: {camera.width}x{camera.height}, fx={camera.fx:g} fy={camera.fy:g} "
        f"cx={camera.cx:g} cy={camera.cy:g} (pixel centres at integer coordinates)\n"
        f"- pixel noise sigma: {noise_sigma:g} grey levels\n{effects}\n"
        "Files: `rgb/` 8-bit grey images (R = G = B), `depth/` 16-bit z-depth (5000 per metre,\n"
        "0 = invalid), `rgb.txt`, `depth.txt`, `groundtruth.txt` (timestamp tx ty tz qx qy qz qw,\n"
        "camera-to-world, world frame = first camera), `camera.txt` (LSD-SLAM pinhole format).\n"
    )


#: Limits of :func:`render_sequence`'s options (checked by :func:`check_render_options`): up to
#: an hour of frames at 30 fps, a side of up to 4096 pixels (a 4096x4096 frame's render arrays
#: take about 1 GiB), noise up to the whole grey range, gains up to about exp(+-3) (a larger
#: jitter saturates every frame), up to 64 renders per blurred frame.
MAX_FRAMES = 100_000
MIN_SIDE, MAX_SIDE = 16, 4096
MAX_NOISE_SIGMA = 255.0
MAX_EXPOSURE_JITTER = 1.0
MAX_BLUR = 64

#: The ``lsdflow synth`` option of each :func:`render_sequence` parameter, for error messages.
CLI_FLAGS = {"frames": "--frames", "motion": "--motion", "seed": "--seed",
             "width": "--size width", "height": "--size height", "noise_sigma": "--noise",
             "fps": "fps", "exposure_jitter": "--exposure-jitter", "blur": "--blur",
             "outdir": "the output folder"}


def _is_int(value: Any) -> bool:
    """An integer (also a float or NumPy scalar that equals one), never a bool."""
    if isinstance(value, bool):
        return False
    try:
        return math.isfinite(value) and int(value) == value
    except (TypeError, ValueError, OverflowError):
        return False


def _is_number(value: Any) -> bool:
    """A finite real number, never a bool."""
    if isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except (TypeError, ValueError, OverflowError):
        return False


def check_render_options(frames: Any = 30, motion: Any = "xyz", seed: Any = 0, width: Any = 640,
                         height: Any = 480, noise_sigma: Any = 0.0, fps: Any = 30.0,
                         exposure_jitter: Any = 0.0, blur: Any = 1,
                         names: dict[str, str] | None = None) -> None:
    """Refuse an option of :func:`render_sequence` outside its range with one InputError naming
    it: by its Python name, or by ``names[name]`` (``lsdflow synth`` passes :data:`CLI_FLAGS`,
    so that the message names the flag the user typed)."""
    def fail(name: str, rule: str, value: Any) -> None:
        raise InputError(f"{(names or {}).get(name, name)} must be {rule}, got {value!r}")

    if motion not in MOTIONS:
        raise InputError(f"unknown {(names or {}).get('motion', 'motion')} {motion!r}; valid "
                         f"motions: {', '.join(MOTIONS)}")
    if not (_is_int(frames) and 1 <= frames <= MAX_FRAMES):
        fail("frames", f"an integer from 1 to {MAX_FRAMES}", frames)
    if not (_is_int(seed) and seed >= 0):
        fail("seed", "a non-negative integer", seed)
    for name, value in (("width", width), ("height", height)):
        if not (_is_int(value) and MIN_SIDE <= value <= MAX_SIDE and value % 16 == 0):
            fail(name, f"a multiple of 16 from {MIN_SIDE} to {MAX_SIDE}", value)
    if not (_is_number(noise_sigma) and 0 <= noise_sigma <= MAX_NOISE_SIGMA):
        fail("noise_sigma", f"a number from 0 to {MAX_NOISE_SIGMA:g} (grey levels)", noise_sigma)
    if not (_is_number(fps) and fps > 0):
        fail("fps", "a finite number > 0", fps)
    if not (_is_number(exposure_jitter) and 0 <= exposure_jitter <= MAX_EXPOSURE_JITTER):
        fail("exposure_jitter", f"a number from 0 to {MAX_EXPOSURE_JITTER:g} (0 = off)",
             exposure_jitter)
    if not (_is_int(blur) and 1 <= blur <= MAX_BLUR):
        fail("blur", f"an integer from 1 to {MAX_BLUR} (1 = no motion blur)", blur)


def check_output_folder(outdir: str | os.PathLike, overwrite: bool = False,
                        name: str = "outdir") -> Path:
    """The folder :func:`render_sequence` may write: not empty text, not the current folder or
    one above it (it is replaced as a whole), not a file, empty unless ``overwrite``."""
    if str(outdir) == "":
        raise InputError(f"{name} is empty; give the folder to render into")
    path = Path(outdir)
    try:
        here, target = Path.cwd().resolve(), path.resolve()
    except OSError as exc:
        raise InputError(f"{name} {path}: {exc.strerror or exc}") from None
    if target == here or target in here.parents:
        raise InputError(f"{name} {path} is the current folder or one above it; the sequence "
                         "replaces its folder as a whole, give a new one")
    above = next((a for a in path.absolute().parents if a.exists()), None)
    if above is not None and not above.is_dir():
        raise InputError(f"{name} {path}: {above} is not a folder")
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{path} exists and is not a folder")
        if any(path.iterdir()) and not overwrite:
            raise InputError(f"{path} already exists and is not empty; remove it or choose "
                             "another folder")
    return path


def render_sequence(outdir: str | os.PathLike, frames: int = 30, motion: str = "xyz", seed: int = 0,
                    width: int = 640, height: int = 480, noise_sigma: float = 0.0, fps: float = 30.0,
                    progress: Callable[[int, int], None] | None = None, overwrite: bool = False,
                    exposure_jitter: float = 0.0, blur: int = 1) -> Path:
    """Render a synthetic sequence into the TUM RGB-D style folder ``outdir`` and return its path.

    The folder is built under a temporary name next to ``outdir`` and renamed into place at the
    end, so an interrupted render leaves nothing half-written. An existing non-empty ``outdir``
    is an InputError unless ``overwrite`` is true. ``progress(done, total)`` is called after each
    frame is written. Pixel noise (Gaussian, ``noise_sigma`` grey levels) comes from a generator
    seeded by (seed, frame index). ``exposure_jitter`` (per-frame affine brightness) and ``blur``
    (motion blur over N sub-frame renders) are described in the module docstring; 0 and 1 are off.
    """
    check_render_options(frames, motion, seed, width, height, noise_sigma, fps, exposure_jitter,
                         blur)
    frames, seed, blur, width, height = int(frames), int(seed), int(blur), int(width), int(height)
    outdir = check_output_folder(outdir, overwrite)
    try:
        outdir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.", suffix=".tmp", dir=outdir.parent))
    except OSError as exc:
        raise InputError(f"cannot write {outdir}: {exc.strerror or exc}") from None
    restore = _terminate_raises()  # SIGTERM (kill, timeout) also removes the temporary folder
    try:
        scene = _shared_scene(seed)
        camera = default_camera(width, height)
        poses = trajectory(motion, frames, fps, seed)
        stamps = [_stamp(i, fps) for i in range(frames)]
        pose_at = _motion_function(motion, seed)
        exposure_lines = ["# exposure per frame: grey = gain * image + offset (before noise and rounding)",
                          "# timestamp gain offset"]
        for i, (stamp, pose) in enumerate(zip(stamps, poses)):
            image, depth = render(scene, pose, camera)
            if blur > 1:
                subs = [render_image(scene, pose_at((i - 1 + k / blur) / fps), camera) for k in range(1, blur)]
                image = (sum(subs, np.zeros_like(image, dtype=np.float64)) + image) / blur
            if exposure_jitter > 0:
                z = np.random.default_rng([seed, _SEED_KEY_EXPOSURE, i]).standard_normal(2)
                gain, offset = math.exp(exposure_jitter * z[0]), 4.0 * exposure_jitter * z[1]
                image = gain * image + offset
                exposure_lines.append(f"{stamp} {gain:.9f} {offset:.9f}")
            if noise_sigma > 0:
                rng = np.random.default_rng([seed, _SEED_KEY_NOISE, i])
                image = image + rng.normal(0.0, noise_sigma, image.shape)
            grey = np.clip(np.rint(image), 0, 255).astype(np.uint8)
            write_image(tmp / "rgb" / f"{stamp}.png", np.repeat(grey[:, :, None], 3, axis=2))
            valid = np.isfinite(depth) & (depth > 0)
            depth16 = np.where(valid, np.clip(np.rint(depth * DEPTH_SCALE), 0, 65535), 0).astype(np.uint16)
            write_image(tmp / "depth" / f"{stamp}.png", depth16)
            if progress is not None:
                progress(i + 1, frames)
        source = f"lsdflow synthetic, seed {seed}, motion {motion}"
        write_text(tmp / "rgb.txt", _list_txt("color images", "rgb", stamps, source))
        write_text(tmp / "depth.txt", _list_txt("depth maps", "depth", stamps, source))
        write_text(tmp / "groundtruth.txt", _groundtruth_txt(stamps, poses, source))
        write_text(tmp / "camera.txt", _camera_txt(camera))
        write_text(tmp / "README.md", _readme(seed, motion, frames, fps, camera, noise_sigma, exposure_jitter, blur))
        if exposure_jitter > 0:
            write_text(tmp / "exposure.txt", "\n".join(exposure_lines) + "\n")
        _move_into_place(tmp, outdir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        restore()
    return outdir


def _move_into_place(tmp: Path, outdir: Path) -> None:
    """Rename the finished folder ``tmp`` onto ``outdir``, replacing an existing one."""
    if not outdir.exists():
        os.rename(tmp, outdir)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.", suffix=".old", dir=outdir.parent))
    os.rename(outdir, old / "previous")
    try:
        os.rename(tmp, outdir)
    except BaseException:
        os.rename(old / "previous", outdir)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)
