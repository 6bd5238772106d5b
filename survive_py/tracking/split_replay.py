"""A capture replayed on two cores: its second half tracked by a second process at the same time.

The fusion estimator's smoothed keyframe depends on the light and IMU within its lag window (2.5 s)
and hardly on anything older: it starts from one PnP solve and is at the noise within a few
keyframes.  So after the station survey (the same stations for the whole capture), a second
process forked from the pipeline tracks the capture from a batch near its middle while this one
tracks the first part.  In device time (per device, on its own clock; batches are the decoded
capture's stretches, the same in every pass: ``SurveyResult.batch_starts``)::

    0 ............ start ....... split ...... stop .......................... end
    this:   tracks ---------------------------->|  then decodes only (configurations, OOTX, faults)
    second: decodes only ->| tracks: warm-up,   | records kept --------------------->
                           | records dropped    |

* ``split`` is ``WARMUP_S`` after ``start``, ``stop`` the lag, one smoother update's span
  (``FusionOptions.update_span_s``) and ``MARGIN_S`` after the split
  (every record before the split is written by then, as one process writes it; this process's
  last batch is cut there, the second's first batch at the start).  The start gives the two
  processes stretches that end together (:func:`plan_split`), with the seam moved into the nearest
  stop of the survey that every station saw (:func:`_seam`), where the estimate is best
  determined.  This process decodes the rest for its capture summary, registry and a fault at the
  end: those of the whole capture.
* Records of a device before its split come from this process, the later ones from the second
  (packed for the way back: :func:`survive_py.tracking.pose_record.pack_records`).  Counters
  (``FusionEstimator.stats``, the gravity sum, hit flags, clipped IMU samples) are this process's
  before the batch after the start plus the second's from there on.
* One process keeps the whole run (:func:`eligible`) for ``--hits`` logs, ``max_seconds``, the
  low-latency and batch outputs, the sweep estimator, no survey, or a station the survey found
  moved between stops.
* Speculative: the second process's records stand only if nothing set the two runs apart; else
  this process goes on alone and the result is one process's.  It goes on alone when, by its stop,
  it has raised a health event (a moved station: the second would not know of it) or a keyframe
  before the split is still unwritten (a device that went quiet), when the second's warm-up did not
  settle (an event there, or a device seen before the start that it did not track for
  ``SETTLE_S`` before the split), when the two did not learn alike by the split (the IMU's white
  noise, its relative error learned in motion, the light's residual floor:
  ``FusionEstimator.learned``; a real IMU's scale error, learned over fast moves, would otherwise
  be missing from the second's first moves), or when the second process failed.  Events the second raises
  after the split (a station it found moved) are the run's, with that station's new pose.  (The
  second's station monitor starts without history, as at a capture's start.)

Measured (``bench/track.py``, the 60 s LH2 capture on this 2-core machine) in docs/tracking.md;
the records after the split differ from one process's by microns, and by up to 0.05 mm at a stop
under a one-station occlusion soon after the seam, whose range rests on the IMU's bias (the two
runs' estimates of it differ within its noise) (``tests/tracking/test_split_replay.py``).
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import sys
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from decoder.columns import EventColumns
from decoder.timecode import TICKS_PER_SECOND
from survive_py.tracking.pose_record import pack_records, unpack_records

SEAM_MARGIN_S = 0.5
"""The split is placed at least this far inside a stop of the survey (:func:`_seam`) ..."""
SEAM_SHIFT = 0.15
"""... when one is within this fraction of the capture from the balanced split."""
MIN_CAPTURE_S = 30.0
"""Captures shorter than this keep one process (the fork and the warm-up would cost more than they save)."""
WARMUP_S = 4.0
"""The second process tracks this much (at least, whole batches) before its first kept record."""
SETTLE_S = 1.0
"""... and must have tracked each device without a re-initialisation for this long before it."""
MARGIN_S = 0.3
"""The first process tracks this much beyond the split plus the lag (light decoding lags the IMU)."""
LEARNED_REL = 0.25
"""How far the two runs' learned IMU noise and light floor may differ at the split (a fraction)."""
SECOND_LONGER_S = 1.0
"""Seconds of capture the second process's stretch is longer than the first's: the first also hands
its records out (to be written) as it tracks, the second's come back in one piece at its end, which
costs less; so both end together (measured on the 60 s capture: 3 s the other way ended the second
0.2 s early)."""



