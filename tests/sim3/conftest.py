"""Shared fixtures and helpers of the Sim(3) alignment tests.

* ``runtime``: one session-wide :class:`lsdflow.opencl.Runtime` (PoCL by default).
* ``scene``: a deterministic pair of level-1-sized keyframes (320x240): a textured reference
  image and a target image (the same texture, slightly shifted), the target's inverse-depth map
  with holes (var <= 0) and the reference keyframe's keypoints with their gradients. Keypoints
  include the edge cases of the tracking tests (outside the image, behind the camera, NaN / inf,
  idepth-0 padding) so every rejection path runs.
* :func:`run_stage`: one stage kernel alone, the host standing in for its neighbours
  (tests/stage_harness.py).
* :func:`assert_bytes_equal`: the project's standard on PoCL, bits equal, with a message that
  names the first differing elements (tests/bitexact.py).
* ``case``, :func:`run_case_stage`, :func:`check_case_outputs`: what the per-stage tests
  (test_read.py ... test_accumulate.py) share: a design point of :data:`STAGE_SETTINGS` with the
  reference chain's channel contents, one stage run on it, its outputs held to the chain's.

Conventions as in the kernels: the estimate S = (s, R, t) maps reference-keyframe coordinates to
target coordinates, p' = s R p + t, and is passed as float32 (s R, t) plus the roll block Q.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import cv2
import numpy as np
import pyopencl as cl
import pytest

from lsdflow.camera import Camera
from lsdflow.lie import so3_exp
from lsdflow.opencl import Runtime
from lsdflow.reference.sim3 import chain
from lsdflow.sim3.params import SIM3_PARAMS
from lsdflow.sim3.pipeline import CHANNELS, Sim3Pipeline, blocks_per_cu, stage_graph
from lsdflow.sim3.types import TYPES

import stage_harness
from bitexact import assert_bitexact

CHANNEL_STRUCT = {name: struct for name, _, _, struct, _ in CHANNELS}

#: TUM fr1 intrinsics at level 1
LEVEL1_CAMERA = Camera(320, 240, 517.3 / 2, 516.5 / 2, (318.6 + 0.5) / 2 - 0.5,
                       (255.3 + 0.5) / 2 - 0.5)

#: (SIM3_CU, SIM3_UNROLL, SIM3_BANKS, SIM3_FIXED_POINT, SIM3_GATHER) design points: scalar, small
#: and wide vectors, one and two lane-bank sets, one and two compute units, both frame caches,
#: both gather forms
SETTINGS = [(1, 1, 1, 0, 0), (2, 4, 8, 1, 1), (2, 16, 16, 1, 0), (1, 16, 32, 0, 1)]


def setting_id(s) -> str:
    return "cu%d-u%d-b%d-fp%d-g%d" % s


def params_of(setting, variant: str = "dataflow") -> dict:
    cu, unroll, banks, fp, gather = setting
    return {"SIM3_CU": cu, "SIM3_UNROLL": unroll, "SIM3_BANKS": banks, "SIM3_FIXED_POINT": fp,
            "SIM3_GATHER": gather, "SIM3_VARIANT": variant}


def defines_of(setting) -> dict:
    return SIM3_PARAMS.defines(SIM3_PARAMS.resolve(params_of(setting)))


def textured(seed: int, width: int, height: int, blur: float = 3.0) -> np.ndarray:
    """(h, w) float32 image whose pixels are multiples of 1/4 in [10, 245] (a pyramid level:
    blurred seeded noise quantised to 8 bits at twice the size, then 2x2 means)."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((2 * height, 2 * width)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), blur)
    lo, hi = float(smooth.min()), float(smooth.max())
    l0 = np.round(10.0 + 235.0 * (smooth - lo) / (hi - lo)).astype(np.float32)
    return (0.25 * (l0[0::2, 0::2] + l0[0::2, 1::2] + l0[1::2, 0::2] + l0[1::2, 1::2])
            ).astype(np.float32)


def to_q88(image: np.ndarray) -> np.ndarray:
    q = np.asarray(image, np.float64) * 256.0
    assert np.array_equal(np.round(q), q), "not exact in Q8.8"
    return q.astype(np.uint16)


