"""How far libsurvive's own LH1 station geometry is from the truth, beside ours, on simulated
captures that libsurvive decodes to the clock tick (the reference the LH1 ``.json`` comparison of
issue #5 leans on).

    python bench/libsurvive_lh1.py [--duration S]

For the committed ``captures/scenes/lh1-static.toml`` scene with (a) zero factory calibration and
(b) a real station's calibration (gibmag 0.02, as station 4152238579 of the shared captures), it
simulates a capture, runs libsurvive 1.1.21 on it (``../shared/tools/libsurvive-peer``) and
``survive-py track``, and prints the distance between the two stations each finds against the
truth.  Needs the peer tool (a Python 3.10 venv with the pysurvive wheel); not a test.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PEER = REPO.parent / "shared" / "tools" / "libsurvive-peer"
SCENE = REPO / "captures" / "scenes" / "lh1-static.toml"
CALS = {
    "zero calibration": None,
    "real calibration (gibmag 0.02)": dict(phase=[0.0228, 0.0291], tilt=[-0.0095, -0.0079], curve=[0.0023, 0.0021],
                                           gibphase=[1.81, -1.18], gibmag=[0.0206, -0.0123], ogeephase=[0.0, 0.0],
                                           ogeemag=[0.0, 0.0]),
}
ZERO = dict(phase=[0.0, 0.0], tilt=[0.0, 0.0], curve=[0.0, 0.0], gibphase=[0.0, 0.0], gibmag=[0.0, 0.0],
            ogeephase=[0.0, 0.0], ogeemag=[0.0, 0.0])


def scene_with(cal0: dict, cal1: dict) -> str:
    """The committed scene with explicit calibrations for its two stations."""
    text = SCENE.read_text()
    head, s0, rest = text.split("[[station]]")
    s1, dev = rest.split("[device]")

    def block(c: dict) -> str:
        return "\n[station.calibration]\n" + "".join(f"{k} = {v}\n" for k, v in c.items())

    return head + "[[station]]" + s0.rstrip() + "\n" + block(cal0) + "\n[[station]]" + s1.rstrip() + "\n" + \
        block(cal1) + "\n[device]" + dev


def libsurvive_distance(rec: Path) -> float | None:
    last = {}
    for line in rec.read_text(errors="replace").splitlines():
        p = line.split()
        if len(p) >= 6 and p[2] == "LH_POSE":
            last[p[1]] = np.array([float(x) for x in p[3:6]])
    if len(last) < 2:
        return None
    a, b = sorted(last)[:2]
    return float(np.linalg.norm(last[a] - last[b]))


def our_distance(stations_json: Path) -> float | None:
    st = json.loads(stations_json.read_text())
    if len(st) < 2:
        return None
    p = [np.array([s["x"], s["y"], s["z"]]) for s in st[:2]]
    return float(np.linalg.norm(p[0] - p[1]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=12.0)
    a = ap.parse_args()
    print(f"{'scene':34} {'true m':>8} {'libsurvive m':>13} {'error mm':>9} {'survive-py m':>13} {'error mm':>9}")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for name, cal in CALS.items():
            toml = d / "scene.toml"
            toml.write_text(scene_with(cal or ZERO, ZERO))
            cap = d / "sim.pcap.gz"
            subprocess.run(["survive-py", "simulate", str(toml), "-o", str(cap), "--duration", str(a.duration)],
                           check=True, capture_output=True)
            truth = json.loads((d / "sim.truth.json").read_text())
            pos = [np.array(s["T_world_station"][:3]) for s in truth["stations"][:2]]  # [x, y, z, qw, qx, qy, qz]
            true = float(np.linalg.norm(pos[0] - pos[1]))
            lib = None
            if PEER.exists():
                r = subprocess.run(["bash", str(PEER), str(cap), str(d / "sim.rec")], capture_output=True, text=True)
                if r.returncode == 0:
                    lib = libsurvive_distance(d / "sim.rec")
            subprocess.run(["survive-py", "track", str(cap), "-o", str(d / "p.csv"), "--stations", str(d / "st.json")],
                           check=True, capture_output=True)
            ours = our_distance(d / "st.json")
            fmt = lambda v: (f"{v:13.4f} {1000 * (v - true):9.1f}" if v is not None else f"{'-':>13} {'-':>9}")  # noqa: E731
            print(f"{name:34} {true:8.4f} {fmt(lib)} {fmt(ours)}", flush=True)


if __name__ == "__main__":
    main()
