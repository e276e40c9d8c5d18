"""Pinhole cameras, calibration files and undistortion.

Conventions
-----------
* Pixel coordinates are ``(u, v) = (column, row)``; **integer coordinates are pixel centres**, so
  the image spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``. OpenCV uses the same convention; the
  relative (PTAM) intrinsics of LSD-SLAM calibration files do not, and are converted on reading
  (``c_x = cx_rel * w - 0.5``).
* :class:`Camera` is an ideal pinhole camera (no distortion). It is what the SLAM system runs on:
  the *output* of an :class:`Undistorter`.
* Pyramid level ``l`` halves the image ``l`` times: ``f_l = f / 2^l``,
  ``c_l = (c + 0.5) / 2^l - 0.5``, size ``(w >> l, h >> l)``. Tracking needs 5 levels, so the
  image size must be a multiple of 16: a size the pyramid cannot divide is cropped (default) or
  scaled to the nearest one that it can at undistortion, with the camera adjusted
  (:meth:`Undistorter.fit_pyramid`; ``lsdflow run --resize crop|scale``).
* Sizes: every side of an image (input or output) lies in ``MIN_SIDE .. MAX_SIDE`` (48 .. 16384
  pixels: level 4 of the pyramid keeps 3 pixels; the undistortion maps of the largest take
  2 GiB); a size outside is refused before anything is allocated.

Calibration files (``camera.txt``), four lines; blank lines and ``#`` comments are ignored:

1. the input camera, one of
   * LSD-SLAM FOV/ATAN (PTAM): ``fx/w fy/h cx/w cy/h omega`` (relative; ``omega = 0`` is a pinhole),
   * LSD-SLAM OpenCV: ``fx fy cx cy k1 k2 p1 p2`` in pixels (if ``cx < 1`` the four intrinsics are
     relative and multiplied by ``w, h``), or the same with ``k3`` appended (our extension),
   * DSO: ``RadTan fx fy cx cy k1 k2 p1 p2``, ``FOV fx fy cx cy omega``, ``Pinhole fx fy cx cy 0``;
     pixels, or relative when ``cx < 1`` and ``cy < 1`` (then ``c = c_rel * w - 0.5``);
2. ``w_in h_in``: the size of the images as they come from the camera;
3. the output mode: ``crop`` (only valid pixels), ``full`` (the whole input stays visible),
   ``none`` (keep the input intrinsics, scaled if the size changes; FOV only with ``omega = 0``) or
   ``e1 e2 e3 e4 0`` (explicit output intrinsics, relative like the FOV line);
4. ``w_out h_out``: the size of the undistorted images the system runs on.

:func:`write_calibration` writes the pre-rectified pinhole form ``fx/w fy/h (cx+0.5)/w (cy+0.5)/h 0
/ w h / none / w h``, which passes images through unchanged.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from decimal import Decimal, localcontext
from fractions import Fraction
from pathlib import Path
from typing import Union

import cv2
import numpy as np

from lsdflow import constants as C
from lsdflow.errors import CalibrationError, InputError
from lsdflow.io import write_text

#: Output mode: ``"crop"``, ``"full"``, ``"none"`` or explicit relative intrinsics (e1, e2, e3, e4).
OutputMode = Union[str, tuple[float, float, float, float]]

MODES = ("crop", "full", "none")
#: Map value for output pixels without a valid source; far outside so remap returns the border 0.
_INVALID = -1.0e4


# --------------------------------------------------------------------------------------------
# Camera
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Camera:
    """Ideal pinhole camera: image size and intrinsics in pixels (integer coordinates = centres)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx} fy={self.fy}")

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)``."""
        return (self.width, self.height)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix (float64)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_inv(self) -> np.ndarray:
        """Inverse of :attr:`K` (float64), computed in closed form."""
        return np.array(
            [
                [1.0 / self.fx, 0.0, -self.cx / self.fx],
                [0.0, 1.0 / self.fy, -self.cy / self.fy],
                [0.0, 0.0, 1.0],
            ]
        )

    def level(self, l: int) -> "Camera":
        """The camera of pyramid level ``l`` (level 0 is this camera)."""
        if l < 0:
            raise ValueError(f"pyramid level must be >= 0, got {l}")
        if l == 0:
            return self
        s = float(2**l)
        return Camera(
            self.width >> l,
            self.height >> l,
            self.fx / s,
            self.fy / s,
            (self.cx + 0.5) / s - 0.5,
            (self.cy + 0.5) / s - 0.5,
        )

    def levels(self, n: int) -> list["Camera"]:
        """Cameras of pyramid levels ``0 .. n-1``."""
        return [self.level(l) for l in range(n)]

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project camera-frame points ``(N, 3)`` to pixels ``(N, 2)`` (no check of ``z > 0``)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        z = p[:, 2]
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    def backproject(self, u, v, depth) -> np.ndarray:
        """Camera-frame points ``(..., 3)`` at pixels ``(u, v)`` with depth ``z`` (broadcast)."""
        u, v, z = np.broadcast_arrays(
            np.asarray(u, np.float64), np.asarray(v, np.float64), np.asarray(depth, np.float64)
        )
        return np.stack([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z], axis=-1)


def scale_camera(camera: Camera, width: int, height: int) -> Camera:
    """The same field of view resampled to ``width x height`` (pixel-centre convention kept)."""
    if (width, height) == camera.size:
        return camera
    sx = width / camera.width
    sy = height / camera.height
    return Camera(
        width,
        height,
        camera.fx * sx,
        camera.fy * sy,
        (camera.cx + 0.5) * sx - 0.5,
        (camera.cy + 0.5) * sy - 0.5,
    )


#: smallest and largest side of an image, input or output (module docstring)
MIN_SIDE = 48
MAX_SIDE = 16384
#: how a size the pyramid cannot divide is made divisible (Undistorter.fit_pyramid)
RESIZE_MODES = ("crop", "scale")


def check_side_limits(width: int, height: int, what: str, low: int = MIN_SIDE) -> None:
    """InputError (``what`` names the file and field) for a side outside low .. MAX_SIDE."""
    for name, v in (("width", width), ("height", height)):
        if not low <= v <= MAX_SIDE:
            raise InputError(f"{what}: image {name} {v} is outside {low} .. {MAX_SIDE} pixels "
                             f"({width}x{height})")


def pyramid_size(width: int, height: int, resize: str = "crop",
                 levels: int = C.PYRAMID_LEVELS) -> tuple[int, int]:
    """The size the pyramid can divide nearest to ``width x height``: rounded down (``crop``: the
    crop must fit inside) or to the nearest multiple (``scale``)."""
    m = 2 ** (levels - 1)
    if resize == "crop":
        return max(m, width // m * m), max(m, height // m * m)
    return max(m, int(math.floor(width / m + 0.5)) * m), max(m, int(math.floor(height / m + 0.5)) * m)


def check_pyramid_size(camera: Camera, levels: int = C.PYRAMID_LEVELS, source: str | None = None) -> None:
    """Reject an output size that is not divisible by ``2**(levels-1)`` (InputError says the fix).

    ``source`` (the calibration file or preset the size comes from) is named in the message.
    """
    m = 2 ** (levels - 1)
    w, h = camera.width, camera.height
    if w % m == 0 and h % m == 0:
        return
    sw = max(m, (w // m) * m)
    sh = max(m, (h // m) * m)
    where = f"{source}: " if source else ""
    raise InputError(
        f"{where}image size {w}x{h} is rejected: width and height must be multiples of {m} "
        f"({levels} pyramid levels). Set line 4 of camera.txt (the output size) to a multiple "
        f"of {m}, e.g. '{sw} {sh}'."
    )


# --------------------------------------------------------------------------------------------
# Undistorter
# --------------------------------------------------------------------------------------------
def _explicit_camera(e: tuple[float, ...], w: int, h: int) -> Camera:
    """Output camera from explicit relative intrinsics (PTAM convention)."""
    return Camera(w, h, e[0] * w, e[1] * h, e[2] * w - 0.5, e[3] * h - 0.5)


def _fov_undistorted_radius(r_d: float, omega: float) -> float:
    """Undistorted radius of distorted radius ``r_d`` (FOV model, omega > 0)."""
    if r_d * omega >= math.pi / 2:
        raise CalibrationError(
            f"FOV omega={omega} is too large for radius {r_d:.4f}: the image edge lies beyond 90 deg"
        )
    return math.tan(r_d * omega) / (2.0 * math.tan(omega / 2.0))


def _fov_output_camera(
    inp: Camera, omega: float, mode: OutputMode, out_w: int, out_h: int
) -> Camera:
    """Output intrinsics of the FOV model (facts sheet 2.1)."""
    if not isinstance(mode, str):
        return _explicit_camera(mode, out_w, out_h)
    if omega == 0.0:
        return scale_camera(inp, out_w, out_h)
    if mode == "none":
        raise CalibrationError(
            f"output mode 'none' needs omega = 0 (a pinhole input); with omega={omega} use "
            "'crop', 'full' or explicit 'e1 e2 e3 e4 0'"
        )
    w_in, h_in = inp.size
    fx, fy, cx, cy = inp.fx, inp.fy, inp.cx, inp.cy
    L, R = cx / fx, (w_in - 1 - cx) / fx
    T, B = cy / fy, (h_in - 1 - cy) / fy
    und = lambda r: _fov_undistorted_radius(r, omega)  # noqa: E731
    if mode == "crop":
        Lu, Ru, Tu, Bu = und(L), und(R), und(T), und(B)
        ofx = fx * (L + R) / (Lu + Ru) * (out_w / w_in)
        ofy = fy * (T + B) / (Tu + Bu) * (out_h / h_in)
        return Camera(out_w, out_h, ofx, ofy, ofx * Lu, ofy * Tu)
    # full
    tl, tr = math.hypot(L, T), math.hypot(R, T)
    bl, br = math.hypot(L, B), math.hypot(R, B)
    tlu, tru, blu, bru = und(tl), und(tr), und(bl), und(br)
    hor = max(br, tr) + max(bl, tl)
    vert = max(tr, tl) + max(bl, br)
    hor_u = max(bru, tru) + max(blu, tlu)
    vert_u = max(tru, tlu) + max(blu, bru)
    ofx = fx * hor / hor_u * (out_w / w_in)
    ofy = fy * vert / vert_u * (out_h / h_in)
    ocy = max(tlu / tl, tru / tr) * ofy * cy / fy
    ocx = max(blu / bl, tlu / tl) * ofx * cx / fx
    return Camera(out_w, out_h, ofx, ofy, ocx, ocy)


def _fov_maps(inp: Camera, omega: float, out: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Source coordinates (float64) in the input image of every output pixel, FOV model."""
    x, y = np.meshgrid(np.arange(out.width, dtype=np.float64), np.arange(out.height, dtype=np.float64))
    xu = (x - out.cx) / out.fx
    yu = (y - out.cy) / out.fy
    if omega == 0.0:
        fac = np.ones_like(xu)
    else:
        r = np.hypot(xu, yu)
        d2t = 2.0 * math.tan(omega / 2.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            fac = np.where(r > 0.0, np.arctan(r * d2t) / (omega * r), 1.0)
    return inp.fx * fac * xu + inp.cx, inp.fy * fac * yu + inp.cy


def _radtan_output_camera(
    inp: Camera, dist: np.ndarray, mode: OutputMode, out_w: int, out_h: int
) -> Camera:
    if not isinstance(mode, str):
        return _explicit_camera(mode, out_w, out_h)
    if mode == "none":
        return scale_camera(inp, out_w, out_h)
    alpha = 0.0 if mode == "crop" else 1.0
    new_k, _ = cv2.getOptimalNewCameraMatrix(
        inp.K, dist, inp.size, alpha, (out_w, out_h), centerPrincipalPoint=False
    )
    return Camera(out_w, out_h, float(new_k[0, 0]), float(new_k[1, 1]), float(new_k[0, 2]), float(new_k[1, 2]))


class Undistorter:
    """Maps raw camera images to the ideal pinhole :attr:`camera` the system runs on.

    Built once from a calibration (see :func:`load_calibration`, :func:`preset`); the remap tables
    are computed in the constructor. Output pixels whose source lies outside the open interval
    ``(0, w_in-1) x (0, h_in-1)`` are 0.

    Attributes: ``input_size`` ``(w, h)``, ``input_camera`` (the distorted input's intrinsics in
    pixels), ``distortion`` (``(omega,)`` for FOV, ``(k1, k2, p1, p2, k3)`` for radtan, ``()`` for
    pinhole), ``mode``, ``camera`` (output), ``model`` (``"fov"``, ``"pinhole"`` or ``"radtan"``),
    ``is_identity``, ``source`` (file or preset name, for messages), ``map_x``/``map_y`` (float32
    source coordinates per output pixel, ``None`` for the identity).
    """

    def __init__(
        self,
        model: str,
        input_camera: Camera,
        distortion: tuple[float, ...],
        mode: OutputMode,
        output_size: tuple[int, int],
        source: str = "<calibration>",
    ) -> None:
        if isinstance(mode, str) and mode not in MODES:
            raise CalibrationError(f"{source}: unknown output mode {mode!r} (use one of {MODES})")
        self.model = model
        self.input_camera = input_camera
        self.input_size = input_camera.size
        self.distortion = tuple(float(d) for d in distortion)
        self.mode = mode
        self.source = source
        out_w, out_h = output_size
        # huge sizes before the maps are allocated; tiny ones where the size is used
        # (fit_pyramid: a camera file may well describe a small sensor)
        check_side_limits(*self.input_size, f"{source}: the input size", low=1)
        check_side_limits(out_w, out_h, f"{source}: the output size", low=1)
        self.resize: str | None = None      #: how fit_pyramid made the size divisible, or None
        self._post: tuple | None = None      #: ("crop", x0, y0, w, h) or ("scale", w, h)
        if model in ("fov", "pinhole"):
            omega = self.distortion[0] if self.distortion else 0.0
            self.camera = _fov_output_camera(input_camera, omega, mode, out_w, out_h)
            self.is_identity = omega == 0.0 and self.camera == input_camera
            maps = None if self.is_identity else _fov_maps(input_camera, omega, self.camera)
        elif model == "radtan":
            if len(self.distortion) != 5:
                raise CalibrationError(f"{source}: radtan needs (k1, k2, p1, p2, k3)")
            dist = np.array(self.distortion, dtype=np.float64)
            self.camera = _radtan_output_camera(input_camera, dist, mode, out_w, out_h)
            self.is_identity = not dist.any() and self.camera == input_camera
            maps = None
            if not self.is_identity:
                maps = cv2.initUndistortRectifyMap(
                    input_camera.K, dist, None, self.camera.K, self.camera.size, cv2.CV_32FC1
                )
        else:
            raise CalibrationError(f"{source}: unknown camera model {model!r}")
        self.map_x: np.ndarray | None = None
        self.map_y: np.ndarray | None = None
        if maps is not None:
            self.map_x, self.map_y = self._mark_invalid(*maps)
        self.undistorted_camera = self.camera  #: the output camera before fit_pyramid

    def fit_pyramid(self, resize: str = "crop", levels: int = C.PYRAMID_LEVELS) -> "Undistorter":
        """Make the output size one the pyramid divides (a multiple of 2^(levels-1)), nearest to
        the undistorted size, adjusting the camera; returns self. ``crop``: the central window
        of the largest such size inside the image (the principal point moves by the crop's
        offset; focal lengths stay); ``scale``: the image resampled to the nearest such size
        (INTER_AREA for grey images, nearest neighbour for depth; intrinsics scaled as in
        :func:`scale_camera`). A size that is already divisible is left as it is, bit for bit.
        Calling it again starts from the undistorted size."""
        if resize not in RESIZE_MODES:
            raise InputError(f"resize must be one of {', '.join(RESIZE_MODES)}, got {resize!r}")
        cam = self.undistorted_camera
        self.camera, self._post, self.resize = cam, None, None
        check_side_limits(cam.width, cam.height, f"{self.source}: the output size")
        w2, h2 = pyramid_size(cam.width, cam.height, resize, levels)
        if (w2, h2) == cam.size:
            return self
        check_side_limits(w2, h2, f"{self.source}: the output size {cam.width}x{cam.height} "
                                  f"{'cropped' if resize == 'crop' else 'scaled'} to {w2}x{h2}")
        if resize == "crop":
            x0, y0 = (cam.width - w2) // 2, (cam.height - h2) // 2
            self.camera = Camera(w2, h2, cam.fx, cam.fy, cam.cx - x0, cam.cy - y0)
            self._post = ("crop", x0, y0, w2, h2)
        else:
            self.camera = scale_camera(cam, w2, h2)
            self._post = ("scale", w2, h2)
        self.resize = resize
        return self

    def _apply_post(self, image: np.ndarray, interpolation: int) -> np.ndarray:
        if self._post is None:
            return image
        if self._post[0] == "crop":
            _, x0, y0, w, h = self._post
            return np.ascontiguousarray(image[y0:y0 + h, x0:x0 + w])
        _, w, h = self._post
        return cv2.resize(image, (w, h), interpolation=interpolation)

    def _mark_invalid(self, mx: np.ndarray, my: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w_in, h_in = self.input_size
        mx = np.asarray(mx, np.float64)
        my = np.asarray(my, np.float64)
        valid = (mx > 0) & (mx < w_in - 1) & (my > 0) & (my < h_in - 1)
        mx = np.where(valid, mx, _INVALID).astype(np.float32)
        my = np.where(valid, my, _INVALID).astype(np.float32)
        return mx, my

    def _check(self, image: np.ndarray, name: str) -> None:
        if image.ndim not in (2, 3):
            raise InputError(f"{name}: expected a grey or colour image, got shape {image.shape}")
        h, w = image.shape[:2]
        if (w, h) != self.input_size:
            W, H = self.input_size
            raise InputError(
                f"{name}: image size {w}x{h} differs from the calibration input size {W}x{H} "
                f"(line 2 of {self.source})"
            )

    def __call__(self, image: np.ndarray, name: str = "image") -> np.ndarray:
        """Undistort a grey or colour image (bilinear; dtype kept, normally uint8).

        The identity returns ``image`` itself, unchanged.
        """
        self._check(image, name)
        if self.is_identity:
            return self._apply_post(image, cv2.INTER_AREA)
        return self._apply_post(cv2.remap(image, self.map_x, self.map_y, cv2.INTER_LINEAR,
                                          borderMode=cv2.BORDER_CONSTANT, borderValue=0),
                                cv2.INTER_AREA)

    def undistort_depth(self, depth: np.ndarray, name: str = "depth image") -> np.ndarray:
        """Undistort a depth image with nearest-neighbour lookup (never mixes depths; invalid = 0)."""
        self._check(depth, name)
        if self.is_identity:
            return self._apply_post(depth, cv2.INTER_NEAREST)
        return self._apply_post(cv2.remap(depth, self.map_x, self.map_y, cv2.INTER_NEAREST,
                                          borderMode=cv2.BORDER_CONSTANT, borderValue=0),
                                cv2.INTER_NEAREST)

    def __repr__(self) -> str:
        return (
            f"Undistorter(model={self.model!r}, source={self.source!r}, input_size={self.input_size}, "
            f"mode={self.mode!r}, camera={self.camera}, is_identity={self.is_identity})"
        )


# --------------------------------------------------------------------------------------------
# Calibration files
# --------------------------------------------------------------------------------------------
@dataclass
class _Line:
    number: int
    text: str

    @property
    def tokens(self) -> list[str]:
        return self.text.split()


_LINE_WHAT = (
    "the camera intrinsics",
    "'width height' of the input images",
    "the output mode ('crop', 'full', 'none' or 'e1 e2 e3 e4 0')",
    "'width height' of the output images",
)
_FOV_REL_FIELDS = ("fx/w", "fy/h", "cx/w", "cy/h", "omega")
_RADTAN_FIELDS = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
_DSO_MODELS = {"radtan": "RadTan", "fov": "FOV", "pinhole": "Pinhole"}


def _content_lines(path: Path) -> list[_Line]:
    if not path.is_file():
        raise CalibrationError(f"calibration file {path} does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationError(f"calibration file {path} cannot be read: {e}") from e
    lines = []
    for number, raw in enumerate(text.splitlines(), start=1):
        content = raw.split("#", 1)[0].strip()
        if content:
            lines.append(_Line(number, content))
    return lines


def _floats(path: Path, line: _Line, tokens: list[str], names: tuple[str, ...]) -> list[float]:
    values = []
    for tok, name in zip(tokens, names):
        try:
            v = float(tok)
        except ValueError:
            raise CalibrationError(
                f"{path} line {line.number}: field {name} is not a number: {tok!r}"
            ) from None
        if not math.isfinite(v):
            raise CalibrationError(f"{path} line {line.number}: field {name} is not finite: {tok!r}")
        values.append(v)
    return values


def _size(path: Path, line: _Line) -> tuple[int, int]:
    toks = line.tokens
    try:
        if len(toks) != 2:
            raise ValueError
        w, h = int(toks[0]), int(toks[1])
    except ValueError:
        raise CalibrationError(
            f"{path} line {line.number}: expected 'width height', got {line.text!r}"
        ) from None
    if w <= 0 or h <= 0:
        raise CalibrationError(
            f"{path} line {line.number}: width and height must be positive, got {line.text!r}"
        )
    return w, h


def _mode(path: Path, line: _Line) -> OutputMode:
    toks = line.tokens
    if len(toks) == 1 and toks[0].lower() in MODES:
        return toks[0].lower()
    if len(toks) in (4, 5):
        try:
            vals = [float(t) for t in toks]
        except ValueError:
            vals = None
        if vals is not None:
            if not all(math.isfinite(v) for v in vals) or vals[0] <= 0 or vals[1] <= 0:
                raise CalibrationError(
                    f"{path} line {line.number}: explicit output intrinsics 'e1 e2 e3 e4 0' need "
                    f"finite values and positive e1, e2, got {line.text!r}"
                )
            if len(vals) == 5 and vals[4] != 0.0:
                raise CalibrationError(
                    f"{path} line {line.number}: the 5th explicit output value (omega) must be 0, "
                    f"got {toks[4]!r}"
                )
            return (vals[0], vals[1], vals[2], vals[3])
    raise CalibrationError(
        f"{path} line {line.number}: expected output mode 'crop', 'full', 'none' or "
        f"'e1 e2 e3 e4 0', got {line.text!r}"
    )


def _relative(token: str, size: int, offset: float = 0.0) -> float:
    """``token * size - offset`` computed exactly from the decimal text and rounded once.

    A single rounding makes :func:`write_calibration` round trips exact.
    """
    try:
        value = Fraction(token)
    except ValueError:
        value = Fraction(float(token))
    return float(value * size - Fraction(offset))


def _check_focals(path: Path, line: _Line, names: tuple[str, ...], vals: list[float]) -> None:
    for name, v in zip(names[:2], vals[:2]):
        if v <= 0:
            raise CalibrationError(f"{path} line {line.number}: {name} must be positive, got {v}")


def _check_omega(path: Path, line: _Line, omega: float) -> None:
    if not 0.0 <= omega < math.pi:
        raise CalibrationError(
            f"{path} line {line.number}: FOV omega must be in [0, pi) radians, got {omega}"
        )


def _intrinsics(
    path: Path, line: _Line, size: tuple[int, int]
) -> tuple[str, Camera, tuple[float, ...]]:
    """Parse line 1: returns (model, input camera in pixels, distortion)."""
    toks = line.tokens
    w, h = size
    try:
        float(toks[0])
        dso_name = None
    except ValueError:
        dso_name = toks[0].lower()
    if dso_name is not None:
        if dso_name not in _DSO_MODELS:
            raise CalibrationError(
                f"{path} line {line.number}: camera model {toks[0]!r} is not supported; use "
                f"{', '.join(_DSO_MODELS.values())} (DSO) or LSD-SLAM's 5 (FOV) / 8 or 9 (OpenCV) numbers"
            )
        return _dso_intrinsics(path, line, dso_name, toks[1:], size)
    n = len(toks)
    if n == 5:
        v = _floats(path, line, toks, _FOV_REL_FIELDS)
        _check_focals(path, line, _FOV_REL_FIELDS, v)
        _check_omega(path, line, v[4])
        fx, fy = _relative(toks[0], w), _relative(toks[1], h)
        cx, cy = _relative(toks[2], w, 0.5), _relative(toks[3], h, 0.5)
        cam = Camera(w, h, fx, fy, cx, cy)
        return ("pinhole" if v[4] == 0.0 else "fov"), cam, (v[4],)
    if n in (8, 9):
        v = _floats(path, line, toks, _RADTAN_FIELDS)
        _check_focals(path, line, _RADTAN_FIELDS, v)
        fx, fy, cx, cy = v[:4]
        if cx < 1:  # relative intrinsics (LSD-SLAM's OpenCV rule: multiply only)
            fx, fy = _relative(toks[0], w), _relative(toks[1], h)
            cx, cy = _relative(toks[2], w), _relative(toks[3], h)
        dist = tuple(v[4:]) + ((0.0,) if n == 8 else ())
        return "radtan", Camera(w, h, fx, fy, cx, cy), dist
    raise CalibrationError(
        f"{path} line {line.number}: expected 5 numbers 'fx/w fy/h cx/w cy/h omega' (FOV), "
        f"8 'fx fy cx cy k1 k2 p1 p2' or 9 '... k3' (OpenCV), or a DSO model name; "
        f"got {n} fields: {line.text!r}"
    )


def _dso_intrinsics(
    path: Path, line: _Line, model: str, toks: list[str], size: tuple[int, int]
) -> tuple[str, Camera, tuple[float, ...]]:
    name = _DSO_MODELS[model]
    if model == "radtan":
        names, counts = _RADTAN_FIELDS, (8, 9)
        form = "RadTan fx fy cx cy k1 k2 p1 p2 [k3]"
    elif model == "fov":
        names, counts = ("fx", "fy", "cx", "cy", "omega"), (5,)
        form = "FOV fx fy cx cy omega"
    else:
        names, counts = ("fx", "fy", "cx", "cy", "0"), (4, 5)
        form = "Pinhole fx fy cx cy 0"
    if len(toks) not in counts:
        raise CalibrationError(
            f"{path} line {line.number}: expected '{form}', got {len(toks)} numbers after {name!r}"
        )
    v = _floats(path, line, toks, names)
    _check_focals(path, line, names, v)
    w, h = size
    fx, fy, cx, cy = v[:4]
    if cx < 1 and cy < 1:  # relative (DSO / PTAM rule)
        fx, fy = _relative(toks[0], w), _relative(toks[1], h)
        cx, cy = _relative(toks[2], w, 0.5), _relative(toks[3], h, 0.5)
    cam = Camera(w, h, fx, fy, cx, cy)
    if model == "radtan":
        return "radtan", cam, tuple(v[4:]) + ((0.0,) if len(v) == 8 else ())
    if model == "fov":
        _check_omega(path, line, v[4])
        return ("pinhole" if v[4] == 0.0 else "fov"), cam, (v[4],)
    if len(v) == 5 and v[4] != 0.0:
        raise CalibrationError(
            f"{path} line {line.number}: the 5th Pinhole value must be 0, got {toks[4]!r}"
        )
    return "pinhole", cam, (0.0,)


def load_calibration(path: str | os.PathLike) -> Undistorter:
    """Read a ``camera.txt`` (LSD-SLAM or DSO format, see the module docstring)."""
    path = Path(path)
    lines = _content_lines(path)
    if len(lines) < 4:
        nxt = lines[-1].number + 1 if lines else 1
        raise CalibrationError(
            f"{path} line {nxt}: missing {_LINE_WHAT[len(lines)]} (the file has {len(lines)} of the "
            "4 lines: intrinsics, input size, output mode, output size)"
        )
    if len(lines) > 4:
        raise CalibrationError(
            f"{path} line {lines[4].number}: unexpected extra line {lines[4].text!r} "
            "(a calibration has exactly 4 lines)"
        )
    in_size = _size(path, lines[1])
    model, cam, dist = _intrinsics(path, lines[0], in_size)
    mode = _mode(path, lines[2])
    out_size = _size(path, lines[3])
    try:
        return Undistorter(model, cam, dist, mode, out_size, source=str(path))
    except CalibrationError as e:  # output intrinsics impossible for this mode (line 3)
        raise CalibrationError(f"{path} line {lines[2].number}: {e}") from None


# --------------------------------------------------------------------------------------------
# Presets and writing
# --------------------------------------------------------------------------------------------
#: TUM RGB-D colour cameras (Freiburg 1-3): fx fy cx cy (pixels) and k1 k2 p1 p2 k3, 640x480.
TUM_PRESETS: dict[str, tuple[tuple[float, float, float, float], tuple[float, ...]]] = {
    "tum1": ((517.3, 516.5, 318.6, 255.3), (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "tum2": ((520.9, 521.0, 325.1, 249.7), (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "tum3": ((535.4, 539.2, 320.1, 247.6), (0.0, 0.0, 0.0, 0.0, 0.0)),
}


def preset(name: str) -> Undistorter:
    """Built-in calibration: ``tum1``, ``tum2``, ``tum3`` (640x480, mode ``none``: K kept)."""
    key = name.lower()
    if key not in TUM_PRESETS:
        raise CalibrationError(
            f"unknown camera preset {name!r}; valid presets: {', '.join(TUM_PRESETS)}"
        )
    (fx, fy, cx, cy), dist = TUM_PRESETS[key]
    cam = Camera(640, 480, fx, fy, cx, cy)
    return Undistorter("radtan", cam, dist, "none", (640, 480), source=f"preset {key}")


def _relative_text(value: float, size: int, offset: float) -> str:
    """Decimal text ``q`` with ``float(Fraction(q) * size - offset) == value`` (the reader's rule).

    Tries the shortest float text first, then more significant digits until the round trip is exact.
    """
    exact = (Fraction(value) + Fraction(offset)) / size
    q = repr(float(exact))
    for digits in range(20, 80, 10):
        if float(Fraction(q) * size - Fraction(offset)) == value:
            return q
        with localcontext() as ctx:
            ctx.prec = digits
            q = str(Decimal(exact.numerator) / Decimal(exact.denominator))
    return q


def write_calibration(path: str | os.PathLike, camera: Camera, comment: str | None = None) -> None:
    """Write ``camera`` as a pre-rectified pinhole calibration (LSD-SLAM FOV format, ``none``).

    :func:`load_calibration` reads it back as an identity undistorter with exactly ``camera``.
    ``comment`` (optional) is appended as ``#`` lines after the four calibration lines, where the
    original LSD-SLAM reader (which reads only the first four lines) also accepts it. Atomic.
    """
    w, h = camera.width, camera.height
    rel = (
        _relative_text(camera.fx, w, 0.0),
        _relative_text(camera.fy, h, 0.0),
        _relative_text(camera.cx, w, 0.5),
        _relative_text(camera.cy, h, 0.5),
    )
    text = f"{' '.join(rel)} 0\n{w} {h}\nnone\n{w} {h}\n"
    if comment:
        text += "".join(f"# {c}\n" for c in comment.splitlines())
    write_text(path, text)
