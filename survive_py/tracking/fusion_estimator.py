"""The fusion estimator (``--estimator fusion``, the default): light and IMU in one GTSAM factor graph.

Per device, read top to bottom:

1. **Initialisation.**  Until the graph exists, solve windows go to the per-sweep estimator
   (:class:`survive_py.tracking.device_tracker.DeviceTracker`: PnP, then robust least squares).
   Its first good pose starts the graph: keyframe 0 at that window's newest hit, with a prior on
   the pose (the solve's covariance, widened), on the velocity (0 +- 1 m/s) and on the IMU bias.
2. **Keyframes** ``X(k)`` (Pose3, ``T_world_device`` of the ``modelPoints`` frame), ``V(k)``
   (world velocity, m/s) and ``B(k)`` (IMU bias, IMU frame) are placed at light: a closed sweep
   more than ``keyframe_s`` after the newest keyframe makes a new one at its last hit; other
   sweeps attach to the newest keyframe.  Without light, keyframes go on every ``keyframe_s``,
   carried by the IMU alone (status ``imu_only`` once no light is within ``light_support_s``), for
   at most ``max_dark_s``; after that the device is ``lost`` and step 1 starts again.
3. **IMU**: a ``CombinedImuFactor`` between consecutive keyframes (bias random walk included),
   preintegrated by GTSAM from the samples pre-averaged over ``imu_step_s`` steps
   (:class:`solver.imu_integrals.ImuIntegrals`), accelerations in m/s^2.  The samples are first
   rotated into the body frame and moved to its origin (:class:`_ImuBuffer`: the lever arm's
   tangential and centrifugal terms), and each step's force is turned by half the step's rotation
   (GTSAM applies it at the step's start).  The white noise is measured on still keyframes and used
   at ``imu_noise_margin`` (2) times the measured density (``estimate_imu_noise``; :mod:`solver.imu_noise`
   states the defaults).
   Where an IMU axis clipped (a raw count at full scale, flagged by the pipeline), the true value is
   beyond the reading: the preintegration over it takes, along that axis, an error as large as the
   reading itself, so that the light decides the motion there (a flicked controller: 0.44 mrad
   residuals, not 37).
4. **Light**: one factor per sweep on ``(X(k), V(k))`` (the model of :mod:`solver.sweep_factor`),
   each hit's time offset from its keyframe carried through the velocity and the IMU-measured
   rotation; Huber per hit.  It enters the smoother linearised at the keyframe's current state
   (:mod:`solver.sweep_linearize`, :func:`solver.sweep_factor.linearised_factor`: a Python
   ``CustomFactor`` in ISAM2 is handed a copy of the whole window at each linearisation) and is
   rebuilt at the estimate when the smoother relinearises that keyframe; ``batch`` keeps the
   nonlinear :func:`solver.sweep_factor.sweep_factor`.  Hits predicted worse than ``gate_rad``
   from the current estimate are left out before they reach the graph (reflections, wrong
   disambiguation), counted in ``dropped``.
5. **Zero velocity**: while the device is at rest (:meth:`FusionEstimator._rest`: over the last
   ``still_window_s`` the angular rate under ``still_gyro_rad_s``, the specific force steady within
   ``still_accel_m_s2`` and equal to gravity alone, the velocity it implies within
   ``still_velocity_sigmas`` times the accelerometer's white noise integrated over the window, the
   velocity estimate under ``still_speed_m_s``), a prior ``V(k) = 0 +- zero_velocity_sigma``.  A
   keyframe that passes all but the velocity test (a robot settling after a stop, 4 mm/s at 6 Hz,
   or the first ~20 ms of a smooth start: both passed as rest without that test, and those tight
   priors cost 0.1-0.2 mm at the stops of the robot scenes) gets ``V(k) = 0 +- its excursion``.
   For ``low_latency`` the velocity test is off by default: without the light that comes later, the
   tight prior's hold on a settling device weighs more than its error there (on ``lh1-robot`` the
   filtered RMS is 0.38 mm without the test, 0.51 mm with it).
6. **Smoother**: :class:`solver.fixed_lag_smoother.FixedLagSmoother` (ISAM2 with QR, its Bayes
   tree kept in time order so that an update re-eliminates only the newest keyframes), lag
   ``lag_s`` (2.5 s; 0.15 s for ``low_latency``, where only the newest keyframe is output),
   updated every ``batch_keyframes`` keyframes (``batch_keyframes_min`` once the light disagrees
   with the IMU-predicted states: :meth:`FusionEstimator._prediction_off`).  Output ``smoothed``
   (the default, for replay): each keyframe once, as it leaves the lag window.  ``low_latency``
   (what a live user sees): after each input, one update with the keyframes it made (one, or after
   a stretch without light the IMU-only keyframes before it too), each then output (status
   ``filtered``); and an IMU
   prediction at every IMU sample in between (status ``predicted``).
   ``batch``: after the run, Levenberg-Marquardt over every factor, from the fixed-lag estimates.
   The marginal covariance is computed every ``covariance_every`` keyframes and carried between
   (8 in ``low_latency``, where it is the newest keyframe's, at the root of the smoother's tree, and
   cheap; 16 for the smoothed output, where each keyframe's is taken at ``covariance_age_s``, 0.2 s,
   and carried to its record: deeper in the tree a marginal costs more).  On the robot scenes the
   position error against that covariance averages 4.2 (LH2) and 2.0 (LH1) for the 3 of a
   consistent one (``tests/tracking/test_fusion_estimator.py``).

Frames: world z up (gravity ``-z``); times in 48 MHz device ticks; records carry the world
velocity, the body angular rate (gyro minus bias, rad/s) and the 6x6 marginal covariance of the
pose tangent ``[omega, v]``.  The gravity direction the IMU sees in the world (the seed paper's
"tilted reference frame") is accumulated over still keyframes: :attr:`FusionEstimator.gravity_tilt_deg`.
"""

from __future__ import annotations

import bisect
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import gtsam
import numpy as np
import numpy.typing as npt
from gtsam.symbol_shorthand import B, V, X

from solver.fixed_lag_smoother import FixedLagSmoother
from solver.imu_integrals import TICKS_PER_SECOND, ImuIntegrals
from solver.imu_noise import ImuNoise, preintegration_params
from solver.lever_arm import angular_acceleration, force_at_origin
from solver.measurements import StationModel
from solver.pose_solver import PoseSolverOptions
from solver.rest_test import rest_excursion
from solver.se3 import Transform
from solver.sweep_factor import (
    GRAVITY_M_S2,
    SweepData,
    linearisation_point,
    linearised_factor,
    sweep_factor,
    sweep_factor_rebuild,
)
from solver.sweep_linearize import linearize_sweep
from survive_py.tracking.device_tracker import DeviceTracker
from survive_py.tracking.pose_record import PoseRecord
from survive_py.tracking.sweep_estimator import record_from_solution
from survive_py.tracking.sweep_grouping import SolveWindow, Sweep


def update_span_s(batch_keyframes: int, keyframe_s: float) -> float:
    """The longest stretch of capture (s) one smoother update brings in: ``batch_keyframes``
    keyframes, at most twice ``keyframe_s`` apart while there is light, and 50 ms.  A keyframe is
    written at most this much after it has left the lag window."""
    return 0.05 + 2 * batch_keyframes * keyframe_s


