"""The run's plots (host/plots.py, matplotlib): inverse-depth maps with a colour bar and grey
where there is no estimate, the scan heat map, trajectory and timing plots of the given size."""
from __future__ import annotations

import cv2
import pytest
import numpy as np

from lsdflow.plots import plot_inverse_depth, plot_scan_heatmap, plot_series, plot_trajectories


def _read(path):
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def _coloured(img: np.ndarray) -> int:
    """Pixels that are not grey (a colour-mapped estimate or colour bar)."""
    i = img.astype(int)
    return int(np.count_nonzero(np.abs(i[..., 0] - i[..., 2]) > 40))


def test_inverse_depth_plot_shows_no_estimate_as_the_grey_image(tmp_path):
    h, w = 96, 128
    image = np.full((h, w), 128.0, np.float32)
    none = np.full((h, w), np.nan, np.float32)
    half = none.copy()
    half[:, w // 2:] = np.linspace(0.5, 2.0, w - w // 2)[None, :]
    plot_inverse_depth(tmp_path / "none.png", none, image, True, "t")
    plot_inverse_depth(tmp_path / "half.png", half, image, True, "t")
    a, b = _read(tmp_path / "none.png"), _read(tmp_path / "half.png")
    assert a.shape == b.shape and a.shape[0] >= h and a.shape[1] >= w
    assert _coloured(a) == 0                        # nothing estimated: grey image, no colour bar
    assert _coloured(b) > (h * w) // 4              # the estimated half (and the bar) in colour


def test_inverse_depth_plot_labels_metric_and_monocular_units_differently(tmp_path):
    idepth = np.tile(np.linspace(0.5, 2.0, 64, dtype=np.float32), (48, 1))
    image = np.zeros((48, 64), np.float32)
    plot_inverse_depth(tmp_path / "m.png", idepth, image, True, "t")
    plot_inverse_depth(tmp_path / "r.png", idepth, image, False, "t")
    assert not np.array_equal(_read(tmp_path / "m.png"), _read(tmp_path / "r.png"))


def test_scan_heatmap_and_plot_sizes(tmp_path):
    counts = np.zeros((48, 64), np.int32)
    counts[10:20, 10:30] = 7
    plot_scan_heatmap(tmp_path / "h.png", counts)
    assert _coloured(_read(tmp_path / "h.png")) > 100
    plot_trajectories(tmp_path / "t.png", {"est": np.random.default_rng(0).normal(size=(20, 3))},
                      "t", size=(640, 480), unit="map units")
    assert _read(tmp_path / "t.png").shape == (480, 640, 3)
    plot_series(tmp_path / "s.png", np.arange(5), {"a [ms]": np.arange(5.0)}, "t", "frame",
                "time [ms]", size=(500, 300))
    assert _read(tmp_path / "s.png").shape == (300, 500, 3)


def _find(png: np.ndarray, patch_bgr: np.ndarray) -> tuple[int, int]:
    """Top-left (x, y) of an exact copy of ``patch_bgr`` in ``png``; fails if there is none."""
    sq = cv2.matchTemplate(png.astype(np.float32), patch_bgr.astype(np.float32), cv2.TM_SQDIFF)
    loc = cv2.minMaxLoc(sq)[2]  # best match (float32 sums: not exactly 0 even when exact)
    (x, y), (h, w) = loc, patch_bgr.shape[:2]
    assert np.array_equal(png[y:y + h, x:x + w], patch_bgr)
    return loc


def test_inverse_depth_plot_draws_the_map_pixel_for_pixel_in_the_colour_bars_colours(tmp_path):
    """No resampling (every keyframe pixel is one PNG pixel: nothing blurred or dropped), grey
    where there is no estimate, and each estimate in the colour the colour map (and so the colour
    bar) gives its value, matplotlib's own mapping computed independently here."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    rng = np.random.default_rng(3)
    h, w = 60, 80
    image = rng.integers(0, 256, (h, w)).astype(np.float32)   # a pattern found only once
    idepth = np.full((h, w), np.nan, np.float32)
    idepth[20:40, 10:70] = rng.uniform(0.2, 3.0, (20, 60))
    plot_inverse_depth(tmp_path / "p.png", idepth, image, True, "t")
    png = _read(tmp_path / "p.png")
    has = np.isfinite(idepth)
    lo, hi = np.percentile(idepth[has].astype(np.float64), [2, 98])
    expected = np.repeat(image.astype(np.uint8)[:, :, None], 3, axis=2)
    expected[has] = colormaps["jet"](Normalize(lo, hi)(idepth[has].astype(np.float64)),
                                     bytes=True)[:, :3]
    _find(png, expected[:, :, ::-1])


def test_scan_heatmap_is_drawn_pixel_for_pixel_on_its_square_root_scale(tmp_path):
    from matplotlib import colormaps
    from matplotlib.colors import PowerNorm

    counts = np.random.default_rng(4).integers(0, 50, (40, 56)).astype(np.int32)
    plot_scan_heatmap(tmp_path / "h.png", counts)
    expected = colormaps["inferno"](PowerNorm(0.5, vmin=0, vmax=float(counts.max()))(
        counts.astype(np.float64)), bytes=True)[:, :, 2::-1]
    _find(_read(tmp_path / "h.png"), np.ascontiguousarray(expected))


def test_image_plot_refuses_a_size_the_map_does_not_fit(tmp_path):
    with pytest.raises(ValueError, match="does not fit"):
        plot_inverse_depth(tmp_path / "x.png", np.ones((100, 200)), np.zeros((100, 200)), True,
                           "t", size=(150, 150))
    assert not (tmp_path / "x.png").exists()
