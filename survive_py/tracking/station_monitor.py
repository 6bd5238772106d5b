"""Station-move detection during tracking: a bumped base station is seen, quarantined, re-solved.

Every estimator shows the monitor each sweep (fusion) or each window's per-station angles (sweep)
with its residuals at the pose *predicted before that light is used* (fusion: the IMU-propagated
state; sweep: the last pose carried by the fitted twist).  A station that moved shows a sudden,
persistent offset in its own residuals while the other stations keep fitting:

1. **Suspect** (the first sweep off): the sweep's median absolute residual is above ``off_rad``
   and ``off_ratio`` times the recent level of another station of the same device, which itself
   fits (below ``fit_rad``).  From then on the station's light is *quarantined*: kept out of every
   device's solve (so the bump cannot drag the pose), and held for the re-solve.
2. **Moved** (``confirm_sweeps`` off sweeps in a row): a ``station_moved``
   :class:`survive_py.tracking.tracking_events.TrackingEvent` is recorded (in :attr:`events`) with a
   first estimate of the shift and rotation (a quick re-solve on the held sweeps at the filtered
   poses).  ``clear_sweeps`` fitting sweeps in a row instead clear a suspicion (a burst of
   reflections, not a move).
3. **Re-solve** (:func:`solver.station_resolve.resolve_station`): once ``resolve_s`` of the station's
   light has been held after the move (the first ``settle_s`` after the first off sweep left out:
   the bump's own motion), its pose is solved from those hits at the device poses the estimators
   gave (the smoothed ones where already out), the world held by the other stations.  The new pose
   replaces the old one (:class:`survive_py.tracking.station_setup.StationRegistry`, every device's
   estimator told through ``on_replace``), the quarantine ends and tracking goes on with it.  If the
   window's two halves (fusion) give poses further apart than 3 mm / 0.05 deg and than their
   covariances allow (chi-square over ``steady_chi2``: the station was still moving, a slow push
   rather than a knock), the first half is dropped and the collection goes on (at most three
   times); a fit worse than ``resolve_max_rms_rad`` starts it again.

**A pose that never fitted** (fewer than ``established_sweeps`` fitting sweeps before it went off,
e.g. a station solved late from a few windows) is re-solved the same way, with a message instead
of an event: the station did not move, its first pose was poor.

**One station only.**  A device that sees no other station cannot tell "the station moved" from
"the device moved" by the light alone.  The IMU can: while the estimator calls the device still
(fusion: zero-velocity keyframes), a jump of the only station's residuals is a station move (it
is confirmed after ``single_confirm_sweeps``); while the device moves, nothing is decided.  The
sweep estimator has no IMU: it decides only with another station in view.

All times are device ticks (48 MHz); residuals radians; shifts metres; rotations degrees.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from solver.robust_stats import abs_median
from solver.se3 import Transform
from solver.station_resolve import StationResolve, resolve_station
from solver.units import GRAVITY_M_S2, TICKS_PER_SECOND
from survive_py.tracking.tracking_events import TrackingEvent

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MonitorOptions:
    """Thresholds of the station monitor (module docstring); radians, seconds."""

    enabled: bool = True
    off_rad: float = 2e-3
    sweep_off_rad: float = 2e-3  # the sweep estimator's (no IMU: its prediction is the last pose)
    moving_factor: float = 2.5  # off_rad times this while the device is not at rest
    off_ratio: float = 6.0
    fit_rad: float = 1e-3
    confirm_sweeps: int = 8
    single_confirm_sweeps: int = 10
    clear_sweeps: int = 4
    recent_s: float = 0.15
    settle_s: float = 0.1
    resolve_s: float = 0.6
    resolve_wait_s: float = 0.6  # at most this long after resolve_s for the smoothed poses
    min_resolve_hits: int = 120
    resolve_max_rms_rad: float = 4e-4
    steady_chi2: float = 50.0  # the two halves of the re-solve window agree within this (else: still moving)
    sigma_rad: float = 1e-4
    warmup_s: float = 1.0  # after an estimator (re)starts, its predictions are not judged
    established_sweeps: int = 50  # a station whose pose never fitted this many sweeps did not move: its
    # first pose was poor (a late solve); it is re-solved the same way, without a station_moved event

    def __post_init__(self) -> None:
        for name in ("off_rad", "off_ratio", "fit_rad", "recent_s", "resolve_s", "sigma_rad"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"MonitorOptions.{name} must be positive, got {v!r}")


def world_points(T_world_device: np.ndarray, velocity: np.ndarray, body: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Sensor positions (N, 3) in the world at each hit of a fusion sweep: ``R b + t + v dt + g dt^2 / 2``
    (``solver.sweep_factor``'s model; ``body`` in the keyframe's body frame, ``dt`` s after it)."""
    M = np.asarray(T_world_device, float)
    p = np.asarray(body, float) @ M[:3, :3].T + M[:3, 3] + np.outer(dt, np.asarray(velocity, float))
    p[:, 2] -= 0.5 * GRAVITY_M_S2 * np.asarray(dt, float) ** 2
    return p


