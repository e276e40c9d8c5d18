"""Result plots, drawn with matplotlib (Agg, no display): trajectory top views, per-frame timing
curves and keyframe inverse-depth maps.

What this module is for: PNGs next to a run's results (``trajectory.png``, ``tracking_ms.png``,
``mapping_ms.png``, ``keyframes/<id>_idepth.png``), written atomically with
:func:`lsdflow.io.write_image` (the figure is rendered into an array first).

Conventions
-----------
* ``size`` is ``(width, height)`` in pixels; the PNG has exactly that size.
* :func:`plot_trajectories` draws positions with EQUAL scale on both axes (a top view is a map);
  ``plane`` names the horizontal then the vertical axis, e.g. ``'xz'``: x to the right, z upwards.
  Every trajectory gets its own colour (in dict order); its first pose is marked with a circle
  and its last with a square, and the legend says so.
* :func:`plot_series` draws curves over a shared x axis; the legend names every curve and, for
  each, its median; axis labels carry the units.
* :func:`plot_inverse_depth` shows a keyframe's inverse depth over its grey image with a colour
  bar: in 1/m for a metric map, in the map's own (arbitrary, monocular) units otherwise; pixels
  without an estimate show the grey image, and the caption says so.
* Image plots (:func:`plot_inverse_depth`, :func:`plot_scan_heatmap`) draw the map pixel for
  pixel: one map pixel is one PNG pixel (no resampling, nothing blurred or dropped), coloured
  here through the colour map's own table, so each pixel has the colour the bar gives its
  value. The default figure leaves room for the bar and the text; a ``size`` too small for the
  map is refused (ValueError), not shrunk.
* Non-finite values (nan, inf) are left out: a curve breaks there. Degenerate input (no data, a
  single point, a zero range) still gives a valid plot.
* Only :class:`matplotlib.figure.Figure` with its own Agg canvas is used, never pyplot: no GUI
  backend whatever the user's ``MPLBACKEND`` or matplotlibrc says, no global figure state, and
  the user's backend is left alone.

Cost, measured on the project's 2-core machine: a 640x480 keyframe's plot is about 150 ms of
CPU, most of it matplotlib's text (title, caption, colour-bar ticks) and the PNG encoding; the
first plot of a process also pays for importing matplotlib (0.7 to 2 s).
"""
from __future__ import annotations

import os
from typing import Mapping

import numpy as np

from lsdflow.io import write_image

#: default figure size (width, height) in pixels
DEFAULT_SIZE = (900, 700)
_DPI = 100

