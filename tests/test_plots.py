"""The run's plots (host/plots.py, matplotlib): inverse-depth maps with a colour bar and grey
where there is no estimate, the scan heat map, trajectory and timing plots of the given size."""
from __future__ import annotations

import cv2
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