def _apart(a: StationResolve, b: StationResolve, chi2: float) -> bool:
    """The two re-solves differ by more than 3 mm or 0.05 deg, and by more than their covariances
    allow (chi-square of the 6-vector difference over ``chi2``)."""
    from solver.se3 import so3_log

    rel = a.T_world_station.inverse() @ b.T_world_station
    d = np.concatenate([so3_log(rel.R), rel.t])
    if np.linalg.norm(rel.t) <= 3e-3 and np.degrees(np.linalg.norm(d[:3])) <= 0.05:
        return False  # close enough either way
    if a.covariance is None or b.covariance is None:
        return True
    try:
        return bool(d @ np.linalg.solve(a.covariance + b.covariance, d) > chi2)
    except np.linalg.LinAlgError:
        return False


@dataclass
class _Held:
    """One quarantined sweep (or one window's hits of the station)."""

    device: str
    key: int | None  # the estimator's keyframe index (fusion), for the smoothed pose later
    timecode: int
    axis: np.ndarray
    angle: np.ndarray
    body: np.ndarray | None  # fusion: keyframe body frame and dt (s) per hit
    dt: np.ndarray | None
    points: np.ndarray  # (N, 3) world positions at the pose known so far
    smoothed: bool = False


@dataclass
class _Station:
    state: str = "ok"  # ok | suspect | moved
    off: int = 0
    fit: int = 0
    since: int = 0  # first off sweep (ticks)
    device: str = ""
    single: bool = False
    held: list[_Held] = field(default_factory=list)
    event_index: int | None = None
    confirmed_tc: int = 0
    attempts: int = 0
    seen: set = field(default_factory=set)  # sweep estimator: (axis, sensor, hit ticks) already held
    fitted: int = 0  # sweeps that fitted since the station's pose was set
    halvings: int = 0  # re-solve windows cut because the station was still moving (at most 3)
    vetoes: int = 0  # fitting sweeps of other devices while suspected
    established: bool = False  # it had fitted (established_sweeps) before it went off


