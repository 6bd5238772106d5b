"""Accuracy and output contract of the fusion estimator (``survive_py.tracking.fusion_estimator``)
through the whole ``track`` pipeline, on the committed simulated robot scenes.

Scenes: ``captures/scenes/lh2-robot.pcap.gz`` (20 s, two LH2 stations) and ``lh1-robot.pcap.gz``
(16 s, two LH1 stations): a wired tracker on a robot flange, minimum-jerk moves up to ~1.2 m/s and
~100 deg/s between 2.3 s dwells, each stop ringing (6 Hz, damped); station index 1 occluded from
9.4 s to 11.4 s and all light lost from 13.0 s to 13.25 s (times in s since the capture start, the
truth's first timecode).  Each scene is tracked once per module with the defaults
(``track_capture(path, TrackOptions())``: estimator ``fusion``, output ``smoothed``, stations
surveyed from the capture's still stops).  The static case is ``lh2-static.pcap.gz`` with the truth
calibrations given by a calibration-only stations file.

How the error is measured (``simhelp.trajectory_errors``): the tracker's world is the device frame
at the first still stop, levelled by gravity, so it differs from the truth's by a rigid transform;
the truth (interpolated at each pose record's timecode) is brought into it by the best rigid
alignment (Horn / Umeyama, no scale) of the positions of *all* pose records; the position error is
then the distance of the positions, the orientation error the angle of ``(R_align R_true)^T R_est``.

What is measured (each on LH2 and LH1 unless said):

1. ATE over all pose records: position RMS <= 0.3 mm and max <= 2 mm, orientation RMS <= 0.05 deg.
2. Dark gap (13.0-13.25 s): a pose record in every 50 ms bin from 12.9 s to 13.4 s (and in >= 99.9 %
   of the 50 ms bins between the first and last pose record), records in the gap ``imu_only`` or
   ``ok``, position error in the gap <= 2 mm.
3. One station hidden (9.4-11.4 s): max position error there <= 2 mm.
4. Stops (arrival: the truth speed drops below 1 mm/s after a move, ``simhelp.truth_stops``): from
   20 ms after the arrival to the end of that dwell the position error <= 0.3 mm (worst stop), the
   stop that arrives under the one-station occlusion included (``STOP_MM`` says how).
5. Still, no drift (LH2 static): per-axis spread (max - min) of the positions <= 0.2 mm over the
   whole run; the mean positions of the first and the last second differ by <= 0.1 mm.
6. Output contract: timecodes increase per device, rotations are proper (unit quaternion),
   covariances are symmetric positive definite where present, ``velocity_world`` is finite on every
   pose record.
7. Covariance consistency: the position error against the reported world position covariance,
   ``e^T P^-1 e`` (NEES, 3 degrees of freedom: 3 on average when the covariance is right), averages
   between 1 and 6 over the pose records (the sigmas neither too small nor too large by more than
   about 1.7x).
8. ``--smooth`` (``output="batch"``: one Levenberg-Marquardt over every factor after the run, its
   light factors nonlinear): on LH1 the same ATE bounds, one record per keyframe, each with a
   covariance.
9. A clipping IMU (``lh2-flick``: 0.35 m flicks in 0.12 s, ~14 g against the accelerometer's 8 g):
   the clipped samples are flagged (``imu_clipped``) and the ATE bounds of 1. hold (measured 0.11 /
   1.0 mm; without widening the IMU's noise over them: 3.3 mm RMS, 17 mm max).

The figures are printed (``pytest -s``) and carried in every assertion message.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from simhelp import _truth_at, calibration_file_from_truth, load_truth, rms, trajectory_errors, truth_stops

from solver.station_config import load_stations
from survive_py.tracking.fusion_estimator import FusionOptions
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture

SCENES_DIR = Path(__file__).resolve().parents[2] / "captures" / "scenes"
ROBOT_SCENES = ("lh2-robot", "lh1-robot")

DARK = (13.0, 13.25)  # all light lost (s since the capture start)
DARK_WINDOW = (12.9, 13.4)  # bins checked around it
HIDDEN = (9.4, 11.4)  # station index 1 occluded
BIN_S = 0.05


@pytest.fixture(scope="module")
def tracked():
    """``tracked(scene) -> (pipeline, records, truth, errors)``; each scene tracked once per module."""
    cache: dict = {}

    def get(scene: str):
        if scene not in cache:
            cap = SCENES_DIR / f"{scene}.pcap.gz"
            truth = load_truth(cap)
            p, recs = track_capture(cap, TrackOptions())
            cache[scene] = (p, recs, truth, trajectory_errors(recs, truth))
        return cache[scene]

    return get


@pytest.fixture(scope="module")
def static_run(tmp_path_factory):
    cap = SCENES_DIR / "lh2-static.pcap.gz"
    loaded = load_stations(calibration_file_from_truth(cap, tmp_path_factory.mktemp("static") / "cal.json"))
    return track_capture(cap, TrackOptions(), loaded)


@pytest.mark.parametrize("scene", ROBOT_SCENES)
def test_ate_all_pose_records(tracked, scene):
    _, recs, _, e = tracked(scene)
    f = dict(n=len(e.pos_err_m), pos_rms_mm=rms(e.pos_err_m) * 1e3, pos_max_mm=float(e.pos_err_m.max()) * 1e3,
             pos_max_at_s=float(e.time_s[np.argmax(e.pos_err_m)]), rot_rms_deg=rms(e.rot_err_deg),
             rot_max_deg=float(e.rot_err_deg.max()))
    print(scene, "ATE", {k: round(v, 4) if isinstance(v, float) else v for k, v in f.items()})
    assert f["n"] == sum(r.ok for r in recs) and f["n"] > 0, f
    assert f["pos_rms_mm"] <= 0.3, f
    assert f["pos_max_mm"] <= 2.0, f
    assert f["rot_rms_deg"] <= 0.05, f


@pytest.mark.parametrize("scene", ROBOT_SCENES)
def test_dark_gap_carried_by_imu(tracked, scene):
    _, recs, truth, e = tracked(scene)
    t = e.time_s
    lo, hi = DARK_WINDOW
    edges = lo + BIN_S * np.arange(int(round((hi - lo) / BIN_S)))
    window_hits = [bool(np.any((t >= b) & (t < b + BIN_S))) for b in edges]
    bins = np.floor((t - t[0]) / BIN_S).astype(np.int64)
    overall = len(np.unique(bins)) / (int(bins[-1]) + 1)
    t0 = int(truth.timecode[0])
    in_gap_all = [r for r in recs if DARK[0] <= (r.timecode - t0) / 48e6 <= DARK[1]]
    statuses = sorted({r.status for r in in_gap_all})
    gap = (t >= DARK[0]) & (t <= DARK[1])
    near = (t >= lo) & (t < hi)
    f = dict(window_coverage=float(np.mean(window_hits)), overall_coverage=overall, bins=int(bins[-1]) + 1,
             gap_records=len(in_gap_all), gap_imu_only=int(np.count_nonzero(e.status[gap] == "imu_only")),
             statuses=statuses, gap_pos_max_mm=float(e.pos_err_m[gap].max()) * 1e3 if gap.any() else float("nan"),
             window_pos_max_mm=float(e.pos_err_m[near].max()) * 1e3 if near.any() else float("nan"))
    print(scene, "dark gap", f)
    assert f["window_coverage"] == 1.0, f
    assert f["overall_coverage"] >= 0.999, f
    assert in_gap_all and set(statuses) <= {"imu_only", "ok"}, f
    assert all(r.ok for r in in_gap_all), f
    assert f["gap_pos_max_mm"] <= 2.0, f


@pytest.mark.parametrize("scene", ROBOT_SCENES)
def test_one_station_hidden(tracked, scene):
    _, _, _, e = tracked(scene)
    m = (e.time_s >= HIDDEN[0]) & (e.time_s <= HIDDEN[1])
    f = dict(n=int(m.sum()), pos_max_mm=float(e.pos_err_m[m].max()) * 1e3, pos_rms_mm=rms(e.pos_err_m[m]) * 1e3,
             rot_max_deg=float(e.rot_err_deg[m].max()))
    print(scene, "station hidden", f)
    assert f["n"] > 0.9 * (HIDDEN[1] - HIDDEN[0]) / 0.02, f  # records go on (keyframes at 10-20 ms)
    assert f["pos_max_mm"] <= 2.0, f


def _stop_figures(e, truth):
    t = e.time_s
    out = []
    for arrive, end in truth_stops(truth):
        m = (t >= arrive + 0.02) & (t <= end)
        if not m.any():
            out.append((arrive, end, 0, float("nan"), float("nan")))
            continue
        k = int(np.flatnonzero(m)[np.argmax(e.pos_err_m[m])])
        out.append((arrive, end, int(m.sum()), float(e.pos_err_m[k]) * 1e3, float(t[k])))
    return out


STOP_MM = 0.3
"""Every stop, the one that arrives under the one-station occlusion (10.244 s, inside HIDDEN) too:
the issue's 0.3 mm from 20 ms after the arrival to the end of the dwell.  That stop's own light
cannot do it: with one station the range along that station's view rests on the device's few
centimetres of sensor baseline, and ``bench/stop_bound.py`` puts the light-only Cramer-Rao bound
there (0.4 s of light from 20 ms after the arrival) at 1.6 mm (LH2) and 2.2 mm (LH1), 1 sigma,
against 0.06 mm with both LH2 stations.  The estimate gets there through the 2.5 s lag: the still
device is held by zero-velocity priors to where both stations see it again after 11.4 s (with
the 0.4 s lag it was 0.67-0.77 mm here, 0.4-1.7 mm on other seeds of these scenes)."""


def _stops_split(tracked, scene):
    _, _, truth, e = tracked(scene)
    stops = _stop_figures(e, truth)
    for arrive, end, n, worst_mm, at in stops:
        print(f"{scene} stop {arrive:.3f}-{end:.3f} s: {n} records from arrival+20 ms, worst {worst_mm:.4f} mm "
              f"at {at:.3f} s")
    assert len(stops) == (5 if scene == "lh2-robot" else 4), stops
    assert all(n > 0 for _, _, n, _, _ in stops), stops
    hidden = [s for s in stops if HIDDEN[0] <= s[0] < HIDDEN[1]]
    clear = [s for s in stops if not HIDDEN[0] <= s[0] < HIDDEN[1]]
    assert len(hidden) == 1, stops
    return clear, hidden[0], stops


@pytest.mark.parametrize("scene", ROBOT_SCENES)
def test_error_after_every_stop(tracked, scene):
    clear, hidden, stops = _stops_split(tracked, scene)
    worst = max(clear, key=lambda s: s[3])
    assert worst[3] <= STOP_MM, (f"worst stop {worst[0]:.3f} s: {worst[3]:.4f} mm at {worst[4]:.3f} s", stops)
    assert hidden[3] <= STOP_MM, (f"stop under the occlusion {hidden[0]:.3f} s: {hidden[3]:.4f} mm "
                                  f"at {hidden[4]:.3f} s", stops)


def test_static_no_drift(static_run):
    _, recs = static_run
    pose = [r for r in recs if r.ok]
    P = np.array([r.T_world_device.t for r in pose])
    ts = (np.array([r.timecode for r in pose], np.int64) - pose[0].timecode) / 48e6
    spread = (P.max(axis=0) - P.min(axis=0)) * 1e3
    d = (P[ts >= ts[-1] - 1.0].mean(axis=0) - P[ts <= 1.0].mean(axis=0)) * 1e3
    f = dict(n=len(pose), records=len(recs), duration_s=float(ts[-1]), spread_mm=np.round(spread, 4).tolist(),
             first_last_mm=round(float(np.linalg.norm(d)), 4), first_last_xyz_mm=np.round(d, 4).tolist())
    print("lh2-static", f)
    assert f["n"] >= 0.95 * len(recs) and f["duration_s"] > 8.0, f
    assert np.all(spread <= 0.2), f
    assert f["first_last_mm"] <= 0.1, f


@pytest.mark.parametrize("scene", ROBOT_SCENES)
def test_output_contract(tracked, scene):
    _, recs, _, _ = tracked(scene)
    by_dev: dict[str, list[int]] = {}
    for r in recs:
        by_dev.setdefault(r.device, []).append(r.timecode)
    min_step = {k: int(np.min(np.diff(v))) if len(v) > 1 else None for k, v in by_dev.items()}
    pose = [r for r in recs if r.ok]
    orth = max(float(np.abs(r.T_world_device.R.T @ r.T_world_device.R - np.eye(3)).max()) for r in pose)
    det = max(abs(float(np.linalg.det(r.T_world_device.R)) - 1.0) for r in pose)
    qn = max(abs(float(np.linalg.norm(r.T_world_device.quat)) - 1.0) for r in pose)
    covs = [np.asarray(r.covariance, float) for r in recs if r.covariance is not None]
    asym = max((float(np.abs(C - C.T).max() / np.abs(C).max()) for C in covs), default=float("nan"))
    min_eig = min((float(np.linalg.eigvalsh((C + C.T) / 2).min()) for C in covs), default=float("nan"))
    vel_ok = all(r.velocity_world is not None and np.all(np.isfinite(r.velocity_world)) and
                 np.asarray(r.velocity_world).shape == (3,) for r in pose)
    f = dict(records=len(recs), pose=len(pose), min_tick_step=min_step, R_orth_err=orth, det_err=det, quat_norm_err=qn,
             covariances=len(covs), cov_rel_asym=asym, cov_min_eig=min_eig, velocity_finite=vel_ok)
    print(scene, "contract", f)
    assert all(s is None or s > 0 for s in min_step.values()), f
    # the pose is stored as a matrix: its quaternion is unit exactly when the matrix is a rotation
    assert orth < 1e-9 and det < 1e-9 and qn < 1e-12, f
    assert covs, f
    for C in covs:
        assert C.shape == (6, 6) and np.all(np.isfinite(C)), C
        assert np.allclose(C, C.T, rtol=0, atol=1e-9 * np.abs(C).max()), C
        np.linalg.cholesky((C + C.T) / 2)  # positive definite
    assert min_eig > 0, f
    assert vel_ok, f


@pytest.mark.parametrize("scene", ROBOT_SCENES)
def test_covariance_consistent(tracked, scene):
    _, recs, truth, e = tracked(scene)
    recs = [r for r in recs if r.ok and r.T_world_device is not None and r.position_covariance_world is not None]
    tc = np.array([r.timecode for r in recs], np.int64)
    p_true = _truth_at(truth, tc)[0] @ e.alignment.R.T + e.alignment.t
    err = np.array([r.T_world_device.t for r in recs]) - p_true
    nees = np.array([float(d @ np.linalg.solve(np.asarray(r.position_covariance_world, float), d))
                     for r, d in zip(recs, err)])
    sigma_mm = np.median([np.sqrt(np.trace(r.position_covariance_world)) for r in recs]) * 1e3
    msg = (f"{scene}: NEES mean {nees.mean():.2f} (median {np.median(nees):.2f}) over {len(nees)} records; "
           f"median position sigma {sigma_mm:.3f} mm, error RMS {1e3 * rms(np.linalg.norm(err, axis=1)):.3f} mm")
    print(msg)
    assert len(nees) > 0.9 * len(e.pos_err_m), msg
    assert 1.0 <= nees.mean() <= 6.0, msg


def test_batch_smoother(tracked):
    cap = SCENES_DIR / "lh1-robot.pcap.gz"
    p, recs = track_capture(cap, TrackOptions(fusion=FusionOptions(output="batch")))
    e = trajectory_errors(recs, load_truth(cap))
    pe = e.pos_err_m * 1e3
    smoothed = tracked("lh1-robot")[1]
    msg = (f"batch: RMS {rms(pe):.3f} mm, max {pe.max():.2f} mm, orientation RMS {rms(e.rot_err_deg):.4f} deg; "
           f"{len(recs)} records ({len(smoothed)} smoothed)")
    print(msg)
    assert rms(pe) <= 0.3 and pe.max() <= 2.0 and rms(e.rot_err_deg) <= 0.05, msg
    ok = [r for r in recs if r.ok]
    assert abs(len(ok) - sum(r.ok for r in smoothed)) <= 2, msg
    assert all(r.covariance is not None for r in ok), msg


def test_clipping_imu():
    cap = SCENES_DIR / "lh2-flick.pcap.gz"
    p, recs = track_capture(cap, TrackOptions())
    e = trajectory_errors(recs, load_truth(cap))
    pe = e.pos_err_m * 1e3
    stats = next(iter(p.devices.values())).estimator.stats
    msg = (f"lh2-flick: RMS {rms(pe):.3f} mm, max {pe.max():.2f} mm at {e.time_s[np.argmax(pe)]:.2f} s, orientation "
           f"RMS {rms(e.rot_err_deg):.4f} deg; {stats.get('imu_clipped', 0)} clipped IMU samples; "
           f"peak speed {e.speed_m_s.max():.2f} m/s")
    print(msg)
    assert stats.get("imu_clipped", 0) >= 20, msg
    assert rms(pe) <= 0.3 and pe.max() <= 2.0 and rms(e.rot_err_deg) <= 0.05, msg


def test_smoother_memory_flat(monkeypatch):
    """The smoother's factor graph stays the size of its lag window (marginalised factors' slots are
    reused): over the 20 s LH2 robot scene the slot count at the end is within 1.5x of that after a
    quarter of the updates (without slot reuse it grows with the capture: ~18800 slots after 60 s)."""
    import survive_py.tracking.fusion_estimator as fe

    sizes: list[int] = []
    flush = fe.FusionEstimator._flush

    def spy(self):
        flush(self)
        if self.smoother is not None:
            sizes.append(int(self.smoother.getFactors().size()))

    monkeypatch.setattr(fe.FusionEstimator, "_flush", spy)
    track_capture(SCENES_DIR / "lh2-robot.pcap.gz", TrackOptions())
    assert len(sizes) > 30, len(sizes)  # (32 keyframes per update)
    quarter, end = sizes[len(sizes) // 4], sizes[-1]
    assert end <= 1.5 * quarter, f"factor slots {quarter} after a quarter of the updates, {end} at the end"


BIASED_IMU = """
[device.imu]
acc_bias = [0.03, 0.02, -0.02]
gyro_bias = [-0.02, 0.015, 0.01]
acc_bias_walk = 2e-4
gyro_bias_walk = 2e-5
"""


def test_a_biased_imu(tmp_path_factory):
    """The LH2 robot scene with an uncalibrated IMU (0.03 g of accelerometer bias, 0.02 rad/s of
    gyroscope bias, both walking): the survey solves the accelerometer bias with the stops (within
    3 mg of the truth, device frame), so the world is levelled by gravity rather than by gravity
    plus the bias, and the fused track keeps the robot scenes' bounds.  (Unmodelled, the bias
    tilts the world ~2 deg: 0.23 deg orientation RMS, 0.54 mm 20 ms after a stop.)"""
    from simhelp import simulate

    from solver.se3 import quat_to_matrix

    text = (SCENES_DIR / "lh2-robot.toml").read_text()
    i = text.index("[trajectory]")
    cap = simulate(text[:i] + BIASED_IMU + "\n" + text[i:], tmp_path_factory.mktemp("biased") / "biased.pcap.gz")
    p, recs = track_capture(cap, TrackOptions())
    truth = load_truth(cap)
    e = trajectory_errors(recs, truth)
    doc = json.loads(cap.with_name("biased.truth.json").read_text())
    R_ti = quat_to_matrix(np.array(doc["device"]["T_trackref_imu"][3:]))
    b_true = R_ti @ np.array(doc["device"]["imu"]["acc_bias_g_first"])  # trackref frame, g
    b_est = p.geometry.solution.accel_bias_device
    stops = _stop_figures(e, truth)
    f = dict(pos_rms_mm=rms(e.pos_err_m) * 1e3, pos_max_mm=float(e.pos_err_m.max()) * 1e3,
             rot_rms_deg=rms(e.rot_err_deg), stops_worst_mm=max(s[3] for s in stops),
             bias_error_mg=float(np.linalg.norm(b_est - b_true)) * 1e3 if b_est is not None else float("nan"))
    print("biased IMU", {k: round(v, 4) for k, v in f.items()})
    assert f["bias_error_mg"] <= 3.0, f
    note = [m for m in p.messages if "accelerometer bias solved with the stops" in m]
    assert note and "of 3 dof: significant" in note[0], p.messages  # the user is told
    assert f["pos_rms_mm"] <= 0.3 and f["pos_max_mm"] <= 2.0 and f["rot_rms_deg"] <= 0.05, f
    assert f["stops_worst_mm"] <= STOP_MM, f
