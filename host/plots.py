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
* Non-finite values (nan, inf) are left out: a curve breaks there. Degenerate input (no data, a
  single point, a zero range) still gives a valid plot.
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
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    w, h = size
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | os.PathLike) -> None:
    """Render ``fig`` and write it as a BGR PNG of exactly the figure's pixel size."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    bgr = np.ascontiguousarray(rgba[:, :, 2::-1])
    write_image(path, bgr)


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
    ax.set_xlabel(f"{plane[0]} [{unit}]")
    ax.set_ylabel(f"{plane[1]} [{unit}]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=9, framealpha=0.85)
    fig.tight_layout()
    _save(fig, path)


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
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if ys:
        ax.legend(loc="best", fontsize=9, framealpha=0.85)
    fig.tight_layout()
    _save(fig, path)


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
    show the grey image.
    """
    idepth = np.asarray(idepth, np.float64)
    h, w = idepth.shape
    if size is None:
        size = (max(480, w + 200), max(300, h + 110))
    fig = _figure(size)
    ax = fig.add_axes((0.02, 0.1, 0.78, 0.8))
    ax.imshow(np.asarray(image, np.float64), cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    has = np.isfinite(idepth)
    n = int(np.count_nonzero(has))
    if n:
        lo, hi = np.percentile(idepth[has], [2, 98])
        if not hi > lo:
            lo, hi = lo - 0.5, hi + 0.5
        shown = np.ma.masked_where(~has, idepth)
        im = ax.imshow(shown, cmap="jet", vmin=lo, vmax=hi, interpolation="nearest")
        cax = fig.add_axes((0.83, 0.1, 0.03, 0.8))
        bar = fig.colorbar(im, cax=cax)
        bar.set_label("inverse depth [1/m]" if metric else
                      "inverse depth [relative units, monocular scale]")
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)
    fig.text(0.02, 0.03, f"{100 * n / idepth.size:.0f} % of pixels estimated (colour); grey: no "
             "estimate (the keyframe image)", fontsize=9)
    _save(fig, path)


def plot_scan_heatmap(path: str | os.PathLike, counts: np.ndarray,
                      size: tuple[int, int] | None = None) -> None:
    """How often each keyframe pixel needed an epipolar scan over the run (thesis Fig. 5.10),
    with a colour bar in scans (square-root scale: the few hot pixels do not hide the rest)."""
    from matplotlib.colors import PowerNorm

    c = np.asarray(counts, np.float64)
    h, w = c.shape
    if size is None:
        size = (max(480, w + 200), max(300, h + 90))
    fig = _figure(size)
    ax = fig.add_axes((0.02, 0.05, 0.78, 0.85))
    im = ax.imshow(c, cmap="inferno", norm=PowerNorm(0.5, vmin=0, vmax=max(float(c.max()), 1.0)),
                   interpolation="nearest")
    ax.set_axis_off()
    ax.set_title(f"epipolar scans per pixel over the run ({int(c.sum())} in all)", fontsize=10)
    bar = fig.colorbar(im, cax=fig.add_axes((0.83, 0.05, 0.03, 0.85)))
    bar.set_label("scans per pixel (square-root scale)")
    _save(fig, path)
