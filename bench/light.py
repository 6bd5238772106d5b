"""Light decoding throughput (LH1 pulses, LH2 syncs/sweeps to angles and OOTX) per shared capture.

    python bench/light.py [--captures DIR] [--repeat N] [--no-push] [--no-startup]

Each capture's light columns are first collected through ``Capture.batches()`` (the report layer,
not timed); then, per device, ``LightDecoder.push_columns`` is timed over the same batches the
capture delivered (one call per device and batch, as a pipeline makes them), and ``push`` over the
same events as objects (the live path; the events are built before timing).  Printed: light events,
the light events per second and the ratio to real time (the capture's host-clock span) of each
path, the best of ``--repeat`` runs.  The kernels are compiled (or loaded from numba's cache)
before timing; "startup" times a fresh interpreter's first calls, with numba's cache as it is
(warm) and with an empty cache (cold: compilation included).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from decoder.columns import EventColumns, in_order  # noqa: E402
from decoder.light import LightDecoder  # noqa: E402
from survive_py.pipeline import open_capture  # noqa: E402

LIGHT = ("pulse", "sync", "sweep")


def collect(path: Path) -> tuple[list[tuple[str, int | None, list[EventColumns]]], float]:
    """The capture's light batches as ``(device, sensor_count, [batches of one stretch])`` in
    order, and its real-time span (s)."""
    cap = open_capture(path, light=False)
    sensors: dict[str, int | None] = {}
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for cols, objs in cap.batches():
            for _, ev in objs:
                if ev.kind == "config":  # type: ignore[attr-defined]
                    sensors[ev.device] = ev.config.sensor_count  # type: ignore[attr-defined]
            per_dev: dict[str, list[EventColumns]] = {}
            for c in cols:
                if c.kind in LIGHT and len(c):
                    per_dev.setdefault(c.device, []).append(c)
            for dev, batches in per_dev.items():
                out.append((dev, sensors.get(dev), batches))
    return out, cap.duration_s


def time_columns(batches) -> tuple[float, int]:
    decs: dict[str, LightDecoder] = {}
    n_out = 0
    t0 = time.perf_counter()
    for dev, ns, cols in batches:
        d = decs.get(dev)
        if d is None:
            d = decs[dev] = LightDecoder(dev, ns)
        res = d.push_columns(*cols)
        n_out += len(res[0])
    return time.perf_counter() - t0, n_out


def time_push(events) -> tuple[float, int]:
    decs: dict[str, LightDecoder] = {}
    n_out = 0
    t0 = time.perf_counter()
    for dev, ns, evs in events:
        d = decs.get(dev)
        if d is None:
            d = decs[dev] = LightDecoder(dev, ns)
        push = d.push
        for ev in evs:
            r = push(ev)
            if r:
                n_out += len(r)
    return time.perf_counter() - t0, n_out


_STARTUP = r"""
import time
t0 = time.perf_counter()
import numpy as np
from decoder.columns import EventColumns
from decoder.events import LightPulse, Lh2Sweep, Lh2Sync
from decoder.light import LightDecoder
t1 = time.perf_counter()
n = 64
o = np.arange(n, dtype=np.int64)
tc = o * 10_000
d = LightDecoder("X", 8)
d.push_columns(EventColumns("pulse", "X", o, {"timecode": tc, "sensor": o % 8, "hw_sensor": o % 8,
                                              "length": np.full(n, 3000)}))
t2 = time.perf_counter()
d.push_columns(EventColumns("sync", "X", o, {"timecode": tc, "channel": o % 2, "ootx": o % 2, "gen": o % 2}),
               EventColumns("sweep", "X", o, {"timecode": tc + 5, "channel": o % 2, "sensor": o % 8,
                                              "hw_sensor": o % 8, "half_clock": o % 2}))
t3 = time.perf_counter()
e = LightDecoder("Y", 8)
e.push(LightPulse("Y", 1, 1, 1, 3000)); e.push(Lh2Sync("Y", 1, 0, 1, 1)); e.push(Lh2Sweep("Y", 9, 0, 1, 1, 0))
t4 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {t3 - t2:.3f} {t4 - t3:.3f}")
"""


def startup(cache_dir: str | None) -> list[float]:
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    r = subprocess.run([sys.executable, "-c", _STARTUP], cwd=str(REPO), env=env, capture_output=True,
                       text=True, timeout=900)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    return [float(x) for x in r.stdout.split()]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--captures", default=str(REPO / ".." / "shared" / "captures"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-push", action="store_true", help="time push_columns only")
    ap.add_argument("--no-startup", action="store_true")
    a = ap.parse_args()
    caps = sorted(Path(a.captures).glob("*.pcap.gz")) + sorted(Path(a.captures).glob("*.rec.gz"))
    caps += sorted((Path(a.captures) / "oracle").glob("*.rec.gz"))
    warm = LightDecoder("W", 8)  # compile / load the kernels before timing
    o = __import__("numpy").arange(4)
    warm.push_columns(EventColumns("pulse", "W", o, {"timecode": o, "sensor": o, "hw_sensor": o, "length": o}),
                      EventColumns("sync", "W", o, {"timecode": o, "channel": o, "ootx": o, "gen": o}),
                      EventColumns("sweep", "W", o, {"timecode": o, "channel": o, "sensor": o, "hw_sensor": o,
                                                     "half_clock": o}))
    for ev in in_order([EventColumns("pulse", "W", o, {"timecode": o, "sensor": o, "hw_sensor": o, "length": o})]):
        warm.push(ev)
    print(f"{'capture':52} {'light ev':>9} {'real s':>7} {'angles':>7} {'columns ev/s':>13} {'x real':>8}"
          + ("" if a.no_push else f" {'push ev/s':>10} {'x real':>7} {'speedup':>8}"))
    for p in caps:
        batches, real = collect(p)
        n = sum(len(c) for _, _, cols in batches for c in cols)
        if not n:
            continue
        name = str(p.relative_to(a.captures)) if p.is_relative_to(a.captures) else p.name
        dt = min(time_columns(batches)[0] for _ in range(a.repeat))
        n_ang = time_columns(batches)[1]
        line = f"{name:52} {n:9d} {real:7.1f} {n_ang:7d} {n / dt:13.0f} {real / dt:8.0f}"
        if not a.no_push:
            events = [(dev, ns, in_order(cols)) for dev, ns, cols in batches]
            dp = min(time_push(events)[0] for _ in range(a.repeat))
            line += f" {n / dp:10.0f} {real / dp:7.0f} {dp / dt:7.1f}x"
        print(line, flush=True)
    if not a.no_startup:
        labels = "import, first LH1 push_columns, first LH2 push_columns, first push of each kind"
        w = startup(None)
        print(f"\nstartup, warm numba cache (s): {labels}: " + ", ".join(f"{x:.3f}" for x in w))
        with tempfile.TemporaryDirectory() as d:
            c = startup(d)
        print(f"startup, cold (empty) numba cache (s): {labels}: " + ", ".join(f"{x:.3f}" for x in c)
              + f"; total {sum(c):.2f}")


if __name__ == "__main__":
    main()
