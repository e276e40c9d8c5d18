"""Known answers of the tracking core, where the maths gives the result without a reference.

(a) Identity: the keyframe tracked against itself at the identity pose has zero residual at
    every in-bounds point, zero error and gradient, and every in-bounds point is good.
(b) Jacobian: the analytic Jacobian (facts 4.5) against numerical central differences of the
    residual r(exp(eps e_k) T) in each of the six left-increment directions. The relation is
    dr/dxi_k = -J_k, since r = I_K - I_F(pi(exp(xi) T p)) and J is the derivative of the warped
    intensity. The image is a sum of long-wavelength sinusoids f(u, v) known analytically:
      * the reference's ``track_jacobian`` per point, and the accumulate kernel's A and g, fed
        with f's exact gradient, must match to float32 rounding;
      * the whole pipeline on the rendered (float) frame uses interpolated half central
        differences instead of f's gradient, which differ by a bounded amount (SmoothImage.
        gradient_error_bound); A and g must match within that bound propagated through J.
(c) Usage: a fronto-parallel plane translated along the optical axis: moving closer keeps
    every point's usage min(1, z/z') at 1, moving away to z' = 2z makes it exactly 1/2.
(d) Brightness: a frame that is exactly a I + b of the keyframe, at the identity pose, has zero
    residual with (a, b) given to the kernel, and the closed-form fit from the sums of a pass
    with (1, 0) recovers (a, b).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pytest

from lsdflow.lie import SE3
from lsdflow.tracking.affine import AffineSettings, fit_affine
from lsdflow.reference.tracking.accumulate import track_jacobian
from lsdflow.tracking.accumulate import TrackAccumulate
from lsdflow.tracking.pipeline import LevelKeypoints, TrackingPipeline, sums_to_system
from lsdflow.tracking.types import NSUM, TRACK_TERM

from .conftest import (U32, Camera, assert_close, assert_exact, backproject, frame_buffer,
                       frame_pixels, reference_chain, run_stage,
                       small_motion, sum_tolerance, tracking_defines)

#: dyadic intrinsics: back-projecting an integer pixel at a power-of-two depth and projecting it
#: again is exact in float32, so "at the pixel centre" holds to the last bit
DYADIC_CAMERA = Camera(320, 240, 256.0, 256.0, 160.0, 120.0)

#: finite-difference step in the tangent space. A rotation of 1e-5 moves a point by ~4e-3 px; the
#: truncation error eps^2/6 * d3r/dxi3 is ~1e-5 absolute against J ~ 1e3, the float64 rounding
#: error ~1e-16 * 255 / eps ~ 3e-9: both far below the float32 rounding of J (~1e-4 absolute).
FD_EPS = 1e-5


def _pipeline(runtime, variant: str, fixed_point: int) -> TrackingPipeline:
    return TrackingPipeline(runtime, {"TRACK_VARIANT": variant, "TRACK_FIXED_POINT": fixed_point,
                                      "TRACK_CU": 2, "TRACK_UNROLL": 16, "TRACK_BANKS": 16})


def _evaluate(runtime, pipe, xyzd, iv, pixels, camera, R, t):
    kps = LevelKeypoints.upload(runtime.context, 1, xyzd, iv, np.arange(len(xyzd)),
                                pipe.compute_units, pipe.unroll)
    res = pipe.evaluate(kps, frame_buffer(runtime, pixels), camera, R, t)
    return res, pipe.last_flags()


# ------------------------------------------------------------------------------ (a) identity --
def _self_keypoints(camera: Camera, frame: np.ndarray):
    """Keyframe points at integer pixels (random ones and the rows and columns 1, 2, w-3, w-2),
    power-of-two depths, the frame's own intensity; returns (xyzd, iv, expected in-bounds)."""
    rng = np.random.default_rng(21)
    w, h = camera.width, camera.height
    flat = rng.choice(w * h, 3000, replace=False)
    xs, ys = list(flat % w), list(flat // w)
    for y in range(0, h, 7):
        xs += [0, 1, 2, w - 3, w - 2, w - 1]
        ys += [y] * 6
    for x in range(0, w, 9):
        xs += [x] * 6
        ys += [0, 1, 2, h - 3, h - 2, h - 1]
    xs, ys = np.array(xs), np.array(ys)
    idepth = rng.choice([0.25, 0.5, 1.0, 2.0, 4.0], len(xs))
    xyzd = backproject(camera, xs, ys, idepth)
    iv = np.stack([frame[ys, xs], rng.uniform(1e-3, 1e-1, len(xs))], axis=1).astype(np.float32)
    inside = (xs >= 2) & (xs <= w - 3) & (ys >= 2) & (ys <= h - 3)  # 1 < u < w-2, 1 < v < h-2
    return xyzd, iv, inside


@pytest.mark.parametrize("fixed_point", [0, 1])
@pytest.mark.parametrize("variant", ["dataflow", "fused"])
def test_keyframe_against_itself_has_zero_residual(runtime, frame, variant, fixed_point):
    camera = DYADIC_CAMERA
    xyzd, iv, inside = _self_keypoints(camera, frame)
    pipe = _pipeline(runtime, variant, fixed_point)
    R, t = np.eye(3, dtype=np.float32), np.zeros(3, np.float32)
    res, flags = _evaluate(runtime, pipe, xyzd, iv, frame_pixels(frame, fixed_point), camera,
                           R, t)
    assert_exact(flags, np.where(inside, 3, 0).astype(np.uint8), "flags (3 = in bounds and good)")
    n_in = int(np.count_nonzero(inside))
    assert (res.n_in, res.good, res.bad) == (n_in, n_in, 0)
    # every summand w r^2 and w r J is exactly 0 (w = 1/16 > 0), so the sums are exact zeros
    assert res.error == 0.0
    assert np.all(res.b == 0.0)
    assert res.usage == n_in / len(xyzd)  # min(1, z/z) = 1 per in-bounds point
    terms = reference_chain(xyzd, iv, frame_pixels(frame, fixed_point), R, t, camera,
                            bool(fixed_point))["ch_residual_to_accumulate"]
    assert_exact(terms["r"], np.zeros(len(xyzd), np.float32), "reference residuals")


# ---------------------------------------------------------------------------- (d) brightness --
#: a gain and offset under which the level-1 frame (multiples of 1/4 in [10, 245]) stays exact
#: in float32 and in Q8.8 (multiples of 3/16 plus 20, inside [27.5, 203.75])
GAIN, OFFSET = 0.75, 20.0


@pytest.mark.parametrize("fixed_point", [0, 1])
@pytest.mark.parametrize("variant", ["dataflow", "fused"])
def test_frame_that_is_an_affine_map_of_the_keyframe_has_zero_residual_and_gives_a_b(
        runtime, frame, variant, fixed_point):
    camera = DYADIC_CAMERA
    xyzd, iv, inside = _self_keypoints(camera, frame)
    moved = (np.float32(GAIN) * frame + np.float32(OFFSET)).astype(np.float32)
    pipe = _pipeline(runtime, variant, fixed_point)
    R, t = np.eye(3, dtype=np.float32), np.zeros(3, np.float32)
    kps = LevelKeypoints.upload(runtime.context, 1, xyzd, iv, np.arange(len(xyzd)),
                                pipe.compute_units, pipe.unroll)
    fb = frame_buffer(runtime, frame_pixels(moved, fixed_point))
    res = pipe.evaluate(kps, fb, camera, R, t, (GAIN, OFFSET))
    n_in = int(np.count_nonzero(inside))
    assert_exact(pipe.last_flags(), np.where(inside, 3, 0).astype(np.uint8), "flags")
    assert (res.n_in, res.good, res.bad) == (n_in, n_in, 0)
    assert res.error == 0.0 and np.all(res.b == 0.0)
    # without the model the same pass has a large residual, and its sums give (a, b) back
    plain = pipe.evaluate(kps, fb, camera, R, t)
    assert plain.error > 1.0
    exact = fit_affine(plain.sums, AffineSettings(prior_a=0.0, prior_b=0.0))
    assert exact == pytest.approx((GAIN, OFFSET), rel=1e-5, abs=1e-3)
    # the default prior pulls a towards 1 by prior_a / (weighted variance + prior_a): a little
    a, b = fit_affine(plain.sums)
    assert abs(a - GAIN) < 0.02 and abs(b - OFFSET) < 3.0
    assert abs(a - 1.0) < abs(GAIN - 1.0)
    # the gain-only model: the ratio of the weighted means, which an offset shifts
    gain, zero = fit_affine(plain.sums, AffineSettings(offset=False))
    k_mean = plain.sums[33] / plain.sums[32]
    assert zero == 0.0 and gain == pytest.approx(GAIN + OFFSET / k_mean, rel=1e-6)


@pytest.mark.parametrize("variant", ["dataflow", "fused"])
def test_gain_only_model_recovers_a_pure_gain_exactly(runtime, frame, variant):
    """A frame 0.75 I (exact in Q8.8): the gain mode's a = sum w F / sum w K is 0.75 to float
    rounding, and with it the residual is zero."""
    camera = DYADIC_CAMERA
    xyzd, iv, inside = _self_keypoints(camera, frame)
    moved = (np.float32(GAIN) * frame).astype(np.float32)
    pipe = _pipeline(runtime, variant, 1)
    R, t = np.eye(3, dtype=np.float32), np.zeros(3, np.float32)
    kps = LevelKeypoints.upload(runtime.context, 1, xyzd, iv, np.arange(len(xyzd)),
                                pipe.compute_units, pipe.unroll)
    fb = frame_buffer(runtime, frame_pixels(moved, True))
    a, b = fit_affine(pipe.evaluate(kps, fb, camera, R, t).sums, AffineSettings(offset=False))
    assert (a, b) == (pytest.approx(GAIN, rel=1e-6), 0.0)
    assert pipe.evaluate(kps, fb, camera, R, t, (GAIN, 0.0)).error == 0.0


def test_affine_fit_of_a_flat_frame_keeps_the_gain_and_fits_the_offset():
    """A textureless patch (all keyframe intensities equal) cannot tell gain from offset: the
    prior keeps a near 1 and the offset takes most of the brightness change (a K + b = F still);
    no weight gives no fit."""
    sums = np.zeros(NSUM)
    w, K, F = 10.0, 100.0, 130.0
    sums[32:37] = [w, w * K, w * K * K, w * F, w * K * F]
    a, b = fit_affine(sums)
    assert abs(a - 1.0) < 0.05 and b > 25.0 and abs(a * K + b - F) < 0.1
    assert fit_affine(np.zeros(NSUM)) is None
    # a wild estimate is clamped to the allowed range
    sums[32:37] = [1.0, 10.0, 200.0, 250.0, 5000.0]   # F = 25 K (E[K] = 10, E[K^2] = 200)
    assert fit_affine(sums, AffineSettings(prior_a=0.0, prior_b=0.0, a_range=(0.0, 100.0))
                      ) == pytest.approx((25.0, 0.0), abs=1e-9)
    a, b = fit_affine(sums, AffineSettings(prior_a=0.0, prior_b=0.0))
    assert (a, b) == (AffineSettings().a_range[1], pytest.approx(0.0, abs=1e-9))


# ------------------------------------------------------------------------------ (b) Jacobian --
@dataclass(frozen=True)
class SmoothImage:
    """f(u, v) = mean + sum_i a_i sin(ku_i u + kv_i v + phase_i), wavelengths >= 100 px."""

    mean: float = 128.0
    waves: tuple = ((40.0, 2 * np.pi / 120, 0.0, 0.3),
                    (30.0, 0.0, 2 * np.pi / 100, -0.7),
                    (20.0, 2 * np.pi / 150 * np.cos(0.6), 2 * np.pi / 150 * np.sin(0.6), 1.1))

    def __call__(self, u, v):
        return self.mean + sum(a * np.sin(ku * u + kv * v + ph) for a, ku, kv, ph in self.waves)

    def gradient(self, u, v):
        gu = sum(a * ku * np.cos(ku * u + kv * v + ph) for a, ku, kv, ph in self.waves)
        gv = sum(a * kv * np.cos(ku * u + kv * v + ph) for a, ku, kv, ph in self.waves)
        return gu, gv

    def render(self, camera: Camera) -> np.ndarray:
        v, u = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)
        return self(u, v).astype(np.float32)

    def gradient_error_bound(self) -> tuple[float, float]:
        """Bound on |interpolated half central difference - true derivative| (per pixel).

        For a_i sin(k.p + phase): the half central difference along u is a_i sin(ku) cos(.),
        off by a_i |ku - sin ku| <= a_i |ku|^3 / 6; bilinear interpolation of that field errs by
        at most (max|h_uu| + max|h_vv|) / 8 <= a_i |ku| (ku^2 + kv^2) / 8. The float32 rendering
        and interpolation arithmetic add < 1e-4 (a few roundings of values < 256).
        """
        bu = sum(a * (abs(ku) ** 3 / 6 + abs(ku) * (ku ** 2 + kv ** 2) / 8)
                 for a, ku, kv, _ in self.waves)
        bv = sum(a * (abs(kv) ** 3 / 6 + abs(kv) * (ku ** 2 + kv ** 2) / 8)
                 for a, ku, kv, _ in self.waves)
        return bu + 1e-4, bv + 1e-4