@dataclass(frozen=True)
class SplitPlan:
    """Where a capture splits: per device, timecodes (ticks), and the batches they fall in.  The
    second process tracks from ``start_tc`` (within ``start_batch``) and keeps its records from
    ``split_tc`` on; the first tracks up to ``stop_tc``.  Both take their counters at the start of
    ``tally_batch`` (the one after ``start_batch``): the first's before it and the second's after it
    add up to the whole capture's."""

    start_tc: dict[str, int]
    split_tc: dict[str, int]
    stop_tc: dict[str, int]
    start_batch: int
    verdict_batch: int  # the second says, before it, whether its warm-up settled (the first batch past the split)
    stop_batch: int  # the last batch the first process tracks (up to stop_tc)
    fresh: frozenset[str] = frozenset()  # devices first seen from start_batch on: both runs start them alike

    @property
    def tally_batch(self) -> int:
        return self.start_batch + 1


def _seam(split_main: int, stops, stops_off: int, span: int) -> int:
    """The split (main device's ticks) moved into the nearest stop that saw the most stations, at
    least ``SEAM_MARGIN_S`` inside it, when that is within ``SEAM_SHIFT`` of the capture's ``span``;
    else ``split_main``.  ``stops``: (first, last timecode, stations seen) on a clock ``stops_off``
    ahead of the main device's."""
    margin = int(SEAM_MARGIN_S * TICKS_PER_SECOND)
    most = max(x[2] for x in stops)
    good = [(a - stops_off, b - stops_off) for a, b, n in stops if n == most and b - a >= 2 * margin]
    best = None
    for a, b in good:
        s = min(max(split_main, a + margin), b - margin)
        if best is None or abs(s - split_main) < abs(best - split_main):
            best = s
    return best if best is not None and abs(best - split_main) <= SEAM_SHIFT * span else split_main


def plan_split(batch_starts, lag_s: float, warmup_s: float = WARMUP_S, min_s: float = MIN_CAPTURE_S,
               stops=(), stops_device: str | None = None) -> SplitPlan | None:
    """Where to split a capture with these batches (``batch_starts``: per batch, {device: its first
    timecode there}), or None when it is too short (``min_s`` of the longest-running device) or its
    batches too coarse.  The second process starts at ``start`` and keeps its records from
    ``warmup_s`` after it; the first tracks up to ``lag_s + MARGIN_S`` after that split (``lag_s``:
    how long after its time a keyframe is written at most, the smoother's lag and an update's span).  The start
    makes the second's stretch ``SECOND_LONGER_S`` longer than the first's; decoding what one skips
    costs next to nothing.  The capture's end is its last batch's start plus a median batch."""
    starts = list(batch_starts)
    devs = sorted({d for b in starts for d in b})
    if len(starts) < 3 or not devs:
        return None
    first = {d: next(b[d] for b in starts if d in b) for d in devs}
    last = {d: next(b[d] for b in reversed(starts) if d in b) for d in devs}
    main = max(devs, key=lambda d: last[d] - first[d])
    t = [b.get(main) for b in starts]
    known = [x for x in t if x is not None]
    end = last[main] + int(np.median(np.diff(known))) if len(known) >= 2 else last[main]
    tps = TICKS_PER_SECOND
    if end - first[main] < min_s * tps:
        return None
    warm, after = int(warmup_s * tps), int((lag_s + MARGIN_S) * tps)
    # the stretches: start + warm + after - first[main] + SECOND_LONGER_S == end - start
    start_main = (end + first[main] - warm - after - int(SECOND_LONGER_S * tps)) // 2
    if stops and stops_device is not None:  # the seam where the device is at rest and best seen
        shared = [b for b in starts if main in b and stops_device in b]
        if shared:
            near = min(shared, key=lambda b: abs(b[main] - start_main - warm))
            start_main = _seam(start_main + warm, stops, near[stops_device] - near[main], end - first[main]) - warm
    stop_main = start_main + warm + after
    start_batch = max((i for i, ti in enumerate(t) if ti is not None and ti <= start_main), default=None)
    stop_batch = max((i for i, ti in enumerate(t) if ti is not None and ti < stop_main), default=None)
    if start_batch is None or stop_batch is None or start_batch < 1 or stop_batch <= start_batch:
        return None
    if stop_batch >= len(starts) - 1:  # (the second process must have something of its own)
        return None
    both = [b for b in starts if main in b]
    start_tc, split_tc, stop_tc = {}, {}, {}
    for d in devs:  # on each device's clock: its offset to the main device's in the batch nearest the split
        shared = [b for b in both if d in b]
        if not shared:
            continue
        near = min(shared, key=lambda b: abs(b[main] - start_main - warm))
        off = near[d] - near[main]
        start_tc[d], split_tc[d], stop_tc[d] = start_main + off, start_main + warm + off, stop_main + off
    verdict_batch = next((i for i in range(start_batch + 1, len(starts))
                          if all(starts[i].get(d, tc) >= tc for d, tc in split_tc.items())), None)
    if verdict_batch is None:
        return None
    fresh = frozenset(d for d in devs if not any(d in b for b in starts[:start_batch + 1]))
    return SplitPlan(start_tc, split_tc, stop_tc, start_batch, verdict_batch, stop_batch, fresh)


