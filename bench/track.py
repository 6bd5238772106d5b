"""Tracking speed, memory and latency against the project's targets: at least 20x real time for the
whole process (one tracker, two stations, a 60 s capture), wall time no more than libsurvive's on the
same capture (ratio <= 1.0), memory flat in capture length, and <= 2 ms from a sweep's completion to
its corrected pose (p99) on the live path.

    python3 bench/track.py [--quick] [--no-peer] [--repeat N]

1. Throughput, per capture: the committed robot scenes (lh2-robot 20 s, lh1-robot 16 s), a 60 s
   version of lh2-robot simulated into a temp dir (``survive-py simulate ... --duration 60``; its
   trajectory ends at ~20 s, the device then stays still; ``track`` replays it on two processes by
   default, so it is also run with ``--workers 1``) and, when ``../shared/captures`` exists, the
   shared real captures.  Each ``survive-py track CAPTURE -o /dev/null`` is a subprocess (the
   whole process: interpreter start, imports, station survey, tracking, output), one untimed warm-up
   run (numba's cache, the page cache) then the median of ``--repeat`` runs, for ``--estimator
   fusion`` (the default) and ``--estimator sweep``; peak RSS is the subprocess's own ``ru_maxrss``
   (``os.wait4``).  libsurvive: ``../shared/tools/libsurvive-peer CAPTURE`` (pysurvive 1.1.21 in a
   Python 3.10 venv; it replays usbmon pcaps with their .usbdevs and .rec recordings), also a
   subprocess timed whole (median, after a warm-up), and the in-loop wall time it prints itself.
2. Memory flat: peak RSS of the 20 s and the 60 s lh2-robot (same scene, three times the capture).
3. Latency, the low-latency live path: ``TrackerPipeline.from_capture`` with
   ``FusionOptions(output="low_latency")``, ``survey`` first, then every event of ``cap.events()``
   through ``push`` one at a time, each call timed with ``perf_counter_ns``.

Not a test: speed lives here.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from survive_py.pipeline import open_capture  # noqa: E402

SCENES = REPO / "captures" / "scenes"
SHARED = REPO.parent / "shared" / "captures"
PEER = REPO.parent / "shared" / "tools" / "libsurvive-peer"
REAL = ["index-yank-up-down.rec.gz", "WM1-wand.pcap.gz", "lh2_test_cal.pcap.gz"]
SIM_SCENE = SCENES / "lh2-robot.toml"
SPEED_X, RATIO, LATENCY_MS, FLAT_FRAC = 20.0, 1.0, 2.0, 0.05


def survive_py_cmd() -> list[str]:
    """The installed entry point (beside this interpreter, not the pyenv shim), else ``-m``."""
    exe = Path(sys.executable).with_name("survive-py")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("survive-py")
    return [found] if found else [sys.executable, "-c", "from survive_py.cli import main; main()"]


@dataclass
class Run:
    wall: float
    rss_mb: float
    rc: int
    err: str
    cpu: float = 0.0  # user + system CPU seconds of the child


def run_child(cmd: list[str], cwd: Path | None = None, timeout: float = 1800) -> Run:
    """Wall time (whole process) and the child's own peak RSS (``wait4``), stdout discarded."""
    with tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=cwd)
        deadline = t0 + timeout
        while True:
            pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                pid, status, ru = os.wait4(proc.pid, 0)
                break
            time.sleep(0.002)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        return Run(wall, ru.ru_maxrss / 1024.0, proc.returncode, err.read(), ru.ru_utime + ru.ru_stime)


