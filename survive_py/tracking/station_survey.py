"""The station survey: every base-station pose solved from all the still stops of a capture.

A first, light pass over a capture (decoding, sweep grouping and still-run detection only; no pose
tracking) keeps every still run of every device (:class:`survive_py.tracking.geometry_setup.GeometrySetup`
with ``keep_runs``: runs of at least ``min_survey_windows`` windows).  The stations are then solved
by one bundle adjustment (:func:`solver.geometry.solve_station_geometry`) over one merged sample per
run, each with its own device pose and its accelerometer "up": a robot or a user who stops at
several places constrains the stations far better than one stop does (one stop leaves each station
free to orbit the device, only the device's few centimetres of sensor baseline hold it).

The world is that of the first run (``device_start``: the device frame there, levelled by the
accelerometer), as for the single-stop geometry.  The tracking pass then starts with these poses
(``TrackerPipeline.preset_geometry``).  With fewer than two usable runs the survey gives None and
the tracking pass solves the geometry itself, as before.  A station bumped during the capture makes
the later stops disagree with the earlier ones (:func:`first_inconsistent_run`): the survey keeps
the stops before the move: before a still run in which one station's angles jumped while the
others' stayed (``station_jumps`` of the still-run detection), and before the first stop that does
not fit the others (the tracking pass's station monitor then sees the move when it happens).  A
move too small for either (a station bumped and re-aimed between two stops) is found by the
stations' disagreement across the stops and repaired: the larger side is solved whole, the moved
station re-solved on the other, and the tracking switches its pose between the two stops
(:mod:`survive_py.tracking.station_change`).
The decoded batches are kept for the tracking pass while they are small (``KEEP_BATCHES_BYTES``),
so that a capture is decoded once.  Calibrations are the capture's OOTX (or the
seeds of ``--load-stations`` / the ``.json`` companion), as they stand at the end of the pass.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decoder.timecode import TICKS_PER_SECOND
from solver.geometry import GeometrySample, GeometrySolution, solve_station_geometry
from solver.measurements import AngleMeasurements
from solver.station_config import StationSet
from solver.station_resolve import station_residuals
from survive_py.tracking.geometry_setup import DeviceModel, GeometrySetup
from survive_py.tracking.hit_filter import HitFilter
from survive_py.tracking.station_change import find_change, repair_change, sides_of, stop_disagreements
from survive_py.tracking.station_setup import StationRegistry
from survive_py.tracking.sweep_grouping import SolveWindow, SweepGrouper


@dataclass(frozen=True)
class SurveyResult:
    solution: GeometrySolution | None  # None: fewer than two usable stops (the tracking pass solves)
    device: str
    reference_timecode: int  # device ticks of the first run's first window (the world's origin)
    runs: int
    registry: StationRegistry
    capture: object = None  # the survey pass's survive_py.pipeline.Capture (fault, summaries)
    batches: list | None = None  # its decoded (cols, objs, bytes_read), kept for the tracking pass when small
    note: str = ""  # what was left out and why (stops after a station moved)
    changes: tuple = ()  # survive_py.tracking.station_change.StationChange: a station moved between stops
    batch_starts: tuple = ()  # per decoded batch, {device: its first IMU or angle timecode there (ticks)}
    stops: tuple = ()  # the stops solved from: (first, last window timecode (ticks, device's clock), stations seen)


MOVED_RUN_RAD = 1e-3
"""A stop whose robust residual scale for one station exceeds this (and 4x the median stop's) does not fit the
others: the station moved (or the stop is bad).  1 mrad is 3 mm at 3 m."""


def first_inconsistent_run(samples: list[GeometrySample], sol: GeometrySolution, points, models,
                           threshold_rad: float = MOVED_RUN_RAD) -> int | None:
    """Index of the first stop (in time order) that the survey's solution does not fit: its device
    pose failed, or one station's robust residual scale there (1.4826 x median |r|) is above
    ``threshold_rad`` and 4x the median of all stops and stations.  None when every stop fits."""
    P = np.asarray(points, float)
    per: list[dict[int, float] | None] = []
    for smp, Td in zip(samples, sol.T_world_device):
        if Td is None:
            per.append(None)
            continue
        m = smp.meas
        out: dict[int, float] = {}
        for k in m.stations():
            T = sol.T_world_station.get(int(k))
            st = models.get(int(k))
            if T is None or st is None or st.calibration is None:
                continue
            sel = (m.station == k) & np.isfinite(m.angle) & (m.sensor >= 0) & (m.sensor < len(P))
            if np.count_nonzero(sel) < 8:
                continue
            r = station_residuals(Td.apply(P[m.sensor[sel]]), m.axis[sel], m.angle[sel], T, st.calibration,
                                  st.generation)
            out[int(k)] = 1.4826 * float(np.median(np.abs(r)))  # robust: a stop's few stray hits do not count
        per.append(out)
    allv = [v for d in per if d for v in d.values()]
    if not allv:
        return None
    thr = max(threshold_rad, 4 * float(np.median(allv)))
    for i, d in enumerate(per):
        if d is None or any(v > thr for v in d.values()):
            return i
    return None


def _repair_between_stops(sol: GeometrySolution, runs: list, samples: list, d, models, o, geo, all_runs):
    """(solution, runs, samples, changes, note): with a station that moved between two stops
    (:mod:`survive_py.tracking.station_change`), the larger segment's solution and stops and the
    change; else what came in.  The moved station is re-solved from every stop of the smaller
    segment (``all_runs``: before the cap on the survey's runs) with twice the light per stop."""
    dis = stop_disagreements(samples, sol, d.model.points, models, sigma_rad=o.sigma_rad)
    step = find_change(dis)
    if step is None:
        return sol, runs, samples, (), ""
    kw = _solve_kw(d, o)
    tcs = [(int(r[0].timecode), int(r[-1].timecode)) for r in runs]
    t_before, t_after = tcs[step.cut - 1][1], tcs[step.cut][0]
    # stops between the two (left out of the detection by the cap on its runs): on which side?
    mid = [r for r in all_runs if t_before < int(r[0].timecode) and int(r[-1].timecode) < t_after]
    if mid:
        side = sides_of(step, [_merged_sample(geo, d, r, o.survey_windows_per_run) for r in mid], sol,
                        d.model.points, models, o.sigma_rad)
        if None in side or side != sorted(side):
            return sol, runs, samples, (), "; a station seems to have moved between stops, but when cannot be told"
        t_before = max([t_before] + [int(r[-1].timecode) for r, a in zip(mid, side, strict=True) if not a])
        t_after = min([t_after] + [int(r[0].timecode) for r, a in zip(mid, side, strict=True) if a])

    def minor_samples(before: bool) -> list[GeometrySample]:
        rs = [r for r in all_runs if (int(r[-1].timecode) <= t_before if before else int(r[0].timecode) >= t_after)]
        return [_merged_sample(geo, d, r, 2 * o.survey_windows_per_run) for r in rs]

    tcs[step.cut - 1], tcs[step.cut] = (tcs[step.cut - 1][0], t_before), (t_after, tcs[step.cut][1])
    rep = repair_change(step, samples, tcs, d.model.points, models, kw, minor_samples)
    if rep is None:
        return sol, runs, samples, (), ""
    new, ch = rep
    keep = range(step.cut) if ch.solved_from == "before" else range(step.cut, len(runs))
    ch = dataclasses.replace(ch, reference_timecode=int(runs[keep[0]][0].timecode))
    t_s = (ch.timecode - int(runs[0][0].timecode)) / TICKS_PER_SECOND
    note = (f"; lighthouse {ch.lighthouse} moved between two stops {t_s:.1f} s after the first "
            f"({1e3 * ch.step_rad:.1f} mrad, {ch.shift_m * 1e3:.1f} mm / {ch.rotation_deg:.2f} deg): solved from "
            f"the {len(keep)} stops {ch.solved_from}, re-solved for the {ch.stops_resolved} others"
            + (f"; {ch.note}" if ch.note else ""))
    return new, [runs[i] for i in keep], [samples[i] for i in keep], (ch,), note


def _solve_kw(d, o) -> dict:
    """The keyword arguments of every survey solve of device ``d`` (``o``: the
    :class:`survive_py.tracking.geometry_setup.GeometryOptions`; the bias modelled by its
    ``accel_bias_sigma_g``)."""
    return dict(world=o.world, sigma_rad=o.sigma_rad, gravity_sigma_rad=o.gravity_sigma_rad,
                normals_device=d.model.normals, static=False, accel_bias_sigma=o.accel_bias_sigma_g)


BIAS_CHI2_P01 = 11.34
"""The chi-square (3 dof) above which the survey calls a solved accelerometer bias significant (p = 0.01)."""


def _bias_note(sol: GeometrySolution) -> str:
    """The survey note's words on the accelerometer bias solved with the stops (trackref frame, mg),
    with its chi-square against zero (3 dof; significant above ``BIAS_CHI2_P01``)."""
    b = sol.accel_bias_device
    if b is None:
        return ""
    chi2 = sol.accel_bias_chi2
    verdict = "" if chi2 is None else (f", chi-square {chi2:.1f} of 3 dof: "
                                       + ("significant" if chi2 > BIAS_CHI2_P01 else "not significant"))
    return f"; accelerometer bias solved with the stops: {np.round(1e3 * b, 1).tolist()} mg (device frame{verdict})"


KEEP_BATCHES_BYTES = 0
"""The survey keeps the decoded batches for the tracking pass (no second decode) up to this size."""


def _nbytes(cols, objs) -> int:
    return sum(a.nbytes for c in cols for a in c.cols.values()) + sum(c.order.nbytes for c in cols) + 256 * len(objs)


def _batch_start(cols) -> dict[str, int]:
    """{device: the first timecode (ticks) of its IMU and angle columns} in one decoded batch."""
    out: dict[str, int] = {}
    for c in cols:
        if c.kind in ("imu", "angle") and len(c):
            t = int(c.cols["timecode"].min())
            out[c.device] = min(t, out.get(c.device, t))
    return out


def _stop_span(run: list[SolveWindow]) -> tuple[int, int, int]:
    """(first, last window timecode, the fewest stations seen in any of five windows spread over it)
    of a stop (a stop under an occlusion counts the stations it kept)."""
    idx = np.linspace(0, len(run) - 1, 5).round().astype(int)
    seen = min(len(run[i].meas.stations()) for i in idx)
    return int(run[0].timecode), int(run[-1].timecode), seen


def _merged_sample(geo: GeometrySetup, d, run: list[SolveWindow], cap_windows: int) -> GeometrySample:
    """One run as one sample: each hit once (windows share sweeps) and the accelerometer's mean; with
    ``level_from_rest``, both over the run's part at rest by the accelerometer (the ends of a stop
    found by the light lie a little inside the moves), else over the whole run."""
    rr = geo.run_rest(d, run)
    run = geo.rest_windows(run, rr.span)
    accel = rr.up()
    if len(run) > cap_windows:
        idx = np.linspace(0, len(run) - 1, cap_windows).round().astype(int)
        run = [run[i] for i in idx]
    parts = [s.meas for s in geo._samples(d, run, static=True)]
    return GeometrySample(AngleMeasurements.concatenate(parts), accel)


def survey_capture(path: str | Path, options, loaded_stations: StationSet | None = None,
                   on_progress=None, keep_bytes: int = KEEP_BATCHES_BYTES) -> SurveyResult:
    """Solve the stations from every still run of the capture at ``path`` (see the module docstring).
    ``options`` is a :class:`survive_py.tracking.tracker_pipeline.TrackOptions`; ``on_progress(cap)``
    is called after each decoded batch.  The decoded batches are kept in the result (for the tracking
    pass) while they take less than ``keep_bytes``."""
    from survive_py.pipeline import open_capture

    cap = open_capture(path, light=options.angle_source != "recording")
    kept: list | None = []
    size = 0
    registry = StationRegistry(path, loaded_stations, use_companion=options.use_companion)
    geo = GeometrySetup(registry, options.geometry)
    geo.keep_runs = True
    geo.ready = True  # no bootstrap: only collect runs
    groupers: dict[str, SweepGrouper] = {}
    hits = HitFilter(options.hits, enabled=options.filter_hits)
    first_tc: dict[str, int] = {}
    starts: list[dict[str, int]] = []
    stop = False
    for cols, objs in cap.batches():
        if stop:
            break
        starts.append(_batch_start(cols))
        if kept is not None:
            size += _nbytes(cols, objs)
            if size > keep_bytes:
                kept = None
            else:
                kept.append((cols, objs, cap.bytes_read))
        if on_progress is not None:
            on_progress(cap)
        for _, ev in objs:
            kind = getattr(ev, "kind", None)
            name = getattr(ev, "device", None)
            if kind == "config" and name is not None and (options.devices is None or name in options.devices):
                P = np.asarray(ev.config.sensor_positions_m, float)
                N = np.asarray(ev.config.sensor_normals, float)
                if P.ndim == 2 and P.shape[1] == 3 and len(P) and name not in geo.devices:
                    geo.add_device(DeviceModel(name, P, N if N.shape == P.shape else None,
                                               np.asarray(ev.config.T_trackref_imu.R, float)))
                    hits.set_model(name, P)
            elif kind == "ootx":
                registry.on_ootx(ev)
        for c in cols:
            if c.kind == "ootx":
                for ev in c.events():
                    registry.on_ootx(ev)
            elif c.kind == "imu" and len(c) and c.device in geo.devices:
                geo.on_imu_batch(c.device, c.cols["timecode"], c.cols["accel_g"])
            elif c.kind == "angle" and len(c) and c.device in geo.devices:
                g = groupers.setdefault(c.device, SweepGrouper(c.device, options.grouping))
                k = c.cols
                ws, sw = g.push_columns(k["timecode"], k["lighthouse"], k["axis"], k["sensor"], k["angle"], k["gen"])
                ws = hits.apply(c.device, sw, ws)[1]  # only ok hits (survive_py.tracking.hit_filter)
                d = geo.devices[c.device]
                if options.max_seconds is not None and ws:  # the survey sees what the tracking will
                    first = first_tc.setdefault(c.device, ws[0].timecode)
                    limit = first + int(options.max_seconds * TICKS_PER_SECOND)
                    if ws[-1].timecode > limit:
                        stop = True
                        ws = [w for w in ws if w.timecode <= limit]
                for w in ws:
                    for st in w.meas.stations():
                        registry.ensure(st, w.generation)
                    geo._static_update(d, w)
    o = options.geometry
    starts_t = tuple(starts)
    none = SurveyResult(None, "", 0, 0, registry, cap, kept, batch_starts=starts_t)
    best: SurveyResult | None = None
    for name, d in geo.devices.items():
        runs = list(d.runs)
        if len(d.run) >= o.min_survey_windows:
            runs.append(d.run)
        runs = [r for r in runs if r]
        jump_note = ""
        if d.station_jumps:  # a station's angles jumped while the device stayed put: keep the stops before
            t_jump, moved = d.station_jumps[0]
            before = [r for r in runs if int(r[-1].timecode) <= t_jump]
            if len(before) < len(runs):
                jump_note = (f"; {len(runs) - len(before)} stops left out from device time {t_jump}: lighthouse "
                             f"{', '.join(str(k) for k in moved)} moved while the device was still")
                runs = before
        if len(runs) < 2:
            continue
        all_runs = runs
        if len(runs) > o.max_survey_runs:  # the longest ones, in time order
            keep = sorted(sorted(range(len(runs)), key=lambda i: -len(runs[i]))[: o.max_survey_runs])
            runs = [runs[i] for i in keep]
        models = geo._models_for_geometry()
        if not models:
            return none
        samples = [_merged_sample(geo, d, r, o.survey_windows_per_run) for r in runs]
        sol = solve_station_geometry(samples, d.model.points, models, **_solve_kw(d, o))
        left_out = jump_note + _bias_note(sol)
        changes: tuple = ()
        if len(sol.T_world_station) >= 2:  # a station moved between stops, too little for the monitor
            sol, runs, samples, changes, note = _repair_between_stops(sol, runs, samples, d, models, o, geo, all_runs)
            left_out += note
        while sol.T_world_station:  # a station moved during the capture: keep the stops before it
            cut = first_inconsistent_run(samples, sol, d.model.points, models)
            if cut is None:
                break
            if cut < 2:
                sol = GeometrySolution(sol.status, message="the stops disagree")
                break
            t_cut = (int(runs[cut][0].timecode) - int(runs[0][0].timecode)) / 48e6
            left_out += (f"; {len(runs) - cut} later stops left out (from {t_cut:.1f} s after the first: "
                        f"a station no longer fits them, moved?)")
            runs, samples = runs[:cut], samples[:cut]
            sol = solve_station_geometry(samples, d.model.points, models, **_solve_kw(d, o))
        if not sol.T_world_station:
            continue
        ref = int(runs[0][0].timecode)
        if changes:  # the tracking starts with the poses the stations had before the change
            ch = changes[0]
            sol = dataclasses.replace(sol, T_world_station={**sol.T_world_station, ch.lighthouse: ch.T_before})
            ref = ch.reference_timecode if ch.reference_timecode is not None else ref
        res = SurveyResult(sol, name, ref, len(runs), registry, cap, kept, left_out, changes, starts_t,
                           tuple(_stop_span(r) for r in runs))
        if best is None or (len(sol.T_world_station), res.runs) > (len(best.solution.T_world_station), best.runs):
            best = res
    return best if best is not None else none
