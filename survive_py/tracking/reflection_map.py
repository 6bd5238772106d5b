"""Reflection maps: per station, where in angle space the hits fell, true and flagged.

Angle space is the station's own: ``(axis-0 angle, axis-1 angle)`` in radians (LH1: the x and y
sweep angles, as libsurvive's calibration tool draws them; LH2: the two planes' angles).  A hit
carries one axis's angle; its other coordinate is the same sensor's latest angle on the other axis
(from :mod:`survive_py.tracking.hit_classifier`, column ``other_angle`` of the hit log).  The map is
a grid of ``MAP_CELLS`` x ``MAP_CELLS`` cells of ``MAP_CELL_RAD`` over ``+-MAP_HALF_RAD``, counted
separately for ``ok`` and flagged hits.  A cell is *persistently reflective* when it holds at least
``min_hits`` flagged hits, ``ratio`` times more flagged than ok ones, seen over at least
``min_span_s`` of the capture; neighbouring reflective cells form one *region* (its bounding box,
centre and counts are reported).

The classifier learns its own map online with the same grid (this module's constants: one rule in
one place).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

MAP_HALF_RAD = 1.6
"""The map spans -1.6..+1.6 rad on both axes (LH1 sweeps +-pi/2, LH2 planes about +-1.1)."""
MAP_CELLS = 64
MAP_CELL_RAD = 2 * MAP_HALF_RAD / MAP_CELLS
"""One cell: 0.05 rad (2.9 deg)."""


def cell_index(angle: npt.ArrayLike) -> np.ndarray:
    """Grid index (0..MAP_CELLS-1) of angles in radians, clipped at the edges."""
    a = np.asarray(angle, float)
    return np.clip(np.floor((a + MAP_HALF_RAD) / MAP_CELL_RAD), 0, MAP_CELLS - 1).astype(np.int64)


def cell_centre(index: npt.ArrayLike) -> np.ndarray:
    """Angle (rad) of a cell's centre."""
    return -MAP_HALF_RAD + (np.asarray(index, float) + 0.5) * MAP_CELL_RAD


@dataclass
class StationMap:
    """One station's map.  ``ok`` / ``flagged``: (MAP_CELLS, MAP_CELLS) counts indexed
    ``[axis-0 cell, axis-1 cell]``; ``points_*``: (N, 2) the mapped hits' coordinates (rad) for
    plotting; ``regions``: the persistently reflective regions (see the module docstring)."""

    lighthouse: int
    ok: np.ndarray
    flagged: np.ndarray
    points_ok: np.ndarray
    points_flagged: np.ndarray
    reflective: np.ndarray  # (MAP_CELLS, MAP_CELLS) bool
    regions: list[dict]
    hits: int
    flagged_hits: int
    unmapped: int  # hits without an other-axis angle (not on the map)


def build_maps(lighthouse: np.ndarray, axis: np.ndarray, angle: np.ndarray, other: np.ndarray,
               flagged: np.ndarray, timecode: np.ndarray, *, min_hits: int = 20, ratio: float = 4.0,
               min_span_s: float = 0.5, max_points: int = 200_000) -> dict[int, StationMap]:
    """One :class:`StationMap` per lighthouse from hit-log columns (angles rad, ``flagged`` bool,
    ``timecode`` 48 MHz ticks)."""
    lighthouse = np.asarray(lighthouse, np.int64)
    axis = np.asarray(axis, np.int64)
    angle = np.asarray(angle, float)
    other = np.asarray(other, float)
    flagged = np.asarray(flagged, bool)
    timecode = np.asarray(timecode, np.int64)
    out: dict[int, StationMap] = {}
    for L in np.unique(lighthouse).tolist():
        sel = lighthouse == L
        ok_xy = np.isfinite(angle) & np.isfinite(other) & sel
        x = np.where(axis == 0, angle, other)[ok_xy]
        y = np.where(axis == 0, other, angle)[ok_xy]
        f = flagged[ok_xy]
        t = timecode[ok_xy]
        cx, cy = cell_index(x), cell_index(y)
        lin = cx * MAP_CELLS + cy
        grid_ok = np.bincount(lin[~f], minlength=MAP_CELLS * MAP_CELLS).reshape(MAP_CELLS, MAP_CELLS)
        grid_fl = np.bincount(lin[f], minlength=MAP_CELLS * MAP_CELLS).reshape(MAP_CELLS, MAP_CELLS)
        span = np.zeros(MAP_CELLS * MAP_CELLS)
        if np.any(f):
            tmin = np.full(MAP_CELLS * MAP_CELLS, np.iinfo(np.int64).max)
            tmax = np.full(MAP_CELLS * MAP_CELLS, np.iinfo(np.int64).min)
            np.minimum.at(tmin, lin[f], t[f])
            np.maximum.at(tmax, lin[f], t[f])
            has = grid_fl.reshape(-1) > 0
            span[has] = (tmax[has] - tmin[has]) / 48e6
        refl = (grid_fl >= min_hits) & (grid_fl >= ratio * grid_ok) & (span.reshape(MAP_CELLS, MAP_CELLS) >= min_span_s)
        pts_ok = np.column_stack([x[~f], y[~f]])
        pts_fl = np.column_stack([x[f], y[f]])
        if len(pts_ok) > max_points:
            pts_ok = pts_ok[np.linspace(0, len(pts_ok) - 1, max_points).astype(int)]
        if len(pts_fl) > max_points:
            pts_fl = pts_fl[np.linspace(0, len(pts_fl) - 1, max_points).astype(int)]
        out[int(L)] = StationMap(int(L), grid_ok, grid_fl, pts_ok, pts_fl, refl,
                                 _regions(refl, grid_ok, grid_fl), int(sel.sum()), int((flagged & sel).sum()),
                                 int(sel.sum() - ok_xy.sum()))
    return out