def plan_for(pipe, survey, min_s: float = MIN_CAPTURE_S) -> SplitPlan | None:
    """:func:`plan_split` for a pipeline's fusion options and its survey: the first process tracks
    until every keyframe before the split is written, the smoother's lag and one update's span
    (``FusionOptions.update_span_s``) after it, and ``MARGIN_S`` more."""
    fo = pipe.options.fusion
    return plan_split(survey.batch_starts, fo.lag_s + fo.update_span_s(), min_s=min_s, stops=survey.stops,
                      stops_device=survey.device)


def _cut(cols: list, bound: dict[str, int], below: bool) -> list:
    """The IMU and angle columns of a batch restricted to timecodes below (``below``) or at and
    after each device's ``bound``; the other kinds (OOTX, raw light) only in the part below."""
    out = []
    for c in cols:
        b = bound.get(c.device)
        if c.kind not in ("imu", "angle") or b is None:
            if below:
                out.append(c)
            continue
        keep = (c.cols["timecode"] < b) if below else (c.cols["timecode"] >= b)
        if keep.all():
            out.append(c)
        elif keep.any():
            out.append(EventColumns(c.kind, c.device, c.order[keep], {k: v[keep] for k, v in c.cols.items()}, c.cls))
    return out


def eligible(pipe, survey) -> str | None:
    """Why a replay keeps one process (None: it may split).  ``pipe`` a
    :class:`survive_py.tracking.tracker_pipeline.TrackerPipeline`, ``survey`` its survey result."""
    o = pipe.options
    if o.estimator != "fusion" or o.fusion.output != "smoothed":
        return "only the fusion's smoothed output splits"
    if o.log_hits or o.max_seconds is not None:
        return "--hits and --max-seconds keep one process"
    if survey is None or survey.solution is None or not survey.batch_starts:
        return "no station survey"
    if survey.changes:
        return "a station moved between stops"
    if "fork" not in multiprocessing.get_all_start_methods():
        return "no fork on this platform"
    return None


# ---------------------------------------------------------------------------------------- counters
def tally(pipe) -> dict:
    """The additive counts of a run so far: per device its estimator's numeric ``stats``, gravity
    sum and count and clipped IMU samples; the hit filter's flag totals."""
    devs = {}
    for name, d in pipe.devices.items():
        est = d.estimator
        st = {} if est is None else {k: v for k, v in est.stats.items() if isinstance(v, int)}
        g = None if est is None else (np.array(est.gravity_sum, float), int(est.gravity_n))
        devs[name] = (st, g, int(d.imu_saturated))
    return {"devices": devs, "flags": pipe.hit_filter.flag_totals.copy(), "left_out": int(pipe.hit_filter.left_out)}


