"""Hit classification: how many reflected hits are flagged, how many true ones, what the mirror
costs the trajectory, and what the classifier costs in time.

    python3 bench/hits.py [--no-shared]

Simulated (per-hit truth): the committed reflection scene ``captures/scenes/lh2-reflections``
(static tracker, ceiling panel, window, spurious hits; its calibration from the truth, 4 s being
too short for the OOTX) and the fence scene ``tests/tracking/scenes/lh2-fence.toml`` (the robot
scene beside a clear panel), each also run without its mirrors; fusion and per-sweep estimators.
The position RMS is after the best rigid alignment to the truth (``tests/tracking/simhelp.py``;
for the static scene that is the jitter).  Real captures: the flagged share per device, decode and
classification only, and the classifier's time per second of light.  Prints tables; not a test.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / "tests" / "tracking"))
    from simhelp import calibration_file_from_truth, load_truth, trajectory_errors

    from solver.station_config import load_stations
    from survive_py.simulate.engine import simulate
    from survive_py.simulate.scene import load_scene
    from survive_py.simulate.truth import read_json, truth_paths
    from survive_py.tracking.health_report import collect
    from survive_py.tracking.hit_classifier import FLAG_OK
    from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--no-shared", action="store_true", help="skip the real captures")
    a = ap.parse_args()
    warnings.simplefilter("ignore")
    tmp = Path(tempfile.mkdtemp(prefix="bench-hits-"))
    scenes = [("lh2-reflections", REPO / "captures" / "scenes" / "lh2-reflections.toml", True),
              ("lh2-fence", REPO / "tests" / "tracking" / "scenes" / "lh2-fence.toml", False)]
    print("| scene | estimator | hits | reflected | reflected flagged | true flagged | spurious flagged | "
          "pos RMS mirror / clear (mm) | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, toml, need_cal in scenes:
        sc = load_scene(toml)
        caps = {}
        for kind, s in (("mirror", sc), ("clear", replace(sc, faults=tuple(f for f in sc.faults if f.kind != "reflection")))):
            p = tmp / f"{name}-{kind}.pcap.gz"
            simulate(s, p)
            caps[kind] = (p, load_stations(calibration_file_from_truth(p, tmp / f"{name}-{kind}.st.json")) if need_cal else None)
        for est in ("fusion", "sweep"):
            err = {}
            for kind, (p, st) in caps.items():
                pipe, recs = track_capture(p, TrackOptions(estimator=est, log_hits=True), st)
                err[kind] = trajectory_errors([r for r in recs if r.ok], load_truth(p)).pos_rms_m
                if kind == "mirror":
                    (dev,) = pipe.hit_log.devices
                    c = pipe.hit_log.device_columns(dev)
                    doc = read_json(truth_paths(p)[1])
                    H = {k: np.asarray(v) for k, v in doc["hits"].items() if k in ("kind", "sensor", "tick", "flags")}
                    sw = H["kind"] == 0
                    truth = dict(zip((H["tick"][sw].astype(np.int64) * 64 + H["sensor"][sw]).tolist(),
                                     H["flags"][sw].astype(int).tolist()))
                    tf = np.array([truth.get(k, -1) for k in (c["timecode"] * 64 + c["sensor"]).tolist()])
                    fl = c["flag"] != FLAG_OK
                    refl, true, spur = (tf & 1) > 0, tf == 0, (tf & 2) > 0
                    row = (len(tf), int(refl.sum()), f"{100 * fl[refl].mean():.2f} %", f"{100 * fl[true].mean():.3f} %",
                           f"{100 * fl[spur].mean():.1f} %" if spur.any() else "-")
            print(f"| {name} | {est} | " + " | ".join(str(x) for x in row)
                  + f" | {err['mirror'] * 1e3:.3f} / {err['clear'] * 1e3:.3f} | {err['mirror'] / err['clear']:.2f} |")
    if a.no_shared:
        return
    shared = (REPO / ".." / "shared" / "captures").resolve()
    if not shared.is_dir():
        print(f"(real captures not found at {shared})")
        return
    print()
    print("| capture | device | hits | flagged | of which reflection / outlier / invalid | decode + classify (s) |")
    print("|---|---|---|---|---|---|")
    for p in sorted(shared.glob("*.gz")):
        if ".pcap" not in p.name and ".rec" not in p.name:
            continue
        t = time.perf_counter()
        data = collect(p, track=False)
        dt = time.perf_counter() - t
        for dev in data.hit_log.devices:
            n = data.hit_log.counts(dev)
            tot = sum(n.values())
            print(f"| {p.name} | {dev} | {tot} | {100 * (tot - n['ok']) / max(tot, 1):.3f} % | "
                  f"{n['reflection']} / {n['outlier']} / {n['invalid']} | {dt:.1f} |")


if __name__ == "__main__":
    main()
