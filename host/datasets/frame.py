"""One input frame as every dataset reader delivers it, and the shared conversion steps.

Order of operations (all readers): the raw image is converted to **grey first** (uint8), then the
grey uint8 image is undistorted (bilinear), as LSD-SLAM does; the result is kept as float32 holding
the uint8 values 0..255. Colour arrays are converted with ``cv2.cvtColor(BGR2GRAY)``
(:func:`to_grey_u8`); readers of image files may instead let ``cv2.imread(IMREAD_GRAYSCALE)``
convert, which can differ from ``cvtColor`` by one grey level on some pixels.

Depth images (raw integer units) are undistorted with nearest-neighbour lookup and then divided by
the depth scale, giving float32 metres with 0 where there is no depth.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lsdflow.camera import Camera, Undistorter
from lsdflow.errors import InputError


@dataclass
class Frame:
    """An undistorted frame.

    ``image``: float32 (H, W) grey values 0..255; ``camera``: the pinhole camera of ``image``;
    ``depth``: float32 (H, W) metres (0 = invalid) or ``None``; ``path``: the source image file.
    """

    index: int
    timestamp: float
    image: np.ndarray
    camera: Camera
    depth: np.ndarray | None
    path: str

    def __post_init__(self) -> None:
        shape = (self.camera.height, self.camera.width)
        if self.image.shape != shape or self.image.dtype != np.float32:
            raise ValueError(
                f"frame image must be float32 {shape}, got {self.image.dtype} {self.image.shape}"
            )
        if self.depth is not None and (self.depth.shape != shape or self.depth.dtype != np.float32):
            raise ValueError(
                f"frame depth must be float32 {shape}, got {self.depth.dtype} {self.depth.shape}"
            )


def to_grey_u8(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Grey uint8 of a grey, BGR or BGRA uint8 image (``cv2.cvtColor``)."""
    if image.dtype != np.uint8:
        raise InputError(f"{name}: expected an 8-bit image, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise InputError(f"{name}: expected a grey or colour image, got shape {image.shape}")


def make_frame(
    index: int,
    timestamp: float,
    grey: np.ndarray,
    undistorter: Undistorter,
    path: str,
    depth_raw: np.ndarray | None = None,
    depth_scale: float = 5000.0,
    depth_path: str = "depth image",
) -> Frame:
    """Undistort a grey uint8 image (and optional raw depth in ``1/depth_scale`` metres)."""
    image = undistorter(to_grey_u8(grey, path), name=path).astype(np.float32)
    depth = None
    if depth_raw is not None:
        if depth_raw.ndim != 2:
            raise InputError(f"{depth_path}: expected a single-channel depth image, got shape {depth_raw.shape}")
        depth = undistorter.undistort_depth(depth_raw, name=depth_path).astype(np.float32) / np.float32(depth_scale)
    return Frame(index, float(timestamp), image, undistorter.camera, depth, path)
