"""Reflection maps as PNG (matplotlib, no display needed): one figure per station.

Left: every mapped hit in the station's angle space (axis-0 angle across, axis-1 angle up, radians;
see :mod:`survive_py.tracking.reflection_map`), ok hits grey, flagged hits red.  Right: the density
of flagged hits per cell (log colour scale) with the ok hits' cells as contours and the persistently
reflective cells outlined, in the style of libsurvive's calibration-tool reflection map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from survive_py.tracking.reflection_map import MAP_HALF_RAD, StationMap


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_station_map(m: StationMap, path: str | Path, title: str = "") -> Path:
    """Write station ``m``'s map to ``path`` (PNG); the path."""
    plt = _pyplot()
    from matplotlib.colors import LogNorm

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5.6), constrained_layout=True)
    ext = [-MAP_HALF_RAD, MAP_HALF_RAD, -MAP_HALF_RAD, MAP_HALF_RAD]
    pts = np.vstack([m.points_ok, m.points_flagged]) if len(m.points_ok) + len(m.points_flagged) else np.zeros((0, 2))
    if len(pts):
        lo = np.percentile(pts, 0.5, axis=0) - 0.1
        hi = np.percentile(pts, 99.5, axis=0) + 0.1
        lo, hi = np.maximum(lo, -MAP_HALF_RAD), np.minimum(hi, MAP_HALF_RAD)
    else:
        lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    if len(m.points_ok):
        a.scatter(m.points_ok[:, 0], m.points_ok[:, 1], s=2, c="0.45", alpha=0.5, lw=0,
                  label=f"ok ({m.hits - m.flagged_hits})")
    if len(m.points_flagged):
        a.scatter(m.points_flagged[:, 0], m.points_flagged[:, 1], s=3, c="tab:red", alpha=0.6, lw=0,
                  label=f"flagged ({m.flagged_hits})")
    a.set_title("hits")
    if len(m.points_ok) or len(m.points_flagged):
        a.legend(loc="upper right", markerscale=4)
    fl = np.where(m.flagged > 0, m.flagged, np.nan).T
    im = b.imshow(fl, origin="lower", extent=ext, cmap="magma_r", interpolation="nearest",
                  norm=LogNorm(vmin=1, vmax=max(2, np.nanmax(m.flagged) if np.any(m.flagged) else 2)))
    fig.colorbar(im, ax=b, label="flagged hits per cell")
    xs = np.linspace(-MAP_HALF_RAD, MAP_HALF_RAD, m.ok.shape[0] + 1)
    cx = 0.5 * (xs[1:] + xs[:-1])
    if np.any(m.ok):
        b.contour(cx, cx, np.log10(1 + m.ok.T), levels=4, colors="tab:blue", linewidths=0.8)
    from matplotlib.patches import Rectangle

    w = xs[1] - xs[0]
    for i, j in zip(*np.nonzero(m.reflective)):
        b.add_patch(Rectangle((xs[i], xs[j]), w, w, fill=False, edgecolor="black", linewidth=1.4))
    for r in m.regions[:5]:
        b.annotate(f"{r['flagged_hits']}", r["centre_rad"], color="black", fontsize=8, ha="center")
    b.set_title(f"flagged density; blue: ok hits, black: reflective ({len(m.regions)} region(s))")
    for ax in (a, b):
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel("axis 0 angle (rad)")
        ax.set_ylabel("axis 1 angle (rad)")
        ax.set_aspect("equal", adjustable="box")
    fig.suptitle(title or f"lighthouse {m.lighthouse}: {m.hits} hits, {m.flagged_hits} flagged, "
                 f"{m.unmapped} without an other-axis angle")
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
