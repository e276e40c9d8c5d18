"""Readable NumPy references of kernels/pyramid/image.cl and kernels/pyramid/keyframe.cl."""
from __future__ import annotations

import numpy as np

from .. import constants as C

f32 = np.float32


def downsample(img: np.ndarray) -> np.ndarray:
    """2x2 box mean: 0.25 (a + b + c + d), in float32 and that order."""
    img = np.asarray(img, f32)
    a, b = img[0::2, 0::2], img[0::2, 1::2]
    c, d = img[1::2, 0::2], img[1::2, 1::2]
    return f32(0.25) * (((a + b) + c) + d)


def image_pyramid(img_u8: np.ndarray, levels: int = C.PYRAMID_LEVELS) -> list[np.ndarray]:
    out = [np.asarray(img_u8, f32)]
    for _ in range(1, levels):
        out.append(downsample(out[-1]))
    return out


def to_fixed(img: np.ndarray) -> np.ndarray:
    """float -> Q8.8 uint16: round half to even of v * 256, clamped to 0..65535; NaN -> 0."""
    v = np.asarray(img, f32) * f32(256)
    return np.where(np.isnan(v), 0, np.clip(np.rint(v), 0, 65535)).astype(np.uint16)


def gradient_magnitude(img: np.ndarray) -> np.ndarray:
    """|grad I| from half central differences; 0 on the one-pixel border."""
    img = np.asarray(img, f32)
    out = np.zeros_like(img)
    gx = f32(0.5) * (img[1:-1, 2:] - img[1:-1, :-2])
    gy = f32(0.5) * (img[2:, 1:-1] - img[:-2, 1:-1])
    out[1:-1, 1:-1] = np.sqrt(gx * gx + gy * gy)
    return out


def max_gradient(mag: np.ndarray) -> np.ndarray:
    """3x3 maximum of the gradient magnitude; 0 on the one-pixel border."""
    h, w = mag.shape
    out = np.zeros_like(mag)
    stack = [mag[1 + dy:h - 1 + dy, 1 + dx:w - 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    out[1:-1, 1:-1] = np.maximum.reduce(stack)
    return out


def idepth_from_depth(depth: np.ndarray, max_grad: np.ndarray, min_grad: float,
                      var_init: float) -> tuple[np.ndarray, np.ndarray]:
    """Valid iff depth > 0, finite and maxGrad >= min_grad: (1/depth, var_init), else (-1, -1)."""
    depth = np.asarray(depth, f32)
    with np.errstate(all="ignore"):
        valid = (depth > 0) & np.isfinite(depth) & (max_grad >= f32(min_grad))
        idepth = np.where(valid, f32(1) / depth, f32(-1)).astype(f32)
    var = np.where(valid, f32(var_init), f32(-1)).astype(f32)
    return idepth, var


def idepth_downsample(idepth: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Variance-weighted 2x2 downsampling (facts 3): weighted mean, harmonic-mean variance."""
    idepth = np.asarray(idepth, f32)
    var = np.asarray(var, f32)
    h, w = idepth.shape[0] // 2, idepth.shape[1] // 2
    sum_w = np.zeros((h, w), f32)
    sum_wd = np.zeros((h, w), f32)
    n = np.zeros((h, w), np.int32)
    for dy, dx in ((0, 0), (0, 1), (1, 0), (1, 1)):  # the kernel's child order
        v = var[dy::2, dx::2]
        d = idepth[dy::2, dx::2]
        ok = v > 0
        with np.errstate(divide="ignore"):
            iv = np.where(ok, f32(1) / v, f32(0)).astype(f32)
        sum_w = np.where(ok, sum_w + iv, sum_w)
        sum_wd = np.where(ok, sum_wd + d * iv, sum_wd)
        n += ok
    with np.errstate(all="ignore"):
        out_d = np.where(n > 0, sum_wd / sum_w, f32(-1)).astype(f32)
        out_v = np.where(n > 0, n.astype(f32) / sum_w, f32(-1)).astype(f32)
    return out_d, out_v


def keypoints(idepth: np.ndarray, var: np.ndarray, image: np.ndarray, camera
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keypoints of one level in row-major order: (xyzd (n,4), iv (n,2), pixel index (n,)).

    Pixels 1 <= x <= w-2, 1 <= y <= h-2 with var > 0 and idepth != 0;
    p = (1/idepth) ((x - cx)/fx, (y - cy)/fy, 1) (facts 4.1).
    """
    h, w = idepth.shape
    ys, xs = np.mgrid[0:h, 0:w]
    sel = (var > 0) & (idepth != 0)
    sel[0, :] = sel[-1, :] = False
    sel[:, 0] = sel[:, -1] = False
    idx = np.flatnonzero(sel)
    x = xs.reshape(-1)[idx].astype(f32)
    y = ys.reshape(-1)[idx].astype(f32)
    d = idepth.reshape(-1)[idx].astype(f32)
    z = f32(1) / d
    ifx = f32(1) / f32(camera.fx)
    ify = f32(1) / f32(camera.fy)
    xyzd = np.stack([(x - f32(camera.cx)) * ifx * z, (y - f32(camera.cy)) * ify * z, z, d], axis=1)
    iv = np.stack([np.asarray(image, f32).reshape(-1)[idx], var.reshape(-1)[idx].astype(f32)], axis=1)
    return xyzd.astype(f32), iv.astype(f32), idx.astype(np.int32)