def _add_tally(pipe, base: dict, child_at: dict, child_end: dict, child_stats: dict) -> None:
    """The pipeline's counters := ``base`` (its own at ``tally_batch``) + ``child_end`` - ``child_at``;
    a device's non-numeric stats (the measured IMU noise, ...) its own if it has them, else the child's."""
    hf = pipe.hit_filter
    hf.flag_totals = base["flags"] + child_end["flags"] - child_at["flags"]
    hf.left_out = base["left_out"] + child_end["left_out"] - child_at["left_out"]
    for name, (st_end, g_end, sat_end) in child_end["devices"].items():
        st0, g0, sat0 = base["devices"].get(name, ({}, None, 0))
        st_at, g_at, sat_at = child_at["devices"].get(name, ({}, None, 0))
        d = pipe.devices.get(name)
        if d is None:
            continue
        d.imu_saturated = sat0 + sat_end - sat_at
        est = d.estimator
        if est is None:
            continue
        for key in set(st0) | set(st_end):
            est.stats[key] = st0.get(key, 0) + st_end.get(key, 0) - st_at.get(key, 0)
        for key, v in child_stats.get(name, {}).items():
            if key == "imu_relative_error":
                est.stats[key] = max(float(est.stats.get(key, 0.0)), float(v))
            elif key not in est.stats:
                est.stats[key] = v
        if g_end is not None:
            s0, n0 = g0 if g0 is not None else (np.zeros(3), 0)
            s_at, n_at = g_at if g_at is not None else (np.zeros(3), 0)
            est.gravity_sum = s0 + g_end[0] - s_at
            est.gravity_n = n0 + g_end[1] - n_at


# ---------------------------------------------------------------------------------------- the second process
def _child(pipe, path, light: bool, plan: SplitPlan, conn) -> None:
    """The second process: decode, track from the plan's start, send the warm-up's verdict before
    ``verdict_batch`` and, at the end, the kept records with the counters (or the error)."""
    try:
        from survive_py.pipeline import open_capture

        cap = open_capture(path, light=light)
        n_events = len(pipe.events)
        n_messages = len(pipe.messages)
        kept = []
        at = None
        told = False
        for i, (cols, objs) in enumerate(cap.batches()):
            if i < plan.start_batch:
                pipe.push_rare(cols, objs)
                continue
            if i == plan.start_batch:  # (its configurations and OOTX whole, its columns from the start)
                pipe.push_rare(cols, objs)
                cols, objs = _cut(cols, plan.start_tc, below=False), []
            if i == plan.tally_batch:
                at = tally(pipe)
            if i == plan.verdict_batch:
                conn.send(("verdict", _verdict(pipe, plan, n_events), learned(pipe)))
                told = True
            for r in pipe.push_batch(cols, objs):
                if r.timecode >= plan.split_tc.get(r.device, 1 << 62):
                    kept.append(r)
        if not told:  # (the capture ended before the split: the first process goes on alone)
            conn.send(("verdict", "the capture ended before the split", {}))
            return
        kept.extend(r for r in pipe.finish_tracking() if r.timecode >= plan.split_tc.get(r.device, 1 << 62))
        stations = {k: (e.T_world_station, e.pose_source) for k, e in pipe.registry.entries.items()}
        other = {name: {k: v for k, v in d.estimator.stats.items() if not isinstance(v, int)}
                 for name, d in pipe.devices.items() if d.estimator is not None}
        events = [ev for ev in pipe.events[n_events:] if ev.timecode >= _split_of(plan, ev)]
        conn.send(("done", pack_records(kept), at, tally(pipe), other, events, pipe.messages[n_messages:], stations))
    except BaseException:  # noqa: BLE001 (whatever it was, the first process goes on alone)
        try:
            conn.send(("error", traceback.format_exc()))
        except (OSError, ValueError):
            pass
    finally:
        conn.close()


