"""Accuracy figures of the solver on synthetic data (not a test; run: python3 tests/solver/accuracy_report.py).

Scene: a VIVE Tracker Pro sensor layout (22 sensors, tests/solver/data), 2 stations 2-4 m away mounted
1.8-2.4 m high with real factory calibrations from ../shared/captures/*.json, tracker facing the stations,
65 urad Gaussian angle noise, accelerometer noise 5e-4 g per sample.

1. Station geometry: static device, N sweep pairs merged, world = device_start (error measured
   against the truth expressed in the same convention).
2. Device pose with the *estimated* stations: per-sweep RMS error over 200 sweeps, ratio to the
   Cramer-Rao bound of one sweep (from the Jacobians, true stations), and a 4-sweep static window.
   The per-sweep figures come from the pipeline's tracker,
   :class:`survive_py.tracking.device_tracker.DeviceTracker`, with motion compensation and still
   averaging off (each sweep one solve, warm-started from the last good pose): with still averaging
   on, a static device's error would fall with the number of sweeps and no longer be a per-sweep one.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from scenes import SIGMA, two_station_scene  # noqa: E402
from solver.crlb import device_pose_crlb  # noqa: E402
from solver.geometry import GeometrySample, _level_rotation, solve_station_geometry  # noqa: E402
from solver.measurements import AngleMeasurements, StationModel  # noqa: E402
from solver.pose_solver import PoseSolverOptions, solve_pose  # noqa: E402
from solver.se3 import Transform  # noqa: E402
from solver.synthetic import accelerometer_reading, simulate_measurements  # noqa: E402
from survive_py.tracking.device_tracker import DeviceTracker  # noqa: E402
from survive_py.tracking.sweep_grouping import SolveWindow, default_window_ticks  # noqa: E402


def sweep_window(meas: AngleMeasurements, generation: int, k: int) -> SolveWindow:
    """Sweep ``k`` of a static device as a :class:`SolveWindow`: one window per schedule (LH1 cycle,
    LH2 rotor turn), its (station, axis) sweeps a quarter of it apart (LH1: 8.3 ms), the last one at
    the reference time.  (Hit times matter only to motion compensation, which the report leaves off.)"""
    period = default_window_ticks(generation)
    tc = 10 ** 9 + k * period
    g = np.unique(meas.station * 2 + meas.axis, return_inverse=True)[1]
    n = int(g.max()) + 1 if g.size else 1
    hit = (tc - (n - 1 - g) * (period // n)).astype(np.int64)
    return SolveWindow("report", generation, tc, meas, hit, int(meas.station[-1]) if len(meas) else 0)


def run(generation: int, seed: int, n_geometry: int = 600, n_sweeps: int = 200) -> dict:
    P, N, st, T, rng = two_station_scene(generation, seed)
    samples = [GeometrySample(simulate_measurements(P, N, T, st, SIGMA, rng), accelerometer_reading(T, 5e-4, rng))
               for _ in range(n_geometry)]
    geo = solve_station_geometry(samples, P, {k: StationModel(s.generation, s.calibration) for k, s in st.items()},
                                 sigma_rad=SIGMA, gravity_sigma_rad=5e-4, normals_device=N, static=True)
    W = Transform(_level_rotation(T.R.T @ np.array([0, 0, 1.0])), np.zeros(3)) @ T.inverse()
    st_err = {k: (geo.T_world_station[k].distance_to(W @ st[k].T_world_station),
                  np.degrees(geo.T_world_station[k].rotation_angle_to(W @ st[k].T_world_station))) for k in st}
    est = {k: StationModel(s.generation, s.calibration, geo.T_world_station[k]) for k, s in st.items()}
    T_true = W @ T  # the device in the estimated world
    truth_w = {k: StationModel(s.generation, s.calibration, W @ s.T_world_station) for k, s in st.items()}
    opt = PoseSolverOptions(sigma_rad=SIGMA)
    tr = DeviceTracker(P, N, est, opt, motion_compensation=False, static_averaging=False)
    pe, re = [], []
    for k in range(n_sweeps):
        s = tr.update(sweep_window(simulate_measurements(P, N, T, st, SIGMA, rng), generation, k))
        pe.append(s.T_world_device.distance_to(T_true))
        re.append(s.T_world_device.rotation_angle_to(T_true))
    bound = device_pose_crlb(simulate_measurements(P, N, T, st, 0.0), P, T_true, truth_w, SIGMA)
    pw, rw = [], []
    for _ in range(50):
        m = AngleMeasurements.concatenate([simulate_measurements(P, N, T, st, SIGMA, rng) for _ in range(4)])
        s = solve_pose(m, P, est, T_true, opt, N)
        pw.append(s.T_world_device.distance_to(T_true))
        rw.append(s.T_world_device.rotation_angle_to(T_true))
    rms = lambda v: float(np.sqrt(np.mean(np.square(v))))  # noqa: E731
    return dict(status=geo.status.value, st_err=st_err,
                dist={k: float(np.linalg.norm(st[k].T_world_station.t - T.t)) for k in st},
                pos=rms(pe), rot=np.degrees(rms(re)), pos_b=bound.position_rms_m, rot_b=bound.orientation_rms_deg,
                pos_w=rms(pw), rot_w=np.degrees(rms(rw)))


def main() -> None:
    print("gen seed | station err (mm, deg) @ distance | per-sweep pos mm (CRLB ratio) rot deg (ratio) "
          "| 4-sweep window pos mm rot deg")
    for generation in (1, 2):
        for seed in range(4):
            r = run(generation, seed)
            st = "  ".join(f"S{k}: {e[0] * 1e3:.2f} mm {e[1]:.4f} deg @{r['dist'][k]:.1f} m" for k, e in r["st_err"].items())
            print(f"LH{generation} {seed} | {st} | {r['pos'] * 1e3:.3f} ({r['pos'] / r['pos_b']:.2f}) "
                  f"{r['rot']:.4f} ({r['rot'] / r['rot_b']:.2f}) | {r['pos_w'] * 1e3:.3f} {r['rot_w']:.4f} [{r['status']}]")


if __name__ == "__main__":
    main()