_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def _figure(size: tuple[int, int]):
    """A bare Agg figure of exactly ``size`` pixels: :class:`matplotlib.figure.Figure` with its
    own :class:`FigureCanvasAgg`, never pyplot (no global figure state, no GUI backend, whatever
    the user's ``MPLBACKEND`` or matplotlibrc says)."""
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    w, h = size
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _finish_axes(fig, ax, path, xlabel: str, ylabel: str, title: str, legend: bool) -> None:
    """The line plots' common end: labels, title, a light grid, the legend, layout, the PNG."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if legend:
        ax.legend(loc="best", fontsize=9, framealpha=0.85)
    fig.tight_layout()
    _save(fig, path)


def _save(fig, path: str | os.PathLike, panels=()) -> None:
    """Render ``fig`` and write it as a BGR PNG of exactly the figure's pixel size, with each
    panel ``(rgb, left, top)`` of :func:`_image_panel` copied in pixel for pixel."""
    import cv2

    fig.canvas.draw()
    bgr = cv2.cvtColor(np.asarray(fig.canvas.buffer_rgba()), cv2.COLOR_RGBA2BGR)
    for rgb, left, top in panels:
        h, w = rgb.shape[:2]
        bgr[top:top + h, left:left + w] = rgb[:, :, ::-1]
    write_image(path, bgr)


def _image_panel(fig, rgb: np.ndarray, left: int, top: int):
    """Reserve the place of ``rgb`` (h, w, 3 uint8) on ``fig``, its top-left corner ``left``
    pixels from the figure's left and ``top`` from its top; :func:`_save` copies it in pixel
    for pixel (one image pixel is one PNG pixel: no resampling, no interpolation, nothing
    blurred or dropped, and none of matplotlib's image pipeline to pay for). Returns the panel
    for :func:`_save` and its rectangle in figure fractions (left, bottom, width, height), e.g.
    to size a colour bar."""
    h, w = rgb.shape[:2]
    fw, fh = fig.canvas.get_width_height()
    if left < 0 or top < 0 or left + w > fw or top + h > fh:
        raise ValueError(f"a {w}x{h} image does not fit a {fw}x{fh} figure at ({left}, {top})")
    return (rgb, left, top), (left / fw, (fh - top - h) / fh, w / fw, h / fh)


def _colour_bar(fig, rect, cmap, norm, label: str) -> None:
    """A vertical colour bar for ``cmap``/``norm`` beside an image panel (``rect`` from
    :func:`_image_panel`), 18 pixels wide and as tall as the image, 16 pixels to its right."""
    from matplotlib.cm import ScalarMappable

    fw, _ = fig.canvas.get_width_height()
    x0, y0, w, h = rect
    cax = fig.add_axes((x0 + w + 16 / fw, y0, 18 / fw, h))
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax)
    bar.set_label(label)


def _colours(x: np.ndarray, cmap) -> np.ndarray:
    """RGB uint8 of ``cmap`` at ``x`` (normalised values; NaN allowed, its colour is unused),
    through the colour map's own 256-entry table and with its own rule (entry ``floor(x * N)``,
    clipped to the ends), so the pixels match what ``cmap(x, bytes=True)`` and the colour bar
    show."""
    n = cmap.N
    lut = cmap(np.arange(n), bytes=True)[:, :3]
    idx = np.nan_to_num(np.asarray(x, np.float64) * n, nan=0.0, posinf=n - 1, neginf=0.0)
    return lut[np.clip(idx, 0, n - 1).astype(np.intp)]


def _grey(image: np.ndarray) -> np.ndarray:
    """A grey image (0..255, any dtype) as uint8, rounded and clipped."""
    image = np.asarray(image)
    if image.dtype == np.uint8:
        return image
    return np.clip(np.rint(np.nan_to_num(image.astype(np.float32))), 0, 255).astype(np.uint8)


def _panel_layout(w: int, h: int, size: tuple[int, int] | None, below: int):
    """Figure size and the image's top-left corner for an image panel with a title above,
    ``below`` pixels of caption under it and a colour bar to its right."""
    if size is None:
        size = (max(480, w + 200), max(300, h + 70 + below))
    fw, fh = size
    left = 10
    top = max(30, (fh - h - below) // 2 + 15)  # centred when the figure is taller than needed
    return size, left, top


def plot_trajectories(
    path: str | os.PathLike,
    named_xyz: Mapping[str, np.ndarray],
    title: str,
    plane: str = "xz",
    size: tuple[int, int] = DEFAULT_SIZE,
    unit: str = "m",
) -> None:
    """Top view of one or more trajectories (equal scale on both axes), written as a PNG.

    ``named_xyz`` maps a legend name to positions (N, 3) in ``unit`` (metres, or "map units"
    for a monocular map without an alignment); ``plane`` picks the horizontal and vertical axes
    ('xz', 'xy' or 'yz').
    """
    if plane not in _PLANES:
        raise ValueError(f"plane must be one of {tuple(_PLANES)}, got {plane!r}")
    ih, iv = _PLANES[plane]
    fig = _figure(size)
    ax = fig.add_subplot(1, 1, 1)
    any_point = False
    for k, (name, xyz) in enumerate(named_xyz.items()):
        arr = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)[:, [ih, iv]]
        colour = f"C{k % 10}"
        ax.plot(arr[:, 0], arr[:, 1], "-", color=colour, lw=1.6, label=name)
        finite = arr[np.all(np.isfinite(arr), axis=1)]
        if len(finite):
            any_point = True
            ax.plot(*finite[0], "o", color=colour, ms=9, mec="black", mew=0.8)
            ax.plot(*finite[-1], "s", color=colour, ms=8, mec="black", mew=0.8)
    # marker meanings, once, in the legend
    ax.plot([], [], "o", color="white", mec="black", ms=9, label="start (first frame)")
    ax.plot([], [], "s", color="white", mec="black", ms=8, label="end (last frame)")
    ax.set_aspect("equal", adjustable="datalim")
    if not any_point:
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
    _finish_axes(fig, ax, path, f"{plane[0]} [{unit}]", f"{plane[1]} [{unit}]", title,
                 legend=True)


def plot_series(
    path: str | os.PathLike,
    x: np.ndarray,
    series: Mapping[str, np.ndarray],
    title: str,
    xlabel: str,
    ylabel: str,
    size: tuple[int, int] = DEFAULT_SIZE,
) -> None:
    """Curves ``y(x)`` (e.g. per-frame tracking time) over a shared x, written as a PNG.

    Every array in ``series`` must have the length of ``x``; non-finite values break the curve.
    The legend gives each curve's name and median.
    """
    xs = np.asarray(x, dtype=np.float64).reshape(-1)
    ys: dict[str, np.ndarray] = {}
    for name, y in series.items():
        arr = np.asarray(y, dtype=np.float64).reshape(-1)
        if arr.size != xs.size:
            raise ValueError(f"series {name!r} has {arr.size} values but x has {xs.size}")
        ys[name] = arr
    fig = _figure(size)
    ax = fig.add_subplot(1, 1, 1)
    unit = ylabel.split("[")[-1].rstrip("]") if "[" in ylabel else ylabel
    for k, (name, y) in enumerate(ys.items()):
        ok = np.isfinite(y) & np.isfinite(xs)
        med = f", median {np.median(y[ok]):.3g} {unit}" if ok.any() else ", no values"
        ax.plot(xs, y, "-", color=f"C{k % 10}", lw=1.4, marker="." if xs.size < 60 else None,
                label=f"{name}{med}")
    _finish_axes(fig, ax, path, xlabel, ylabel, title, legend=bool(ys))


def plot_inverse_depth(
    path: str | os.PathLike,
    idepth: np.ndarray,
    image: np.ndarray,
    metric: bool,
    title: str,
    size: tuple[int, int] | None = None,
) -> None:
    """A keyframe's inverse depth (NaN = no estimate) over its grey image, with a colour bar.

    ``metric``: the map is in metres (ground-truth poses, dataset depth), the bar in 1/m;
    otherwise in the map's own units (monocular: the first keyframe fixes an arbitrary scale).
    The colour range is the 2nd..98th percentile of the estimates; pixels without an estimate
    show the grey image. The map is drawn pixel for pixel (no resampling), the colours composed
    here with the colour map's own table.
    """
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    idepth = np.asarray(idepth, np.float64)
    h, w = idepth.shape
    size, left, top = _panel_layout(w, h, size, 40)
    fig = _figure(size)
    grey = _grey(image)
    if grey.shape != (h, w):
        raise ValueError(f"image is {grey.shape[1]}x{grey.shape[0]}, inverse depth {w}x{h}")
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    panel, rect = _image_panel(fig, rgb, left, top)  # filled in below, copied in by _save
    has = np.isfinite(idepth)
    n = int(np.count_nonzero(has))
    if n:
        lo, hi = np.percentile(idepth[has], [2, 98])
        if not hi > lo:
            lo, hi = lo - 0.5, hi + 0.5
        cmap, norm = colormaps["jet"], Normalize(vmin=lo, vmax=hi)
        np.copyto(rgb, _colours((idepth - lo) / (hi - lo), cmap), where=has[:, :, None])
        _colour_bar(fig, rect, cmap, norm, "inverse depth [1/m]" if metric else
                    "inverse depth [relative units, monocular scale]")
    fw, fh = size
    fig.text(left / fw, 1 - (top - 8) / fh, title, fontsize=10, va="bottom")
    fig.text(left / fw, (fh - top - h - 12) / fh,
             f"{100 * n / idepth.size:.0f} % of pixels estimated (colour); grey: no "
             "estimate (the keyframe image)", fontsize=9, va="top")
    _save(fig, path, [panel])


def plot_scan_heatmap(path: str | os.PathLike, counts: np.ndarray,
                      size: tuple[int, int] | None = None) -> None:
    """How often each keyframe pixel needed an epipolar scan over the run (thesis Fig. 5.10),
    with a colour bar in scans (square-root scale: the few hot pixels do not hide the rest);
    drawn pixel for pixel like :func:`plot_inverse_depth`."""
    from matplotlib import colormaps
    from matplotlib.colors import PowerNorm

    c = np.asarray(counts, np.float64)
    h, w = c.shape
    size, left, top = _panel_layout(w, h, size, 20)
    fig = _figure(size)
    cmap = colormaps["inferno"]
    norm = PowerNorm(0.5, vmin=0, vmax=max(float(c.max()), 1.0))
    panel, rect = _image_panel(fig, _colours(np.ma.filled(norm(c), np.nan), cmap), left, top)
    fw, fh = size
    fig.text(left / fw, 1 - (top - 8) / fh,
             f"epipolar scans per pixel over the run ({int(c.sum())} in all)", fontsize=10,
             va="bottom")
    _colour_bar(fig, rect, cmap, norm, "scans per pixel (square-root scale)")
    _save(fig, path, [panel])
