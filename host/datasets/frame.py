"""One input frame as every dataset reader delivers it, and the shared conversion steps.

Order of operations (all readers): the raw image is converted to **grey first** (uint8), then the
grey uint8 image is undistorted (bilinear), as LSD-SLAM does; the result is kept as float32 holding
the uint8 values 0..255. Colour arrays are converted with ``cv2.cvtColor(BGR2GRAY)``
(:func:`to_grey_u8`); readers of image files may instead let ``cv2.imread(IMREAD_GRAYSCALE)``
convert, which can differ from ``cvtColor`` by one grey level on some pixels.

Depth images (raw integer units) are undistorted with nearest-neighbour lookup and then divided by
the depth scale, giving float32 metres with 0 where there is no depth.

A reader may hand the depth over as a *loader* (a callable returning the raw depth image) instead
of the image itself: the depth is then decoded the first time ``frame.depth`` is read, so a
monocular run, which needs the depth of its keyframes only (for the depth error), does not decode
every frame's depth PNG. An unreadable depth image raises its InputError at that first read.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from lsdflow.camera import Camera, Undistorter
from lsdflow.errors import InputError


@dataclass
class Frame:
    """An undistorted frame.

    ``image``: float32 (H, W) grey values 0..255; ``camera``: the pinhole camera of ``image``;
    ``depth``: float32 (H, W) metres (0 = invalid) or ``None``; ``path``: the source image file.
    ``depth`` may be given as a callable returning it: it is then called (once) on the first read
    of ``frame.depth`` (see the module docstring). :attr:`grey`: the same image as uint8.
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

    @property
    def grey(self) -> np.ndarray | None:
        """``image`` as uint8 (what the device pyramid uploads), when the reader kept it
        (:meth:`keep_grey`): the conversion is then the reader thread's, not the tracking
        path's. None for a frame whose ``image`` was replaced (``dataclasses.replace``), so it
        always matches ``image`` (which is not changed in place)."""
        kept = self.__dict__.get("_grey")
        return kept[1] if kept is not None and kept[0] is self.image else None

    def keep_grey(self, grey: np.ndarray) -> None:
        """Keep the uint8 image ``image`` was made from (C-contiguous, same shape)."""
        if grey.dtype != np.uint8 or grey.shape != self.image.shape:
            raise ValueError(f"frame grey must be uint8 {self.image.shape}, got {grey.dtype} {grey.shape}")
        self.__dict__["_grey"] = (self.image, np.ascontiguousarray(grey))

    def _check_depth(self, depth: np.ndarray | None) -> np.ndarray | None:
        shape = (self.camera.height, self.camera.width)
        if depth is not None and (depth.shape != shape or depth.dtype != np.float32):
            raise ValueError(f"frame depth must be float32 {shape}, got {depth.dtype} {depth.shape}")
        return depth

    def __getstate__(self) -> dict:
        """Pickling and deep copies: a pending depth is decoded first (a loader and its lock do
        not pickle)."""
        state = dict(self.__dict__)
        state["_depth"] = self.depth
        state["_depth_loader"] = None
        state.pop("_depth_lock", None)
        return state

    @property
    def depth_loaded(self) -> bool:
        """Whether ``depth`` is known without decoding anything (eager, or already loaded)."""
        return self.__dict__.get("_depth_loader") is None


def _get_depth(self: Frame) -> np.ndarray | None:
    loader = self.__dict__.get("_depth_loader")
    if loader is not None:
        with self.__dict__["_depth_lock"]:
            if self.__dict__.get("_depth_loader") is not None:   # not loaded by another thread
                self.__dict__["_depth"] = self._check_depth(loader())
                self.__dict__["_depth_loader"] = None
    return self.__dict__["_depth"]


def _set_depth(self: Frame, value) -> None:
    if callable(value):
        self.__dict__["_depth_loader"] = value
        self.__dict__["_depth_lock"] = threading.Lock()
        self.__dict__["_depth"] = None
    else:
        self.__dict__["_depth_loader"] = None
        self.__dict__["_depth"] = self._check_depth(value)


#: ``depth`` is a property (set after the dataclass is made, so the field keeps no default):
#: the dataclass ``__init__`` and ``dataclasses.replace`` go through it
Frame.depth = property(_get_depth, _set_depth, doc="float32 (H, W) metres, 0 = invalid, or None")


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
    """Undistort a grey uint8 image (and optional raw depth in ``1/depth_scale`` metres;
    ``depth_raw`` may be a callable returning it: the depth is then made on the first read of
    ``frame.depth``)."""
    grey_u8 = undistorter(to_grey_u8(grey, path), name=path)
    image = grey_u8.astype(np.float32)

    def depth_of(raw: np.ndarray) -> np.ndarray:
        if raw.ndim != 2:
            raise InputError(f"{depth_path}: expected a single-channel depth image, got shape {raw.shape}")
        return undistorter.undistort_depth(raw, name=depth_path).astype(np.float32) / np.float32(depth_scale)

    depth: np.ndarray | None | Callable[[], np.ndarray] = None
    if callable(depth_raw):
        depth = lambda: depth_of(depth_raw())  # noqa: E731
    elif depth_raw is not None:
        depth = depth_of(depth_raw)
    frame = Frame(index, float(timestamp), image, undistorter.camera, depth, path)
    if grey_u8.dtype == np.uint8:
        frame.keep_grey(grey_u8)
    return frame
