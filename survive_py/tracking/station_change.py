"""A base station that moved between two still stops, found by the survey and repaired.

A bump small enough to pass the tracking's per-sweep station monitor (a few millimetres of
residual, or a station moved and re-aimed at the same spot: a fraction of a milliradian per hit)
still puts the stops after it in a different room: the survey's one bundle over all the stops
is then a compromise that fits neither half, and every pose tracked with it is biased.

**Detection.** At every still stop ``i`` and for every station ``k`` the device pose is solved
twice from the stop's merged light, starting at the survey's pose: with station ``k`` alone and
with every other station (:func:`stop_disagreements`).  The world-frame rotation between the two,
``delta_ik = log(R_ik_alone R_ik_others^T)`` (radians), is the same at every stop while the
stations keep still (a station pose error turns every pose it implies the same way), and steps
when one moves.  :func:`find_change` looks, per station, for the cut into "before" and "after"
that best splits that sequence into two constant means, scaled by the sequence's own stop-to-stop
scatter (robust: the median of successive differences), so that the test holds on real light with
model errors as on simulated light.  A change is declared when the step exceeds
``min_step_rad`` and ``min_sigmas`` times its standard error.

**Which station.**  With three or more stations the moved one has the largest step.  With two the
light is symmetric (either station can have moved), and gravity decides: the stops of the other
segment are solved once for each hypothesis, the candidate re-solved with the other held fixed,
and the device's accelerometer "up" at every stop must stay vertical in the true world
(:func:`repair_change`).  A move about the vertical leaves gravity blind: the change is then
``ambiguous`` (tracking goes on, in a world that may have turned about z at the change).

**Repair.**  The stations are solved from the larger segment (the world is that segment's); the
moved station is re-solved from the other segment with the others held fixed.  The tracking pass
switches the station's pose between the two stops (``StationChange.timecode``) and records a
``station_moved`` event with ``extra["source"] = "survey"``.

Angles in radians, positions in metres, timecodes in device ticks (48 MHz).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from solver.geometry import GeometrySample, GeometrySolution, solve_station_geometry
from solver.measurements import StationModel
from solver.pose_refine import refine_pose
from solver.se3 import Transform, so3_log

MIN_STEP_RAD = 1.5e-3
"""A step of the stations' relative rotation below this is not called a move (4.5 mm at 3 m)."""

MIN_SIGMAS = 8.0
"""... nor one within this many standard errors of the stop-to-stop scatter."""

MIN_SEGMENT = 2
"""Stops on either side of a change (fewer: the survey's residual check, not this one, decides)."""

GRAVITY_MIN_RATIO = 2.0
GRAVITY_MIN_DIFF_RAD = 5e-4
"""Gravity names the moved one of two stations when one hypothesis's RMS tilt is this many times,
and this much above, the other's."""


@dataclass(frozen=True)
class StationChange:
    """A station that moved between two stops: ``lighthouse`` (the candidate, see ``ambiguous``),
    ``timecode`` (device ticks: the switch, between the end of the last stop before and the
    start of the first stop after), the poses before and after (world), and the step of the
    stations' relative rotation that showed it (radians)."""

    lighthouse: int
    timecode: int
    last_before_tc: int
    first_after_tc: int
    T_before: Transform
    T_after: Transform
    step_rad: float
    sigmas: float
    ambiguous: bool
    solved_from: str  # "before" / "after": the side solved whole (the larger); the other re-solved
    stops_resolved: int  # stops the moved station was re-solved from
    note: str = ""
    reference_timecode: int | None = None  # the world's origin: the first stop of the segment solved whole

    @property
    def shift_m(self) -> float:
        return self.T_after.distance_to(self.T_before)

    @property
    def rotation_deg(self) -> float:
        return math.degrees(self.T_before.rotation_angle_to(self.T_after))


def _posed(models: Mapping[int, StationModel], poses: Mapping[int, Transform], keys) -> dict[int, StationModel]:
    return {k: dataclasses.replace(models[k], T_world_station=poses[k]) for k in keys
            if k in models and k in poses and models[k].calibration is not None}


def _thin(mask: np.ndarray, max_hits: int) -> np.ndarray:
    """``mask`` with at most ``max_hits`` of its True entries kept, evenly spread."""
    idx = np.flatnonzero(mask)
    if idx.size <= max_hits:
        return mask
    out = np.zeros_like(mask)
    out[idx[np.linspace(0, idx.size - 1, max_hits).round().astype(int)]] = True
    return out