@dataclass(frozen=True)
class FusionOptions:
    """Tuning of the fusion estimator (see the module docstring); seconds, radians, metres."""

    keyframe_s: float = 0.01
    lag_s: float | None = None  # None: 2.5 s (smoothed, batch), 0.15 s (low_latency: cheaper updates)
    sigma_rad: float = 1e-4
    huber_k: float = 3.0
    gate_rad: float = 0.01
    min_hits: int = 2
    imu: ImuNoise = ImuNoise()
    imu_step_s: float = 0.005
    zero_velocity_sigma_m_s: float = 0.0002
    still_gyro_rad_s: float = 0.02
    still_accel_m_s2: float = 0.15
    still_window_s: float = 0.1
    # the implied velocity's excursion at rest, in sigma of the integrated white noise; None: 2.5
    # (smoothed, batch), inf (low_latency: see the module docstring)
    still_velocity_sigmas: float | None = None
    still_speed_m_s: float = 0.02
    light_support_s: float = 0.06
    max_dark_s: float = 1.0
    output: Literal["smoothed", "low_latency", "batch"] = "smoothed"
    covariance: bool = True
    covariance_every: int | None = None  # None: 8 (low_latency, at the newest keyframe: cheap), 16 (else)
    covariance_age_s: float = 0.2  # smoothed output: each keyframe's covariance is taken at this age
    estimate_imu_noise: bool = True
    adapt_imu_weight: bool = True  # learn the IMU's relative error from the light (else: imu_relative_error)
    imu_relative_error: float = 0.01  # the most scale / axis error assumed, a fraction of what the IMU measures
    imu_relative_step: float = 0.005
    adapt_ratio: float = 2.0
    noise_samples: int = 400
    imu_noise_margin: float = 2.0  # the preintegration uses this times the measured white noise
    # smoothed output: keyframes per smoother update (each update has a fixed cost: 32 against 16
    # takes 12 % less of a 60 s replay's tracking, the same figures on the robot scenes and real captures) ...
    batch_keyframes: int = 32
    batch_keyframes_min: int = 4  # ... but this few once the light disagrees with the IMU-predicted states:
    prediction_off_fraction: float = 0.25  # this share of their hits beyond Huber's k at the prediction
    relinearize_threshold: float = 0.01  # rad / m: a variable's step beyond which its factors are relinearised
    relinearize_window_s: float | None = 0.4  # only keyframes this recent are relinearised (None: all)
    init_pose_sigma_scale: float = 3.0
    init_velocity_sigma_m_s: float = 1.0

    def update_span_s(self) -> float:
        """:func:`update_span_s` of the smoothed output's ``batch_keyframes``."""
        return update_span_s(self.batch_keyframes, self.keyframe_s)

    def __post_init__(self) -> None:
        if self.lag_s is None:
            object.__setattr__(self, "lag_s", 0.15 if self.output == "low_latency" else 2.5)
        if self.covariance_every is None:
            object.__setattr__(self, "covariance_every", 8 if self.output == "low_latency" else 16)
        if self.still_velocity_sigmas is None:
            object.__setattr__(self, "still_velocity_sigmas", np.inf if self.output == "low_latency" else 2.5)
        if not (np.isfinite(self.covariance_age_s) and self.covariance_age_s >= 0):
            raise ValueError(f"FusionOptions.covariance_age_s must be >= 0, got {self.covariance_age_s!r}")
        if self.covariance_every < 1:
            raise ValueError(f"FusionOptions.covariance_every must be >= 1, got {self.covariance_every!r}")
        for name in ("keyframe_s", "lag_s", "sigma_rad", "huber_k", "gate_rad", "imu_step_s", "relinearize_threshold",
                     "zero_velocity_sigma_m_s", "light_support_s", "max_dark_s", "imu_noise_margin"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"FusionOptions.{name} must be positive, got {v!r}")
        if not self.still_velocity_sigmas > 0:  # (inf: the velocity test is off)
            raise ValueError(f"FusionOptions.still_velocity_sigmas must be positive, got "
                             f"{self.still_velocity_sigmas!r}")
        if self.lag_s < 2 * self.keyframe_s:
            raise ValueError("FusionOptions.lag_s must span at least two keyframes")
        if self.output not in ("smoothed", "low_latency", "batch"):
            raise ValueError(f"FusionOptions.output must be smoothed, low_latency or batch, got {self.output!r}")


@dataclass
class _Keyframe:
    index: int
    timecode: int
    light_sweeps: int = 0
    hits: int = 0
    hits_dropped: int = 0
    predicted_hits: int = 0  # hits of its sweeps at the state it was linearised at ...
    predicted_off: int = 0  # ... and how many of them beyond Huber's k there
    still: bool = False
    status: str = ""  # batch output: the status decided when the keyframe left the lag window
    residuals: list = field(default_factory=list)
    sensors: dict = field(default_factory=dict)  # lighthouse -> set of sensors
    fit: tuple | None = None  # (pose, n sweeps, residuals per sweep) at the last estimate
    estimate: tuple | None = None  # (Pose3, velocity) right after the update that added it
    cov: np.ndarray | None = None  # smoothed output: its marginal covariance, taken at covariance_age_s
    cov_done: bool = False


class _ImuBuffer:
    """The recent IMU samples of one device, moved to the body origin, and their integrals.

    Samples arrive in the IMU frame at the IMU (specific force in m/s^2 here, rate in rad/s).  They
    are rotated into the body (``modelPoints``) axes and the specific force is moved from the IMU's
    position ``r`` to the body origin (:mod:`solver.lever_arm`: ``f_0 = f - dw x r - w x (w x r)``,
    with ``dw`` the gyro's least-squares slope over +-``rate_half_width_s``; a batch's last samples
    get a one-sided fit).  (GTSAM's ``body_P_sensor`` would correct only the centrifugal term; on a
    robot's 6 rad/s^2 moves the tangential one is 0.4 m/s^2 at 6 cm.)
    """

    def __init__(self, keep_ticks: int, T_body_imu: Transform, rate_half_width_s: float = 0.008) -> None:
        self.keep = keep_ticks
        self.rate_half_width_s = rate_half_width_s
        self.R = np.asarray(T_body_imu.R, float)
        self.r = np.asarray(T_body_imu.t, float)
        self.integrals: ImuIntegrals | None = None
        # clipped samples (an axis at full scale), rare: their ticks and, per IMU axis, the reading of
        # each clipped axis (|specific force| m/s^2 for the accelerometer's three, |rate| rad/s for
        # the gyroscope's; 0 where that axis did not clip)
        self.clipped_tc = np.zeros(0, np.int64)
        self.clipped_mag = np.zeros((0, 6))

    @property
    def tc(self) -> np.ndarray:
        return self.integrals.tc if self.integrals is not None else np.zeros(0, np.int64)

    def add(self, tc: np.ndarray, accel_m_s2: np.ndarray, gyro: np.ndarray, saturated: np.ndarray | None = None
            ) -> None:
        tc = np.asarray(tc, np.int64)
        ok = np.all(np.isfinite(accel_m_s2), axis=1) & np.all(np.isfinite(gyro), axis=1)
        if saturated is not None:  # the readings of the clipped axes, IMU frame (before any filtering)
            sat = np.asarray(saturated, bool).reshape(-1, 6)
            clip_rows = np.any(sat, axis=1) & ok
            clip_mag = np.abs(np.concatenate([accel_m_s2, gyro], axis=1)) * sat
        I = self.integrals
        last = I.last if I is not None else None
        if last is not None:
            ok &= tc > last
        if len(tc) > 1:  # out-of-order samples are dropped
            ok &= np.concatenate([[True], np.diff(tc) > 0])
        if not np.any(ok):
            return
        tc = tc[ok]
        f = accel_m_s2[ok] @ self.R.T
        w = gyro[ok] @ self.R.T
        if saturated is not None:
            rows = np.flatnonzero(clip_rows[ok])
            if rows.size:
                self.clipped_tc = np.concatenate([self.clipped_tc, tc[rows]])
                self.clipped_mag = np.concatenate([self.clipped_mag, clip_mag[ok][rows]])
        if np.any(self.r):  # (the samples of the last half-window before these join the rate's fit)
            t_new = tc / TICKS_PER_SECOND
            k = 0
            if I is not None and I.tc.size:
                k = I.tc.size - int(np.searchsorted(I.tc, tc[0] - int(self.rate_half_width_s * TICKS_PER_SECOND)))
            t_all = np.concatenate([I.tc[I.tc.size - k:] / TICKS_PER_SECOND, t_new]) if k else t_new
            w_all = np.concatenate([I.w[I.w.shape[0] - k:], w]) if k else w
            dw = angular_acceleration(t_all, w_all, self.rate_half_width_s)[k:]
            f = force_at_origin(f, w, dw, self.r)
        if I is None:
            self.integrals = ImuIntegrals(tc, w, f)
        else:
            I.append(tc, w, f)

    def trim(self, before_tc: int) -> None:
        """Drop samples older than ``keep`` ticks before ``before_tc``, in steps of a quarter of
        ``keep`` (each trim copies the buffer: not at every input of the live path)."""
        I = self.integrals
        if I is not None and I.tc.size and int(I.tc[0]) < before_tc - self.keep - self.keep // 4:
            I.trim_before(before_tc - self.keep)
        if self.clipped_tc.size and self.clipped_tc[0] < before_tc - self.keep:
            i = int(np.searchsorted(self.clipped_tc, before_tc - self.keep))
            self.clipped_tc, self.clipped_mag = self.clipped_tc[i:], self.clipped_mag[i:]

    def clipped(self, t0: int, t1: int) -> np.ndarray | None:
        """Per IMU axis (accelerometer x y z in m/s^2, gyroscope x y z in rad/s) the largest reading
        of that axis where it clipped in [t0, t1] widened by 10 ms on each side (the integrals
        interpolate between samples), 0 where it did not; None when nothing clipped."""
        if not self.clipped_tc.size:
            return None
        pad = TICKS_PER_SECOND // 100
        i, j = np.searchsorted(self.clipped_tc, [t0 - pad, t1 + pad])
        if j <= i:
            return None
        return self.clipped_mag[i:j].max(axis=0)

    @property
    def last(self) -> int | None:
        return self.integrals.last if self.integrals is not None else None

    def window(self, t0: int, t1: int) -> tuple[np.ndarray, np.ndarray]:
        I = self.integrals
        if I is None:
            return np.zeros((0, 3)), np.zeros((0, 3))
        i, j = np.searchsorted(I.tc, [t0, t1])
        return I.f[i:j], I.w[i:j]


