"""Tests of the device pyramids (host/pyramid.py, kernels/pyramid/*.cl) against host/reference/pyramid.py.

What is compared
----------------
* :class:`FramePyramid`: the float levels 0..4, their Q8.8 copies, the gradient magnitude and the
  3x3 max-gradient of every level.
* :class:`TrackingReference`: the inverse-depth/variance pyramid, the keypoints of levels 1..4 in
  the tracking core's blocked layout (decoded with ``from_block_layout``), their pixel indices,
  the zeroed padding slots after the last keypoint, and ``mean_idepth``; the keypoints in three
  blocked layouts (LAYOUTS: compute units x unroll).

Inputs: a 640x480 synthetic render (lsdflow.synth, textured room with exact depth) and seeded random
images (full-range noise, other sizes, hand-made inverse depths with invalid and zero pixels).

Tolerances: none. Every kernel does the same float32 operations in the same order as its
reference (the kernels are built with FP_CONTRACT OFF, so no fused multiply-adds), and on PoCL's
CPU drivers float32 division and square root are correctly rounded like NumPy's, so the results
agree bit for bit (measured). A device whose ``sqrt`` or ``/`` are not correctly rounded (OpenCL
allows 3 and 2.5 ulp) would need a few-ulp tolerance on the gradient, idepth and keypoint checks;
the image levels and Q8.8 copies are exact in any case (sums of multiples of 1/4^l below 2^24).
"""
from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from lsdflow import synth
from lsdflow.camera import Camera
from lsdflow.opencl import Runtime
from lsdflow.pyramid import FramePyramid, TrackingReference
from lsdflow.reference import pyramid as ref
from lsdflow.tracking.pipeline import from_block_layout

from bitexact import assert_bitexact

LEVELS = 5
TRACKING_LEVELS = (1, 2, 3, 4)
COMPUTE_UNITS = 2
UNROLL = 16
#: (compute units, unroll) of the keypoints' blocked layout: the default, scalar lanes on one
#: compute unit, and an odd number of compute units with narrow vectors
LAYOUTS = [(COMPUTE_UNITS, UNROLL), (1, 1), (3, 4)]


