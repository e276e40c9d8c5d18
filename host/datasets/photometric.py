"""Photometric calibration of the TUM monoVO dataset (``pcalib.txt``, ``vignette.png``), DSO's way.

A raw pixel value ``r`` (0..255) is what the camera's response ``G`` made of the irradiance that
reached the pixel, ``r = G(V(x) * E)``, where ``V`` is the lens vignette (attenuation per pixel)
and ``E`` the scene irradiance. Undoing both gives brightness constancy across the image::

    I(x) = G^-1(r(x)) / V(x)

as DSO's ``PhotometricUndistorter`` does (DSO is GPL; the conventions are restated here):

* ``pcalib.txt`` holds the inverse response ``G^-1`` as 256 numbers (one per raw value 0..255,
  DSO reads them from the first line; we accept them spread over several lines). They must be
  strictly increasing. Like DSO they are rescaled to 0..255: ``255 (g - g[0]) / (g[255] - g[0])``.
* ``vignette.png`` holds ``V`` at the raw image size, 16-bit or 8-bit, and is divided by its
  maximum (so ``V <= 1``, 1 where the lens does not attenuate).

Beyond DSO: DSO keeps ``I`` as floats without a bound, so ``I`` may exceed 255 where ``V < 1``.
The system's image pyramid is 8-bit (it rounds and clips to 0..255), so the reader clips here,
where it is visible: ``I`` is clipped to [0, 255]. Pixels with ``V = 0`` (no light reaches them)
give 0. The result is float32, not rounded (it is rounded once, when the pyramid is built).

The correction works on the raw (distorted) image, where ``V`` is defined, before the geometric
undistortion. Either file may be absent; then only the other one is applied.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np

from lsdflow.errors import InputError
from lsdflow.imageio import read_image

#: Number of values in a response file (8-bit images).
RESPONSE_SIZE = 256


def read_response(path: str | os.PathLike) -> np.ndarray:
    """The inverse response ``G^-1`` of ``pcalib.txt``, rescaled to 0..255 (float64, 256 values)."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"photometric calibration {path} cannot be read: {e}") from None
    values: list[float] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0]
        for tok in line.split():
            try:
                v = float(tok)
            except ValueError:
                raise InputError(
                    f"{path} line {number}: value {len(values)} of the inverse response is not a "
                    f"number: {tok!r}"
                ) from None
            if not math.isfinite(v):
                raise InputError(
                    f"{path} line {number}: value {len(values)} of the inverse response is not "
                    f"finite: {tok!r}"
                )
            values.append(v)
    if len(values) != RESPONSE_SIZE:
        raise InputError(
            f"{path}: expected {RESPONSE_SIZE} values of the inverse response G^-1(0..255), "
            f"got {len(values)}"
        )
    g = np.array(values, dtype=np.float64)
    bad = np.flatnonzero(np.diff(g) <= 0)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{path}: the inverse response must increase strictly, but value {k + 1} "
            f"({float(g[k + 1])!r}) follows value {k} ({float(g[k])!r})"
        )
    return 255.0 * (g - g[0]) / (g[-1] - g[0])


def read_vignette(path: str | os.PathLike, size: tuple[int, int]) -> np.ndarray:
    """``vignette.png`` (16- or 8-bit grey) divided by its maximum: float64 (h, w), max 1."""
    path = Path(path)
    img = read_image(path, cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if img is None:
        raise InputError(f"vignette {path} is missing or not a readable image")
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise InputError(
            f"vignette {path}: expected a single-channel 8- or 16-bit image, got "
            f"{img.dtype} with shape {img.shape}"
        )
    h, w = img.shape
    if (w, h) != tuple(size):
        raise InputError(
            f"vignette {path}: size {w}x{h} differs from the image size {size[0]}x{size[1]}"
        )
    peak = float(img.max())
    if peak <= 0:
        raise InputError(f"vignette {path} is 0 everywhere")
    return img.astype(np.float64) / peak


class PhotometricCalibration:
    """``I = G^-1(raw) / V`` clipped to 0..255 (see the module docstring); call it on a raw uint8
    grey image of the calibration's size."""

    def __init__(self, response: np.ndarray | None, vignette: np.ndarray | None,
                 source: str) -> None:
        if response is None and vignette is None:
            raise ValueError("a photometric calibration needs a response, a vignette or both")
        self.response = None if response is None else np.asarray(response, np.float64)
        self.vignette = None if vignette is None else np.asarray(vignette, np.float64)
        self.source = source
        if self.vignette is not None:
            with np.errstate(divide="ignore"):
                self._inv_v = np.where(self.vignette > 0, 1.0 / self.vignette, 0.0)

    @classmethod
    def load(cls, pcalib: str | os.PathLike | None, vignette: str | os.PathLike | None,
             size: tuple[int, int]) -> "PhotometricCalibration | None":
        """The calibration of the files that are given (None if neither is)."""
        if pcalib is None and vignette is None:
            return None
        g = None if pcalib is None else read_response(pcalib)
        v = None if vignette is None else read_vignette(vignette, size)
        names = [str(p) for p in (pcalib, vignette) if p is not None]
        return cls(g, v, " + ".join(names))

    def __call__(self, raw: np.ndarray, name: str = "image") -> np.ndarray:
        if raw.dtype != np.uint8 or raw.ndim != 2:
            raise InputError(f"{name}: photometric calibration needs an 8-bit grey image, got "
                             f"{raw.dtype} with shape {raw.shape}")
        if self.vignette is not None and raw.shape != self.vignette.shape:
            h, w = self.vignette.shape
            raise InputError(f"{name}: image size {raw.shape[1]}x{raw.shape[0]} differs from the "
                             f"vignette size {w}x{h} ({self.source})")
        e = raw.astype(np.float64) if self.response is None else self.response[raw]
        if self.vignette is not None:
            e = e * self._inv_v
        return np.clip(e, 0.0, 255.0).astype(np.float32)
