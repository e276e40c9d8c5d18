"""Shared fixtures and helpers of the tracking tests.

What lives here
---------------
* ``runtime``: one session-wide :class:`lsdflow.opencl.Runtime` (PoCL by default). It caches every
  program per define set, so tests that ask for the same parameters share one build.
* ``camera``, ``frame``: a level-1-like pinhole camera (TUM fr1 intrinsics halved, 320x240) and a
  deterministic textured frame built exactly like a pyramid level: seeded noise blurred at
  640x480, quantised to 8 bits, then 2x2-box-averaged, so every pixel is a multiple of 1/4 and
  its Q8.8 form (:func:`to_q88`) is exact.
* :func:`make_keypoints`: keyframe points back-projected from random pixels at random inverse
  depths, with keyframe intensities that mostly match the frame (so both good and bad points
  occur), plus :func:`edge_keypoints` (outside the image, behind the camera, NaN/inf producing,
  idepth-0 padding lanes) mixed in at seeded random positions.
* :func:`run_stage`: one stage kernel alone, the host standing in for its neighbours
  (``stage_graph`` FIFOs filled with ``host_write``, drained with ``host_read``, counters checked).
* :func:`reference_chain`: the NumPy references of all stages, giving every channel's contents.
* :func:`assert_fields` (bit for bit, via tests/bitexact.py), :func:`assert_exact`,
  :func:`assert_close`, :func:`assert_sums_close`: comparisons whose failure message names the
  indices and both values.
* :func:`sum_scales`, :func:`sum_tolerance`: the float32 accumulation error bound used for sums.
* :func:`banked_sums`: the accumulate kernel's float32 sums replayed in its fixed bank/lane order
  (what the per-CU sums must equal bit for bit; the float64 reference is the exact answer).

Conventions as in the kernels: the pose (R, t) maps keyframe coordinates to frame coordinates;
per-point arrays are the structured dtypes of host/tracking/types.py; "slots" are keypoints plus
the idepth == 0 padding that fills the last blocks of every compute unit.
"""
from __future__ import annotations

from typing import Mapping

import cv2
import numpy as np
import pyopencl as cl
import pytest

from lsdflow.camera import Camera  # noqa: F401 (the tests import it from here)
from lsdflow.lie import so3_exp
from lsdflow.opencl import Runtime
from lsdflow.reference.tracking import (track_accumulate, track_interp, track_project, track_read,
                                     track_residual)
from lsdflow.reference.tracking.accumulate import track_jacobian
from lsdflow.tracking.params import TRACKING_PARAMS
from lsdflow.tracking.pipeline import CHANNELS, blocks_per_cu, stage_graph
from lsdflow.tracking.types import NSUM, TRIU, TYPES

import stage_harness
from bitexact import assert_bitexact

#: channel name -> element struct name (for the block conversions of run_stage)
CHANNEL_STRUCT = {name: struct for name, _, _, struct, _ in CHANNELS}

#: unit roundoff of float32 (half an ulp of 1)
U32 = 2.0 ** -24

#: per-point tolerance, relative, for comparisons on a device other than PoCL only: there
#: divisions and square roots need not be correctly rounded (OpenCL allows 2.5 and 3 ulp). On PoCL
#: kernel and reference do the same float32 operations in the same order (FP_CONTRACT OFF), so the
#: stage tests hold them to the same bits (:func:`assert_fields`).
POINT_RTOL = 1e-6


# ------------------------------------------------------------------------------------ data ----
#: TUM fr1 intrinsics at level 1: f / 2 and c -> (c + 0.5) / 2 - 0.5 (pixel centres at integers)
LEVEL1_CAMERA = Camera(320, 240, 517.3 / 2, 516.5 / 2, (318.6 + 0.5) / 2 - 0.5,
                       (255.3 + 0.5) / 2 - 0.5)


def make_level1_frame(seed: int = 7, width: int = 320, height: int = 240,
                      blur_sigma: float = 3.0) -> np.ndarray:
    """(height, width) float32 textured frame whose pixels are multiples of 1/4 in [10, 245].

    Seeded noise at twice the size, Gaussian-blurred, stretched to [10, 245] and rounded to
    uint8 (a level-0 image), then the 2x2 box mean of a pyramid level (facts 3).
    """
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((2 * height, 2 * width)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), blur_sigma)
    lo, hi = float(smooth.min()), float(smooth.max())
    level0 = np.round(10.0 + 235.0 * (smooth - lo) / (hi - lo)).astype(np.uint8)
    l0 = level0.astype(np.float32)
    level1 = 0.25 * (l0[0::2, 0::2] + l0[0::2, 1::2] + l0[1::2, 0::2] + l0[1::2, 1::2])
    return level1.astype(np.float32)