class FusionEstimator:
    """Light + IMU fusion for one device (see the module docstring)."""

    name = "fusion"

    def __init__(self, device: str, points: np.ndarray, normals: np.ndarray | None, T_trackref_imu: Transform,
                 stations: Mapping[int, StationModel], options: FusionOptions = FusionOptions(),
                 init_options: PoseSolverOptions = PoseSolverOptions(sigma_rad=1e-4)) -> None:
        self.device = device
        self.P = np.ascontiguousarray(points, float)
        self.stations = stations
        self.o = options
        self.T_bi = T_trackref_imu
        self.R_bi = np.asarray(T_trackref_imu.R, float)
        self.params = preintegration_params(options.imu, np.eye(4))  # samples are moved to the body origin
        self.init_tracker = DeviceTracker(points, normals, stations, init_options, True)
        self.imu = _ImuBuffer(int(2 * TICKS_PER_SECOND), T_trackref_imu)
        self.pending: list[Sweep] = []
        self.light_until: int | None = None
        self._lost_tc: int | None = None  # when the device was last declared lost
        # lighthouse -> (StationModel, T_world_station 4x4, cal (7, 2), its R (3, 3) and t (3,) contiguous)
        self._station_cache: dict[int, tuple] = {}
        self._point: tuple | None = None  # (Pose3, velocity, keyframe, their gtsam.Values): last linearisation point
        self.kf_ticks = int(options.keyframe_s * TICKS_PER_SECOND)
        self._step_ticks = max(1, int(options.imu_step_s * TICKS_PER_SECOND))
        self._zero_velocity_noise = gtsam.noiseModel.Isotropic.Sigma(3, options.zero_velocity_sigma_m_s)
        self.lag_ticks = int(options.lag_s * TICKS_PER_SECOND)
        self.cov_age_ticks = int(options.covariance_age_s * TICKS_PER_SECOND)
        self.support_ticks = int(options.light_support_s * TICKS_PER_SECOND)
        self.dark_ticks = int(options.max_dark_s * TICKS_PER_SECOND)
        self._batch_size = 1 if options.output == "low_latency" else options.batch_keyframes
        self._publish_cap = max(1, self.lag_ticks // (2 * self.kf_ticks))  # low_latency: keyframes per update, at most
        # light gaps longer than this get IMU-only keyframes: two keyframes (the smoothed output's
        # records, 20 ms apart at most); three in low_latency, whose IMU predictions fill any gap
        # (an LH1 station alone leaves 25 ms between its sweep pairs: no extra keyframes per sweep)
        self._dark_gap_ticks = (3 if options.output == "low_latency" else 2) * self.kf_ticks
        self.noise = options.imu
        self._accel_white_density = options.imu.accel_noise_density  # m/s^2/sqrt(Hz), measured once learnt
        self._noise_acc = [0.0, 0.0, 0, 0.0, 0]
        self._noise_done = False
        self._floor: float | None = None  # light residual RMS of still keyframes (rad)
        self._ratio = 1.0  # moving average of moving keyframes' residual RMS over that floor
        self._kappa = 0.0  # the IMU's learned relative error (adapt_imu_weight)
        self.initial_bias = gtsam.imuBias.ConstantBias()  # see set_initial_accel_bias
        self._reset_graph()
        self.t_origin: int | None = None
        self.stats = dict(keyframes=0, light_factors=0, hits=0, hits_gated=0, imu_only_keyframes=0, resets=0,
                          sweeps_before_init=0, sweeps_unusable=0, sweeps_late=0, zero_velocity=0,
                          settling_velocity=0)
        self.gravity_sum = np.zeros(3)
        self.gravity_n = 0
        self.started_tc: int | None = None  # the first keyframe since the last (re-)initialisation (ticks)
        self.station_monitor = None  # survive_py.tracking.station_monitor.StationMonitor (set by the pipeline)

    @property
    def bias(self) -> gtsam.imuBias.ConstantBias:
        """The newest IMU bias estimate (``bias_gyro`` rad/s, ``bias_accel`` m/s^2: its parts as arrays)."""
        return self._bias

    @bias.setter
    def bias(self, b: gtsam.imuBias.ConstantBias) -> None:
        self._bias = b
        self.bias_gyro = np.asarray(b.gyroscope(), float)
        self.bias_accel = np.asarray(b.accelerometer(), float)

    def set_initial_accel_bias(self, bias_device_g: npt.ArrayLike | None) -> None:
        """Start (and restart) the IMU bias at ``bias_device_g``, the accelerometer bias the station
        survey solved (:attr:`solver.geometry.GeometrySolution.accel_bias_device`: trackref frame, g;
        None: zero); its prior keeps ``ImuNoise.accel_bias_sigma``.  The gyroscope's starts at zero."""
        b = np.zeros(3) if bias_device_g is None else np.asarray(bias_device_g, float).reshape(3)
        if not np.all(np.isfinite(b)):
            raise ValueError(f"the initial accelerometer bias must be finite, got {b}")
        self.initial_bias = gtsam.imuBias.ConstantBias(self.R_bi.T @ b * GRAVITY_M_S2, np.zeros(3))
        if self.smoother is None:
            self.bias = self.initial_bias

    # ------------------------------------------------------------------ graph state
    def _reset_graph(self) -> None:
        self.smoother: FixedLagSmoother | None = None
        self.kfs: deque[_Keyframe] = deque()
        self.next_index = getattr(self, "next_index", 0)  # keys stay unique across re-initialisations
        self.bias = self.initial_bias
        self.last_pose: gtsam.Pose3 | None = None
        self.last_vel = np.zeros(3)
        self.last_light_tc: int | None = None
        self.queued: list[tuple] = []  # (light factor, rebuild, keys) of sweeps attached since the last update
        self.light_times: list[int] = []  # last-hit times of the sweeps used, increasing
        self._batch = (gtsam.NonlinearFactorGraph(), gtsam.Values(), [], [])  # graph, values, stamps, light
        self._unflushed: list[_Keyframe] = []
        self._cov: np.ndarray | None = None
        if not hasattr(self, "_all_graph"):  # output="batch": every factor and keyframe of the run
            self._all_graph = gtsam.NonlinearFactorGraph()
            self._all_values = gtsam.Values()
            self._all_kfs: list[_Keyframe] = []

    @property
    def gravity_tilt_deg(self) -> float:
        """Angle (deg) between the world's +z and the up direction the accelerometer saw in the world
        over still keyframes (nan before any)."""
        if self.gravity_n == 0:
            return float("nan")
        g = self.gravity_sum / np.linalg.norm(self.gravity_sum)
        return float(np.degrees(np.arccos(np.clip(g[2], -1.0, 1.0))))

    def _seconds(self, tc: int) -> float:
        if self.t_origin is None:
            self.t_origin = tc
        return (tc - self.t_origin) / TICKS_PER_SECOND

    def _make_smoother(self) -> FixedLagSmoother:
        # the smoother keeps a little more than the output lag: keyframes are emitted `lag_s` behind the
        # newest one, and a batched update must not marginalise one before it was emitted
        margin = update_span_s(self._batch_size, self.o.keyframe_s)
        # low_latency updates once per keyframe: the relinearisation check (it reads the window's
        # whole linear step) every 4th, as ISAM2's own relinearizeSkip does every 10th
        return FixedLagSmoother(self.o.lag_s + margin, relinearize_threshold=self.o.relinearize_threshold,
                                factorization="QR", relinearize_window_s=self.o.relinearize_window_s,
                                relinearize_skip=4 if self.o.output == "low_latency" else 1)

    # ------------------------------------------------------------------ inputs
    def on_imu(self, timecode: np.ndarray, accel_g: np.ndarray, gyro_rad_s: np.ndarray,
               saturated: np.ndarray | None = None) -> list[PoseRecord]:
        """IMU samples (ticks, g and rad/s in the IMU frame); ``saturated`` (N, 6) bool: the axes
        (accelerometer x y z, gyroscope x y z) at full scale (clipped), see :meth:`_preintegrate`."""
        tc = np.asarray(timecode, np.int64)
        if tc.size == 0:
            return []
        prev_last = self.imu.last
        self.imu.add(tc, np.asarray(accel_g, float).reshape(-1, 3) * GRAVITY_M_S2,
                     np.asarray(gyro_rad_s, float).reshape(-1, 3), saturated)
        if saturated is not None and np.any(saturated):
            n_clipped = int(np.count_nonzero(np.any(saturated, axis=1)))
            self.stats["imu_clipped"] = self.stats.get("imu_clipped", 0) + n_clipped
        out = self._advance()
        if self.o.output == "low_latency" and self.smoother is not None and self.kfs:
            out.extend(self._predictions(prev_last))
        return out

    def on_light(self, sweeps: list[Sweep], windows: list[SolveWindow], light_until: int | None = None
                 ) -> list[PoseRecord]:
        """Closed sweeps and windows; ``light_until`` (ticks): every sweep closing before it has been
        delivered (so a stretch without sweeps before it is truly dark).  Without it, the newest hit
        delivered so far is taken."""
        out: list[PoseRecord] = []
        if self.smoother is None:
            out.extend(self._initialise(windows))
        self.pending.extend(sweeps)
        if light_until is None and sweeps:
            light_until = max(s.last for s in sweeps)
        if light_until is not None and (self.light_until is None or light_until > self.light_until):
            self.light_until = light_until
        out.extend(self._advance())
        if self.smoother is None and self._lost_tc is not None and windows:
            # lost within this stretch (a long dark gap inside one batch): start again from its
            # windows after the loss, and go on with the sweeps kept pending
            later = [w for w in windows if w.timecode > self._lost_tc]
            if later:
                out.extend(self._initialise(later))
                out.extend(self._advance())
        return out

    def finish(self) -> list[PoseRecord]:
        out = self._advance(final=True)
        out.extend(self._emit(final=True))
        if self.o.output == "batch":
            out.extend(self._batch_solve())
        return out

    def _batch_solve(self) -> list[PoseRecord]:
        """``output="batch"``: Levenberg-Marquardt over every factor of the run, started from the
        fixed-lag estimates; one record per keyframe with the batch estimate and its marginal
        covariance (memory grows with the capture: a research mode)."""
        if not self._all_kfs:
            return []
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(30)
        params.setRelativeErrorTol(1e-6)
        try:
            result = gtsam.LevenbergMarquardtOptimizer(self._all_graph, self._all_values, params).optimize()
        except RuntimeError as exc:
            self.stats["batch_failed"] = str(exc)
            result = self._all_values
        marg = None
        if self.o.covariance:
            try:
                marg = gtsam.Marginals(self._all_graph, result)
            except (RuntimeError, ValueError):  # Cholesky may call an IMU graph indeterminate
                marg = None
        out = []
        for kf in self._all_kfs:
            cov = None
            if marg is not None:
                try:
                    cov = np.asarray(marg.marginalCovariance(X(kf.index)))
                except RuntimeError:
                    cov = None
            self.bias = result.atConstantBias(B(kf.index))
            out.append(self._record(kf, result.atPose3(X(kf.index)), result.atVector(V(kf.index)), kf.status, cov))
        self._all_kfs = []
        return out

    # ------------------------------------------------------------------ initialisation
    def _initialise(self, windows: list[SolveWindow]) -> list[PoseRecord]:
        out: list[PoseRecord] = []
        for w in windows:
            if self.smoother is not None:
                break
            if self.station_monitor is not None:  # a moved station, not yet re-solved, does not start the graph
                w = self.station_monitor.without_quarantined(w)
            sol = self.init_tracker.update(w)
            last = self.imu.last
            if not (sol.ok and sol.T_world_device is not None) or last is None or last < w.timecode - self.kf_ticks:
                rec = record_from_solution(w, sol, "fusion")
                if rec.ok:  # a light-only pose before the IMU covers it: reported as what it is
                    rec = PoseRecord.failed(w.device, w.timecode, "initialising", "waiting for IMU samples",
                                            len(w.meas), "fusion")
                out.append(rec)
                continue
            self._start(w.timecode, sol.T_world_device, sol.covariance)
            self.pending = [s for s in self.pending if s.last > w.timecode]
        return out

    def replace_station(self, lighthouse: int, station: StationModel) -> None:
        """Use ``station`` (a re-solved pose) for ``lighthouse`` from the next sweep on."""
        if isinstance(self.stations, dict) and self.stations.get(lighthouse) is not station:
            self.stations[lighthouse] = station
        self._station_cache.pop(lighthouse, None)

    def _start(self, tc: int, T: Transform, cov: np.ndarray | None) -> None:
        self.smoother = self._make_smoother()
        self.started_tc = tc
        if self.station_monitor is not None:
            self.station_monitor.started(self.device, tc)
        k = self.next_index
        self.next_index += 1
        pose = gtsam.Pose3(T.matrix())
        if cov is None or not np.all(np.isfinite(cov)):
            sig = np.array([0.01] * 3 + [0.01] * 3)
            pose_noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
        else:
            C = (cov + cov.T) / 2 * self.o.init_pose_sigma_scale ** 2 + np.eye(6) * 1e-10
            pose_noise = gtsam.noiseModel.Gaussian.Covariance(C)
        g = gtsam.NonlinearFactorGraph()
        g.add(gtsam.PriorFactorPose3(X(k), pose, pose_noise))
        g.add(gtsam.PriorFactorVector(V(k), np.zeros(3),
                                      gtsam.noiseModel.Isotropic.Sigma(3, self.o.init_velocity_sigma_m_s)))
        n = self.o.imu
        g.add(gtsam.PriorFactorConstantBias(B(k), self.initial_bias, gtsam.noiseModel.Diagonal.Sigmas(
            np.array([n.accel_bias_sigma] * 3 + [n.gyro_bias_sigma] * 3))))
        vals = gtsam.Values()
        vals.insert(X(k), pose)
        vals.insert(V(k), np.zeros(3))
        vals.insert(B(k), self.initial_bias)
        self.bias = self.initial_bias
        t = self._seconds(tc)
        ts = [(key, t) for key in (X(k), V(k), B(k))]
        self._keep(g)
        self.smoother.update(g, vals, ts)
        self.kfs.append(_Keyframe(k, tc))
        self.last_pose, self.last_vel = pose, np.zeros(3)
        self.last_light_tc = tc
        self.light_times.append(tc)
        self.stats["keyframes"] += 1

    # ------------------------------------------------------------------ the main loop
    def _advance(self, final: bool = False) -> list[PoseRecord]:
        out: list[PoseRecord] = []
        imu_last = self.imu.last
        if self.smoother is None:
            if self.pending and not final:
                keep_from = self.pending[-1].last - self.lag_ticks
                self.stats["sweeps_before_init"] += sum(1 for s in self.pending if s.last < keep_from)
                self.pending = [s for s in self.pending if s.last >= keep_from]
            return out
        if imu_last is None:
            return out
        self.pending.sort(key=lambda s: s.last)
        ready = [s for s in self.pending if s.last <= imu_last]
        self.pending = [s for s in self.pending if s.last > imu_last]
        for i, s in enumerate(ready):
            out.extend(self._dark_until(s.last))
            if self.smoother is None:  # lost: the rest wait for the next start
                self.pending = ready[i:] + self.pending
                break
            kf = self.kfs[-1]
            if s.last - kf.timecode >= self.kf_ticks:
                out.extend(self._new_keyframe(s.last, [s]))
            elif s.last >= kf.timecode - self.lag_ticks // 2:
                self._attach(kf, s)
            else:
                self.stats["sweeps_late"] += 1
        if self.smoother is not None:
            if final:
                horizon = min(imu_last, self.last_light_tc + self.support_ticks) if self.last_light_tc else imu_last
            else:
                horizon = min(imu_last, self.light_until if self.light_until is not None else imu_last)
                if self.pending:
                    horizon = min(horizon, self.pending[0].last)
            out.extend(self._dark_until(horizon))
        out.extend(self._publish())
        if self.smoother is not None and self.kfs:
            self.imu.trim(self.kfs[0].timecode)
        return out

    def _dark_until(self, tc: int) -> list[PoseRecord]:
        """IMU-only keyframes every keyframe_s while ``tc`` is more than ``_dark_gap_ticks`` ahead."""
        out: list[PoseRecord] = []
        while self.smoother is not None and self.kfs and tc - self.kfs[-1].timecode > self._dark_gap_ticks:
            t_new = self.kfs[-1].timecode + self.kf_ticks
            if self.imu.last is None or t_new > self.imu.last + self.kf_ticks:
                break
            if self.last_light_tc is not None and t_new - self.last_light_tc > self.dark_ticks:
                out.extend(self._lose(t_new))
                break
            self.stats["imu_only_keyframes"] += 1
            out.extend(self._new_keyframe(t_new, []))
        return out

    def _lose(self, tc: int) -> list[PoseRecord]:
        out = self._publish()
        out.extend(self._emit(final=True))
        out.append(PoseRecord.failed(self.device, tc, "lost",
                                     f"no light for {self.o.max_dark_s:g} s: tracking lost, re-initialising",
                                     estimator="fusion"))
        self.stats["resets"] += 1
        self._lost_tc = tc
        self._reset_graph()
        self.init_tracker.reset()
        return out

    # ------------------------------------------------------------------ keyframes and factors
    def _rest(self, t1: int) -> tuple[bool, float]:
        """Whether the IMU says the device is at rest over the last ``still_window_s`` before ``t1``:
        the bias-corrected rate is small, the specific force is steady and equals gravity alone in
        the world (no acceleration), the velocity it implies stays within ``still_velocity_sigmas``
        times the white noise integrated over the window, and the current velocity estimate is
        small.  (An IMU alone cannot tell a constant velocity from rest; the last condition and the
        one before catch smooth motion.)  Returns (at rest, the implied velocity's excursion, m/s:
        ``inf`` when any other condition fails; a settling device passes all but the velocity's)."""
        if self.last_pose is None or float(np.linalg.norm(self.last_vel)) >= self.o.still_speed_m_s:
            return False, np.inf
        acc, gyr = self.imu.window(t1 - int(self.o.still_window_s * TICKS_PER_SECOND), t1)
        if len(acc) < 3:
            return False, np.inf
        exc = float(rest_excursion(acc, gyr, self.bias_gyro, self.bias_accel, self.last_pose.rotation().matrix(),
                                   self.o.still_gyro_rad_s, self.o.still_accel_m_s2, self.o.still_window_s / len(acc)))
        # the excursion that white noise alone leaves over the window, with the measured density once
        # learnt (_learn_noise), else the stated one
        dv = self.o.still_velocity_sigmas * self._accel_white_density * np.sqrt(self.o.still_window_s)
        return bool(np.isfinite(exc) and exc <= dv), exc

    def _noise_used(self) -> ImuNoise:
        """The IMU white noise the preintegration uses (measured on still keyframes, or stated)."""
        return self.noise

    def _preintegrate(self, t0: int, t1: int) -> gtsam.PreintegratedCombinedMeasurements:
        n = max(1, -(-(t1 - t0) // self._step_ticks))
        # gravity's specific force in the body: R^T (0, 0, g), g times R's last row
        g_body = (GRAVITY_M_S2 * self.last_pose.rotation().matrix()[2] if self.last_pose is not None
                  else np.array([0.0, 0.0, GRAVITY_M_S2]))
        # GTSAM rotates a step's force by the attitude at the step's start: it is handed the force
        # turned by half the step's rotation, so that it is applied at the step's middle (midpoint rule)
        w, f_mid, dts, a_dyn, w_mag = self.imu.integrals.preintegration_steps(t0, t1, n, self.bias_gyro, g_body)
        params = self.params
        k = self._kappa if self.o.adapt_imu_weight else self.o.imu_relative_error
        clip = self.imu.clipped(t0, t1)
        if (k > 0 and self.last_pose is not None) or clip is not None:
            # a real IMU's scale and axes are off by a few percent: an error in proportion to what it
            # measures (the rate, and the force beyond gravity), added to the white noise
            step = float(dts.sum()) / n
            ea, eg = k * a_dyn * np.sqrt(step), k * w_mag * np.sqrt(step)
            base = self._noise_used()
            if clip is not None or ea > 0.1 * base.accel_noise_density or eg > 0.1 * base.gyro_noise_density:
                params = preintegration_params(replace(
                    base, accel_noise_density=float(np.hypot(base.accel_noise_density, ea)),
                    gyro_noise_density=float(np.hypot(base.gyro_noise_density, eg))), np.eye(4))
            if clip is not None:
                # where an axis clipped, the true value is beyond what it read: along that axis (turned
                # into the body frame) an error as large as the reading itself; the other axes keep
                # their weight
                Rb = self.imu.R
                for j, (setter, d) in enumerate(((params.setAccelerometerCovariance, params.getAccelerometerCovariance),
                                                 (params.setGyroscopeCovariance, params.getGyroscopeCovariance))):
                    e = clip[3 * j:3 * j + 3]
                    if np.any(e):
                        setter(np.asarray(d(), float) + step * (Rb * (e * e)) @ Rb.T)
        pim = gtsam.PreintegratedCombinedMeasurements(params, self.bias)
        for i in range(n):
            pim.integrateMeasurement(f_mid[i], w[i], float(dts[i]))
        return pim

    def _new_keyframe(self, tc: int, sweeps: list[Sweep]) -> list[PoseRecord]:
        prev = self.kfs[-1]
        k = self.next_index
        self.next_index += 1
        pim = self._preintegrate(prev.timecode, tc)
        nav = pim.predict(gtsam.NavState(self.last_pose, self.last_vel), self.bias)
        kf = _Keyframe(k, tc)
        b = self._batch
        g = b[0]  # the next update's graph
        g.add(gtsam.CombinedImuFactor(X(prev.index), V(prev.index), X(k), V(k), B(prev.index), B(k), pim))
        at_rest, excursion = self._rest(tc)
        if at_rest:
            kf.still = True
            self.stats["zero_velocity"] += 1
            g.add(gtsam.PriorFactorVector(V(k), np.zeros(3), self._zero_velocity_noise))
        elif np.isfinite(excursion):  # settling (or a smooth start): near rest, within what the IMU implies
            self.stats["settling_velocity"] += 1
            g.add(gtsam.PriorFactorVector(V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(
                3, max(excursion, self.o.zero_velocity_sigma_m_s))))
        pose_pred = nav.pose()
        vel_pred = nav.velocity()
        for s in sweeps:
            f = self._light_factor(kf, s, pose_pred, vel_pred)
            if f is not None:
                b[3].append(f)
        # (keyword arguments: pybind11 then skips the other overloads of insert without trying to
        # convert the value to each, 2-3x faster for a Pose3 and a bias)
        b[1].insert(j=X(k), pose3=pose_pred)
        b[1].insert(V(k), vel_pred)
        b[1].insert(j=B(k), constant_bias=self.bias)
        t = self._seconds(tc)
        b[2].extend(((X(k), t, 6), (V(k), t, 3), (B(k), t, 6)))  # (key, seconds, tangent dimension)
        self.kfs.append(kf)
        self._unflushed.append(kf)
        self.stats["keyframes"] += 1
        self.last_pose, self.last_vel = pose_pred, vel_pred
        out: list[PoseRecord] = []
        if kf.still and self.o.estimate_imu_noise:
            self._learn_noise(prev.timecode, tc)
        if self.o.output != "low_latency" and (len(self._unflushed) >= self._batch_size or self._prediction_off()):
            self._flush()
            out.extend(self._emit(final=False))
        elif len(self._unflushed) >= self._publish_cap:  # a long dark stretch: in pieces well inside the lag
            out.extend(self._publish())
        return out

    def _prediction_off(self) -> bool:
        """Smoothed output: update before ``batch_keyframes`` once ``batch_keyframes_min`` keyframes
        wait and their light disagrees with the IMU-predicted states they were linearised at (fast
        real motion: an IMU that clips or is mis-scaled drifts within the batch, and each light factor
        is linearised at that prediction); measured on the real Index HMD jerked up and down (2 m/s):
        the residual RMS at speed is 1.0 mrad with 16 keyframes per update, 0.46 with 4."""
        u = self._unflushed
        if len(u) < self.o.batch_keyframes_min:
            return False
        hits = sum(kf.predicted_hits for kf in u)
        return hits > 0 and sum(kf.predicted_off for kf in u) > self.o.prediction_off_fraction * hits

    def _publish(self) -> list[PoseRecord]:
        """``low_latency``: one smoother update with the keyframes this input made (usually one; a
        sweep after a stretch without light brings the IMU-only keyframes before it too), then each
        of them as a ``filtered`` record."""
        if self.o.output != "low_latency" or self.smoother is None or not self._unflushed:
            return []
        new = list(self._unflushed)
        self._flush()
        out = self._emit(final=False)
        if self.o.covariance:  # the newest keyframe's, when any of these is due
            self._covariance_of(new[-1], any(kf.index % self.o.covariance_every == 0 for kf in new))
        for kf in new:
            out.append(self._record(kf, *kf.estimate, "filtered", self._cov))
        return out

    def _learn_noise(self, t0: int, t1: int) -> None:
        """White noise of the IMU from still stretches (first differences of consecutive samples):
        once ``noise_samples`` differences are in, the preintegration uses ``imu_noise_margin`` (2) times
        the measured densities (margin for what the white-noise model leaves out), within [1/4, 4] x the stated
        defaults; ``stats["imu_noise"]`` says what was measured and used."""
        I = self.imu.integrals
        if I is None or self._noise_done:
            return
        i, j = np.searchsorted(I.tc, [t0, t1])
        if j - i < 3:
            return
        da, dg = np.diff(I.f[i:j], axis=0), np.diff(I.w[i:j], axis=0)
        acc = self._noise_acc
        acc[0] += float(np.sum(da * da))
        acc[1] += float(np.sum(dg * dg))
        acc[2] += da.size
        acc[3] += float(np.sum(np.diff(I.tc[i:j]))) / TICKS_PER_SECOND
        acc[4] += j - i - 1
        if acc[4] < self.o.noise_samples:
            return
        period = acc[3] / acc[4]
        sa = np.sqrt(acc[0] / acc[2] / 2 * period)
        sg = np.sqrt(acc[1] / acc[2] / 2 * period)
        d = self.o.imu
        k = self.o.imu_noise_margin
        use_a = float(np.clip(k * sa, d.accel_noise_density / 4, d.accel_noise_density * 4))
        use_g = float(np.clip(k * sg, d.gyro_noise_density / 4, d.gyro_noise_density * 4))
        self.noise = replace(d, accel_noise_density=use_a, gyro_noise_density=use_g)
        self._accel_white_density = use_a / k
        self.params = preintegration_params(self.noise, np.eye(4))
        self.stats["imu_noise"] = {"accel_measured": float(sa), "gyro_measured": float(sg), "accel_used": use_a,
                                   "gyro_used": use_g, "samples": int(acc[4])}
        self._noise_done = True

    def _keep(self, g: gtsam.NonlinearFactorGraph) -> None:
        if self.o.output == "batch":
            self._all_graph.push_back(g)

    def _adapt_imu_weight(self, estimates: dict) -> None:
        """Learn how far the IMU can be trusted in motion.  A real IMU's scale and axes are off by a
        few percent, an error in proportion to what it measures (:meth:`_preintegrate` adds
        ``relative error x |rate|`` and ``x |force beyond gravity|`` to the white noise).  That
        relative error starts at 0 (the simulator's IMU is exact) and is learned from the light: the
        residual RMS of still keyframes is the light's own floor (slow average); while moving
        keyframes fit their sweeps clearly worse than the floor (moving average above
        ``adapt_ratio``), the relative error grows by ``imu_relative_step`` per update up to
        ``imu_relative_error``, and decays slowly when they fit again.  On the real Index HMD
        jerked up and down, 2.9 mrad residuals at speed become 0.3 mrad."""
        for kf in self._unflushed:
            if not kf.residuals:
                continue
            r = np.concatenate([r for _, r in self._fit(kf, *estimates[kf.index])])
            rms = float(np.sqrt(np.mean(r * r)))
            if kf.still:
                self._floor = rms if self._floor is None else 0.98 * self._floor + 0.02 * rms
                continue
            floor = max(self._floor if self._floor is not None else self.o.sigma_rad, self.o.sigma_rad)
            self._ratio = 0.7 * self._ratio + 0.3 * (rms / floor)
        if self._ratio > self.o.adapt_ratio:
            self._kappa = min(self._kappa + self.o.imu_relative_step, self.o.imu_relative_error)
        elif self._ratio < 0.6 * self.o.adapt_ratio:
            self._kappa = max(self._kappa - 0.05 * self.o.imu_relative_step, 0.0)
        self.stats["imu_relative_error"] = max(self.stats.get("imu_relative_error", 0.0), self._kappa)

    def _fit(self, kf: _Keyframe, pose: gtsam.Pose3, vel: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Each sweep's raw residuals (rad) at ``pose``, ``vel`` as ``(lighthouse, residuals)``, kept
        on the keyframe for the same pose object (the update's adaptation and its record share them)."""
        f = kf.fit
        if f is not None and f[0] is pose and f[1] == len(kf.residuals):
            return f[2]
        M = pose.matrix()
        res = [(lh, d.residuals_rad(M, vel)) for lh, d in kf.residuals]
        kf.fit = (pose, len(kf.residuals), res)
        return res

    def _flush(self) -> None:
        """One smoother update with the keyframes made since the last one."""
        if self.smoother is None or not self._unflushed:
            return
        g, vals, ts, light = self._batch
        self._keep(g)  # (the batch solve has its own light factors: _light_factor)
        rebuild = []
        for f, fn, keys in self.queued + light:
            rebuild.append((g.size(), fn, keys))
            g.add(f)
        self.queued = []
        self.smoother.update(g, vals, ts, rebuild)
        self._batch = (gtsam.NonlinearFactorGraph(), gtsam.Values(), [], [])
        k = self.kfs[-1].index
        self.last_pose = self.smoother.calculateEstimatePose3(X(k))
        self.last_vel = self.smoother.calculateEstimateVector(V(k))
        self.bias = self.smoother.calculateEstimateConstantBias(B(k))
        sm = self.smoother
        estimates = {kf.index: (self.last_pose, self.last_vel) if kf.index == k else
                     (sm.calculateEstimatePose3(X(kf.index)), sm.calculateEstimateVector(V(kf.index)))
                     for kf in self._unflushed}
        if self.o.adapt_imu_weight:
            self._adapt_imu_weight(estimates)
        for kf in self._unflushed:
            kf.estimate = estimates[kf.index]
            if kf.still:
                acc, _ = self.imu.window(kf.timecode - self.kf_ticks, kf.timecode)
                if len(acc):
                    up = estimates[kf.index][0].rotation().matrix() @ (
                        np.mean(acc, axis=0) - self.bias_accel)
                    self.gravity_sum += up / max(np.linalg.norm(up), 1e-12)
                    self.gravity_n += 1
        self._unflushed = []
        self._aged_covariances()

    def _attach(self, kf: _Keyframe, s: Sweep) -> None:
        """A sweep close after the newest keyframe: its factor joins that keyframe (next update)."""
        if self.smoother is None:
            return
        pose = self.smoother.calculateEstimatePose3(X(kf.index)) if kf is not self.kfs[-1] else self.last_pose
        vel = self.last_vel
        f = self._light_factor(kf, s, pose, vel)
        if f is not None:
            self.queued.append(f)

    def _light_factor(self, kf: _Keyframe, s: Sweep, pose: gtsam.Pose3, vel: np.ndarray):
        st = self.stations.get(s.lighthouse)
        if st is None or st.calibration is None or st.T_world_station is None:
            self.stats["sweeps_unusable"] += 1
            return None
        c = self._station_cache.get(s.lighthouse)
        if c is None or c[0] is not st:  # the registry replaces a StationModel when it changes
            T = st.T_world_station.matrix()
            c = self._station_cache[s.lighthouse] = (st, T, st.calibration.stacked(), np.ascontiguousarray(T[:3, :3]),
                                                     np.ascontiguousarray(T[:3, 3]))
        M = pose.matrix()
        lin = linearize_sweep(self.imu.integrals, kf.timecode, s.timecodes, s.sensors, s.angles, s.axis, self.P,
                              self.bias_gyro, self.bias_accel, M, vel, c[1], c[2], int(st.generation),
                              self.o.sigma_rad, self.o.huber_k, c[3], c[4])
        if lin is None or len(lin[1]) < self.o.min_hits:
            self.stats["sweeps_unusable"] += 1
            return None
        # raw residuals (rad) for the checks; whitened rows and Jacobians for the factor
        data, sensor, res, r_w, Jx, Jv, n_huber = lin
        kf.predicted_hits += len(sensor)
        kf.predicted_off += n_huber
        body, dt, angle = data.body, data.dt, data.angle
        light_recent = self.last_light_tc is not None and kf.timecode - self.last_light_tc < self.support_ticks
        if self.station_monitor is not None and not self.station_monitor.fusion_sweep(
                self.device, s.lighthouse, s.last, res, kf.still, light_recent, kf.index, M, vel, data):
            return None  # a station that moved: quarantined until it is re-solved
        bad = np.abs(res) > self.o.gate_rad
        if light_recent and np.count_nonzero(bad) and np.median(np.abs(res)) < self.o.gate_rad / 4:
            keep = ~bad
            kf.hits_dropped += int(np.count_nonzero(bad))
            self.stats["hits_gated"] += int(np.count_nonzero(bad))
            if np.count_nonzero(keep) < self.o.min_hits:
                self.stats["sweeps_unusable"] += 1
                return None
            data = SweepData(np.ascontiguousarray(body[keep]), np.ascontiguousarray(dt[keep]), data.axis[keep],
                             np.ascontiguousarray(angle[keep]), data.T_world_station, data.cal, data.generation,
                             data.sigma_rad, data.huber_k)
            sensor = sensor[keep]
            r_w, Jx, Jv = r_w[keep], Jx[keep], Jv[keep]
        kf.light_sweeps += 1
        kf.hits += len(data.angle)
        kf.sensors.setdefault(s.lighthouse, set()).update(sensor.tolist())
        kf.residuals.append((s.lighthouse, data))
        self.stats["light_factors"] += 1
        self.stats["hits"] += len(data.angle)
        self.last_light_tc = max(self.last_light_tc or s.last, s.last)
        if not self.light_times or s.last >= self.light_times[-1]:
            self.light_times.append(s.last)
            if len(self.light_times) > 512 and self.kfs:  # keep what the keyframes still to be output need
                lt = self.light_times
                del lt[:min(bisect.bisect_left(lt, self.kfs[0].timecode - self.support_ticks), len(lt) - 1)]
        if self.o.output == "batch":  # the batch solve relinearises every factor itself
            self._all_graph.add(sweep_factor(X(kf.index), V(kf.index), data))
        # linearised here (a CustomFactor in ISAM2 costs a copy of the window at each linearisation);
        # the smoother rebuilds it at the estimate when it relinearises the keyframe
        pt = self._point
        if pt is None or pt[0] is not pose or pt[1] is not vel or pt[2] != kf.index:
            # the sweeps of one keyframe share their linearisation point
            pt = self._point = (pose, vel, kf.index, linearisation_point(X(kf.index), V(kf.index), pose, vel))
        x, v = X(kf.index), V(kf.index)
        return linearised_factor(x, v, r_w, Jx, Jv, pt[3]), sweep_factor_rebuild(x, v, data), (x, v)

    # ------------------------------------------------------------------ outputs
    def _supported(self, tc: int) -> bool:
        """A light hit within ``light_support_s`` of ``tc`` (light_times is in increasing order)."""
        lt = self.light_times
        i = bisect.bisect_left(lt, tc - self.support_ticks)
        return i < len(lt) and lt[i] <= tc + self.support_ticks

    def _record(self, kf: _Keyframe, pose: gtsam.Pose3, vel: np.ndarray, status: str | None = None,
                cov: np.ndarray | None = None) -> PoseRecord:
        M = pose.matrix()
        T = Transform(M[:3, :3].copy(), M[:3, 3].copy())
        if status is None:
            status = "ok" if self._supported(kf.timecode) else "imu_only"
        if self.station_monitor is not None:
            self.station_monitor.on_pose(self.device, kf.index, M, vel)
        ss: dict[int, float] = {}
        nn: dict[int, int] = {}
        for k, r in self._fit(kf, pose, vel):
            ss[k] = ss.get(k, 0.0) + float(r @ r)
            nn[k] = nn.get(k, 0) + r.size
        n_all = sum(nn.values())
        rms = {k: float(np.sqrt(ss[k] / nn[k])) for k in kf.sensors if nn.get(k)}
        gyr = self.imu.window(kf.timecode - self.kf_ticks // 2, kf.timecode + self.kf_ticks // 2)[1]
        w_body = gyr.sum(axis=0) / len(gyr) - self.bias_gyro if len(gyr) else None
        if cov is not None and status != "imu_only":
            cov = cov * self.light_variance_factor()
        pc = None if cov is None else T.R @ cov[3:, 3:] @ T.R.T
        return PoseRecord(self.device, int(kf.timecode), status, True, T, cov, pc,
                          float(np.sqrt(sum(ss.values()) / n_all)) if n_all else float("nan"),
                          n_all, n_all + kf.hits_dropped, {k: len(v) for k, v in kf.sensors.items()}, rms,
                          {"gated": kf.hits_dropped} if kf.hits_dropped else {}, {},
                          "still" if kf.still else "", np.asarray(vel, float).copy(), w_body, "fusion")

    def learned(self) -> dict:
        """What the estimator has learned from the data so far: the IMU white noise in use
        (``noise``: accelerometer m/s^2/sqrt(Hz), gyroscope rad/s/sqrt(Hz); None before it was
        measured), the IMU's learned relative error (``kappa``) and the light's residual floor of
        still keyframes (``floor``, rad; None before one).  A replay split over two processes
        compares the two runs' where they meet (:mod:`survive_py.tracking.split_replay`)."""
        noise = (self.noise.accel_noise_density, self.noise.gyro_noise_density) if self._noise_done else None
        return {"noise": noise, "kappa": self._kappa, "floor": self._floor}

    def light_variance_factor(self) -> float:
        """The light's a-posteriori variance factor: (the residual RMS of still keyframes / ``sigma_rad``)^2,
        within [1/16, 16]; 1 before a still keyframe was fitted.  A reported covariance with light is
        the graph's marginal (computed with ``sigma_rad``) times this: the light's actual noise,
        measured as the IMU's is.  The estimates do not change (the weights stay).  On the robot scenes
        the residual floor is 6.5e-5 rad (the simulator's timing noise), a factor of 0.42; on the real
        captures 2.8-3.9e-4 rad (factors of 8-15); dark-gap (``imu_only``) records keep the marginal."""
        if self._floor is None:
            return 1.0
        return float(np.clip((self._floor / self.o.sigma_rad) ** 2, 1 / 16, 16.0))

    def _covariance_of(self, kf: _Keyframe, due: bool | None = None) -> None:
        """``kf.cov``: its marginal covariance now, every ``covariance_every`` keyframes (``due``:
        the caller says; between, the last one computed)."""
        if due is None:
            due = kf.index % self.o.covariance_every == 0
        if self._cov is None or due:
            try:
                self._cov = np.asarray(self.smoother.marginalCovariance(X(kf.index)))
            except RuntimeError:
                self._cov = None
        kf.cov, kf.cov_done = self._cov, True

    def _aged_covariances(self) -> None:
        """Smoothed output: the covariance of each keyframe that has reached ``covariance_age_s``.
        Taken then rather than when it leaves the lag window: a keyframe's marginal costs in
        proportion to its depth in the smoother's tree (1.6 ms at 0.4 s, measured with 16 keyframes per
        update), and the light of the following 0.2 s is most of what will ever constrain it (the
        position NEES on the robot scenes: 4.6 / 2.1 at 0.4 s, 4.1 / 1.9 at 0.2 s, 2.2 / 1.0 at the
        newest keyframe)."""
        if self.o.output != "smoothed" or not self.o.covariance or not self.kfs:
            return
        limit = self.kfs[-1].timecode - self.cov_age_ticks
        todo = []
        for kf in reversed(self.kfs):
            if kf.cov_done:
                break
            if kf.timecode <= limit:
                todo.append(kf)
        for kf in reversed(todo):
            self._covariance_of(kf)

    def _emit(self, final: bool) -> list[PoseRecord]:
        """Smoothed output: keyframes about to leave the lag window (all at the end)."""
        out: list[PoseRecord] = []
        if self.smoother is None or not self.kfs:
            return out
        if final:
            self._flush()
        newest = self.kfs[-1].timecode
        while self.kfs and (final or (len(self.kfs) > 1 and newest - self.kfs[0].timecode >= self.lag_ticks)):
            kf = self.kfs.popleft()
            if self.o.output == "smoothed":
                pose = self.smoother.calculateEstimatePose3(X(kf.index))
                vel = self.smoother.calculateEstimateVector(V(kf.index))
                if self.o.covariance and not kf.cov_done:  # (the last keyframes of a run are not that old)
                    self._covariance_of(kf)
                out.append(self._record(kf, pose, vel, None, kf.cov))
            elif self.o.output == "batch":
                kf.status = "ok" if self._supported(kf.timecode) else "imu_only"
                self._all_kfs.append(kf)
                self._all_values.insert(X(kf.index), self.smoother.calculateEstimatePose3(X(kf.index)))
                self._all_values.insert(V(kf.index), self.smoother.calculateEstimateVector(V(kf.index)))
                self._all_values.insert(B(kf.index), self.smoother.calculateEstimateConstantBias(B(kf.index)))
            if final and not self.kfs:
                break
        if final:
            self.kfs.clear()
        return out

    def _predictions(self, prev_last: int | None) -> list[PoseRecord]:
        """Low-latency output: the IMU-propagated pose at each new IMU sample after the newest keyframe."""
        kf = self.kfs[-1]
        tcs = self.imu.tc
        start = max(kf.timecode, prev_last if prev_last is not None else kf.timecode)
        new = tcs[tcs > start]
        out: list[PoseRecord] = []
        for t in new.tolist():
            pim = self._preintegrate(kf.timecode, int(t))
            nav = pim.predict(gtsam.NavState(self.last_pose, self.last_vel), self.bias)
            pose = nav.pose()
            T = Transform(pose.rotation().matrix(), pose.translation())
            cov = None
            if self._cov is not None:  # first order: the keyframe's plus the preintegration's (rotation, position)
                cov = self._cov * self.light_variance_factor() + np.asarray(pim.preintMeasCov())[:6, :6]
            w = self.imu.window(int(t) - self.kf_ticks, int(t) + 1)[1]
            w_body = w[-1] - self.bias_gyro if len(w) else None
            out.append(PoseRecord(self.device, int(t), "predicted", True, T, cov,
                                  None if cov is None else T.R @ cov[3:, 3:] @ T.R.T,
                                  velocity_world=nav.velocity(), angular_velocity_body=w_body, estimator="fusion"))
        return out
