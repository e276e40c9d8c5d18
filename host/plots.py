"""Result plots drawn with OpenCV only (no matplotlib): trajectory top views and per-frame curves.

What this module is for: quick-look PNGs next to a run's results (``trajectory.png``,
``tracking_ms.png``, ...), written atomically with :func:`lsdflow.io.write_image`.

Conventions
-----------
* Images are BGR uint8, white background; ``size`` is ``(width, height)`` in pixels.
* :func:`plot_trajectories` draws metric positions with EQUAL scale on both axes (a top view is a
  map); ``plane`` names the horizontal then the vertical axis, e.g. ``'xz'``: x to the right,
  z upwards. Every trajectory gets its own colour from a fixed palette (in dict order), a filled
  circle at its first point and a small square at its last.
* :func:`plot_series` draws curves over a shared x axis with independent axis scales.
* Non-finite values (nan, inf) are left out: a polyline breaks there. Degenerate input (no data,
  a single point, a zero range) still gives a valid plot: the axis range is widened around the
  data.
* Grid lines sit at "nice" steps (1, 2 or 5 times a power of ten) and carry tick labels.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Mapping, Sequence

import cv2
import numpy as np

from lsdflow.io import write_image

DEFAULT_SIZE = (900, 700)

# Tableau-10 colours, as BGR.
PALETTE: tuple[tuple[int, int, int], ...] = (
    (180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
    (75, 86, 140), (194, 119, 227), (127, 127, 127), (34, 189, 188), (207, 190, 23),
)

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_BLACK = (0, 0, 0)
_GRID = (225, 225, 225)
_WHITE = (255, 255, 255)
_MARGIN_LEFT, _MARGIN_RIGHT, _MARGIN_TOP, _MARGIN_BOTTOM = 90, 25, 45, 65
_SUBPIXEL_BITS = 4  # cv2 drawing with fractional coordinates: shift = 4 -> 1/16 pixel


@dataclass(frozen=True)
class _Axes:
    """Maps data coordinates to pixels in the plot rectangle [left, right] x [top, bottom]."""

    x0: float
    x1: float
    y0: float
    y1: float
    left: int
    top: int
    right: int
    bottom: int

    def to_px(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u = self.left + (np.asarray(x, dtype=np.float64) - self.x0) / (self.x1 - self.x0) * (self.right - self.left)
        v = self.bottom - (np.asarray(y, dtype=np.float64) - self.y0) / (self.y1 - self.y0) * (self.bottom - self.top)
        return np.stack((u, v), axis=-1)


def _finite_range(values: Sequence[np.ndarray]) -> tuple[float, float] | None:
    finite = [v[np.isfinite(v)] for v in values]
    finite = [v for v in finite if v.size]
    if not finite:
        return None
    return float(min(v.min() for v in finite)), float(max(v.max() for v in finite))


def _padded(rng: tuple[float, float] | None, pad_frac: float = 0.05, min_half: float = 0.5) -> tuple[float, float]:
    """Widen a data range by ``pad_frac`` each side; a zero or missing range becomes +-min_half."""
    if rng is None:
        return -min_half, min_half
    lo, hi = rng
    span = hi - lo
    if span <= 1e-12 * max(1.0, abs(lo), abs(hi)):
        centre = 0.5 * (lo + hi)
        half = max(min_half, 0.05 * abs(centre))
        return centre - half, centre + half
    return lo - pad_frac * span, hi + pad_frac * span


def _nice_step(span: float, target_ticks: int) -> float:
    raw = span / max(target_ticks, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * power >= raw:
            return m * power
    return 10.0 * power


def _ticks(lo: float, hi: float, target_ticks: int) -> tuple[np.ndarray, float]:
    step = _nice_step(hi - lo, target_ticks)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return np.arange(first, last + 1) * step, step


def _tick_label(value: float, step: float) -> str:
    decimals = max(0, -int(math.floor(math.log10(step) + 1e-9)))
    text = f"{value:.{decimals}f}"
    if float(text) == 0.0:
        text = f"{0.0:.{decimals}f}"  # no "-0.0"
    return text


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.45,
          color: tuple[int, int, int] = _BLACK, thickness: int = 1, anchor: str = "left") -> None:
    """putText with horizontal anchoring ('left', 'center', 'right'); org is the baseline point."""
    (w, _), _ = cv2.getTextSize(text, _FONT, scale, thickness)
    x, y = org
    if anchor == "center":
        x -= w // 2
    elif anchor == "right":
        x -= w
    cv2.putText(img, text, (int(x), int(y)), _FONT, scale, color, thickness, cv2.LINE_AA)


def _vertical_text(img: np.ndarray, text: str, centre: tuple[int, int], scale: float = 0.5) -> None:
    """Draw text rotated by 90 degrees (reading upwards), centred on ``centre``."""
    (w, h), base = cv2.getTextSize(text, _FONT, scale, 1)
    patch = np.full((h + base + 4, w + 4, 3), 255, dtype=np.uint8)
    cv2.putText(patch, text, (2, h + 2), _FONT, scale, _BLACK, 1, cv2.LINE_AA)
    patch = cv2.rotate(patch, cv2.ROTATE_90_COUNTERCLOCKWISE)
    ph, pw = patch.shape[:2]
    x = max(0, centre[0] - pw // 2)
    y = max(0, centre[1] - ph // 2)
    x_end = min(img.shape[1], x + pw)
    y_end = min(img.shape[0], y + ph)
    img[y:y_end, x:x_end] = np.minimum(img[y:y_end, x:x_end], patch[: y_end - y, : x_end - x])


def _new_canvas(size: tuple[int, int]) -> np.ndarray:
    width, height = int(size[0]), int(size[1])
    min_w = _MARGIN_LEFT + _MARGIN_RIGHT + 50
    min_h = _MARGIN_TOP + _MARGIN_BOTTOM + 50
    if width < min_w or height < min_h:
        raise ValueError(f"plot size {size} is too small (at least {min_w}x{min_h})")
    return np.full((height, width, 3), 255, dtype=np.uint8)


def _plot_rect(img: np.ndarray) -> tuple[int, int, int, int]:
    h, w = img.shape[:2]
    return _MARGIN_LEFT, _MARGIN_TOP, w - _MARGIN_RIGHT, h - _MARGIN_BOTTOM


def _draw_frame(img: np.ndarray, ax: _Axes, title: str, xlabel: str, ylabel: str) -> None:
    """Grid, tick labels, the plot box, axis labels and the title."""
    width_px = ax.right - ax.left
    height_px = ax.bottom - ax.top
    xt, xstep = _ticks(ax.x0, ax.x1, max(2, width_px // 90))
    yt, ystep = _ticks(ax.y0, ax.y1, max(2, height_px // 60))
    for x in xt:
        u = int(round(float(ax.to_px(x, ax.y0)[0])))
        cv2.line(img, (u, ax.top), (u, ax.bottom), _GRID, 1)
        cv2.line(img, (u, ax.bottom), (u, ax.bottom + 5), _BLACK, 1)
        _text(img, _tick_label(float(x), xstep), (u, ax.bottom + 20), anchor="center")
    for y in yt:
        v = int(round(float(ax.to_px(ax.x0, y)[1])))
        cv2.line(img, (ax.left, v), (ax.right, v), _GRID, 1)
        cv2.line(img, (ax.left - 5, v), (ax.left, v), _BLACK, 1)
        _text(img, _tick_label(float(y), ystep), (ax.left - 8, v + 5), anchor="right")
    cv2.rectangle(img, (ax.left, ax.top), (ax.right, ax.bottom), _BLACK, 1)
    _text(img, xlabel, ((ax.left + ax.right) // 2, img.shape[0] - 15), scale=0.5, anchor="center")
    _vertical_text(img, ylabel, (18, (ax.top + ax.bottom) // 2))
    _text(img, title, (img.shape[1] // 2, 28), scale=0.65, anchor="center")


def _draw_legend(img: np.ndarray, ax: _Axes, names: Sequence[str]) -> None:
    """A boxed legend in the top-right corner of the plot rectangle."""
    if not names:
        return
    scale, row_h, swatch = 0.45, 20, 22
    text_w = max(cv2.getTextSize(n, _FONT, scale, 1)[0][0] for n in names)
    box_w = swatch + 18 + text_w
    box_h = row_h * len(names) + 8
    x1 = ax.right - 8
    x0 = max(ax.left + 1, x1 - box_w)
    y0 = ax.top + 8
    cv2.rectangle(img, (x0, y0), (x1, y0 + box_h), _WHITE, -1)
    cv2.rectangle(img, (x0, y0), (x1, y0 + box_h), _BLACK, 1)
    for k, name in enumerate(names):
        y = y0 + 4 + row_h * k + row_h // 2
        colour = PALETTE[k % len(PALETTE)]
        cv2.line(img, (x0 + 6, y), (x0 + 6 + swatch, y), colour, 2, cv2.LINE_AA)
        _text(img, name, (x0 + 12 + swatch, y + 5), scale=scale)


def _polyline_segments(px: np.ndarray) -> list[np.ndarray]:
    """Split (N, 2) pixel coordinates at non-finite rows; return int32 arrays in subpixel units."""
    ok = np.all(np.isfinite(px), axis=1)
    segments: list[np.ndarray] = []
    start = None
    for k in range(len(px) + 1):
        if k < len(px) and ok[k]:
            if start is None:
                start = k
        elif start is not None:
            seg = np.round(px[start:k] * (1 << _SUBPIXEL_BITS)).astype(np.int32)
            segments.append(seg)
            start = None
    return segments


def _draw_curve(img: np.ndarray, px: np.ndarray, colour: tuple[int, int, int], thickness: int = 2) -> None:
    for seg in _polyline_segments(px):
        if len(seg) == 1:
            cv2.circle(img, (int(seg[0, 0]), int(seg[0, 1])), 2 << _SUBPIXEL_BITS, colour, -1,
                       cv2.LINE_AA, _SUBPIXEL_BITS)
        else:
            cv2.polylines(img, [seg.reshape(-1, 1, 2)], False, colour, thickness, cv2.LINE_AA, _SUBPIXEL_BITS)


def _clip_to_plot(img: np.ndarray, background: np.ndarray, ax: _Axes) -> None:
    """Restore everything outside the plot rectangle from ``background`` (curves stay inside)."""
    mask = np.ones(img.shape[:2], dtype=bool)
    mask[ax.top:ax.bottom + 1, ax.left:ax.right + 1] = False
    img[mask] = background[mask]


_PLANES = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2)}


def plot_trajectories(
    path: str | os.PathLike,
    named_xyz: Mapping[str, np.ndarray],
    title: str,
    plane: str = "xz",
    size: tuple[int, int] = DEFAULT_SIZE,
) -> None:
    """Top view of one or more trajectories (equal metric scale on both axes), written as a PNG.

    ``named_xyz`` maps a legend name to positions (N, 3) in metres; ``plane`` picks the
    horizontal and vertical axes ('xz', 'xy' or 'yz').
    """
    if plane not in _PLANES:
        raise ValueError(f"plane must be one of {tuple(_PLANES)}, got {plane!r}")
    ih, iv = _PLANES[plane]
    curves: dict[str, np.ndarray] = {}
    for name, xyz in named_xyz.items():
        arr = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        curves[name] = arr[:, [ih, iv]]

    img = _new_canvas(size)
    left, top, right, bottom = _plot_rect(img)
    hx = _padded(_finite_range([c[:, 0] for c in curves.values()]))
    vy = _padded(_finite_range([c[:, 1] for c in curves.values()]))
    # Equal scale: widen the narrower range so that metres per pixel match on both axes.
    mpp = max((hx[1] - hx[0]) / (right - left), (vy[1] - vy[0]) / (bottom - top))
    cx, cy = 0.5 * (hx[0] + hx[1]), 0.5 * (vy[0] + vy[1])
    half_w, half_h = 0.5 * mpp * (right - left), 0.5 * mpp * (bottom - top)
    ax = _Axes(cx - half_w, cx + half_w, cy - half_h, cy + half_h, left, top, right, bottom)

    names = list(curves)
    _draw_frame(img, ax, title, f"{plane[0]} [m]", f"{plane[1]} [m]")
    background = img.copy()
    for k, name in enumerate(names):
        colour = PALETTE[k % len(PALETTE)]
        px = ax.to_px(curves[name][:, 0], curves[name][:, 1])
        _draw_curve(img, px, colour)
        finite = px[np.all(np.isfinite(px), axis=1)]
        if finite.size:
            s = np.round(finite[0] * (1 << _SUBPIXEL_BITS)).astype(int)
            cv2.circle(img, (int(s[0]), int(s[1])), 6 << _SUBPIXEL_BITS, colour, -1, cv2.LINE_AA, _SUBPIXEL_BITS)
            cv2.circle(img, (int(s[0]), int(s[1])), 6 << _SUBPIXEL_BITS, _BLACK, 1, cv2.LINE_AA, _SUBPIXEL_BITS)
            e = np.round(finite[-1]).astype(int)
            cv2.rectangle(img, (int(e[0]) - 4, int(e[1]) - 4), (int(e[0]) + 4, int(e[1]) + 4), colour, -1)
    _clip_to_plot(img, background, ax)
    cv2.rectangle(img, (ax.left, ax.top), (ax.right, ax.bottom), _BLACK, 1)
    _draw_legend(img, ax, names)
    write_image(path, img)


def plot_series(
    path: str | os.PathLike,
    x: np.ndarray,
    series: Mapping[str, np.ndarray],
    title: str,
    xlabel: str,
    ylabel: str,
    size: tuple[int, int] = DEFAULT_SIZE,
) -> None:
    """Curves ``y(x)`` (e.g. per-frame tracking time or error) over a shared x, written as a PNG.

    Every array in ``series`` must have the length of ``x``; non-finite values break the curve.
    """
    xs = np.asarray(x, dtype=np.float64).reshape(-1)
    ys: dict[str, np.ndarray] = {}
    for name, y in series.items():
        arr = np.asarray(y, dtype=np.float64).reshape(-1)
        if arr.size != xs.size:
            raise ValueError(f"series {name!r} has {arr.size} values but x has {xs.size}")
        ys[name] = arr

    img = _new_canvas(size)
    left, top, right, bottom = _plot_rect(img)
    x_used = [xs[np.isfinite(y)] for y in ys.values()] or [xs]
    hx = _padded(_finite_range(x_used), pad_frac=0.02)
    vy = _padded(_finite_range([y[np.isfinite(xs)] for y in ys.values()]), pad_frac=0.08)
    ax = _Axes(hx[0], hx[1], vy[0], vy[1], left, top, right, bottom)

    names = list(ys)
    _draw_frame(img, ax, title, xlabel, ylabel)
    background = img.copy()
    for k, name in enumerate(names):
        _draw_curve(img, ax.to_px(xs, ys[name]), PALETTE[k % len(PALETTE)])
    _clip_to_plot(img, background, ax)
    cv2.rectangle(img, (ax.left, ax.top), (ax.right, ax.bottom), _BLACK, 1)
    _draw_legend(img, ax, names)
    write_image(path, img)