def _split_of(plan: SplitPlan, ev) -> int:
    """The split timecode for an event (its device's, else the earliest: a station event has no device)."""
    if ev.device is not None and ev.device in plan.split_tc:
        return plan.split_tc[ev.device]
    return min(plan.split_tc.values())


def _verdict(pipe, plan: SplitPlan, n_events: int) -> str | None:
    """Why the second process's warm-up did not settle (None: it did)."""
    early = [ev for ev in pipe.events[n_events:] if ev.timecode < _split_of(plan, ev)]
    if early:
        return f"a {early[0].kind} event in the warm-up"
    settle = int(SETTLE_S * TICKS_PER_SECOND)
    for name, tc in plan.split_tc.items():
        d = pipe.devices.get(name)
        est = None if d is None else d.estimator
        if est is None or name in plan.fresh:  # (a device first seen in the second's stretch starts there anyway)
            continue
        if est.smoother is None or est.started_tc is None or est.started_tc > tc - settle:
            return f"{name} was not tracked for {SETTLE_S:g} s before the split"
    return None


# ---------------------------------------------------------------------------------------- the first process
def run_split(pipe, cap, plan: SplitPlan, on_progress: Callable[[], None] | None = None) -> Iterator:
    """Every pose record of ``cap`` (opened, not yet read) as :meth:`TrackerPipeline.run_capture`
    gives them, the second half from a second process when its result can stand (module docstring).
    ``pipe.split_note`` says which it was."""
    for stream in (sys.stdout, sys.stderr):  # (the second process must not write what this one buffered)
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(pipe, cap.path, cap.light, plan, send), daemon=True)
    proc.start()
    send.close()
    n_events = len(pipe.events)
    held: list = []  # the first process's own records from the split on (its result, if it goes on alone)
    base = None
    mine: dict = {}
    alone: str | None = None
    batches = cap.batches()
    rest: list = []  # the part of the last batch it tracks after its stretch
    try:
        for i, (cols, objs) in enumerate(batches):
            if i == plan.tally_batch:  # the counters where the second process's count begins
                base = tally(pipe)
            if i == plan.stop_batch:
                rest = _cut(cols, plan.stop_tc, below=False)
                cols = _cut(cols, plan.stop_tc, below=True)
            for r in pipe.push_batch(cols, objs):
                if r.timecode < plan.split_tc.get(r.device, 1 << 62):
                    yield r
                else:
                    held.append(r)
            if not mine and (i + 1 == plan.verdict_batch or i == plan.stop_batch):
                mine = learned(pipe)  # what it has learned where the second's records begin
            pipe.progress_bytes = cap.bytes_read
            if on_progress is not None:
                on_progress()
            if i == plan.stop_batch:
                alone = _own_verdict(pipe, plan, n_events) or _child_verdict(recv, mine)
                break
        else:
            alone = "the capture ended before the split"
        if alone is not None:  # the sequential run: the rest tracked here
            proc.terminate()
            pipe.split_note = f"one process ({alone})"
            yield from held
            yield from _go_on(pipe, cap, itertools.chain([(rest, [])], batches), on_progress)
            return
        for cols, objs in batches:  # the rest decoded only, while the second process tracks it
            pipe.push_rare(cols, objs)
            pipe.progress_bytes = cap.bytes_read
            if on_progress is not None:
                on_progress()
        msg = _receive(recv)
        if msg[0] != "done":
            # the second process failed after its warm-up: track the rest here after all
            pipe.split_note = "one process (the second failed: " + msg[-1].strip().splitlines()[-1] + ")"
            yield from held
            yield from _go_on(pipe, None, _batches_from(cap, plan), on_progress)
            return
        _, packed, child_at, child_end, other, events, messages, stations = msg
        _add_tally(pipe, base, child_at, child_end, other)
        pipe.events.extend(events)
        for ev in events:
            if ev.kind == "station_moved" and ev.lighthouse in stations:
                T, source = stations[ev.lighthouse]
                pipe._replace_station(ev.lighthouse, T, source)
        pipe.messages.extend(messages)
        pipe.final_messages()
        pipe.split_note = ("two processes (the records from device time " + ", ".join(
            f"{d} {tc}" for d, tc in plan.split_tc.items()) + " on by the second)")
        yield from unpack_records(packed)
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join(timeout=5)
        recv.close()