def repeated(cmd: list[str], repeat: int, cwd: Path | None = None) -> tuple[Run, list[Run]]:
    """One untimed warm-up, then ``repeat`` runs; (median run by wall, all runs)."""
    warm = run_child(cmd, cwd)
    if warm.rc != 0:
        return warm, [warm]
    runs = [run_child(cmd, cwd) for _ in range(repeat)]
    med = sorted(runs, key=lambda r: r.wall)[len(runs) // 2]
    med = Run(med.wall, max(r.rss_mb for r in runs), med.rc, med.err,  # peak RSS: the largest seen
              statistics.median(r.cpu for r in runs))
    return med, runs


def ok_poses(stderr: str) -> int:
    """Sum of ``ok=N`` over the per-device summary lines ``survive-py: NAME: status=N, ...``."""
    return sum(int(m) for m in re.findall(r"\bok=(\d+)", stderr))


def capture_seconds(path: Path) -> float:
    cap = open_capture(path, light=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in cap.batches():
            pass
    return cap.duration_s


@dataclass
class Peer:
    whole: float | None = None  # whole-process wall (median)
    loop: float | None = None  # libsurvive's own in-loop wall it prints (median)
    poses: int | None = None
    rss_mb: float | None = None
    note: str = ""


def libsurvive(path: Path, repeat: int) -> Peer:
    if not PEER.exists():
        return Peer(note=f"no {PEER}")
    if path.name.endswith((".pcap", ".pcap.gz")) and not Path(str(path) + ".usbdevs").exists():
        return Peer(note="pcap without .usbdevs: libsurvive cannot replay it")
    if not path.name.endswith((".pcap", ".pcap.gz", ".rec", ".rec.gz")):
        return Peer(note="libsurvive reads only usbmon pcaps and .rec recordings")
    med, runs = repeated(["bash", str(PEER), str(path)], repeat)
    pat = r"libsurvive: (\d+) pose updates, ([0-9.]+) s wall"
    found = [re.findall(pat, r.err) for r in runs]
    if med.rc != 0 or not all(found):
        tail = (med.err.strip().splitlines() or ["?"])[-1][:70]
        return Peer(note=f"peer failed (rc {med.rc}): {tail}")
    loops = [float(f[-1][1]) for f in found]
    poses = int(re.findall(pat, med.err)[-1][0])
    note = ""
    if poses == 0:
        note = "libsurvive gave no pose (its 1.1.21 limits: see the peer script), its wall is not comparable work"
    return Peer(med.wall, statistics.median(loops), poses, med.rss_mb, note)


@dataclass
class Row:
    name: str
    kind: str
    seconds: float
    ours: dict[str, Run] = field(default_factory=dict)
    poses: dict[str, int] = field(default_factory=dict)
    peer: Peer = field(default_factory=Peer)


def fmt(v: float | None, spec: str, width: int) -> str:
    return f"{'-':>{width}}" if v is None else f"{v:{width}{spec}}"


def throughput(caps: list[tuple[str, Path]], repeat: int, peer: bool) -> list[Row]:
    cmd = survive_py_cmd()
    print("1. Throughput: whole process `survive-py track CAPTURE -o /dev/null` (subprocess; warm-up, then the "
          f"median of {repeat}); x real = capture s / wall s;\n   cpu = the child's user+system CPU s, all its threads (GTSAM may use more than one; libsurvive runs with threaded posers off); peak MB = the child's ru_maxrss; libsurvive: "
          "../shared/tools/libsurvive-peer, whole process (in-loop wall it prints in brackets);\n"
          "   ratio = ours (whole) / libsurvive (whole), in brackets ours / libsurvive's in-loop wall.  By default `track`\n"
          "   replays a capture of 30 s or more on two processes (survive_py/tracking/split_replay.py; the 60 s one\n"
          "   here), `--workers 1` on one: both are shown for the 60 s capture.\n")
    hdr = (f"{'capture':27} {'fmt':4} {'cap s':>6} | {'fusion s':>8} {'x real':>6} {'cpu':>6} {'MB':>5} {'ok':>5} | "
           f"{'sweep s':>8} {'x real':>6} {'cpu':>6} {'MB':>5} {'ok':>5} | {'libsurv s':>9} {'(loop)':>7} {'poses':>5} | "
           f"{'fus/ls':>6} {'(loop)':>7} {'swp/ls':>6}")
    print(hdr)
    print("-" * len(hdr))
    rows: list[Row] = []
    notes: list[str] = []
    for label, p, *extra in caps:
        if not p.exists():
            notes.append(f"{label}: missing ({p})")
            continue
        kind = "rec" if ".rec" in p.name else "pcap"
        r = Row(label, kind, capture_seconds(p))
        for est in ("fusion", "sweep"):
            med, _ = repeated([*cmd, "track", str(p), "-o", "/dev/null", "--estimator", est, *extra], repeat)
            r.ours[est] = med
            r.poses[est] = ok_poses(med.err)
            if med.rc != 0:
                notes.append(f"{label} {est}: survive-py track failed (rc {med.rc}): "
                             f"{(med.err.strip().splitlines() or ['?'])[-1][:90]}")
        r.peer = libsurvive(p, repeat) if peer and not extra else Peer(note="--no-peer")
        if r.peer.note and r.peer.note != "--no-peer":
            notes.append(f"{label}: {r.peer.note}")
        elif r.peer.poses is not None and r.peer.poses < 0.1 * max(r.poses["fusion"], 1):
            notes.append(f"{label}: libsurvive gave only {r.peer.poses} poses (ours {r.poses['fusion']}): its wall is "
                         "not comparable work")
        rows.append(r)
        f, s, pe = r.ours["fusion"], r.ours["sweep"], r.peer
        ok_f, ok_s = f.rc == 0, s.rc == 0
        ratio = f.wall / pe.whole if pe.whole and ok_f else None
        ratio_loop = f.wall / pe.loop if pe.loop and ok_f else None
        ratio_s = s.wall / pe.whole if pe.whole and ok_s else None
        print(f"{label:27} {kind:4} {r.seconds:6.1f} | {fmt(f.wall if ok_f else None, '.2f', 8)} "
              f"{fmt(r.seconds / f.wall if ok_f else None, '.1f', 6)} {f.cpu:6.2f} {f.rss_mb:5.0f} {r.poses['fusion']:5d} | "
              f"{fmt(s.wall if ok_s else None, '.2f', 8)} {fmt(r.seconds / s.wall if ok_s else None, '.1f', 6)} "
              f"{s.cpu:6.2f} {s.rss_mb:5.0f} {r.poses['sweep']:5d} | {fmt(pe.whole, '.2f', 9)} "
              f"{'(' + format(pe.loop, '.2f') + ')' if pe.loop is not None else '-':>7} {fmt(pe.poses, 'd', 5)} | "
              f"{fmt(ratio, '.1f', 6)} {'(' + format(ratio_loop, '.1f') + ')' if ratio_loop else '-':>7} "
              f"{fmt(ratio_s, '.1f', 6)}", flush=True)
    for n in notes:
        print(f"   note: {n}")
    # the fixed cost of every run: interpreter start and the tracker's imports
    imp = [run_child([sys.executable, "-c", "import survive_py.cli, survive_py.tracking.tracker_pipeline, "
                      "survive_py.tracking.fusion_estimator, survive_py.tracking.station_survey"]) for _ in range(3)]
    imp_wall = statistics.median(r.wall for r in imp)
    print(f"   fixed cost in every run above: python start + imports {imp_wall:.2f} s, {max(r.rss_mb for r in imp):.0f} MB "
          "peak RSS; ok = ok pose records written (fusion: keyframes, sweep: solves); libsurvive poses = its pose "
          "updates")
    return rows


def memory_flat(rows: list[Row]) -> tuple[float, float] | None:
    by = {r.name: r for r in rows}
    a, b = by.get("lh2-robot (20 s)"), by.get("lh2-robot (60 s, sim)")
    if a is None or b is None:
        return None
    print("\n2. Memory flat in capture length: peak RSS of the same scene (lh2-robot) at 20 s and at 60 s")
    worst = -np.inf
    for est in ("fusion", "sweep"):
        m20, m60 = a.ours[est].rss_mb, b.ours[est].rss_mb
        grow = (m60 - m20) / m20
        worst = max(worst, grow)
        print(f"   {est:7} {a.seconds:5.1f} s: {m20:6.1f} MB   {b.seconds:5.1f} s: {m60:6.1f} MB   "
              f"growth {m60 - m20:+6.1f} MB ({100 * grow:+.1f} %, {60 * (m60 - m20) / (b.seconds - a.seconds):+.1f} MB per "
              "minute of capture)")
    return worst, max(b.ours[e].rss_mb - a.ours[e].rss_mb for e in ("fusion", "sweep"))


def latency(path: Path) -> dict[str, np.ndarray] | None:
    from survive_py.sources.errors import CaptureWarning
    from survive_py.tracking.fusion_estimator import FusionOptions
    from survive_py.tracking.tracker_pipeline import TrackerPipeline, TrackOptions

    p, cap = TrackerPipeline.from_capture(path, TrackOptions(fusion=FusionOptions(output="low_latency")))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CaptureWarning)
        if not p.survey(path):
            print(f"   {path.name}: the survey gave no stations")
        filt: list[int] = []
        pred: list[int] = []
        other: list[int] = []
        clock = time.perf_counter_ns
        for ev in cap.events():
            t0 = clock()
            recs = p.push(ev)
            dt = clock() - t0
            if not recs:
                other.append(dt)
                continue
            st = {r.status for r in recs}
            if "filtered" in st:
                filt.append(dt)
            elif st == {"predicted"}:
                pred.append(dt)
            else:
                other.append(dt)
        p.finish()
    return {k: np.asarray(v, float) / 1e6 for k, v in (("filtered", filt), ("predicted", pred), ("other", other))}


def latency_table(caps: list[tuple[str, Path]]) -> float | None:
    print("\n3. Latency, low-latency live path: TrackerPipeline.push(ev) one event at a time (after survey()), each "
          "call timed (perf_counter_ns).\n   'filtered' = the calls returning a filtered record: the event that "
          "completes a sweep (the grouper closes a sweep when a hit of\n   another sweep arrives, or 3 ms of "
          "silence pass) through solve, keyframe, fusion update, to the returned corrected pose;\n   the compute "
          "time only (the up-to-3 ms wait for a sweep to close, and the decode in cap.events(), are not in it;\n"
          "   the raw-light decoding inside push is).  'predicted' = calls returning only IMU predictions (an IMU "
          "sample);\n   'other' = every other call (light hits that close nothing, syncs, ...).  Milliseconds.\n")
    hdr = (f"{'capture':18} | {'filtered':>8} {'median':>7} {'p90':>7} {'p99':>7} {'max':>7} | {'predicted':>9} "
           f"{'median':>7} {'p99':>7} | {'other':>7} {'median':>7} {'p99':>7}")
    print(hdr)
    print("-" * len(hdr))
    worst = None
    for label, p in caps:
        if not p.exists():
            print(f"{label:18} | missing")
            continue
        d = latency(p)
        f, pr, o = d["filtered"], d["predicted"], d["other"]

        def q(a: np.ndarray, x: float) -> str:
            return f"{np.percentile(a, x):7.3f}" if len(a) else f"{'-':>7}"

        print(f"{label:18} | {len(f):8d} {q(f, 50)} {q(f, 90)} {q(f, 99)} {q(f, 100)} | {len(pr):9d} {q(pr, 50)} "
              f"{q(pr, 99)} | {len(o):7d} {q(o, 50)} {q(o, 99)}", flush=True)
        if len(f):
            p99 = float(np.percentile(f, 99))
            worst = p99 if worst is None else max(worst, p99)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only the committed scenes (no 60 s capture, no shared)")
    ap.add_argument("--no-peer", action="store_true", help="do not run libsurvive")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per capture and estimator (the median is shown)")
    a = ap.parse_args()
    print(f"bench/track.py: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start, python "
          f"{sys.version.split()[0]}, {' '.join(survive_py_cmd())}\n")
    scenes = [("lh2-robot (20 s)", SCENES / "lh2-robot.pcap.gz"), ("lh1-robot (16 s)", SCENES / "lh1-robot.pcap.gz")]
    with tempfile.TemporaryDirectory(prefix="bench-track-") as tmp:
        caps = list(scenes)
        if not a.quick:
            sim = Path(tmp) / "lh2-robot-60s.pcap.gz"
            r = subprocess.run([*survive_py_cmd(), "simulate", str(SIM_SCENE), "-o", str(sim), "--duration", "60"],
                               capture_output=True, text=True)
            if r.returncode == 0:
                caps.append(("lh2-robot (60 s, sim)", sim))
                caps.append(("  the same, --workers 1", sim, "--workers", "1"))
            else:
                print(f"note: simulate failed: {(r.stderr.strip().splitlines() or ['?'])[-1]}")
            if SHARED.exists():
                caps += [(n, SHARED / n) for n in REAL]
        rows = throughput(caps, a.repeat, not a.no_peer)
    flat = memory_flat(rows)
    lat = latency_table(scenes)

    print(f"\nverdicts (load average {os.getloadavg()[0]:.2f} at the end; other processes on these "
          f"{os.cpu_count()} CPUs slow the wall times)")
    by = {r.name: r for r in rows}
    target = by.get("lh2-robot (60 s, sim)") or by.get("lh2-robot (20 s)")
    if target is not None and target.ours["fusion"].rc == 0:
        x = target.seconds / target.ours["fusion"].wall
        others = ", ".join(f"{r.name} {r.seconds / r.ours['fusion'].wall:.1f}x" for r in rows
                           if r is not target and r.ours["fusion"].rc == 0)
        xc = target.seconds / target.ours["fusion"].cpu
        print(f"  speed >= {SPEED_X:.0f}x real time (whole process, fusion, {target.name}): {x:.1f}x -> "
              f"{'PASS' if x >= SPEED_X else 'FAIL'}   (by CPU time {xc:.1f}x; others by wall: {others})")
    if target is not None and target.peer.whole and target.ours["fusion"].rc == 0:
        ratio = target.ours["fusion"].wall / target.peer.whole
        loop = target.ours["fusion"].wall / target.peer.loop if target.peer.loop else float("nan")
        print(f"  wall ours / libsurvive <= {RATIO:.1f} ({target.name}, whole process both): {ratio:.1f} -> "
              f"{'PASS' if ratio <= RATIO else 'FAIL'}   ({target.ours['fusion'].wall:.2f} s vs "
              f"{target.peer.whole:.2f} s; vs libsurvive's in-loop {target.peer.loop:.2f} s: {loop:.1f})")
    else:
        print(f"  wall ours / libsurvive <= {RATIO:.1f}: not measured (--no-peer, or the peer did not run)")
    if flat is not None:
        grow, mb = flat
        print(f"  memory flat (60 s vs 20 s peak RSS, growth <= {100 * FLAT_FRAC:.0f} %): worst {100 * grow:+.1f} % "
              f"({mb:+.1f} MB) -> {'PASS' if grow <= FLAT_FRAC else 'FAIL'}")
    else:
        print("  memory flat: not measured (--quick: no 60 s capture)")
    if lat is not None:
        print(f"  latency sweep completion -> corrected pose, p99 <= {LATENCY_MS:.0f} ms (worst scene): {lat:.2f} ms -> "
              f"{'PASS' if lat <= LATENCY_MS else 'FAIL'}")


if __name__ == "__main__":
    main()