class StationMonitor:
    """Watches per-station residuals of every device's estimator (module docstring).

    :param stations: lighthouse -> :class:`solver.measurements.StationModel` (the registry's live
        ``models``), read for the current poses and calibrations.
    :param on_replace: ``on_replace(lighthouse, T_world_station, source)`` sets a re-solved pose.
    :param pose_source: ``pose_source(lighthouse)``: where the station's pose came from (messages).
    """

    def __init__(self, stations, on_replace: Callable[[int, Transform, str], None],
                 options: MonitorOptions = MonitorOptions(), pose_source: Callable[[int], str] | None = None) -> None:
        self.stations = stations
        self.pose_source = pose_source
        self.on_replace = on_replace
        self.o = options
        self.events: list[TrackingEvent] = []
        self.messages: list[str] = []
        self.state: dict[int, _Station] = {}
        self._recent: dict[tuple[str, int], deque] = {}  # (device, lighthouse) -> the last 4 sweeps' median |r|
        self._level: dict[tuple[str, int], tuple[int, float]] = {}  # -> (ticks of the last, median of those 4)
        self._started: dict[str, int] = {}
        self.resolves: list[tuple[int, StationResolve]] = []  # every final re-solve (lighthouse, result)
        self.trace: list[tuple[str, int, int, float]] | None = None  # (device, lighthouse, ticks, median |r|) if set
        self._pending_windows: dict[str, tuple] = {}
        self._floor: dict[tuple[str, int], deque] = {}  # (device, lighthouse) -> the last 200 fitting sweeps' levels
        self._floor_med: dict[tuple[str, int], float] = {}
        self._floor_n: dict[tuple[str, int], int] = {}

    def _note(self, text: str) -> None:
        """Record ``text`` in ``messages`` and log it (the command line prints log records)."""
        self.messages.append(text)
        log.info(text)

    # ------------------------------------------------------------------ queries
    def quarantined(self, lighthouse: int) -> bool:
        st = self.state.get(lighthouse)
        return st is not None and st.state != "ok"

    def started(self, device: str, timecode: int) -> None:
        """An estimator (re)started tracking at ``timecode``: its first predictions are not judged."""
        self._started[device] = int(timecode)

    # ------------------------------------------------------------------ evidence
    def _others_level(self, device: str, lighthouse: int, tc: int) -> float | None:
        """The lowest recent residual level of the device's other stations (None: none in view)."""
        best = None
        horizon = int(self.o.recent_s * TICKS_PER_SECOND)
        for (dev, k), (t_last, lvl) in self._level.items():
            if dev != device or k == lighthouse or tc - t_last > horizon or self.quarantined(k):
                continue
            best = lvl if best is None or lvl < best else best
        return best

    def _level_update(self, device: str, lighthouse: int, tc: int, med: float, fits: bool) -> None:
        """A sweep that was not off: the station's recent level (median of the last 4) and, if it
        fitted, its usual level (median of the last 200 fitting sweeps, refreshed every 25)."""
        key = (device, lighthouse)
        dq = self._recent.get(key)
        if dq is None:
            dq = self._recent[key] = deque(maxlen=4)
        dq.append(med)
        v = sorted(dq)
        n = len(v)
        self._level[key] = (tc, v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2]))
        if fits:
            fl = self._floor.get(key)
            if fl is None:
                fl = self._floor[key] = deque(maxlen=200)
            fl.append(med)
            if len(fl) >= 20 and (len(fl) < 200 or self._floor_n.get(key, 0) % 25 == 0):
                self._floor_med[key] = float(np.median(np.fromiter(fl, float, len(fl))))  # (a deque: 30x slower)
            self._floor_n[key] = self._floor_n.get(key, 0) + 1

    def check(self, device: str, lighthouse: int, timecode: int, residuals_rad: np.ndarray, still: bool | None,
              trusted: bool = True, off_rad: float | None = None) -> bool:
        """One sweep's (or window's) residuals of ``lighthouse`` at the predicted pose; True: use the
        light, False: it is quarantined (hold it with :meth:`hold`).  ``off_rad`` overrides the
        option's."""
        off_thr = self.o.off_rad if off_rad is None else off_rad
        if not self.o.enabled:
            return True
        med, n = abs_median(residuals_rad)
        if n == 0:
            return not self.quarantined(lighthouse)
        tc = int(timecode)
        if self.trace is not None:
            self.trace.append((device, lighthouse, tc, med))
        st = self.state.get(lighthouse)
        if st is None:
            st = self.state[lighthouse] = _Station()
        t0 = self._started.get(device)
        warm = trusted and (t0 is None or tc - t0 >= self.o.warmup_s * TICKS_PER_SECOND)
        if still is False:  # in motion the prediction is rougher (real IMUs): a larger step is needed
            off_thr *= self.o.moving_factor
        floor = self._floor_med.get((device, lighthouse))
        if floor is not None:  # above the station's own usual level on this device, too
            off_thr = max(off_thr, self.o.off_ratio * floor)
        others = self._others_level(device, lighthouse, tc)
        if others is not None:
            off = med > off_thr and others < self.o.fit_rad and med > self.o.off_ratio * others
            single = False
        else:  # no other station in view: only the IMU's "still" can tell the station moved
            off = bool(still) and med > off_thr
            single = True
        fits = med < max(self.o.fit_rad, 3 * (others if others is not None else 0.0))
        if st.state == "ok":
            if not off:
                self._level_update(device, lighthouse, tc, med, fits)
                if fits:
                    st.fitted += 1
            if off and warm:
                st.state, st.off, st.fit, st.since, st.device, st.single = "suspect", 1, 0, tc, device, single
                st.vetoes = 0
                st.established = st.fitted >= self.o.established_sweeps
                st.held = []
                return False
            return True
        if st.state != "ok" and device != st.device and fits and not off and warm:
            # another device sees the station where it was: the station did not move (the suspect
            # device's light is off for its own reasons: reflections, its model)
            st.vetoes += 1
            if st.vetoes >= self.o.clear_sweeps:
                if st.event_index is not None and st.event_index >= 0:
                    self._note(f"lighthouse {lighthouse}: {device} still sees it where it was; "
                                         f"the move seen by {st.device} is withdrawn")
                st.state, st.off, st.fit, st.held, st.vetoes = "ok", 0, 0, [], 0
                return True
            return False
        if st.state == "suspect":
            if off:
                st.off += 1
                st.fit = 0
                st.single = st.single and single
                need = self.o.single_confirm_sweeps if st.single else self.o.confirm_sweeps
                if st.off >= need:
                    self._confirm(lighthouse, st, tc)
            elif fits:
                st.fit += 1
                if st.fit >= self.o.clear_sweeps:
                    st.state, st.off, st.fit, st.held = "ok", 0, 0, []
                    self._level_update(device, lighthouse, tc, med, False)
                    return True
            return False
        # moved: everything of the station is held until it is re-solved
        return False

    def hold(self, device: str, lighthouse: int, timecode: int, axis, angle, points_world, key: int | None = None,
             body=None, dt=None, final: bool = False) -> None:
        """Keep a quarantined sweep for the re-solve: its hits' axes, angles, and the sensors' world
        positions at the pose known now (fusion: also the keyframe ``key`` and the body points and
        times, so that :meth:`on_pose` can move them to the smoothed pose; ``final``: the pose is the
        estimator's last word on it)."""
        st = self.state.get(lighthouse)
        if st is None or st.state == "ok":
            return
        st.held.append(_Held(device, key, int(timecode), np.asarray(axis, np.int64), np.asarray(angle, float),
                             None if body is None else np.asarray(body, float),
                             None if dt is None else np.asarray(dt, float), np.asarray(points_world, float), final))
        if st.state == "moved":
            if st.event_index is None:
                self._announce(lighthouse, st, int(timecode),
                               int(timecode) - st.confirmed_tc >= self.EVENT_DELAY_S * TICKS_PER_SECOND)
            self._maybe_resolve(lighthouse, st, int(timecode))

    # ------------------------------------------------------------------ the estimators' hooks
    def without_quarantined(self, w):
        """A solve window without the angles of quarantined stations (an estimator's (re)start)."""
        bad = [k for k in w.meas.stations() if self.quarantined(int(k))]
        if not bad:
            return w
        from dataclasses import replace as dc_replace

        keep = ~np.isin(w.meas.station, bad)
        return dc_replace(w, meas=w.meas.select(keep), hit_timecode=w.hit_timecode[keep])

    def fusion_sweep(self, device: str, lighthouse: int, timecode: int, residuals_rad: np.ndarray, still: bool,
                     trusted: bool, key: int, T_world_device: np.ndarray, velocity: np.ndarray, data) -> bool:
        """The fusion estimator's hook: one sweep (``data``: its :class:`solver.sweep_factor.SweepData`)
        with its residuals at the predicted state ``T_world_device`` (4x4), ``velocity`` of keyframe
        ``key``; True: use it, False: quarantined (and held)."""
        if self.check(device, lighthouse, timecode, residuals_rad, still, trusted):
            return True
        self.hold(device, lighthouse, timecode, data.axis, data.angle,
                  world_points(T_world_device, velocity, data.body, data.dt), key, data.body, data.dt)
        return False

    def sweep_window(self, device: str, w, T_pred: Transform | None, points_device: np.ndarray,
                     still: bool | None, trusted: bool = True) -> object:
        """The sweep estimator's hook: one solve window ``w`` (:class:`SolveWindow`) before its solve,
        judged per station at the predicted pose ``T_pred``; returns the window without the
        quarantined stations' angles (which are held until :meth:`window_solved` gives the pose)."""
        from solver.station_resolve import station_residuals

        m = w.meas
        drop: list[int] = []
        for k in m.stations():
            k = int(k)
            sel = (m.station == k) & np.isfinite(m.angle) & (m.sensor >= 0) & (m.sensor < len(points_device))
            st_model = self.stations.get(k)
            if T_pred is None or st_model is None or st_model.calibration is None or st_model.T_world_station is None:
                if self.quarantined(k):
                    drop.append(k)
                continue
            if not np.any(sel):
                continue
            r = station_residuals(T_pred.apply(points_device[m.sensor[sel]]), m.axis[sel], m.angle[sel],
                                  st_model.T_world_station, st_model.calibration, int(st_model.generation))
            if not self.check(device, k, int(w.timecode), r, still, trusted, self.o.sweep_off_rad):
                drop.append(k)
        self._pending_windows[device] = (w, drop)
        if not drop:
            return w
        from dataclasses import replace as dc_replace

        keep = ~np.isin(m.station, drop)
        return dc_replace(w, meas=m.select(keep), hit_timecode=w.hit_timecode[keep])

    def window_solved(self, device: str, T_world_device: Transform | None, points_device: np.ndarray,
                      slow: bool) -> None:
        """The sweep estimator's pose of the window last given to :meth:`sweep_window`: the
        quarantined stations' angles of it are held at that pose (only while the device is ``slow``:
        a window's sweeps span ~20 ms, and a solve window has one pose)."""
        w, drop = self._pending_windows.pop(device, (None, []))
        if w is None or not drop or T_world_device is None or not slow:
            return
        m = w.meas
        for k in drop:
            sel = (m.station == k) & np.isfinite(m.angle) & (m.sensor >= 0) & (m.sensor < len(points_device))
            st = self.state.get(k)
            if not np.any(sel) or st is None or st.state == "ok":
                continue
            keys = list(zip(m.axis[sel].tolist(), m.sensor[sel].tolist(), w.hit_timecode[sel].tolist()))
            new = np.array([key not in st.seen for key in keys], bool)  # windows share sweeps: each hit once
            st.seen.update(keys)
            if not np.any(new):
                continue
            idx = np.flatnonzero(sel)[new]
            self.hold(device, k, int(w.timecode), m.axis[idx], m.angle[idx],
                      T_world_device.apply(points_device[m.sensor[idx]]), final=True)

    def on_pose(self, device: str, key: int, T_world_device: np.ndarray, velocity: np.ndarray) -> None:
        """A keyframe's final (smoothed) state: held sweeps of that keyframe move to it."""
        for st in self.state.values():
            if st.state == "ok" or not st.held:
                continue
            for h in st.held:
                if h.key == key and h.device == device and h.body is not None:
                    h.points = world_points(T_world_device, velocity, h.body, h.dt)
                    h.smoothed = True

    # ------------------------------------------------------------------ decisions
    def _usable(self, st: _Station) -> list[_Held]:
        t_from = st.since + int(self.o.settle_s * TICKS_PER_SECOND)
        return [h for h in st.held if h.timecode >= t_from]

    def _solve(self, lighthouse: int, held: list[_Held]) -> StationResolve | None:
        m = self.stations.get(lighthouse)
        if m is None or m.calibration is None or m.T_world_station is None or not held:
            return None
        P = np.concatenate([h.points for h in held])
        ax = np.concatenate([h.axis for h in held])
        an = np.concatenate([h.angle for h in held])
        return resolve_station(P, ax, an, m.T_world_station, m.calibration, int(m.generation), self.o.sigma_rad,
                               min_hits=min(self.o.min_resolve_hits, 24))

    def _source(self, lighthouse: int) -> str:
        return self.pose_source(lighthouse) if self.pose_source is not None else "as set"

    def _confirm(self, lighthouse: int, st: _Station, tc: int) -> None:
        """The move is certain: the event follows once a first estimate is possible (:meth:`_announce`)."""
        st.state = "moved"
        st.event_index = None
        st.confirmed_tc = tc

    def _announce(self, lighthouse: int, st: _Station, tc: int, force: bool) -> None:
        """Record the ``station_moved`` event, with a first estimate of the move from the held sweeps
        at the filtered poses once they hold ``EVENT_HITS`` hits (or without one when ``force``)."""
        hits = sum(len(h.angle) for h in st.held)
        if hits < self.EVENT_HITS and not force:
            return
        old = self.stations.get(lighthouse)
        if not st.established:  # its pose never fitted: a poor first solve, not a move
            st.event_index = -1
            self._note(f"lighthouse {lighthouse}: its pose ({self._source(lighthouse)}) never fitted the "
                                 "light; re-solving it from the other stations")
            return
        res = self._solve(lighthouse, st.held)
        shift = rot = None
        detail = "quarantined, re-solving from the other stations"
        if res is not None and res.T_world_station is not None and old is not None and old.T_world_station is not None:
            shift = old.T_world_station.distance_to(res.T_world_station)
            rot = float(np.degrees(old.T_world_station.rotation_angle_to(res.T_world_station)))
            detail += f" (first estimate from {res.hits_used} hits)"
        if st.single:
            detail += "; only this station in view, the IMU says the device is still"
        ev = TrackingEvent("station_moved", st.confirmed_tc, device=st.device, lighthouse=int(lighthouse),
                           shift_m=shift, rotation_deg=rot, detail=detail,
                           extra={"first_off_timecode": int(st.since), "estimated_at_timecode": int(tc),
                                  "single_station": bool(st.single)})
        st.event_index = len(self.events)
        self.events.append(ev)

    EVENT_HITS = 48  # hits held before the event's first estimate of the move
    EVENT_DELAY_S = 0.3  # at the latest this long after the confirmation, the event goes without one

    def _maybe_resolve(self, lighthouse: int, st: _Station, now: int) -> None:
        usable = self._usable(st)
        if not usable:
            return
        span = now - usable[0].timecode
        need = int(self.o.resolve_s * TICKS_PER_SECOND)
        if span < need:
            return
        window = [h for h in usable if h.timecode <= usable[0].timecode + need]
        done = sum(h.smoothed for h in window) / len(window)
        fusion = any(h.body is not None for h in window)
        if fusion and done < 0.9 and span < need + int(self.o.resolve_wait_s * TICKS_PER_SECOND) and not st.single:
            return
        hits = sum(len(h.angle) for h in window)
        if hits < self.o.min_resolve_hits:
            if span > 4 * need:
                st.held = [h for h in st.held if h.timecode > now - need]
            return
        half = len(window) // 2
        a = b = None
        if fusion and st.halvings < 3:  # (the sweep estimator's one-window poses are too noisy for this test)
            a, b = self._solve(lighthouse, window[:half]), self._solve(lighthouse, window[half:])
        if a is not None and b is not None and a.ok and b.ok and _apart(a, b, self.o.steady_chi2):
            st.halvings += 1
            # the station was still moving in the first half: wait for more of the second
            st.held = [h for h in st.held if h.timecode >= window[half].timecode]
            st.since = window[half].timecode - int(self.o.settle_s * TICKS_PER_SECOND)
            return
        res = self._solve(lighthouse, window)
        st.attempts += 1
        if res is None or not res.ok or not (res.rms_rad <= self.o.resolve_max_rms_rad):
            self._note(f"lighthouse {lighthouse}: re-solve did not fit "
                                 f"({'no result' if res is None else f'{res.rms_rad:.2e} rad, {res.message}'}); "
                                 "collecting again")
            st.held = [h for h in st.held if h.timecode > window[-1].timecode]
            st.since = window[-1].timecode - int(self.o.settle_s * TICKS_PER_SECOND)
            return
        old = self.stations[lighthouse].T_world_station
        self.resolves.append((lighthouse, res))
        self._note(
            f"lighthouse {lighthouse}: re-solved with the other stations fixed, from {res.hits_used} hits "
            f"({sum(h.smoothed for h in window)}/{len(window)} sweeps at smoothed poses), residual "
            f"{res.rms_rad:.2e} rad, 1-sigma {res.position_sigma_m() * 1e3:.2f} mm; changed by "
            f"{old.distance_to(res.T_world_station) * 1e3:.1f} mm / "
            f"{np.degrees(old.rotation_angle_to(res.T_world_station)):.2f} deg")
        self.on_replace(lighthouse, res.T_world_station, "re-solved after a move (others fixed)" if st.established
                        else "re-solved from the light (others fixed)")
        st.state, st.off, st.fit, st.held, st.seen, st.fitted, st.halvings = "ok", 0, 0, [], set(), 0, 0
        for d in (self._recent, self._level, self._floor, self._floor_med, self._floor_n):
            for key in [k for k in d if k[1] == lighthouse]:
                del d[key]
