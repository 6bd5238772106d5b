"""Tracking throughput per capture: poses per second, ratio to real time, and libsurvive's own
playback wall time of the same capture where its peer tool runs (a separate Python 3.10 venv with
the ``pysurvive`` wheel behind ``/work/shared/tools/libsurvive-peer``).

    python3 bench/track.py [--seconds S] [CAPTURE ...]

Columns: capture, device seconds tracked, wall seconds, solves, ok solves, solves/s, x real time
(device seconds / wall seconds), libsurvive wall seconds (or "-").  Not a test: speed lives here.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture  # noqa: E402

SHARED = REPO.parent / "shared" / "captures"
DEFAULT = ["lh2_test_cal.pcap.gz", "wireless-tracker.pcap.gz", "lh1_test_cal.rec.gz", "tracker-cal-attempt.pcap.gz"]
PEER = Path("/work/shared/tools/libsurvive-peer")


def libsurvive_wall(path: Path) -> str:
    if not PEER.exists() or shutil.which(str(PEER)) is None:
        return "-"
    try:
        out = subprocess.run([str(PEER), str(path)], capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.TimeoutExpired):
        return "-"
    m = re.findall(r"libsurvive: (\d+) pose updates, ([0-9.]+) s wall", out.stdout + out.stderr)
    if m:
        return f"{float(m[-1][1]):.2f} ({m[-1][0]} poses)"
    return "-"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("captures", nargs="*")
    ap.add_argument("--seconds", type=float, default=None, help="track only this much device time")
    ap.add_argument("--no-peer", action="store_true")
    a = ap.parse_args()
    names = a.captures or [str(SHARED / n) for n in DEFAULT]
    print(f"{'capture':34s} {'dev s':>6s} {'wall s':>7s} {'solves':>7s} {'ok':>6s} {'solves/s':>9s} {'x real':>7s} "
          f"{'libsurvive s (poses)':>22s}")
    for n in names:
        p = Path(n)
        if not p.exists():
            print(f"{p.name:34s} missing")
            continue
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pipe, recs = track_capture(p, TrackOptions(max_seconds=a.seconds))
        wall = time.perf_counter() - t0
        span = {}
        for r in recs:
            lo, hi = span.get(r.device, (r.timecode, r.timecode))
            span[r.device] = (min(lo, r.timecode), max(hi, r.timecode))
        dev_s = max(((hi - lo) / 48e6 for lo, hi in span.values()), default=0.0)
        ok = sum(r.ok for r in recs)
        peer = "-" if a.no_peer or a.seconds is not None else libsurvive_wall(p)
        print(f"{p.name:34s} {dev_s:6.1f} {wall:7.2f} {len(recs):7d} {ok:6d} {len(recs) / wall:9.1f} "
              f"{dev_s / wall:7.2f} {peer:>22s}", flush=True)


if __name__ == "__main__":
    main()
