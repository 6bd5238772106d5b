"""The reflection map PNG is written and shows both kinds of hits."""

from __future__ import annotations

import numpy as np

from survive_py.tracking.reflection_map import build_maps
from survive_py.tracking.reflection_plot import plot_station_map


def test_png_written_and_not_blank(tmp_path):
    import matplotlib.image as mpimg

    rng = np.random.default_rng(0)
    n = 3000
    ax = rng.integers(0, 2, n)
    fl = rng.random(n) < 0.3
    a = np.where(fl, -0.4, 0.02) + rng.normal(0, 0.01, n)
    o = np.where(fl, -0.25, -0.03) + rng.normal(0, 0.01, n)
    m = build_maps(np.zeros(n), ax, a, o, fl, np.linspace(0, 4.8e8, n).astype(np.int64))[0]
    p = plot_station_map(m, tmp_path / "map.png")
    assert p.stat().st_size > 10_000
    img = mpimg.imread(p)[..., :3]
    assert img.shape[0] > 300 and img.shape[1] > 600
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.35) & (img[..., 2] < 0.35)  # flagged points (tab:red)
    grey = (np.abs(img[..., 0] - img[..., 1]) < 0.03) & (img[..., 0] > 0.3) & (img[..., 0] < 0.7)  # ok points
    assert red.sum() > 200 and grey.sum() > 200


def test_empty_map_still_plots(tmp_path):
    m = build_maps(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, bool), np.zeros(0))
    assert m == {}
    m = build_maps([0], [0], [0.1], [np.nan], [False], [0])[0]
    assert plot_station_map(m, tmp_path / "e.png").stat().st_size > 1000