def stop_disagreements(samples: Sequence[GeometrySample], sol: GeometrySolution, points_device,
                       models: Mapping[int, StationModel], sigma_rad: float = 1e-4, min_hits: int = 12,
                       max_hits: int = 2000) -> dict[int, np.ndarray]:
    """Per station ``k``: an (n_stops, 3) array of ``delta_ik`` (module docstring; world frame,
    radians), NaN at stops where either solve lacks light (``min_hits`` per side).  Each solve takes
    at most ``max_hits`` of the stop's hits, evenly spread (the stop-to-stop scatter of ``delta``,
    not the hits' noise, limits the test)."""
    P = np.asarray(points_device, float)
    keys = sorted(sol.T_world_station)
    out = {k: np.full((len(samples), 3), np.nan) for k in keys}
    if len(keys) < 2:
        return out
    for i, (smp, Td) in enumerate(zip(samples, sol.T_world_device, strict=False)):
        if Td is None:
            continue
        m = smp.meas
        ok = np.isfinite(m.angle) & (m.sensor >= 0) & (m.sensor < len(P))
        for k in keys:
            mine = ok & (m.station == k)
            rest = ok & (m.station != k) & np.isin(m.station, keys)
            if np.count_nonzero(mine) < min_hits or np.count_nonzero(rest) < min_hits:
                continue
            mine, rest = _thin(mine, max_hits), _thin(rest, max_hits)
            # (to a chi-square change of 0.01: a step of a tenth of a sigma, where the test's own
            # scale is the stops' scatter, milliradians; half the iterations of the default)
            a = refine_pose(Td, P, m.select(mine), _posed(models, sol.T_world_station, [k]), sigma_rad,
                            chi2_tol=1e-2)
            b = refine_pose(Td, P, m.select(rest), _posed(models, sol.T_world_station,
                                                         [j for j in keys if j != k]), sigma_rad, chi2_tol=1e-2)
            if a.converged and b.converged:
                out[k][i] = so3_log(a.T_world_device.R @ b.T_world_device.R.T)
    return out


@dataclass(frozen=True)
class _Step:
    lighthouse: int
    cut: int  # first stop after the change (index into the stops)
    step_rad: float
    sigmas: float
    mean_before: np.ndarray | None = None  # the station's delta before and after (rad, world frame)
    mean_after: np.ndarray | None = None


def _best_cut(d: np.ndarray, min_segment: int) -> tuple[int, float, float] | None:
    """(cut, |step| rad, step / standard error) of the best two-mean split of the rows of ``d``
    (NaN rows skipped), or None with too few rows."""
    idx = np.flatnonzero(np.all(np.isfinite(d), axis=1))
    if idx.size < 2 * min_segment:
        return None
    x = d[idx]
    diffs = np.diff(x, axis=0)
    # per-axis scatter from successive differences (a step is one difference: the median ignores it)
    sig = 1.4826 * np.median(np.abs(diffs - np.median(diffs, axis=0)), axis=0) / math.sqrt(2.0)
    sig = np.maximum(sig, 1e-6)
    best = None
    for c in range(min_segment, idx.size - min_segment + 1):
        na, nb = c, idx.size - c
        step = x[c:].mean(axis=0) - x[:c].mean(axis=0)
        z = float(np.sqrt(np.sum((step / sig) ** 2) / (1.0 / na + 1.0 / nb)))
        if best is None or z > best[2]:
            best = (int(idx[c]), float(np.linalg.norm(step)), z)
    return best


def find_change(disagreements: Mapping[int, np.ndarray], min_step_rad: float = MIN_STEP_RAD,
                min_sigmas: float = MIN_SIGMAS, min_segment: int = MIN_SEGMENT) -> _Step | None:
    """The strongest significant step over the stations (module docstring), or None."""
    best: _Step | None = None
    for k, d in disagreements.items():
        r = _best_cut(d, min_segment)
        if r is None or r[1] < min_step_rad or r[2] < min_sigmas:
            continue
        if best is None or (r[1], r[2]) > (best.step_rad, best.sigmas):
            ok = np.all(np.isfinite(d), axis=1)
            idx = np.arange(len(d))
            best = _Step(int(k), r[0], r[1], r[2], d[ok & (idx < r[0])].mean(axis=0),
                         d[ok & (idx >= r[0])].mean(axis=0))
    return best


def sides_of(step: _Step, samples: Sequence[GeometrySample], sol: GeometrySolution, points_device,
             models: Mapping[int, StationModel], sigma_rad: float = 1e-4) -> list[bool | None]:
    """For stops between the two that ``step`` splits (not in the detection, e.g. beyond the survey's
    cap): True when a stop's ``delta`` is nearer the mean after the change than before, None when it
    cannot be told (no pose, too little light).  ``sol`` holds the stations the detection used; the
    stops' own poses are solved here with them held fixed."""
    if step.mean_before is None or step.mean_after is None or not samples:
        return [None] * len(samples)
    fixed = dict(sol.T_world_station)
    posed = solve_station_geometry(list(samples), points_device, models, fixed_stations=fixed, sigma_rad=sigma_rad)
    if len(posed.T_world_device) != len(samples):
        return [None] * len(samples)
    d = stop_disagreements(samples, dataclasses.replace(sol, T_world_device=posed.T_world_device), points_device,
                           models, sigma_rad)[step.lighthouse]
    out: list[bool | None] = []
    for row in d:
        if not np.all(np.isfinite(row)):
            out.append(None)
        else:
            out.append(bool(np.linalg.norm(row - step.mean_after) < np.linalg.norm(row - step.mean_before)))
    return out


