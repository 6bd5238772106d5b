"""Reflection maps: persistent flagged clusters become regions; ok hits and brief flags do not."""

from __future__ import annotations

import numpy as np

from survive_py.tracking.reflection_map import (
    MAP_CELL_RAD,
    build_maps,
    cell_centre,
    cell_index,
    sensor_statistics,
)


def test_cells():
    assert cell_index([-10.0, 0.0, 10.0]).tolist() == [0, 32, 63]
    assert abs(cell_centre(cell_index([0.01]))[0] - 0.5 * MAP_CELL_RAD) < 1e-12


def _hits(rng, centre, n, flagged, t0, t1, lh=0):
    ax = rng.integers(0, 2, n)
    a = np.where(ax == 0, centre[0], centre[1]) + rng.normal(0, 0.005, n)
    o = np.where(ax == 0, centre[1], centre[0]) + rng.normal(0, 0.005, n)
    return dict(lighthouse=np.full(n, lh), axis=ax, angle=a, other=o, flagged=np.full(n, flagged),
                timecode=np.linspace(t0, t1, n).astype(np.int64))


def _cat(*parts):
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def test_regions():
    rng = np.random.default_rng(1)
    h = _cat(_hits(rng, (0.02, -0.03), 2000, False, 0, 480_000_000),        # the device, ok
             _hits(rng, (-0.42, -0.24), 500, True, 0, 480_000_000),         # a mirror, persistent
             _hits(rng, (0.6, 0.6), 100, True, 0, 4_800_000),               # a burst of 0.1 s: not persistent
             _hits(rng, (0.3, 0.3), 5, True, 0, 480_000_000),               # too few
             _hits(rng, (0.0, 0.5), 300, True, 0, 480_000_000, lh=5))       # another station's mirror
    maps = build_maps(h["lighthouse"], h["axis"], h["angle"], h["other"], h["flagged"], h["timecode"])
    assert sorted(maps) == [0, 5]
    m = maps[0]
    assert m.hits == 2605 and m.flagged_hits == 605
    assert m.ok.sum() == 2000 and m.flagged.sum() == 605
    assert len(m.regions) == 1
    r = m.regions[0]
    assert abs(r["centre_rad"][0] + 0.42) < 0.03 and abs(r["centre_rad"][1] + 0.24) < 0.03
    assert r["axis0_rad"][0] <= -0.42 <= r["axis0_rad"][1] and r["flagged_hits"] >= 450 and r["ok_hits"] == 0
    assert len(maps[5].regions) == 1 and abs(maps[5].regions[0]["centre_rad"][1] - 0.5) < 0.03
    assert m.points_ok.shape == (2000, 2) and m.points_flagged.shape == (605, 2)


def test_unmapped_hits_counted():
    m = build_maps([0, 0], [0, 1], [0.1, 0.2], [np.nan, 0.1], [False, False], [0, 1])[0]
    assert m.unmapped == 1 and m.ok.sum() == 1


def test_sensor_statistics():
    rows = sensor_statistics([0, 0, 0, 1, 0], [3, 3, 3, 3, 4], [0, 1, 0, 0, 2], [0.001, np.nan, -0.001, np.nan, 0.02])
    by = {(r["lighthouse"], r["sensor"]): r for r in rows}
    assert by[(0, 3)]["hits"] == 3 and by[(0, 3)]["flagged"] == 1 and by[(0, 3)]["reflection"] == 1
    assert abs(by[(0, 3)]["residual_rms_rad"] - 0.001) < 1e-9
    assert by[(0, 4)]["outlier"] == 1 and by[(0, 4)]["residual_rms_rad"] is None
    assert by[(1, 3)]["flagged_share"] == 0