# ----------------------------------------------------------------------------------- helpers ----
def assert_same(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Bit-for-bit equal (shape and dtype too; floats as bit patterns, so -0.0 and NaN payloads
    count); the message gives the count, the first mismatches, both values and their bits."""
    assert_bitexact(actual, expected, what)


def read_buffer(rt: Runtime, buf: cl.Buffer, dtype=np.float32) -> np.ndarray:
    out = np.empty(buf.size // np.dtype(dtype).itemsize, dtype)
    cl.enqueue_copy(rt.queue, out, buf, is_blocking=True)
    return out


def reference_levels(idepth0: np.ndarray, var0: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    levels = [(idepth0, var0)]
    for _ in range(1, LEVELS):
        levels.append(ref.idepth_downsample(*levels[-1]))
    return levels


# ---------------------------------------------------------------------------------- fixtures ----
@pytest.fixture(scope="module")
def rt() -> Runtime:
    return Runtime()


@pytest.fixture(scope="module")
def render():
    """(camera, 8-bit image, exact depth) of the synthetic room seen from the identity."""
    cam = synth.default_camera(640, 480)
    image, depth = synth.render(synth.make_scene(0), np.eye(4), cam)
    return cam, np.clip(np.rint(image), 0, 255).astype(np.uint8), depth


@pytest.fixture(scope="module")
def random_u8() -> np.ndarray:
    return np.random.default_rng(5).integers(0, 256, (480, 640), dtype=np.uint8)


@pytest.fixture(scope="module")
def render_pyramid(rt, render) -> FramePyramid:
    cam, image, _ = render
    return FramePyramid(rt, cam).load(image)


@pytest.fixture(scope="module")
def render_reference(rt, render, render_pyramid) -> TrackingReference:
    _, _, depth = render
    return TrackingReference.from_depth(rt, render_pyramid, depth, COMPUTE_UNITS, UNROLL)


@pytest.fixture(scope="module")
def random_reference(rt) -> tuple[TrackingReference, np.ndarray, np.ndarray, np.ndarray]:
    """A 160x128 random image with hand-made level-0 idepth/var: 30 % invalid (var -1) plus an
    invalid 32x32 corner (invalid at every level), 5 % of the valid pixels with idepth exactly 0
    (valid, but never a keypoint), negative idepths allowed."""
    rng = np.random.default_rng(17)
    h, w = 128, 160
    image = rng.integers(0, 256, (h, w), dtype=np.uint8)
    idepth = rng.uniform(-0.2, 2.0, (h, w)).astype(np.float32)
    var = (10.0 ** rng.uniform(-4, -1, (h, w))).astype(np.float32)
    invalid = rng.random((h, w)) < 0.3
    invalid[:32, :32] = True
    idepth[invalid], var[invalid] = -1.0, -1.0
    idepth[~invalid & (rng.random((h, w)) < 0.05)] = 0.0
    cam = Camera(w, h, 130.0, 131.0, 79.5, 63.5)
    pyr = FramePyramid(rt, cam).load(image)
    return TrackingReference(rt, pyr, idepth, var, COMPUTE_UNITS, UNROLL), image, idepth, var


# ---------------------------------------------------------------------------- FramePyramid ----
@pytest.mark.parametrize("source", ["render", "random"])
def test_image_levels_equal_the_reference_box_means(rt, render, random_u8, source):
    cam, image = (render[0], render[1]) if source == "render" else (render[0], random_u8)
    pyr = FramePyramid(rt, cam).load(image)
    expected = ref.image_pyramid(image, LEVELS)
    for level in range(LEVELS):
        assert_same(pyr.host_image(level), expected[level], f"{source} level {level}")
        assert pyr.host_image(level).shape == (cam.height >> level, cam.width >> level)


def test_image_levels_are_the_exact_box_means(random_u8):
    """The float32 reference itself is exact: the float64 2^l x 2^l block mean of the 8-bit image."""
    levels = ref.image_pyramid(random_u8, LEVELS)
    img = random_u8.astype(np.float64)
    for level in range(1, LEVELS):
        s = 1 << level
        block_mean = img.reshape(480 // s, s, 640 // s, s).mean(axis=(1, 3))
        assert np.array_equal(levels[level].astype(np.float64), block_mean), f"level {level}"


@pytest.mark.parametrize("source", ["render", "random", "extremes"])
def test_fixed_point_levels_are_exact_q88(rt, render, random_u8, source):
    cam = render[0]
    if source == "render":
        image = render[1]
    elif source == "random":
        image = random_u8
    else:  # 0/255 stripes and a saturated corner: the largest Q8.8 value 255 * 256 = 65280
        image = np.zeros((480, 640), np.uint8)
        image[:, ::2] = 255
        image[:240, :320] = 255
    pyr = FramePyramid(rt, cam).load(image)
    expected = ref.image_pyramid(image, LEVELS)
    for level in range(LEVELS):
        fixed = pyr.host_fixed(level)
        assert_same(fixed, ref.to_fixed(expected[level]), f"{source} Q8.8 level {level}")
        # exact: the Q8.8 value divided by 256 gives back the float level
        assert np.array_equal(fixed.astype(np.float64) / 256.0, expected[level].astype(np.float64))
    if source == "extremes":
        assert pyr.host_fixed(4).max() == 65280


def test_float_input_with_integral_values_loads_like_uint8(rt, render, random_u8):
    cam = render[0]
    a = FramePyramid(rt, cam).load(random_u8)
    b = FramePyramid(rt, cam).load(random_u8.astype(np.float32))
    for level in range(LEVELS):
        assert_same(b.host_image(level), a.host_image(level), f"level {level}")


@pytest.mark.parametrize("source", ["render", "random"])
def test_gradient_and_max_gradient_equal_the_reference_at_every_level(rt, render, random_u8, source):
    cam, image = (render[0], render[1]) if source == "render" else (render[0], random_u8)
    pyr = FramePyramid(rt, cam).load(image)
    levels = ref.image_pyramid(image, LEVELS)
    for level in range(LEVELS):
        mag = ref.gradient_magnitude(levels[level])
        assert_same(pyr.to_host(pyr.gradient(level), level), mag, f"{source} |grad| level {level}")
        assert_same(pyr.to_host(pyr.max_gradient(level), level), ref.max_gradient(mag),
                    f"{source} maxGradient level {level}")


def test_gradient_borders_are_zero(render_pyramid):
    for level in range(LEVELS):
        for buf in (render_pyramid.gradient(level), render_pyramid.max_gradient(level)):
            g = render_pyramid.to_host(buf, level)
            border = np.concatenate([g[0], g[-1], g[:, 0], g[:, -1]])
            assert not border.any(), f"level {level}: non-zero border"
            assert g[1:-1, 1:-1].any(), f"level {level}: empty interior"


def test_reloading_replaces_levels_and_cached_gradients(rt, render, random_u8):
    cam, image, _ = render
    pyr = FramePyramid(rt, cam).load(image)
    pyr.max_gradient(2)  # fill the gradient caches with the render's
    pyr.load(random_u8)
    levels = ref.image_pyramid(random_u8, LEVELS)
    mag = ref.gradient_magnitude(levels[2])
    assert_same(pyr.host_image(2), levels[2], "reloaded level 2")
    assert_same(pyr.to_host(pyr.max_gradient(2), 2), ref.max_gradient(mag), "reloaded maxGradient")


def test_to_fixed_rounds_ties_to_even_and_clamps(rt):
    """The Q8.8 kernel on values an image pyramid never makes: exact ties (x.5 after the scale
    by 256, rounded to even), values just off a tie, negatives, values past 65535, infinities
    and NaN (-> 0), against host/reference/pyramid.to_fixed."""
    rng = np.random.default_rng(29)
    ties = (np.arange(-8, 600, dtype=np.float32) + np.float32(0.5)) / np.float32(256)
    near = np.nextafter(ties, np.float32(np.inf))
    special = np.array([0.0, -0.0, -1.0, 255.99, 255.998, 256.0, 1e6, np.inf, -np.inf, np.nan,
                        np.float32(65535.5) / 256, np.float32(65534.5) / 256], np.float32)
    values = np.concatenate([ties, near, special, rng.uniform(-10, 300, 4096).astype(np.float32)])
    values = np.resize(values, (16, (values.size + 15) // 16)).astype(np.float32)
    h, w = values.shape
    src = cl.Buffer(rt.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=values)
    dst = cl.Buffer(rt.context, cl.mem_flags.WRITE_ONLY, 2 * values.size)
    kernel = cl.Kernel(rt.program("pyramid/image.cl"), "pyramid_to_fixed")
    kernel.set_args(src, dst)
    cl.enqueue_nd_range_kernel(rt.queue, kernel, (w, h), None)
    out = np.empty((h, w), np.uint16)
    cl.enqueue_copy(rt.queue, out, dst, is_blocking=True)
    assert_same(out, ref.to_fixed(values), "Q8.8 of hard values")
    assert ref.to_fixed(np.float32([0.5 / 256, 1.5 / 256, 2.5 / 256])).tolist() == [0, 2, 2]


def test_other_image_size_uses_the_level_widths(rt):
    """96x64 (level 4 is 6x4): catches a kernel that assumes the 640x480 row stride."""
    image = np.random.default_rng(23).integers(0, 256, (64, 96), dtype=np.uint8)
    cam = Camera(96, 64, 80.0, 80.0, 47.5, 31.5)
    pyr = FramePyramid(rt, cam).load(image)
    levels = ref.image_pyramid(image, LEVELS)
    for level in range(LEVELS):
        assert_same(pyr.host_image(level), levels[level], f"level {level}")
        assert_same(pyr.host_fixed(level), ref.to_fixed(levels[level]), f"Q8.8 level {level}")
        assert_same(pyr.to_host(pyr.max_gradient(level), level),
                    ref.max_gradient(ref.gradient_magnitude(levels[level])), f"maxGrad level {level}")


# ------------------------------------------------------------------------ TrackingReference ----
def test_idepth_from_depth_equals_the_reference(rt, render, render_reference):
    _, image, depth = render
    levels = ref.image_pyramid(image, LEVELS)
    maxgrad = ref.max_gradient(ref.gradient_magnitude(levels[0]))
    idepth, var = ref.idepth_from_depth(depth, maxgrad, 5.0, 1e-4)
    assert_same(render_reference.idepth0_host, idepth, "idepth level 0")
    assert_same(render_reference.var0_host, var, "var level 0")
    valid = var > 0
    assert 0.05 < valid.mean() < 0.95  # semi-dense: only pixels with enough gradient


def test_idepth_pyramid_levels_equal_the_reference(rt, render_reference):
    expected = reference_levels(render_reference.idepth0_host, render_reference.var0_host)
    for level in range(1, LEVELS):
        c = render_reference.cameras[level]
        d = read_buffer(rt, render_reference.idepth[level]).reshape(c.height, c.width)
        v = read_buffer(rt, render_reference.var[level]).reshape(c.height, c.width)
        assert_same(d, expected[level][0], f"idepth level {level}")
        assert_same(v, expected[level][1], f"var level {level}")


def test_idepth_pyramid_of_random_input_with_invalid_pixels(rt, random_reference):
    tref, _, idepth, var = random_reference
    expected = reference_levels(idepth, var)
    for level in range(1, LEVELS):
        c = tref.cameras[level]
        d = read_buffer(rt, tref.idepth[level]).reshape(c.height, c.width)
        v = read_buffer(rt, tref.var[level]).reshape(c.height, c.width)
        assert_same(d, expected[level][0], f"idepth level {level}")
        assert_same(v, expected[level][1], f"var level {level}")
        assert np.any(v < 0) and np.any(v > 0), f"level {level}: expected valid and invalid pixels"


def check_keypoints(rt: Runtime, tref: TrackingReference, level: int, idepth: np.ndarray,
                    var: np.ndarray, image: np.ndarray, compute_units: int = COMPUTE_UNITS,
                    unroll: int = UNROLL) -> int:
    """Compare one level's device keypoints (blocked layout, pixels, padding) with the reference."""
    kp = tref.level(level)
    xyzd, iv, pixel = ref.keypoints(idepth, var, image, tref.cameras[level])
    assert kp.n == len(xyzd), f"level {level}: {kp.n} keypoints, reference {len(xyzd)}"
    assert (kp.level, kp.compute_units, kp.unroll) == (level, compute_units, unroll)
    assert kp.n_slots >= kp.n and kp.n_slots % (compute_units * unroll) == 0
    cols_xyzd = from_block_layout(read_buffer(rt, kp.xyzd), 4, unroll)
    cols_iv = from_block_layout(read_buffer(rt, kp.iv), 2, unroll)
    assert len(cols_xyzd) == len(cols_iv) >= kp.n_slots
    assert_same(cols_xyzd[:kp.n], xyzd, f"level {level} xyzd")
    assert_same(cols_iv[:kp.n], iv, f"level {level} intensity/var")
    assert_same(kp.pixel, pixel, f"level {level} pixel index")
    # every slot after the last keypoint, up to the buffer's capacity, is zero (idepth 0 padding)
    assert not cols_xyzd[kp.n:].any(), f"level {level}: padding of xyzd is not zero"
    assert not cols_iv[kp.n:].any(), f"level {level}: padding of intensity/var is not zero"
    return kp.n


@pytest.mark.parametrize("cu, unroll", LAYOUTS, ids=lambda v: str(v))
def test_keypoints_per_level_equal_the_reference_in_blocked_layout(rt, render, render_pyramid,
                                                                   render_reference, cu, unroll):
    tref = (render_reference if (cu, unroll) == (COMPUTE_UNITS, UNROLL)
            else TrackingReference.from_depth(rt, render_pyramid, render[2], cu, unroll))
    expected = reference_levels(tref.idepth0_host, tref.var0_host)
    images = ref.image_pyramid(tref.pyramid.host_image(0), LEVELS)
    counts = [check_keypoints(rt, tref, level, *expected[level], images[level], cu, unroll)
              for level in TRACKING_LEVELS]
    assert sorted(tref.keypoints) == list(TRACKING_LEVELS)
    assert counts == sorted(counts, reverse=True) and counts[-1] > 100, counts


def test_keypoints_of_random_input_skip_invalid_zero_and_border_pixels(rt, random_reference):
    tref, image, idepth, var = random_reference
    expected = reference_levels(idepth, var)
    images = ref.image_pyramid(image, LEVELS)
    for level in TRACKING_LEVELS:
        check_keypoints(rt, tref, level, *expected[level], images[level])
    kp = tref.level(1)
    w, h = tref.cameras[1].width, tref.cameras[1].height
    x, y = kp.pixel % w, kp.pixel // w
    assert x.min() >= 1 and x.max() <= w - 2 and y.min() >= 1 and y.max() <= h - 2
    d1, v1 = expected[1]
    assert np.all(v1.reshape(-1)[kp.pixel] > 0) and np.all(d1.reshape(-1)[kp.pixel] != 0)
    assert np.any(d1.reshape(-1)[kp.pixel] < 0)  # negative inverse depth is a valid keypoint


def test_mean_idepth_is_the_mean_over_valid_level0_pixels(render_reference, random_reference):
    for tref, (idepth, var) in ((render_reference, (render_reference.idepth0_host,
                                                    render_reference.var0_host)),
                                (random_reference[0], random_reference[2:])):
        valid = var > 0
        assert tref.n_valid0 == np.count_nonzero(valid)
        assert tref.mean_idepth == float(np.mean(idepth[valid], dtype=np.float64))
    # the render sees the room at 1.7..4 m
    assert 1 / 4.0 < render_reference.mean_idepth < 1 / 1.7


# ------------------------------------------------------------------------------ bad inputs ----
def test_image_of_the_wrong_size_is_rejected(rt, render):
    cam = render[0]
    pyr = FramePyramid(rt, cam)
    with pytest.raises(ValueError, match=r"image is 320x240, pyramid expects 640x480"):
        pyr.load(np.zeros((240, 320), np.uint8))
    with pytest.raises(ValueError, match=r"pyramid expects 640x480"):
        pyr.load(np.zeros((640, 480), np.uint8))  # transposed


@pytest.mark.parametrize("size", [(100, 100), (648, 480), (640, 488)])
def test_size_not_divisible_by_16_is_rejected(rt, size):
    w, h = size
    with pytest.raises(ValueError, match=rf"{w}x{h} is not divisible by 16"):
        FramePyramid(rt, Camera(w, h, 500.0, 500.0, (w - 1) / 2, (h - 1) / 2))


def test_depth_of_the_wrong_size_is_rejected(rt, render_pyramid):
    with pytest.raises(ValueError, match=r"depth is 320x240, expected 640x480"):
        TrackingReference.from_depth(rt, render_pyramid, np.ones((240, 320), np.float32),
                                     COMPUTE_UNITS, UNROLL)