def frame_pixels(image: np.ndarray, fixed_point: bool) -> np.ndarray:
    return to_q88(image) if fixed_point else np.ascontiguousarray(image, np.float32)


def half_gradient(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(n, 2) float32 half central differences of ``image`` at integer pixels (facts 3)."""
    img = np.asarray(image, np.float32)
    gx = f32(0.5) * (img[y, x + 1] - img[y, x - 1])
    gy = f32(0.5) * (img[y + 1, x] - img[y - 1, x])
    return np.stack([gx, gy], axis=1).astype(np.float32)


f32 = np.float32


def backproject(camera, u, v, idepth) -> np.ndarray:
    u, v, idepth = (np.asarray(a, np.float64) for a in (u, v, idepth))
    z = 1.0 / idepth
    return np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z, idepth],
                    axis=1).astype(np.float32)


def edge_points(camera) -> np.ndarray:
    """Keypoints on every rejection path (as tests/tracking: outside, behind, NaN/inf, padding)."""
    w, h = camera.width, camera.height
    outside = backproject(camera, [-3.0, w + 2.0, 50.0, 60.0, -400.0, 0.5, w - 1.5, 1e5],
                          [50.0, 100.0, -4.0, h + 5.0, -300.0, 0.5, h - 1.5, 1e5], [1.0] * 8)
    behind = backproject(camera, [100.0, 200.0, 40.0], [80.0, 150.0, 200.0], [-0.5, -1.0, -2.0])
    nan_inf = np.array([[np.nan, 0.1, 1.0, 1.0], [0.1, np.nan, 1.0, 1.0],
                        [1.0, 1.0, np.inf, 1e-6], [np.inf, -np.inf, 2.0, 0.5]], np.float32)
    padding = backproject(camera, [120.0, 130.0], [100.0, 110.0], [1.0, 1.0])
    padding[:, 3] = 0.0
    return np.concatenate([outside, behind, nan_inf, padding])


@dataclass
class Scene:
    camera: Camera
    ref_image: np.ndarray      #: (h, w) float32 reference keyframe image
    tgt_image: np.ndarray      #: (h, w) float32 target keyframe image
    tgt_idepth: np.ndarray     #: (h, w) float32, -1 in holes
    tgt_var: np.ndarray        #: (h, w) float32, -1 in holes
    xyzd: np.ndarray           #: (n, 4) reference keypoints
    iv: np.ndarray             #: (n, 2) intensity, variance
    grad: np.ndarray           #: (n, 2) reference gradient at the keypoint pixel


def make_scene(n: int = 2000, seed: int = 3) -> Scene:
    camera = LEVEL1_CAMERA
    w, h = camera.width, camera.height
    rng = np.random.default_rng(seed)
    ref = textured(7, w, h)
    tgt = np.roll(ref, (1, -2), axis=(0, 1)).copy()
    tidepth = rng.uniform(0.4, 2.0, (h, w)).astype(np.float32)
    tvar = (10.0 ** rng.uniform(-4.0, -1.0, (h, w))).astype(np.float32)
    holes = rng.random((h, w)) < 0.3
    tidepth[holes], tvar[holes] = -1.0, -1.0
    u = rng.integers(1, w - 1, n)
    v = rng.integers(1, h - 1, n)
    xyzd = backproject(camera, u, v, rng.uniform(0.4, 2.0, n))
    intensity = ref[v, u].astype(np.float64) + rng.normal(0.0, 3.0, n)
    outlier = rng.random(n) < 0.1
    intensity[outlier] = rng.uniform(0.0, 255.0, np.count_nonzero(outlier))
    iv = np.stack([intensity, 10.0 ** rng.uniform(-4.0, -1.0, n)], axis=1).astype(np.float32)
    grad = half_gradient(ref, u, v)
    ex = edge_points(camera)
    xyzd = np.concatenate([xyzd, ex])
    iv = np.concatenate([iv, np.tile(np.array([[128.0, 0.01]], np.float32), (len(ex), 1))])
    grad = np.concatenate([grad, rng.normal(0, 5, (len(ex), 2)).astype(np.float32)])
    order = rng.permutation(len(xyzd))
    return Scene(camera, ref, tgt, tidepth, tvar, xyzd[order], iv[order], grad[order])


def estimate(scale: float = 1.07):
    """A reference -> target estimate of a few pixels of motion with a scale: float64 (R, t, s)."""
    return so3_exp([0.01, -0.02, 0.015]), np.array([0.02, -0.01, 0.03]), scale


def kernel_args(R, t, s):
    """(s R, t, Q) float32 as the pipeline passes them."""
    return Sim3Pipeline.kernel_pose(R, t, s)


def pad_rows(a: np.ndarray, slots: int) -> np.ndarray:
    out = np.zeros((slots,) + a.shape[1:], np.float32)
    out[:len(a)] = a
    return out


def padded_keypoints(scene: Scene, compute_units: int, unroll: int):
    """(xyzd, iv, grad) zero-padded to CU * n_blk * unroll slots, and n_blk."""
    n_blk = blocks_per_cu(len(scene.xyzd), compute_units, unroll)
    slots = compute_units * n_blk * unroll
    return (pad_rows(scene.xyzd, slots), pad_rows(scene.iv, slots), pad_rows(scene.grad, slots),
            n_blk)


def device_buffer(runtime: Runtime, a: np.ndarray) -> cl.Buffer:
    mf = cl.mem_flags
    return cl.Buffer(runtime.context, mf.READ_ONLY | mf.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(a))


def run_stage(runtime: Runtime, launcher_cls, program: cl.Program, compute_units: int,
              unroll: int, n_blk: int, inputs: Mapping[str, np.ndarray],
              args: Mapping[str, object]) -> dict[str, np.ndarray]:
    """Run one stage kernel alone; return its output channels as per-point arrays (all slots)
    (tests/stage_harness.py)."""
    return stage_harness.run_stage(runtime, launcher_cls, program, compute_units, unroll, n_blk,
                                   inputs, args, stage_graph=stage_graph, types=TYPES,
                                   structs=CHANNEL_STRUCT)


def assert_bytes_equal(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Bit-for-bit equality (so -0 != +0 and NaN payloads count); names the first differences
    (tests/bitexact.py)."""
    assert_bitexact(actual, expected, what)


# --------------------------------------------------------------------------- stage tests ----
#: (CU, UNROLL, BANKS, FIXED_POINT, GATHER) of the per-stage tests (tests/sim3/test_<stage>.py):
#: scalar float frame / wide fixed-point with gathers
STAGE_SETTINGS = [(1, 1, 1, 0, 0), (2, 16, 32, 1, 1)]


@pytest.fixture(scope="session", params=STAGE_SETTINGS, ids=setting_id)
def case(request, runtime, scene):
    """One stage-test design point: the reference chain's channel contents for every slot
    (keypoints, edge cases and padding), its inputs and the built pipeline program."""
    setting = request.param
    cu, unroll, banks, fp, _ = setting
    xyzd, iv, grad, n_blk = padded_keypoints(scene, cu, unroll)
    sR, t, Q = kernel_args(*estimate())
    pixels = frame_pixels(scene.tgt_image, bool(fp))
    ref = chain(xyzd, iv, grad, pixels, scene.tgt_idepth, scene.tgt_var, sR, t, Q, scene.camera,
                bool(fp))
    program = runtime.program("sim3/pipeline.cl", defines_of(setting))
    return dict(setting=setting, cu=cu, unroll=unroll, banks=banks, n_blk=n_blk, ref=ref,
                program=program, xyzd=xyzd, iv=iv, grad=grad, pixels=pixels, sR=sR, t=t, Q=Q)


def run_case_stage(runtime: Runtime, case: dict, launcher, args: Mapping[str, object]) -> dict:
    """``launcher``'s stage alone on ``case``, its inputs the reference chain's channels."""
    inputs = {name: case["ref"][name] for name in launcher.inputs}
    return run_stage(runtime, launcher, case["program"], case["cu"], case["unroll"], case["n_blk"],
                     inputs, args)


def check_case_outputs(out: dict, case: dict, launcher) -> None:
    """Every output channel of ``launcher`` byte for byte the reference chain's."""
    for name in launcher.outputs:
        assert_bytes_equal(out[name], case["ref"][name], name)


@pytest.fixture(scope="session")
def runtime() -> Runtime:
    return Runtime()


@pytest.fixture(scope="session")
def scene() -> Scene:
    return make_scene()