def _own_verdict(pipe, plan: SplitPlan, n_events: int) -> str | None:
    if len(pipe.events) > n_events:
        return f"a {pipe.events[n_events].kind} event before the split"
    for name, tc in plan.split_tc.items():
        d = pipe.devices.get(name)
        est = None if d is None else d.estimator
        kfs = getattr(est, "kfs", None)
        if kfs and kfs[0].timecode < tc:
            return f"{name}'s keyframes before the split were not all written"
    return None


def _child_verdict(recv, mine: dict) -> str | None:
    """Why the second process's records cannot stand, from its verdict and what it learned (None: they can)."""
    msg = _receive(recv)
    if msg[0] != "verdict":
        return "the second process failed: " + str(msg[-1]).strip().splitlines()[-1]
    if msg[1] is not None:
        return f"the second process: {msg[1]}"
    for name, theirs in msg[2].items():
        why = _unlike(mine.get(name), theirs)
        if why:
            return f"the second process learned another {why} of {name} by the split"
    return None


def learned(pipe) -> dict:
    """Per device with a fusion estimator: what it has learned so far (``FusionEstimator.learned``)."""
    return {name: d.estimator.learned() for name, d in pipe.devices.items()
            if d.estimator is not None and hasattr(d.estimator, "learned")}


def _unlike(a: dict | None, b: dict) -> str | None:
    """Which learned value differs between two runs at the split (None: alike).  The IMU noise
    (both measured or neither, each density within ``LEARNED_REL``), the IMU's relative error
    (within a quarter of a percent) and the light's floor (within ``LEARNED_REL``, or neither)."""
    if a is None:
        return None  # (a device this process never tracked: the second's run is the only one)
    if (a["noise"] is None) != (b["noise"] is None) or (a["noise"] is not None and any(
            abs(x - y) > LEARNED_REL * max(x, y) for x, y in zip(a["noise"], b["noise"], strict=True))):
        return "IMU noise"
    if abs(a["kappa"] - b["kappa"]) > 0.0025:
        return "IMU relative error"
    fa, fb = a["floor"], b["floor"]
    if (fa is None) != (fb is None) or (fa is not None and abs(fa - fb) > LEARNED_REL * max(fa, fb)):
        return "light residual floor"
    return None


def _receive(recv, timeout_s: float = 3600.0):
    """The second process's next message, or ("error", why) when it died without one."""
    try:
        if recv.poll(timeout_s):
            return recv.recv()
    except (EOFError, OSError) as exc:
        return ("error", f"it ended without an answer ({type(exc).__name__})")
    return ("error", "no answer in time")


def _batches_from(cap, plan: SplitPlan):
    """The capture's batches after the first process's stretch, decoded afresh: the rest of its last
    batch, then whole batches (configurations and OOTX were seen already: only columns go on)."""
    from survive_py.pipeline import open_capture

    again = open_capture(cap.path, light=cap.light)
    for i, (cols, objs) in enumerate(again.batches()):
        if i == plan.stop_batch:
            yield _cut(cols, plan.stop_tc, below=False), []
        elif i > plan.stop_batch:
            yield [c for c in cols if c.kind != "ootx"], []


def _go_on(pipe, cap, batches, on_progress) -> Iterator:
    """The sequential rest: every remaining batch tracked here, then the end of the run."""
    for cols, objs in batches:
        yield from pipe.push_batch(cols, objs)
        if cap is not None:
            pipe.progress_bytes = cap.bytes_read
        if on_progress is not None:
            on_progress()
    yield from pipe.finish()


def default_workers() -> int:
    """2 when this process may run on two cores or more, else 1."""
    try:
        return 2 if len(os.sched_getaffinity(0)) >= 2 else 1
    except AttributeError:
        return 2 if (os.cpu_count() or 1) >= 2 else 1
