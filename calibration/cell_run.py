"""The robot-cell calibration from a capture and a robot log, end to end (``calibrate cell``).

1. **Stops.** Each robot-log row (``calibration.robot_log``) gets the tracked poses of its still
   interval: a timed row those between ``t_start_s`` and ``t_end_s`` (host clock); rows without times,
   in order, the dwells the tracking shows (``calibration.dwell.detect_dwells``) that no timed row
   covers.
2. **Per stop.** The poses before the stop had settled are dropped (``settle_index``: the data
   decides the margin); the rest are averaged with their covariance (``calibration.stop_average``);
   ``excluded_hits`` counts the light measurements the tracking left out meanwhile (gated or
   outlying in the solve, ``tracked_poses.excluded_hits``, and flagged before it, ``TrackedPoses.flagged_hits``).
3. **Left out, with the reason:** ``missing`` (too few poses in the interval, or no dwell to pair a
   row with), ``moving`` (not still after the settle margin, or too short a settled stretch),
   ``unhealthy`` (a health event -- station moved, tracking lost or regained, OOTX changed -- from
   ``event_margin_s`` before the dwell to its end; many poses not light-supported; or many light
   measurements left out), ``outlier``
   (after a solve, a stop whose normalised residual is far beyond the others'; solved again without
   it, up to ``outlier_rounds`` times and a third of the stops).
4. **Check** that the tracker turned between stops as the robot did (``check_motions_agree``).
5. **Solve.** AX=YB weighted by the per-stop covariances and the robot's stated repeatability
   (``calibration.robot_world.solve_ax_yb``; default), or AX=XB (``calibration.handeye``) with Y
   averaged over the stops.

Frames: ``T_base_tool(i) X = Y T_world_tracker(i)``, X = ``T_tool_tracker``, Y = ``T_base_world``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from calibration.cell import estimate_cell_transform, stop_residuals
from calibration.dwell import DwellOptions, detect_dwells, pose_deviations, settle_index
from calibration.errors import InconsistentDataError, InsufficientDataError
from calibration.evaluation import CellEvaluation, evaluate_cell
from calibration.handeye import solve_ax_xb
from calibration.motion import relative_motions
from calibration.robot_log import RobotStop
from calibration.robot_world import solve_ax_yb
from calibration.stop_average import average_stop
from calibration.tracked_poses import TrackedPoses, host_seconds
from calibration.uncertainty import NoiseModel
from solver.se3 import ArrayF, Transform, so3_log_batch

#: ``ok`` statuses: a light-supported estimate.
LIGHT_STATUSES = frozenset({"ok", "reinitialised"})


@dataclass(frozen=True)
class CellOptions:
    """Tuning of the stop selection (seconds, metres, radians)."""

    dwell: DwellOptions = field(default_factory=DwellOptions)
    min_samples: int = 20
    min_settled_s: float = 0.4
    max_spread_m: float = 0.002
    max_spread_rad: float = math.radians(0.2)
    max_unsupported_fraction: float = 0.2
    max_excluded_fraction: float = 0.2
    outlier_k: float = 5.0
    outlier_rounds: int = 3
    event_margin_s: float = 1.0
    max_motion_mismatch_rad: float = math.radians(0.5)


@dataclass
class StopResult:
    """One robot stop: its log row, the still interval used (host seconds), the averaged tracker pose
    ``tracker`` (tracking world) with ``covariance`` (6x6, tracker frame), ``samples`` averaged,
    ``excluded_hits`` during the dwell, ``settle_s`` (margin dropped at the start), and whether it was
    ``used`` (else ``reason``)."""

    index: int
    line: int
    T_base_tool: Transform
    t_start_s: float | None
    t_end_s: float | None
    tracker: Transform | None = None
    covariance: ArrayF | None = None
    samples: int = 0
    excluded_hits: int = 0
    settle_s: float | None = None
    used: bool = False
    reason: str = ""
    residual: ArrayF | None = None  # [omega rad, v m] in the tracker frame, after the solve
    extra: dict = field(default_factory=dict)


def _interval(tp: TrackedPoses, t0: float, t1: float) -> np.ndarray:
    return np.flatnonzero((tp.host_s >= t0) & (tp.host_s <= t1))


def pair_stops(tp: TrackedPoses, log: list[RobotStop], options: CellOptions = CellOptions()
               ) -> tuple[list[StopResult], list[str]]:
    """Stops with their still intervals (step 1 of the module docstring) and messages."""
    out = [StopResult(i, s.line, s.T_base_tool, s.t_start_s, s.t_end_s) for i, s in enumerate(log)]
    messages: list[str] = []
    untimed = [r for r in out if r.t_start_s is None]
    if untimed:
        timed = [(r.t_start_s, r.t_end_s) for r in out if r.t_start_s is not None]
        dwells = []
        for a, b in detect_dwells(tp, options.dwell):
            ta, tb = float(tp.host_s[a]), float(tp.host_s[b - 1])
            if not any(ta <= t1 and tb >= t0 for t0, t1 in timed):  # type: ignore[operator]
                dwells.append((ta, tb))
        if len(dwells) != len(untimed):
            messages.append(f"{len(untimed)} robot-log rows without times, {len(dwells)} dwells found in the "
                            f"tracking: paired in order, {abs(len(dwells) - len(untimed))} "
                            + ("rows left without a dwell" if len(dwells) < len(untimed) else "dwells unused"))
        for r, (ta, tb) in zip(untimed, dwells):
            r.t_start_s, r.t_end_s = ta, tb
            r.extra["times_from"] = "tracking"
        for r in untimed[len(dwells):]:
            r.reason = "missing: no dwell found in the tracking to pair this row with"
    return out, messages


#: health events that make a stop's data untrustworthy (survive_py.tracking.tracking_events.EVENT_KINDS)
UNHEALTHY_EVENTS = frozenset({"station_moved", "tracking_lost", "tracking_regained", "ootx_changed"})


def _host_s(tp: TrackedPoses, timecode: float) -> float:
    return float(host_seconds(tp.clock, timecode))


def _survey_change(tp: TrackedPoses, e, t0: float, t1: float) -> str | None:
    """Why a stop whose averaged poses span host ``t0`` to ``t1`` is not to be used after a station
    move that the survey found between two stops (``extra["source"] == "survey"``), or None.  The
    tracking switched the station's pose at the event, between the two stops: a stop whose poses
    span the switch is left out.  So are the stops of the side whose pose of the moved station was
    re-solved (from fewer stops, with the others held: its small error is shared by every stop of
    that side, which the hand-eye would take for independent evidence; and when the survey could
    not tell which station moved, that side's world may have turned about the vertical)."""
    x = e.extra
    t = _host_s(tp, e.timecode)
    if t0 < t < t1:
        return f"{e.message()} (during this stop)"
    resolved_after = x.get("solved_from") == "before"
    if (resolved_after and t0 >= t) or (not resolved_after and t1 <= t):
        return (f"{e.message()}: this stop is on the side tracked with its re-solved pose"
                + (" (which station moved cannot be told)" if x.get("ambiguous") else ""))
    return None


def _health_event(tp: TrackedPoses, t0: float, t1: float, margin_s: float, used: tuple[float, float]
                  ) -> str | None:
    """The first health event the tracking reported from ``margin_s`` before host time ``t0`` to ``t1``,
    in words (a move the survey repaired: :func:`_survey_change` over the ``used`` poses' span)."""
    for e in tp.events:
        if getattr(e, "kind", None) not in UNHEALTHY_EVENTS:
            continue
        if (getattr(e, "extra", None) or {}).get("source") == "survey":
            why = _survey_change(tp, e, *used)
            if why is not None:
                return why
            continue
        t = getattr(e, "host_s", None)
        if t is None:
            t = _host_s(tp, e.timecode)
        if t0 - margin_s <= t <= t1:
            return e.message() if hasattr(e, "message") else str(e.kind)
    return None


def average_stops(tp: TrackedPoses, stops: list[StopResult], options: CellOptions = CellOptions()) -> None:
    """Settle, check and average every stop in place (steps 2-3 of the module docstring)."""
    for s in stops:
        if s.reason or s.t_start_s is None or s.t_end_s is None:
            continue
        idx = _interval(tp, s.t_start_s, s.t_end_s)
        good = idx[tp.ok[idx]]
        flagged = tp.flagged_hits(idx)  # left out before the solve (reflections, outliers)
        s.excluded_hits = int(tp.excluded[idx].sum()) + flagged
        if good.size < options.min_samples:
            s.reason = f"missing: {good.size} tracked poses in the dwell (at least {options.min_samples} needed)"
            continue
        k = settle_index(tp.p[good], tp.R[good], options.dwell, np.linalg.norm(tp.velocity_world[good], axis=1))
        use = good[k:]
        s.settle_s = float(tp.host_s[use[0]] - s.t_start_s)
        span = float(tp.host_s[use[-1]] - tp.host_s[use[0]])
        if use.size < options.min_samples or span < options.min_settled_s:
            s.reason = f"moving: settled only for the last {span:.2f} s of the dwell"
            continue
        event = _health_event(tp, s.t_start_s, s.t_end_s, options.event_margin_s,
                              (float(tp.host_s[use[0]]), float(tp.host_s[use[-1]])))
        if event is not None:
            s.reason = f"unhealthy: {event}"
            continue
        unsupported = float(np.mean([st not in LIGHT_STATUSES for st in tp.status[idx]]))
        meas = int(tp.measurements[idx].sum()) + flagged
        excl_frac = s.excluded_hits / meas if meas else 0.0
        if unsupported > options.max_unsupported_fraction:
            s.reason = f"unhealthy: {100 * unsupported:.0f} % of the dwell's poses are not light-supported"
            continue
        if excl_frac > options.max_excluded_fraction:
            s.reason = (f"unhealthy: the tracking left out {s.excluded_hits} of {meas} light measurements "
                        "in the dwell")
            continue
        avg = average_stop(tp.p[use], tp.R[use], tp.covariance[use])
        d, a = pose_deviations(tp.p[use], tp.R[use], avg.T_world_tracker.t, avg.T_world_tracker.R)
        if np.quantile(d, 0.9) > options.max_spread_m or np.quantile(a, 0.9) > options.max_spread_rad:
            s.reason = (f"moving: the settled poses spread {1e3 * float(np.quantile(d, 0.9)):.2f} mm / "
                        f"{math.degrees(float(np.quantile(a, 0.9))):.3f} deg")
            continue
        s.tracker, s.covariance, s.samples = avg.T_world_tracker, avg.covariance, avg.samples
        s.extra["dropped_samples"] = avg.dropped
        s.extra["scatter"] = avg.scatter
        s.used = True


@dataclass(frozen=True)
class CellResult:
    """``X = T_tool_tracker``, ``Y = T_base_world``, the solver used, every stop, the evaluation over
    the used stops (position errors in the cell), ``residual`` (RMS metres) and messages."""

    X: Transform
    Y: Transform
    method: str
    stops: list[StopResult]
    evaluation: CellEvaluation
    residual_m: float
    residual_rotation_rad: float
    sigma_X: dict | None
    sigma_Y: dict | None
    stop_covariance_scale: float | None
    messages: list[str]

    @property
    def used(self) -> list[StopResult]:
        return [s for s in self.stops if s.used]


def _trackers(used: list[StopResult]) -> list[Transform]:
    out = [s.tracker for s in used]
    assert all(T is not None for T in out)
    return out  # type: ignore[return-value]


def _solve(used: list[StopResult], method: str, robot_noise: NoiseModel | None, weighted: bool
           ) -> tuple[Transform, Transform, dict | None, dict | None, float | None, ArrayF | None]:
    A = [s.T_base_tool for s in used]
    B = _trackers(used)
    if method == "yb":
        C = np.array([s.covariance for s in used]) if weighted else None
        r = solve_ax_yb(A, B, stop_covariances=C, robot_noise=robot_noise if weighted else None)
        sx = r.covariance_X.as_dict() if r.covariance_X else None
        sy = r.covariance_Y.as_dict() if r.covariance_Y else None
        return r.T_tool_tracker, r.T_base_world, sx, sy, r.stop_covariance_scale, r.normalized_residuals
    h = solve_ax_xb(A, B)
    Y = estimate_cell_transform(A, B, h.T_tool_tracker).T_base_world
    return h.T_tool_tracker, Y, h.covariance.as_dict() if h.covariance else None, None, None, None


def calibrate_cell(tp: TrackedPoses, log: list[RobotStop], method: str = "yb",
                   robot_noise: NoiseModel | None = None, options: CellOptions = CellOptions(),
                   weighted: bool = True) -> CellResult:
    """X and Y from tracked poses and the robot log (the module docstring's steps)."""
    if method not in ("yb", "xb"):
        raise ValueError(f"method must be 'yb' or 'xb', got {method!r}")
    stops, messages = pair_stops(tp, log, options)
    average_stops(tp, stops, options)
    used = [s for s in stops if s.used]
    if len(used) < 3:
        reasons = "; ".join(f"line {s.line}: {s.reason}" for s in stops if not s.used)[:400]
        raise InsufficientDataError(f"only {len(used)} of {len(stops)} stops are usable (at least 3 needed)"
                                    + (f": {reasons}" if reasons else ""))
    check_motions_agree(used, options.max_motion_mismatch_rad)
    X, Y, sx, sy, scale, nres = _solve(used, method, robot_noise, weighted)
    n_out = 0
    for _ in range(options.outlier_rounds):  # outliers: a residual far beyond the others' (robust z)
        res = stop_residuals([s.T_base_tool for s in used], _trackers(used), X, Y)
        score = np.sqrt(np.sum(nres**2, axis=1)) if nres is not None else _plain_score(res)
        med = float(np.median(score))
        mad = float(np.median(np.abs(score - med))) * 1.4826
        out = score > med + options.outlier_k * max(mad, 1e-12)
        if not np.any(out) or len(used) - int(out.sum()) < 3 or n_out + int(out.sum()) > len(stops) // 3:
            break
        for s, o, z in zip(used, out, score, strict=True):
            if o:
                s.used = False
                s.reason = f"outlier: its residual is {z / max(med, 1e-300):.1f} times the median stop's"
        n_out += int(out.sum())
        used = [s for s in stops if s.used]
        X, Y, sx, sy, scale, nres = _solve(used, method, robot_noise, weighted)
    if n_out:
        messages.append(f"{n_out} stop(s) left out as outliers after a first solve")
    A = [s.T_base_tool for s in used]
    B = _trackers(used)
    ev = evaluate_cell(A, B, X, Y)
    res = stop_residuals(A, B, X, Y)
    for s, r in zip(used, res, strict=True):
        s.residual = r
    return CellResult(X, Y, "AX=YB" if method == "yb" else "AX=XB", stops, ev,
                      float(np.sqrt(np.mean(np.sum(ev.errors_m**2, axis=1)))),
                      float(np.sqrt(np.mean(ev.rotation_errors_rad**2))), sx, sy, scale, messages)


def check_motions_agree(used: list[StopResult], max_mismatch_rad: float) -> None:
    """The rotation angle between two stops is the same for the tool and for the tracker on it (an
    invariant of ``A_ij X = X B_ij``); ``InconsistentDataError`` when the median difference over all pairs
    exceeds ``max_mismatch_rad`` (a robot log that is not this capture's, or rows out of order)."""
    A = [s.T_base_tool for s in used]
    B = _trackers(used)
    m = relative_motions(A, B, "all")
    d = np.abs(np.linalg.norm(so3_log_batch(m.RA), axis=1) - np.linalg.norm(so3_log_batch(m.RB), axis=1))
    med = float(np.median(d))
    if med > max_mismatch_rad:
        raise InconsistentDataError(
            f"the tracker's rotations between stops differ from the robot's by {math.degrees(med):.2f} deg "
            f"(median over {len(d)} pairs of stops; a few hundredths are expected): is the robot log this "
            "capture's, are its rows in the robot's order, is the tracker on the flange?")


def _plain_score(res: ArrayF) -> ArrayF:
    """Residual size with rotation and translation each scaled by its RMS (no covariances at hand)."""
    sr = float(np.sqrt(np.mean(res[:, :3] ** 2))) or 1.0
    st = float(np.sqrt(np.mean(res[:, 3:] ** 2))) or 1.0
    return np.sqrt(np.sum((res[:, :3] / sr) ** 2, axis=1) + np.sum((res[:, 3:] / st) ** 2, axis=1))


def stop_pairs(tp: TrackedPoses, log: list[RobotStop], options: CellOptions = CellOptions()
               ) -> tuple[list[StopResult], list[str]]:
    """The stops of a run (paired, settled, averaged; nothing solved): for ``calibrate evaluate``."""
    stops, messages = pair_stops(tp, log, options)
    average_stops(tp, stops, options)
    return stops, messages
