"""Shared fixtures for the mapping tests: a small rendered keyframe / reference pair and a
plausible map state, deterministic from fixed seeds.

The keyframe camera is at the world origin; the reference frame is a later pose of the
synthetic 'xyz' trajectory, so the pair has a realistic small baseline. Images are 320x240
(width a multiple of 16) to keep the NumPy references fast.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from lsdflow import synth
from lsdflow.camera import Camera
from lsdflow.lie import SE3
from lsdflow.mapping.types import MAP_RECORD
from lsdflow.mapping.update import make_update
from lsdflow.reference.pyramid import gradient_magnitude, max_gradient

W, H = 320, 240


@dataclass
class StereoPair:
    camera: Camera
    kf_image: np.ndarray      # float32 (H, W), 8-bit values
    kf_depth: np.ndarray      # float32 metres
    ref_image: np.ndarray
    ref_depth: np.ndarray
    kf_pose: SE3              # camera-to-world
    ref_pose: SE3
    maxgrad: np.ndarray       # keyframe maxGradients (level 0)

    @property
    def kf_to_ref(self) -> SE3:
        return self.ref_pose.inverse() @ self.kf_pose


@pytest.fixture(scope="session")
def runtime():
    from lsdflow.opencl import Runtime

    return Runtime()


def render_pair(frame_offset: int = 3, width: int = W, height: int = H, seed: int = 0) -> StereoPair:
    scene = synth.make_scene(seed)
    pc = synth.default_camera(width, height)
    cam = Camera(pc.width, pc.height, pc.fx, pc.fy, pc.cx, pc.cy)
    poses = synth.trajectory("xyz", frame_offset + 1)
    kf_img, kf_d = synth.render(scene, poses[0], pc, supersample=3)
    ref_img, ref_d = synth.render(scene, poses[frame_offset], pc, supersample=3)
    kf_img = np.clip(np.rint(kf_img), 0, 255).astype(np.float32)
    ref_img = np.clip(np.rint(ref_img), 0, 255).astype(np.float32)
    mg = max_gradient(gradient_magnitude(kf_img))
    return StereoPair(cam, kf_img, kf_d.astype(np.float32), ref_img, ref_d.astype(np.float32),
                      SE3.from_matrix(poses[0]), SE3.from_matrix(poses[frame_offset]), mg)


@pytest.fixture(scope="session")
def pair() -> StereoPair:
    return render_pair()


def mapped_state(pair: StereoPair, seed: int = 0, ref_id: float = 10.0) -> np.ndarray:
    """A plausible keyframe map (H, W) MAP_RECORD: hypotheses near the true inverse depth on
    textured pixels, some invalid, blacklisted, skipped or unregularised, covering every branch
    of the per-pixel state machine."""
    rng = np.random.default_rng(seed)
    h, w = pair.kf_image.shape
    rec = np.zeros((h, w), MAP_RECORD)
    true_id = np.where(pair.kf_depth > 0, 1.0 / np.maximum(pair.kf_depth, 1e-6), 0).astype(np.float32)
    textured = pair.maxgrad >= 5
    valid = textured & (rng.random((h, w)) < 0.7)
    valid |= (~textured) & (rng.random((h, w)) < 0.05)      # valid on flat pixels -> invalidated
    noise = rng.normal(0, 0.03, (h, w)).astype(np.float32)
    rec["valid"] = valid
    rec["idepth"] = np.where(valid, true_id * (1 + noise), 0)
    rec["var"] = np.where(valid, rng.uniform(1e-4, 0.03, (h, w)), 0)
    rec["sidepth"] = np.where(valid, rec["idepth"] * (1 + rng.normal(0, 0.01, (h, w))), 0)
    rec["svar"] = np.where(valid, rec["var"] * rng.uniform(0.5, 1.0, (h, w)), 0)
    rec["validity"] = np.where(valid, rng.integers(0, 80, (h, w)), 0)
    bl = rng.choice([0, 0, 0, -1, -2, -5], (h, w))
    rec["blacklisted"] = bl
    nxt = rng.choice([0.0, 0.0, ref_id - 2, ref_id + 0.5, ref_id + 1.0, ref_id + 3.7], (h, w))
    rec["next_stereo"] = np.where(valid, nxt, 0).astype(np.float32)
    return rec


@pytest.fixture(scope="session")
def state(pair) -> np.ndarray:
    return mapped_state(pair)


def update_for(pair: StereoPair, **kw):
    kw.setdefault("ref_id", 10.0)
    kw.setdefault("frames_tracked", 12)
    kw.setdefault("frames_mapped", 3)
    kw.setdefault("tracking_residual", 2.5)
    return make_update(pair.camera, pair.kf_to_ref, **kw)


@pytest.fixture(scope="session")
def update(pair):
    return update_for(pair)


def tracking_flags(pair: StereoPair, seed: int = 0) -> np.ndarray:
    """A refPixelWasGood grid (H/2, W/2) uint8 with about 10 % bad pixels."""
    rng = np.random.default_rng(seed)
    h, w = pair.kf_image.shape
    return (rng.random((h // 2, w // 2)) > 0.1).astype(np.uint8)


def to_q88(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(img, np.float32) * 256), 0, 65535).astype(np.uint16)