def to_q88(frame: np.ndarray) -> np.ndarray:
    """Float frame -> Q8.8 uint16 (value * 256); raises ValueError unless that is exact."""
    scaled = np.asarray(frame, np.float64) * 256.0
    q = np.round(scaled)
    if not np.array_equal(q, scaled) or q.min() < 0 or q.max() > 65535:
        raise ValueError("frame is not exactly representable in Q8.8 (multiples of 1/256 in 0..255)")
    return q.astype(np.uint16)


def frame_pixels(frame: np.ndarray, fixed_point: bool) -> np.ndarray:
    """The frame-cache array a pipeline with ``TRACK_FIXED_POINT = fixed_point`` expects."""
    return to_q88(frame) if fixed_point else np.ascontiguousarray(frame, np.float32)


def frame_buffer(runtime: Runtime, pixels: np.ndarray) -> cl.Buffer:
    """A read-only device copy of a frame-cache array."""
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(pixels))


def backproject(camera: Camera, u: np.ndarray, v: np.ndarray, idepth: np.ndarray) -> np.ndarray:
    """(n, 4) float32 (x, y, z, idepth) keyframe points seen at pixels (u, v) (facts 4.1)."""
    u, v, idepth = (np.asarray(a, np.float64) for a in (u, v, idepth))
    z = 1.0 / idepth
    x = (u - camera.cx) / camera.fx * z
    y = (v - camera.cy) / camera.fy * z
    return np.stack([x, y, z, idepth], axis=1).astype(np.float32)


def small_motion() -> tuple[np.ndarray, np.ndarray]:
    """A keyframe -> frame pose of a few pixels of motion at level 1 (float32 R, t)."""
    R = so3_exp([0.01, -0.02, 0.015]).astype(np.float32)
    t = np.array([0.02, -0.01, 0.03], np.float32)
    return R, t