def _tilt_rms(samples: Sequence[GeometrySample], sol: GeometrySolution) -> float:
    """RMS angle (rad) between each stop's accelerometer "up", put in the world by its solved
    pose, and the world's z."""
    t = []
    for smp, Td in zip(samples, sol.T_world_device, strict=False):
        if Td is None or smp.accel_device is None:
            continue
        a = np.asarray(smp.accel_device, float)
        n = float(np.linalg.norm(a))
        if not np.isfinite(n) or n < 1e-6:
            continue
        up = Td.R @ (a / n)
        t.append(math.acos(float(np.clip(up[2], -1.0, 1.0))))
    return float(np.sqrt(np.mean(np.square(t)))) if t else float("nan")


def repair_change(step: _Step, samples: Sequence[GeometrySample], stop_timecodes: Sequence[tuple[int, int]],
                  points_device, models: Mapping[int, StationModel], solve_kwargs: dict,
                  minor_samples=None) -> tuple[GeometrySolution, StationChange] | None:
    """Solve the larger segment with every station, then the moved station from the other segment
    (module docstring).  ``stop_timecodes`` are each stop's (first, last) device ticks;
    ``minor_samples(before: bool)``, when given, returns the samples to re-solve the smaller segment
    from (e.g. every stop there, with more light than the detection used).  Returns the larger
    segment's solution and the change, or None when a solve fails."""
    n = len(samples)
    c = step.cut
    before, after = list(range(c)), list(range(c, n))
    major, minor = (before, after) if len(before) >= len(after) else (after, before)
    sol = solve_station_geometry([samples[i] for i in major], points_device, models, **solve_kwargs)
    if not sol.T_world_station or len(sol.T_world_station) < 2:
        return None
    minor_s = [samples[i] for i in minor] if minor_samples is None else list(minor_samples(minor is before))
    # light only: the accelerometer's "up" (biased by a few mrad) would pull the poses; it judges them after
    kw = {k: v for k, v in solve_kwargs.items() if k not in ("world", "gravity_sigma_rad")}
    light_only = [dataclasses.replace(x, accel_device=None) for x in minor_s]
    keys = sorted(sol.T_world_station)
    candidates = keys if len(keys) == 2 else [step.lighthouse]
    tried: dict[int, tuple[float, GeometrySolution]] = {}
    for h in candidates:
        fixed = {k: T for k, T in sol.T_world_station.items() if k != h}
        r = solve_station_geometry(light_only, points_device, models, fixed_stations=fixed, **kw)
        if h in r.T_world_station:
            tried[h] = (_tilt_rms(minor_s, r), r)
    if not tried:
        return None
    # the stops solved whole show the tilt that is no move (accelerometer bias, noise): only the
    # excess over it counts
    base = _tilt_rms([samples[i] for i in major], sol)
    base = 0.0 if not np.isfinite(base) else base
    tried = {h: (math.sqrt(max(t * t - base * base, 0.0)), r) for h, (t, r) in tried.items()}
    ranked = sorted(tried, key=lambda h: tried[h][0])
    h = ranked[0]
    ambiguous = False
    note = ""
    if len(ranked) == 2:
        t0, t1 = tried[ranked[0]][0], tried[ranked[1]][0]
        ambiguous = not (t1 > GRAVITY_MIN_RATIO * t0 and t1 - t0 > GRAVITY_MIN_DIFF_RAD)
        note = (f"gravity tilt beyond the still stops' {1e3 * base:.2f} mrad: {1e3 * t0:.2f} mrad if lighthouse "
                f"{ranked[0]} moved, {1e3 * t1:.2f} mrad if lighthouse {ranked[1]} did"
                + ("; the move turned about the vertical: which one moved cannot be told" if ambiguous else ""))
        if ambiguous and step.lighthouse in tried:
            h = step.lighthouse
    T_minor = tried[h][1].T_world_station[h]
    T_major = sol.T_world_station[h]
    T_b, T_a = (T_major, T_minor) if major is before else (T_minor, T_major)
    last_before = int(stop_timecodes[c - 1][1])
    first_after = int(stop_timecodes[c][0])
    change = StationChange(h, (last_before + first_after) // 2, last_before, first_after, T_b, T_a,
                           step.step_rad, step.sigmas, ambiguous, "before" if major is before else "after",
                           len(minor_s), note)
    return sol, change