def _regions(refl: np.ndarray, grid_ok: np.ndarray, grid_fl: np.ndarray) -> list[dict]:
    """Connected (8-neighbour) groups of reflective cells, largest first."""
    from scipy import ndimage

    lab, n = ndimage.label(refl, structure=np.ones((3, 3), int))
    regs: list[dict] = []
    for i in range(1, n + 1):
        cx, cy = np.nonzero(lab == i)
        w = grid_fl[cx, cy].astype(float)
        ax0 = cell_centre(cx)
        ax1 = cell_centre(cy)
        half = MAP_CELL_RAD / 2
        regs.append({
            "cells": len(cx),
            "flagged_hits": int(w.sum()),
            "ok_hits": int(grid_ok[cx, cy].sum()),
            "centre_rad": [round(float(np.average(ax0, weights=w)), 4), round(float(np.average(ax1, weights=w)), 4)],
            "axis0_rad": [round(float(ax0.min() - half), 4), round(float(ax0.max() + half), 4)],
            "axis1_rad": [round(float(ax1.min() - half), 4), round(float(ax1.max() + half), 4)],
        })
    regs.sort(key=lambda r: -int(r["flagged_hits"]))
    return regs


def sensor_statistics(lighthouse: np.ndarray, sensor: np.ndarray, flag: np.ndarray, residual: np.ndarray
                      ) -> list[dict]:
    """Per (lighthouse, sensor): hits, flagged hits and share, per-flag counts, residual RMS of the
    ok hits (rad, over those with a residual)."""
    from survive_py.tracking.hit_classifier import FLAG_NAMES, FLAG_OK

    lighthouse = np.asarray(lighthouse, np.int64)
    sensor = np.asarray(sensor, np.int64)
    flag = np.asarray(flag, np.int64)
    residual = np.asarray(residual, float)
    if lighthouse.size == 0:
        return []
    key = lighthouse * 4096 + sensor
    u, inv = np.unique(key, return_inverse=True)
    n = np.bincount(inv)
    rows = []
    per_flag = {name: np.bincount(inv[flag == c], minlength=u.size) for c, name in enumerate(FLAG_NAMES)}
    okr = (flag == FLAG_OK) & np.isfinite(residual)
    ss = np.bincount(inv[okr], weights=residual[okr] ** 2, minlength=u.size)
    nr = np.bincount(inv[okr], minlength=u.size)
    for i, k in enumerate(u.tolist()):
        fl = int(n[i] - per_flag["ok"][i])
        rows.append({"lighthouse": int(k // 4096), "sensor": int(k % 4096), "hits": int(n[i]), "flagged": fl,
                     "flagged_share": round(fl / n[i], 4),
                     **{name: int(per_flag[name][i]) for name in FLAG_NAMES if name != "ok"},
                     "residual_rms_rad": round(float(np.sqrt(ss[i] / nr[i])), 7) if nr[i] else None})
    return rows