def edge_keypoints(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints that exercise every rejection path, (m, 4) xyzd and (m, 2) intensity/var.

    * outside the image before any motion (left, right, above, below, far outside);
    * behind the camera (negative depth, projecting inside: LSD-SLAM keeps them, facts 4.3
      tests only the image bounds) and barely in front (projects far outside);
    * NaN and inf coordinates (x / z becomes NaN, which every bound test rejects);
    * padding lanes: idepth == 0 with otherwise ordinary coordinates.
    """
    w, h = camera.width, camera.height
    outside = backproject(camera, [-3.0, w + 2.0, 50.0, 60.0, -400.0, 0.5, w - 1.5, 1e5],
                          [50.0, 100.0, -4.0, h + 5.0, -300.0, 0.5, h - 1.5, 1e5], [1.0] * 8)
    behind = backproject(camera, [100.0, 200.0, 40.0], [80.0, 150.0, 200.0], [-0.5, -1.0, -2.0])
    barely = np.array([[0.5, 0.4, 1e-4, 1e4]], np.float32)
    nan_inf = np.array([[np.nan, 0.1, 1.0, 1.0],
                        [0.1, np.nan, 1.0, 1.0],
                        [1.0, 1.0, np.inf, 1e-6],
                        [np.inf, -np.inf, 2.0, 0.5]], np.float32)
    padding = backproject(camera, [120.0, 130.0, 140.0], [100.0, 110.0, 120.0], [1.0, 1.0, 1.0])
    padding[:, 3] = 0.0
    xyzd = np.concatenate([outside, behind, barely, nan_inf, padding])
    iv = np.tile(np.array([[128.0, 0.01]], np.float32), (len(xyzd), 1))
    return xyzd, iv


def make_keypoints(camera: Camera, frame: np.ndarray, n: int, seed: int,
                   edges: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(xyzd (N, 4), iv (N, 2)) float32 keypoints of a keyframe that looks like ``frame``.

    ``n`` random integer pixels in 1..w-2 x 1..h-2 (facts 4.1), inverse depths uniform in
    [0.4, 2.0], keyframe intensity = frame value + N(0, 3^2) with 10 % outliers uniform in
    [0, 255], inverse-depth variance log-uniform in [1e-4, 1e-1]. With ``edges`` the
    :func:`edge_keypoints` are mixed in at random positions (N = n + their count).
    """
    rng = np.random.default_rng(seed)
    w, h = camera.width, camera.height
    u = rng.integers(1, w - 1, n)
    v = rng.integers(1, h - 1, n)
    idepth = rng.uniform(0.4, 2.0, n)
    xyzd = backproject(camera, u, v, idepth)
    intensity = frame[v, u].astype(np.float64) + rng.normal(0.0, 3.0, n)
    outlier = rng.random(n) < 0.1
    intensity[outlier] = rng.uniform(0.0, 255.0, np.count_nonzero(outlier))
    var = 10.0 ** rng.uniform(-4.0, -1.0, n)
    iv = np.stack([intensity, var], axis=1).astype(np.float32)
    if edges:
        ex, ei = edge_keypoints(camera)
        xyzd, iv = np.concatenate([xyzd, ex]), np.concatenate([iv, ei])
        order = rng.permutation(len(xyzd))
        xyzd, iv = xyzd[order], iv[order]
    return np.ascontiguousarray(xyzd), np.ascontiguousarray(iv)


def pad_slots(xyzd: np.ndarray, iv: np.ndarray, compute_units: int, unroll: int
              ) -> tuple[np.ndarray, np.ndarray, int]:
    """Keypoints padded with zero rows (idepth 0) to CU * n_blk * unroll slots, and n_blk."""
    n_blk = blocks_per_cu(len(xyzd), compute_units, unroll)
    slots = compute_units * n_blk * unroll
    px = np.zeros((slots, 4), np.float32)
    pv = np.zeros((slots, 2), np.float32)
    px[:len(xyzd)] = xyzd
    pv[:len(iv)] = iv
    return px, pv, n_blk


def reference_chain(xyzd: np.ndarray, iv: np.ndarray, pixels: np.ndarray, R: np.ndarray,
                    t: np.ndarray, camera: Camera, fixed_point: bool,
                    affine: tuple[float, float] = (1.0, 0.0)) -> dict[str, np.ndarray]:
    """Every channel's contents according to the NumPy references, keyed by channel name.

    Also ``"sums"`` and ``"flags"`` (the accumulate outputs). ``affine``: the frame's brightness
    (a, b) against the keyframe (the residual stage's aff_a, aff_b).
    """
    points, attrs = track_read(xyzd, iv)
    uv, warped = track_project(points, R, t, camera)
    samples = track_interp(pixels, uv, fixed_point)
    terms = track_residual(attrs, warped, samples, R, t, camera, affine)
    sums, flags = track_accumulate(terms)
    return {"ch_read_to_project": points, "ch_read_to_residual": attrs,
            "ch_project_to_interp": uv, "ch_project_to_residual": warped,
            "ch_interp_to_residual": samples, "ch_residual_to_accumulate": terms,
            "sums": sums, "flags": flags}


# --------------------------------------------------------------------------------- kernels ----
def tracking_defines(unroll: int, compute_units: int, fixed_point: int = 1,
                     banks: int | None = None, gather: int = 0) -> dict:
    """Validated -D defines for the tracking programs (banks default: ``unroll``)."""
    values = TRACKING_PARAMS.resolve({"TRACK_UNROLL": unroll, "TRACK_CU": compute_units,
                                      "TRACK_FIXED_POINT": fixed_point, "TRACK_GATHER": gather,
                                      "TRACK_BANKS": unroll if banks is None else banks})
    return TRACKING_PARAMS.defines(values)


def run_stage(runtime: Runtime, launcher_cls, program: cl.Program, compute_units: int,
              unroll: int, n_blk: int, inputs: Mapping[str, np.ndarray],
              args: Mapping[str, object]) -> dict[str, np.ndarray]:
    """Run one stage kernel alone; return its output channels as per-point arrays (all slots).

    ``inputs`` holds, for every input channel of the stage, a per-point array of
    ``CU * n_blk * unroll`` slots; slot s goes to compute unit s // (n_blk * unroll). ``args``
    are the ordinary kernel arguments other than ``n_blk``. Raises ChannelError (via
    ``Fifos.check``) if the kernel read or wrote a different number of blocks than it should.
    """
    return stage_harness.run_stage(runtime, launcher_cls, program, compute_units, unroll, n_blk,
                                   inputs, args, stage_graph=stage_graph, types=TYPES,
                                   structs=CHANNEL_STRUCT)


# ------------------------------------------------------------------------------ assertions ----
def _describe(idx: np.ndarray, actual: np.ndarray, expected: np.ndarray, limit: int = 8) -> str:
    rows = [f"  [{i}] actual {actual[i]!r} expected {expected[i]!r}" for i in idx[:limit]]
    more = f"\n  ... and {len(idx) - limit} more" if len(idx) > limit else ""
    return "\n".join(rows) + more


def assert_exact(actual, expected, what: str) -> None:
    """Equal element for element (NaN equals NaN); the message lists indices and both values."""
    a, e = np.asarray(actual).reshape(-1), np.asarray(expected).reshape(-1)
    assert a.shape == e.shape, f"{what}: shape {a.shape} != expected {e.shape}"
    same = (a == e)
    if a.dtype.kind == "f" and e.dtype.kind == "f":
        same |= np.isnan(a) & np.isnan(e)
    bad = np.flatnonzero(~same)
    assert bad.size == 0, f"{what}: {bad.size} of {a.size} differ:\n{_describe(bad, a, e)}"


def assert_close(actual, expected, what: str, rtol: float = POINT_RTOL, atol=0.0) -> None:
    """|actual - expected| <= atol + rtol |expected| element-wise (``atol`` may be an array)."""
    a = np.asarray(actual, np.float64).reshape(-1)
    e = np.asarray(expected, np.float64).reshape(-1)
    assert a.shape == e.shape, f"{what}: shape {a.shape} != expected {e.shape}"
    with np.errstate(invalid="ignore"):
        atol = np.asarray(atol, np.float64)
        tol = (atol.reshape(-1) if atol.size == e.size else atol) + rtol * np.abs(e)
        ok = (np.abs(a - e) <= tol) | (np.isnan(a) & np.isnan(e)) | (a == e)
    bad = np.flatnonzero(~ok)
    assert bad.size == 0, (f"{what}: {bad.size} of {a.size} outside rtol {rtol:g} / atol:\n"
                           f"{_describe(bad, a, e)}")


def assert_fields(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Two structured per-point arrays bit for bit in every field (floats as their bit patterns,
    so NaN payloads and -0.0 count); the message names the slot, both values and their bits."""
    assert_bitexact(actual, expected, what, where=lambda i: f"slot {i}")


# -------------------------------------------------------------------------- sum tolerances ----
SUM_NAMES = ([f"A[{i},{j}]" for i, j in TRIU] + [f"g[{i}]" for i in range(6)]
             + ["err", "usage", "n_in", "good", "bad", "w", "wK", "wK^2", "wF", "wKF"])
#: the three count sums (in-bounds, good, bad): float sums of 0/1, exact below 2^24
COUNT_SLICE = slice(29, 32)


def sum_scales(terms: np.ndarray) -> np.ndarray:
    """(37,) sum over in-bounds points of |each summand| (float64): the condition of each sum."""
    t = terms[(terms["flags"] & 1) != 0]
    J = np.abs(track_jacobian(t).astype(np.float64))
    w = np.abs(t["w"].astype(np.float64))
    r = np.abs(t["r"].astype(np.float64))
    s = np.zeros(NSUM)
    for k, (i, j) in enumerate(TRIU):
        s[k] = np.sum(w * J[:, i] * J[:, j])
    s[21:27] = (w * r) @ J
    s[27] = np.sum(w * r * r)
    s[28] = np.sum(np.abs(t["usage"].astype(np.float64)))
    k = np.abs(t["iref"].astype(np.float64))
    f = np.abs(t["inew"].astype(np.float64))
    s[32:37] = [np.sum(w), np.sum(w * k), np.sum(w * k * k), np.sum(w * f), np.sum(w * k * f)]
    return s


def sum_tolerance(scales: np.ndarray, n_blk: int, unroll: int) -> np.ndarray:
    """Error bound of the kernel's float32 sums against the float64 reference.

    Each of the TRACK_BANKS partial sums is a float32 recursive sum; a bank of one compute unit
    receives at most n_blk terms, then the banks of a lane and the lanes are added in turn, so no
    rounding chain is longer than n_blk + unroll additions. Recursive summation errs by at most
    (chain length) * u * sum|x_i| (Higham, first order), and forming each summand w Ji Jj in
    float32 costs 2 more roundings (J itself is computed identically by both). The compute units
    are combined in float64. So |kernel - reference| <= (n_blk + unroll + 2) u sum|x_i|; a lost
    or doubled point changes a sum by ~sum|x_i| / N, well above this for N in the thousands.
    Measured on PoCL: the errors are 35 to 130 times below this bound.
    """
    return (n_blk + unroll + 2) * U32 * scales


def banked_sums(terms: np.ndarray, compute_units: int, n_blk: int, unroll: int,
                banks: int) -> np.ndarray:
    """(compute_units, 37) float32: the kernel's own float32 sums, in its fixed order.

    The reference (track_accumulate) gives the exact float64 sums; the kernel adds float32
    summands into TRACK_BANKS partial sums (lane l of block i into lane-bank set i mod
    (banks / unroll)), then adds the sets in order and the lanes in order (accumulate.cl's
    track_acc_add, kernels/common/banked.h's lsd_banked_finish). This replays exactly that,
    every operation in float32 in the kernel's order (FP_CONTRACT OFF), so on PoCL the kernel's
    sums must have the same bits.
    The summands are formed as in track_acc_add: J zeroed outside the image, w J_i J_j as
    (w J_i) J_j, w r J_i as (w r) J_i, w r r, usage and the three counts (r, w, usage are not
    masked there: the residual stage makes them 0 outside the image), then the brightness fit's
    w, (w K), (w K) K, w F, (w K) F.
    """
    lane_banks = banks // unroll
    assert lane_banks * unroll == banks and len(terms) == compute_units * n_blk * unroll
    t = terms.reshape(compute_units, n_blk, unroll)
    inb = (t["flags"] & 1) != 0
    good = (t["flags"] & 2) != 0
    J = track_jacobian(terms).reshape(compute_units, n_blk, unroll, 6)
    J = np.where(inb[..., None], J, np.float32(0)).astype(np.float32)
    w, r = t["w"], t["r"]
    S = np.empty((compute_units, n_blk, unroll, NSUM), np.float32)
    with np.errstate(all="ignore"):
        for k, (i, j) in enumerate(TRIU):
            S[..., k] = (w * J[..., i]) * J[..., j]
        wr = w * r
        for i in range(6):
            S[..., 21 + i] = wr * J[..., i]
        S[..., 27] = wr * r
        S[..., 28] = t["usage"]
        S[..., 29] = np.where(inb, 1, 0)
        S[..., 30] = np.where(inb & good, 1, 0)
        S[..., 31] = np.where(inb & ~good, 1, 0)
        wk = w * t["iref"]
        S[..., 32] = w
        S[..., 33] = wk
        S[..., 34] = wk * t["iref"]
        S[..., 35] = w * t["inew"]
        S[..., 36] = wk * t["inew"]
        acc = np.zeros((compute_units, lane_banks, unroll, NSUM), np.float32)
        for i in range(n_blk):
            acc[:, i % lane_banks] += S[:, i]
        s = acc[:, 0].copy()
        for b in range(1, lane_banks):
            s += acc[:, b]
        total = s[:, 0].copy()
        for lane in range(1, unroll):
            total += s[:, lane]
    return total


def assert_sums_close(actual: np.ndarray, expected: np.ndarray, tol: np.ndarray, what: str) -> None:
    """Counts exactly, the other sums within ``tol``; the message names each sum."""
    a, e = np.asarray(actual, np.float64), np.asarray(expected, np.float64)
    bad = [k for k in range(NSUM)
           if (a[k] != e[k] if COUNT_SLICE.start <= k < COUNT_SLICE.stop
               else not abs(a[k] - e[k]) <= tol[k])]
    assert not bad, f"{what}: sums differ:\n" + "\n".join(
        f"  [{k}] {SUM_NAMES[k]}: actual {a[k]!r} expected {e[k]!r} (|diff| {abs(a[k] - e[k]):.3g},"
        f" tolerance {tol[k]:.3g})" for k in bad)


# -------------------------------------------------------------------------------- fixtures ----
@pytest.fixture(scope="session")
def runtime() -> Runtime:
    return Runtime()


@pytest.fixture(scope="session")
def camera() -> Camera:
    return LEVEL1_CAMERA


@pytest.fixture(scope="session")
def frame() -> np.ndarray:
    f = make_level1_frame()
    f.flags.writeable = False
    return f


@pytest.fixture(scope="session")
def keypoints(camera: Camera, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2000 random keypoints plus the 19 edge cases: 2019 in all, a multiple of no unroll * CU > 1."""
    xyzd, iv = make_keypoints(camera, frame, 2000, seed=11)
    xyzd.flags.writeable = False
    iv.flags.writeable = False
    return xyzd, iv


@pytest.fixture(scope="session")
def pose() -> tuple[np.ndarray, np.ndarray]:
    return small_motion()
