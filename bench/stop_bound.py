"""How well light alone can place a still device: the Cramér-Rao bound of its position at a stop.

    python3 bench/stop_bound.py [CAPTURE] [--arrival S] [--span S]

For a simulated capture (with its ``.truth.json``), the decoded angles of the device in
``[arrival, arrival + span)`` (seconds since the capture start), the truth pose in the middle of
that span, the truth stations and calibrations and the scene's timing noise give the Fisher
information of the device pose (:func:`solver.crlb.device_fisher_information`), per station and for
all stations together.  ``span`` (0.4 s) is the light of one lag of the former 0.4 s smoother.

Defaults: ``captures/scenes/lh2-robot.pcap.gz``, the stop arriving at 10.244 s, under the
occlusion of its second station (9.4-11.4 s), from 20 ms after the arrival, over 0.4 s.  It shows
why light of that stop alone cannot meet the 0.3 mm "20 ms after every stop" bound
(``tests/tracking/test_fusion_estimator.py``): with one station the light bounds the position at
about 1.6 mm (1 sigma, along that station's view), against 0.06 mm with both.  The fusion
estimator meets it with its 2.5 s lag: the still device is tied by zero-velocity priors to where
both stations see it again after the occlusion, and that window carries the two-station light
back to the arrival.  Not a test: an accuracy figure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    import sys

    sys.path.insert(0, str(REPO))
    from solver.calibration_model import calibration_from_dict
    from solver.crlb import bound_from_information, device_fisher_information
    from solver.measurements import AngleMeasurements, StationModel
    from solver.se3 import Transform
    from survive_py.pipeline import open_capture

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("capture", nargs="?", default=str(REPO / "captures" / "scenes" / "lh2-robot.pcap.gz"))
    ap.add_argument("--arrival", type=float, default=10.244, help="stop arrival, s since the capture start")
    ap.add_argument("--after", type=float, default=0.02, help="start this long after the arrival (s)")
    ap.add_argument("--span", type=float, default=0.4, help="seconds of light used (the smoother's lag)")
    a = ap.parse_args()
    cap_path = Path(a.capture)
    doc = json.loads(cap_path.with_name(cap_path.name.replace(".pcap.gz", ".truth.json")).read_text())
    truth = np.genfromtxt(cap_path.with_name(cap_path.name.replace(".pcap.gz", ".truth.csv")), delimiter=",",
                          names=True, dtype=None, encoding="ascii")
    tc0 = int(truth["timecode"][0])
    lo = tc0 + int((a.arrival + a.after) * 48e6)
    hi = lo + int(a.span * 48e6)
    i = int(np.searchsorted(truth["timecode"], (lo + hi) // 2))
    row = truth[i]
    T = Transform.from_xyz_qwxyz([row["x"], row["y"], row["z"], row["qw"], row["qx"], row["qy"], row["qz"]])
    stations = {}
    for s in doc["stations"]:
        gen = int(s["generation"])
        stations[int(s["lighthouse"])] = StationModel(
            gen, calibration_from_dict(s["calibration"], generation=gen, tilt_form="model"),
            Transform.from_xyz_qwxyz(s["T_world_station"]))
    sigma = float(doc["light"]["timing_noise_rad"]) if isinstance(doc.get("light"), dict) and \
        "timing_noise_rad" in doc["light"] else 65e-6
    P = None
    rows = []
    for ev in open_capture(cap_path).events():
        kind = getattr(ev, "kind", None)
        if kind == "config" and P is None:
            P = np.asarray(ev.config.sensor_positions_m, float)
        elif kind == "angle" and lo <= ev.timecode < hi:
            rows.append((ev.lighthouse, ev.sensor, ev.axis, ev.angle))
    if P is None or not rows:
        raise SystemExit(f"{cap_path.name}: no configuration or no angles in that span")
    m_all = np.array(rows)
    print(f"{cap_path.name}: stop arriving at {a.arrival:.3f} s, light from +{a.after * 1e3:.0f} ms over "
          f"{a.span:.2f} s, timing noise {sigma:.1e} rad (1 sigma)\n")
    hdr = f"{'stations':>10} | {'hits':>5} | {'position rms':>12} | {'worst axis':>10} | {'orientation':>11}"
    print(hdr + "\n" + "-" * len(hdr))
    for sel in [*sorted(set(m_all[:, 0].astype(int))), "all"]:
        m = m_all if sel == "all" else m_all[m_all[:, 0] == sel]
        meas = AngleMeasurements(m[:, 0].astype(int), m[:, 1].astype(int), m[:, 2].astype(int), m[:, 3])
        b = bound_from_information(device_fisher_information(meas, P, T, stations, sigma))
        worst = float(np.sqrt(np.linalg.eigvalsh(b.covariance[3:, 3:]).max()))
        print(f"{str(sel):>10} | {len(m):5d} | {b.position_rms_m * 1e3:9.3f} mm | {worst * 1e3:7.3f} mm | "
              f"{b.orientation_rms_deg:7.4f} deg")


if __name__ == "__main__":
    main()