def _project(camera: Camera, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return camera.fx * p[:, 0] / p[:, 2] + camera.cx, camera.fy * p[:, 1] / p[:, 2] + camera.cy


def _pixel_derivatives(camera: Camera, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 6) central differences of (u, v) of exp(eps e_k) p, in float64."""
    du, dv = np.zeros((len(p), 6)), np.zeros((len(p), 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = FD_EPS
        up, vp = _project(camera, SE3.exp(e).act(p))
        um, vm = _project(camera, SE3.exp(-e).act(p))
        du[:, k], dv[:, k] = (up - um) / (2 * FD_EPS), (vp - vm) / (2 * FD_EPS)
    return du, dv


def _residual_derivatives(camera: Camera, image: SmoothImage, p: np.ndarray,
                          intensity: np.ndarray) -> np.ndarray:
    """(n, 6) central differences of r = I_K - f(pi(exp(eps e_k) p)), in float64."""
    dr = np.zeros((len(p), 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = FD_EPS
        r_plus = intensity - image(*_project(camera, SE3.exp(e).act(p)))
        r_minus = intensity - image(*_project(camera, SE3.exp(-e).act(p)))
        dr[:, k] = (r_plus - r_minus) / (2 * FD_EPS)
    return dr


def _jacobian_scale(terms: np.ndarray) -> np.ndarray:
    """(n, 6) the Jacobian formula with every term made non-negative: its rounding condition."""
    iz = 1.0 / np.abs(terms["z"].astype(np.float64))
    nx, ny = np.abs(terms["x"]) * iz, np.abs(terms["y"]) * iz
    gx, gy = np.abs(terms["gx"].astype(np.float64)), np.abs(terms["gy"].astype(np.float64))
    return np.stack([gx * iz, gy * iz, (nx * gx + ny * gy) * iz, nx * ny * gx + (1 + ny * ny) * gy,
                     (1 + nx * nx) * gx + nx * ny * gy, ny * gx + nx * gy], axis=1)


def _warped_points(camera: Camera, n: int, seed: int) -> np.ndarray:
    """(n, 3) float64 points in the frame: random in-image pixels at depths 0.5 .. 2.5."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(5, camera.width - 6, n)
    v = rng.uniform(5, camera.height - 6, n)
    return backproject(camera, u, v, rng.uniform(0.4, 2.0, n))[:, :3].astype(np.float64)


def _analytic_terms(camera: Camera, image: SmoothImage, p: np.ndarray, seed: int) -> np.ndarray:
    """TRACK_TERM points at p with f's exact focal-scaled gradient, random r and w, all good."""
    rng = np.random.default_rng(seed)
    gu, gv = image.gradient(*_project(camera, p))
    terms = np.zeros(len(p), TRACK_TERM)
    terms["x"], terms["y"], terms["z"] = p.T
    terms["gx"], terms["gy"] = camera.fx * gu, camera.fy * gv
    terms["r"] = rng.normal(0.0, 5.0, len(p))
    terms["w"] = rng.uniform(0.01, 1.0 / 16, len(p))
    terms["usage"] = 1.0
    terms["flags"] = 3
    return terms


def test_reference_jacobian_matches_central_differences(camera):
    """Per point and direction: d r / d xi_k = -J_k, to float32 rounding of J."""
    image = SmoothImage()
    p = _warped_points(camera, 500, seed=31)
    terms = _analytic_terms(camera, image, p, seed=32)
    J = track_jacobian(terms).astype(np.float64)
    # J is evaluated at the float32 point: differentiate there (the derivative of I_K - f(...)
    # does not depend on I_K, so any intensity will do)
    pf = np.stack([terms["x"], terms["y"], terms["z"]], axis=1).astype(np.float64)
    dr = _residual_derivatives(camera, image, pf, np.full(len(p), 100.0))
    # J in float32 from float32 inputs: ~6 roundings of its terms, bounded by 1e-6 of the
    # term-wise scale; plus the FD error (<1e-4 absolute, see FD_EPS)
    tol = 1e-6 * _jacobian_scale(terms) + 1e-4
    assert_close(-dr, J, "-dr/dxi vs reference J (point-major, 6 per point)", rtol=0.0, atol=tol)


def test_reference_jacobian_of_a_hand_computed_example():
    """p' = (0.2, 0.1, 2), (Gx, Gy) = (300, 0), so x/z = 0.1, y/z = 0.05:
    J = [Gx/z, 0, -(x/z) Gx / z, -(x y / z^2) Gx, (1 + x^2/z^2) Gx, -(y/z) Gx]
      = [150, 0, -15, -1.5, 303, -15]: translation first, then rotation, with these signs."""
    terms = np.zeros(1, TRACK_TERM)
    terms["x"], terms["y"], terms["z"], terms["gx"], terms["gy"] = 0.2, 0.1, 2.0, 300.0, 0.0
    assert_close(track_jacobian(terms)[0], [150.0, 0.0, -15.0, -1.5, 303.0, -15.0], "J")


def test_accumulate_kernel_jacobian_matches_central_differences(runtime, camera):
    """The accumulate kernel fed with f's exact gradients: A = sum w J J^T and g = sum w r J
    with J from central differences (J_k = -dr/dxi_k)."""
    image = SmoothImage()
    unroll, cu = 16, 1
    p = _warped_points(camera, 1024, seed=41)
    terms = _analytic_terms(camera, image, p, seed=42)
    pf = np.stack([terms["x"], terms["y"], terms["z"]], axis=1).astype(np.float64)
    J_fd = -_residual_derivatives(camera, image, pf, np.zeros(len(p)))
    n_blk = len(p) // unroll
    program = runtime.program("tracking/pipeline.cl", tracking_defines(unroll, cu))
    mf = cl.mem_flags
    result = cl.Buffer(runtime.context, mf.READ_WRITE, NSUM * 4)
    flags = cl.Buffer(runtime.context, mf.READ_WRITE, len(p))
    run_stage(runtime, TrackAccumulate, program, cu, unroll, n_blk,
              {"ch_residual_to_accumulate": terms}, {"result": result, "flags": flags})
    sums = np.empty(NSUM, np.float32)
    cl.enqueue_copy(runtime.queue, sums, result, is_blocking=True)
    A, g = sums_to_system(sums.astype(np.float64))
    w, r = terms["w"].astype(np.float64), terms["r"].astype(np.float64)
    # tolerances: the float32 summation bound plus 1e-6 of the term-wise J scale per factor
    Js = _jacobian_scale(terms) + np.abs(J_fd)
    A_scale = (Js * w[:, None]).T @ Js
    g_scale = (w * np.abs(r)) @ Js
    A_tol = sum_tolerance(A_scale, n_blk, unroll) + 2e-6 * A_scale + 1e-4 * w.sum()
    g_tol = sum_tolerance(g_scale, n_blk, unroll) + 1e-6 * g_scale + 1e-4 * (w * np.abs(r)).sum()
    assert_close(A, (J_fd * w[:, None]).T @ J_fd, "A vs sum w J_fd J_fd^T", rtol=0.0, atol=A_tol)
    assert_close(g, (w * r) @ J_fd, "g vs sum w r J_fd", rtol=0.0, atol=g_tol)


def _smooth_keypoints(camera: Camera, image: SmoothImage, n: int, seed: int):
    rng = np.random.default_rng(seed)
    u = rng.integers(1, camera.width - 1, n)
    v = rng.integers(1, camera.height - 1, n)
    xyzd = backproject(camera, u, v, rng.uniform(0.4, 2.0, n))
    intensity = image(u.astype(np.float64), v.astype(np.float64)) + rng.normal(0.0, 4.0, n)
    iv = np.stack([intensity, 10.0 ** rng.uniform(-4, -1, n)], axis=1).astype(np.float32)
    return xyzd, iv


@pytest.mark.parametrize("variant", ["dataflow", "fused"])
def test_pipeline_system_matches_finite_differences_of_the_error(runtime, camera, variant):
    """The kernel's g against central differences of E(xi) = sum w (r_i + f(pi(T p)) -
    f(pi(exp(xi) T p)))^2 at fixed weights (dE/dxi = -2 sum w r J = -2 g), and A against
    sum w J_fd J_fd^T, on the rendered smooth frame (float cache). The kernel uses interpolated
    half differences for the gradient, so the tolerance is the gradient error bound propagated
    through |du/dxi|, |dv/dxi|, plus the float32 summation bound."""
    image = SmoothImage()
    frame = image.render(camera)
    R, t = small_motion()
    xyzd, iv = _smooth_keypoints(camera, image, 3000, seed=51)
    pipe = _pipeline(runtime, variant, 0)
    res, _ = _evaluate(runtime, pipe, xyzd, iv, frame, camera, R, t)
    terms = reference_chain(xyzd, iv, frame, R, t, camera, False)["ch_residual_to_accumulate"]
    inb = (terms["flags"] & 1) != 0
    assert np.count_nonzero(inb) > 2500
    tm = terms[inb]
    p = xyzd[inb, :3].astype(np.float64) @ R.astype(np.float64).T + t.astype(np.float64)
    w, r = tm["w"].astype(np.float64), tm["r"].astype(np.float64)
    f0 = image(*_project(camera, p))

    def error_sum(xi: np.ndarray) -> float:
        return float(np.sum(w * (r + f0 - image(*_project(camera, SE3.exp(xi).act(p)))) ** 2))

    g_fd = np.zeros(6)
    for k in range(6):
        e = np.zeros(6)
        e[k] = FD_EPS
        g_fd[k] = -(error_sum(e) - error_sum(-e)) / (2 * FD_EPS) / 2
    J_fd = -_residual_derivatives(camera, image, p, np.zeros(len(p)))
    A_fd = (J_fd * w[:, None]).T @ J_fd

    A_sum, g_sum = sums_to_system(res.sums)
    bu, bv = image.gradient_error_bound()
    du, dv = _pixel_derivatives(camera, p)
    dJ = bu * np.abs(du) + bv * np.abs(dv)  # bound on |J_kernel - J_fd| per point
    aJ = np.abs(J_fd)
    A_tol = ((dJ * w[:, None]).T @ (aJ + dJ) + (aJ * w[:, None]).T @ dJ
             + sum_tolerance(((aJ + dJ) * w[:, None]).T @ (aJ + dJ), pipe.blocks_per_cu(len(xyzd)),
                             pipe.unroll))
    g_tol = ((w * np.abs(r)) @ dJ
             + sum_tolerance((w * np.abs(r)) @ (aJ + dJ), pipe.blocks_per_cu(len(xyzd)),
                             pipe.unroll) + 1e-6 * np.abs(g_fd))
    assert_close(A_sum, A_fd, "kernel A_sum vs sum w J_fd J_fd^T", rtol=0.0, atol=A_tol)
    assert_close(g_sum, g_fd, "kernel g_sum vs -dE/dxi / 2", rtol=0.0, atol=g_tol)
    # the bound is tight enough to mean something: well below the size of the quantities
    # measured <= 0.380 % and <= 4.39 % on 2026-12-17 (AMD EPYC, PoCL 3.0): bounds 1.45x, 1.41x
    assert np.all(np.diag(A_tol) < 0.0055 * np.diag(A_fd))
    assert np.all(g_tol < 0.062 * np.abs(g_fd))


# --------------------------------------------------------------------------------- (c) usage --
def _plane_keypoints(camera: Camera, frame: np.ndarray, n: int):
    """Points on the plane z = 1 seen in the central half of the image (they stay inside when
    the camera moves 20 % closer: pixels scale by 1.25 about the principal point)."""
    rng = np.random.default_rng(61)
    u = rng.integers(camera.width // 4, 3 * camera.width // 4, n)
    v = rng.integers(camera.height // 4, 3 * camera.height // 4, n)
    xyzd = backproject(camera, u, v, np.ones(n))
    iv = np.stack([frame[v, u], np.full(n, 1e-2)], axis=1).astype(np.float32)
    return xyzd, iv


@pytest.mark.parametrize("variant", ["dataflow", "fused"])
@pytest.mark.parametrize("tz, usage", [(-0.2, 1.0), (1.0, 0.5), (0.25, 0.8)],
                         ids=["closer", "away-twice", "away-1.25"])
def test_plane_moving_along_the_axis_has_usage_z_over_z_prime(runtime, camera, frame, variant,
                                                              tz, usage):
    """p' = p + (0, 0, tz): usage min(1, 1 / (1 + tz)) per point, all points in bounds."""
    n = 2000
    xyzd, iv = _plane_keypoints(camera, frame, n)
    pipe = _pipeline(runtime, variant, 1)
    R, t = np.eye(3, dtype=np.float32), np.array([0.0, 0.0, tz], np.float32)
    res, _ = _evaluate(runtime, pipe, xyzd, iv, frame_pixels(frame, True), camera, R, t)
    assert res.n_in == n
    if usage in (1.0, 0.5):
        # 1/0.8 clamps to exactly 1 and 1/2 is exact: float32 sums of n such values are exact
        assert res.usage == usage
    else:
        # 1/1.25 rounded to float32 (rel. 1.5e-8) plus the float32 summation bound
        chain = pipe.blocks_per_cu(n) + pipe.unroll + 2
        assert abs(res.usage - usage) <= (chain + 1) * U32 * usage
