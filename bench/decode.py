"""Decoding throughput: events per second, ratio to real time and peak memory, per shared capture.

    python bench/decode.py [--no-light] [--captures DIR] [--peer]

Two paths are timed: the columnar fast path (``Capture.batches()``: the USB report layer's events
as numpy columns, what the solver consumes) and the object path (``Capture.events()``: one Python
object per event, with light decoding to angles and OOTX unless ``--no-light``).  Real time is the
capture's own host-clock span; numba's compiled kernels are warmed up (and cached) before timing,
each capture is read once untimed, and the columnar figure is the median of ``--repeat`` runs.  "memory flat" repeats the largest capture
concatenated with itself (x1, x2, x4) and reports the peak traced memory of each run: a streaming
decoder's peak does not grow with the file.  ``--peer`` also times libsurvive's usbmon playback of
each capture through ../shared/tools/libsurvive-peer (if present).
"""

from __future__ import annotations

import argparse
import gzip
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from survive_py.pipeline import open_capture  # noqa: E402
from survive_py.sources.byte_stream import iter_chunks  # noqa: E402


def run(path: Path, light: bool, trace: bool = False, columns: bool = False) -> tuple[int, float, float, int]:
    cap = open_capture(path, light=light)
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    n = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if columns:
            for cols, objs in cap.batches():
                n += sum(len(c) for c in cols) + len(objs)
        else:
            for _ in cap.events():
                n += 1
    dt = time.perf_counter() - t0
    peak = 0
    if trace:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return n, dt, cap.duration_s, peak


def peer_time(path: Path) -> float | None:
    tool = REPO / ".." / "shared" / "tools" / "libsurvive-peer"
    if not tool.exists() or not Path(str(path) + ".usbdevs").exists() and path.name.endswith(".pcap.gz"):
        return None
    t0 = time.perf_counter()
    r = subprocess.run(["bash", str(tool), str(path)], capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        return None
    for line in r.stderr.splitlines():
        if "s wall" in line:
            return float(line.split(",")[-1].split()[0])
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--captures", default=str(REPO / ".." / "shared" / "captures"))
    ap.add_argument("--no-light", action="store_true")
    ap.add_argument("--peer", action="store_true")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs of the columnar path (the median is shown)")
    a = ap.parse_args()
    light = not a.no_light
    caps = sorted(Path(a.captures).glob("*.pcap.gz")) + sorted(Path(a.captures).glob("*.rec.gz"))
    for warm in [REPO / "captures" / "default-static.pcap.gz", *sorted((REPO / "captures" / "scenes").glob("*.pcap.gz"))]:
        run(warm, light, columns=True)  # compile (or load from numba's cache) every kernel before timing
    obj = "objects+light" if light else "objects"
    print(f"{'capture':34} {'real s':>7} | {'columns: events':>15} {'wall s':>7} {'ev/s':>9} {'x real':>7} | "
          f"{obj + ': events':>22} {'wall s':>7} {'x real':>7} | {'peak MB':>8}"
          + (f" | {'libsurvive s':>12} {'x libsurvive':>12}" if a.peer else ""))
    for p in caps:
        run(p, light, columns=True)  # warm: the file in the page cache, this capture's kernels loaded
        times = []
        for _ in range(a.repeat):
            nc, dtc, real, _ = run(p, light, columns=True)
            times.append(dtc)
        dtc = statistics.median(times)
        n, dt, real, _ = run(p, light)
        _, _, _, peak = run(p, light, trace=True, columns=True) if p.stat().st_size < 4_000_000 else (0, 0, 0, 0)
        line = (f"{p.name:34} {real:7.2f} | {nc:15d} {dtc:7.3f} {nc / dtc:9.0f} {real / dtc:7.1f} | "
                f"{n:22d} {dt:7.3f} {real / dt:7.1f} | {peak / 1e6:8.2f}")
        if a.peer:
            pt = peer_time(p)
            line += f" | {pt:12.2f} {pt / dtc:12.2f}" if pt else f" | {'-':>12} {'-':>12}"
        print(line, flush=True)
    # memory flat: the same capture repeated
    src = Path(a.captures) / "lh2_test_cal.pcap.gz"
    if src.exists():
        raw = b"".join(iter_chunks(src))
        usbdevs = Path(str(src) + ".usbdevs").read_bytes()
        memory_flat("lh2_test_cal.pcap", ".pcap.gz", lambda k: raw[:24] + raw[24:] * k, usbdevs, light)
    src = Path(a.captures) / "lh1_test_cal.rec.gz"
    if src.exists():
        raw = b"".join(iter_chunks(src))
        memory_flat("lh1_test_cal.rec", ".rec.gz", lambda k: raw * k, None, light)


def memory_flat(label: str, suffix: str, content, usbdevs: bytes | None, light: bool) -> None:
    """Peak traced memory of the capture ``content(k)`` (k = 1, 2, 4 copies), gzipped to a temp file."""
    print(f"\nmemory vs file size ({label} repeated):")
    with tempfile.TemporaryDirectory() as d:
        for k in (1, 2, 4):
            p = Path(d) / f"rep{k}{suffix}"
            body = content(k)
            with gzip.open(p, "wb", compresslevel=1) as f:
                f.write(body)
            if usbdevs is not None:
                Path(str(p) + ".usbdevs").write_bytes(usbdevs)
            n, dt, real, peak = run(p, light, trace=True, columns=True)
            print(f"  x{k}: {os.path.getsize(p) / 1e6:6.2f} MB gz, {len(body) / 1e6:6.1f} MB raw, {n:7d} events, "
                  f"peak traced {peak / 1e6:6.2f} MB")

if __name__ == "__main__":
    main()
