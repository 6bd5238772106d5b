"""Scene files (TOML) to a typed :class:`Scene`.

World frame: z up, metres.  Station poses are ``T_world_station`` (the station looks along its own
-Z axis); the device pose is that of its *tracking-reference* frame (the frame of the
configuration's ``modelPoints``), ``T_world_trackref``.  Quaternions are w-first.

Layout (every key optional unless marked; see ``docs/simulator.md`` for the full reference)::

    [capture]
    duration_s = 4.0
    device = "tracker-wired"          # or "tracker-rf" (Watchman dongle)
    seed = 1
    clock_start_ticks = 4_244_000_000 # the device clock (48 MHz) at the first sample; wraps at 2**32
    noise = true                      # false: no timing / IMU noise, no bias (noise-free)

    [[station]]                       # one to four
    generation = 2                    # 1 (LH1) or 2 (LH2)              (required)
    channel = 0                       # LH2 channel 0..15
    mode = "B"                        # LH1 mode "A" (single), "B" (master) or "C" (slave)
    position = [2.0, 1.5, 2.2]        # m                               (required)
    look_at = [0, 0, 1]               # or quaternion = [qw, qx, qy, qz]
    roll_deg = 0.0
    id = 0x5ee0001
    phase_ticks = 123456              # LH2: tick of a rotor zero (default drawn)
    [station.calibration]             # any subset; the rest is drawn from the ranges of real stations
    phase = [0.0, -0.004]             # radians; tilt in model form (LH1: tan of the OOTX angle)

    [device]
    model = "vive_tracker_2018"       # a JSON in survive_py/simulate/devices, or a path; default: the
                                      # 2018 tracker wired, the 2017 tracker over RF
    serial = "LHR-5EED0001"
    config_imu_bias = "zero"          # "zero": the sent configuration carries zero IMU biases
    [device.imu]
    period_ticks = 192000             # 250 Hz
    acc_noise_density = 1.5e-4        # g/sqrt(Hz)
    gyro_noise_density = 1.0e-4       # rad/s/sqrt(Hz)
    acc_bias = [0, 0, 0]              # g
    gyro_bias = [0, 0, 0]             # rad/s
    acc_bias_walk = 1e-5              # g/s/sqrt(Hz)
    gyro_bias_walk = 1e-6             # rad/s^2/sqrt(Hz)

    [light]
    timing_noise_rad = 65e-6          # 1 sigma, as an angle
    incidence_cutoff_deg = 80.0
    self_occlusion = true

    [trajectory]
    kind = "static"                   # static | waypoints | random | robot | cell
    position = [0, 0, 1]
    face_toward = [2, 1.5, 2]         # the device's +z toward this point, or quaternion = [...]
    # waypoints / robot: [[trajectory.waypoint]] t, position, face_toward or quaternion, dwell_s
    # random: amplitude_m, amplitude_deg, bandwidth_hz, components
    # robot: settle_hz, settle_damping, settle_amplitude_m
    # cell: a robot cell's stops (survive_py.simulate.robot_cell), with the robot's settle keys

    [[fault]]
    kind = "reflection"               # reflection | spurious | occlusion | tracking_loss |
                                      # station_move | station_bootstrap | usb_drop
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from solver.calibration_model import CAL_FIELDS, LighthouseCalibration
from solver.se3 import Transform, quat_to_matrix
from solver.synthetic import look_at as _look_at

DEVICES = ("tracker-wired", "tracker-rf")

#: Ranges (axis 0 lo, hi, axis 1 lo, hi) of the factory calibration in model form seen in the
#: shared ``.json`` files (6 LH1 and 14 LH2 stations), used to draw what a scene leaves out.
CAL_RANGES: dict[int, dict[str, tuple[float, float, float, float]]] = {
    1: {"phase": (0.0228, 0.0586, 0.0291, 0.0622), "tilt": (-0.0095, 0.0013, -0.0079, 0.0001),
        "curve": (-0.0019, 0.0023, -0.0036, 0.0021), "gibphase": (1.8105, 2.8906, -1.1768, 0.024),
        "gibmag": (0.0047, 0.0206, -0.0123, -0.004), "ogeephase": (0, 0, 0, 0), "ogeemag": (0, 0, 0, 0)},
    2: {"phase": (0.0, 0.0, -0.0074, -0.0022), "tilt": (-0.0505, -0.0471, 0.0414, 0.048),
        "curve": (-0.0671, 0.3486, 0.1434, 0.3489), "gibphase": (1.6055, 2.5352, 0.1208, 2.7148),
        "gibmag": (-0.0087, 0.0022, -0.0074, -0.0025), "ogeephase": (0.4766, 3.0938, 0.365, 3.0703),
        "ogeemag": (-0.3682, 0.2827, -0.2991, 0.3308)},
}

LH1_MODES = {"A": 0, "B": 1, "C": 2}


class SceneError(ValueError):
    """A scene file that cannot be used (the message names the key)."""


def _vec(v: Any, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SceneError(f"{name} must be a list of {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise SceneError(f"{name} must be a list of {n} finite numbers, got {v!r}")
    return a


def orientation(d: dict[str, Any], position: np.ndarray, name: str, *, face_axis: str = "z") -> np.ndarray:
    """Rotation matrix from ``quaternion`` (w-first), ``look_at`` (station: -Z toward the point) or
    ``face_toward`` (device: +z toward the point), with ``roll_deg`` about that axis."""
    roll = np.radians(float(d.get("roll_deg", 0.0)))
    if "quaternion" in d:
        q = _vec(d["quaternion"], 4, f"{name}.quaternion")
        if np.linalg.norm(q) < 1e-9:
            raise SceneError(f"{name}.quaternion is zero")
        return quat_to_matrix(q)
    key = "look_at" if face_axis == "-z" else "face_toward"
    target = d.get(key, d.get("look_at", d.get("face_toward")))
    if target is None:
        return np.eye(3)
    tgt = _vec(target, 3, f"{name}.{key}")
    if np.linalg.norm(tgt - position) < 1e-9:
        raise SceneError(f"{name}.{key} equals the position")
    if face_axis == "-z":
        R = _look_at(position, tgt).R
    else:  # +z toward the target: a station-style frame looking *away* from it
        R = _look_at(position, 2 * position - tgt).R
    c, s = np.cos(roll), np.sin(roll)
    return R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class StationSpec:
    """One base station.  ``lighthouse`` is the number the decoder gives it (LH1: 0 = the station
    whose sync comes second ("C"/"A"), 1 = the master "B"; LH2: its channel)."""

    index: int
    generation: int
    channel: int  # LH2 channel; LH1: -1
    mode: int  # LH1: 0 A, 1 B, 2 C; LH2: the channel
    T_world_station: Transform
    calibration: LighthouseCalibration  # model form, before OOTX (half-float) quantisation
    id: int
    phase_ticks: int  # LH2: device tick of a rotor zero (sync); LH1: unused
    fw_version: int = 0x0238
    hw_version: int = 0x09
    accel_dir: tuple[int, int, int] = (0, 127, 0)

    @property
    def lighthouse(self) -> int:
        if self.generation == 2:
            return self.channel
        return 1 if self.mode == 1 else 0

    @property
    def key(self) -> str:
        return f"lh2:ch{self.channel}" if self.generation == 2 else f"lh1:{self.lighthouse}"


@dataclass(frozen=True)
class ImuSpec:
    period_ticks: int = 192_000
    acc_noise_density: float = 1.5e-4  # g/sqrt(Hz)
    gyro_noise_density: float = 1.0e-4  # rad/s/sqrt(Hz)
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # g
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s
    acc_bias_walk: float = 1.0e-5  # g/s/sqrt(Hz)
    gyro_bias_walk: float = 1.0e-6  # rad/s^2/sqrt(Hz)


@dataclass(frozen=True)
class DeviceSpec:
    model: str = ""  # "": the 2018 tracker when wired, the 2017 tracker (a Watchman RF tracker) over RF
    serial: str = "LHR-5EED0001"
    config_imu_bias: str = "zero"
    imu: ImuSpec = field(default_factory=ImuSpec)


@dataclass(frozen=True)
class LightSpec:
    timing_noise_rad: float = 65e-6
    incidence_cutoff_deg: float = 80.0
    self_occlusion: bool = True


@dataclass(frozen=True)
class Waypoint:
    t: float
    position: np.ndarray
    R: np.ndarray
    dwell_s: float = 0.0


@dataclass(frozen=True)
class TrajectorySpec:
    kind: str = "static"
    position: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    waypoints: tuple[Waypoint, ...] = ()
    amplitude_m: float = 0.1
    amplitude_deg: float = 15.0
    bandwidth_hz: float = 0.6
    components: int = 4
    settle_hz: float = 6.0
    settle_damping: float = 0.15
    settle_amplitude_m: float = 0.002
    cell: Any = None  # kind "cell": survive_py.simulate.robot_cell.CellSpec (its waypoints are the stops)


@dataclass(frozen=True)
class FaultSpec:
    kind: str
    params: dict[str, Any]


FAULT_KINDS = ("reflection", "spurious", "occlusion", "tracking_loss", "station_move", "station_bootstrap",
               "usb_drop")


@dataclass(frozen=True)
class Scene:
    name: str
    duration_s: float
    device_kind: str
    seed: int
    clock_start_ticks: int
    noise: bool
    stations: tuple[StationSpec, ...]
    device: DeviceSpec
    light: LightSpec
    trajectory: TrajectorySpec
    faults: tuple[FaultSpec, ...]
    truth_hits: bool = True  # write the per-hit table into OUT.truth.json

    @property
    def generation(self) -> int:
        return self.stations[0].generation

    def with_overrides(self, *, duration_s: float | None = None, device_kind: str | None = None,
                       seed: int | None = None) -> Scene:
        s = self
        if duration_s is not None:
            if not duration_s > 0:
                raise SceneError("duration must be positive")
            s = replace(s, duration_s=float(duration_s))
        if device_kind is not None:
            if device_kind not in DEVICES:
                raise SceneError(f"device must be one of {DEVICES}, got {device_kind!r}")
            s = replace(s, device_kind=device_kind)
        if seed is not None:
            s = replace(s, seed=int(seed))
        return s


_ORIENTATION_KEYS = ("quaternion", "look_at", "face_toward", "roll_deg")
SCENE_KEYS: dict[str, tuple[str, ...]] = {
    "": ("capture", "station", "device", "light", "trajectory", "fault"),
    "capture": ("duration_s", "device", "seed", "clock_start_ticks", "noise", "truth_hits"),
    "station": ("generation", "position", "calibration", "id", "channel", "phase_ticks", "mode", "accel_dir",
                "fw_version", "hw_version", *_ORIENTATION_KEYS),
    "device": ("model", "serial", "config_imu_bias", "imu"),
    "device.imu": ("period_ticks", "acc_noise_density", "gyro_noise_density", "acc_bias", "gyro_bias",
                   "acc_bias_walk", "gyro_bias_walk"),
    "light": ("timing_noise_rad", "incidence_cutoff_deg", "self_occlusion"),
    "trajectory": ("kind", "position", "waypoint", "amplitude_m", "amplitude_deg", "bandwidth_hz", "settle_hz",
                   "settle_damping", "settle_amplitude_m", "components", *_ORIENTATION_KEYS),
    "trajectory.waypoint": ("t", "position", "dwell_s", *_ORIENTATION_KEYS),
}
"""The keys each scene table may hold (``""`` = the top level); any other key is a ``SceneError``
(a misspelt key must not silently fall back to its default).  ``[[fault]]`` tables take their
kind's own parameters (``survive_py.simulate.faults``)."""


def check_keys(d: Any, table: str, where: str | None = None) -> None:
    """``SceneError`` naming the first key of ``d`` that ``SCENE_KEYS[table]`` does not allow."""
    where = table if where is None else where
    if not isinstance(d, dict):
        raise SceneError(f"[{where}] must be a table, got {d!r}")
    allowed = SCENE_KEYS[table]
    for k in d:
        if k not in allowed:
            place = f"in [{where}]" if where else "at the top level"
            raise SceneError(f"unknown key {k!r} {place} (allowed: {', '.join(allowed)})")


def draw_calibration(generation: int, rng: np.random.Generator,
                     given: dict[str, Any] | None = None) -> LighthouseCalibration:
    """A factory calibration (model form): ``given`` fields as they are, the others uniform in the
    ranges real stations show (:data:`CAL_RANGES`)."""
    given = given or {}
    vals = {}
    for name in CAL_FIELDS:
        lo0, hi0, lo1, hi1 = CAL_RANGES[generation][name]
        drawn = np.array([rng.uniform(lo0, hi0), rng.uniform(lo1, hi1)])
        if name in given:
            vals[name] = _vec(given[name], 2, f"station.calibration.{name}")
        else:
            vals[name] = drawn
    for k in given:
        if k not in CAL_FIELDS:
            raise SceneError(f"unknown calibration field {k!r} (expected {', '.join(CAL_FIELDS)})")
    return LighthouseCalibration(**vals)


def _station(i: int, d: dict[str, Any], rng: np.random.Generator, n_lh1: int) -> StationSpec:
    name = f"station[{i}]"
    check_keys(d, "station", name)
    gen = int(d.get("generation", 0))
    if gen not in (1, 2):
        raise SceneError(f"{name}.generation must be 1 or 2")
    if "position" not in d:
        raise SceneError(f"{name}.position is required")
    pos = _vec(d["position"], 3, f"{name}.position")
    R = orientation(d, pos, name, face_axis="-z")
    cal = draw_calibration(gen, rng, d.get("calibration"))
    ident = int(d.get("id", int(rng.integers(1, 2**32 - 1))))
    if gen == 2:
        ch = int(d.get("channel", i))
        if not 0 <= ch < 16:
            raise SceneError(f"{name}.channel must be 0..15")
        mode = ch
        phase = int(d.get("phase_ticks", int(rng.integers(0, 900_000))))
    else:
        ch = -1
        default = "A" if n_lh1 == 1 else ("B" if i == 0 else "C")
        m = str(d.get("mode", default)).upper()
        if m not in LH1_MODES:
            raise SceneError(f"{name}.mode must be A, B or C")
        mode = LH1_MODES[m]
        phase = 0
    accel = tuple(int(x) for x in d.get("accel_dir", (0, 127, 0)))
    return StationSpec(i, gen, ch, mode, Transform(R, pos), cal, ident & 0xFFFFFFFF, phase,
                        int(d.get("fw_version", 0x0238)), int(d.get("hw_version", 0x09)), accel)  # type: ignore[arg-type]


def _trajectory(d: dict[str, Any], seed: int = 0) -> TrajectorySpec:
    if not isinstance(d, dict):
        raise SceneError(f"[trajectory] must be a table, got {d!r}")
    kind = str(d.get("kind", "static"))
    if kind not in ("static", "waypoints", "random", "robot", "cell"):
        raise SceneError(f"trajectory.kind must be static, waypoints, random, robot or cell, got {kind!r}")
    if kind == "cell":  # its own keys (survive_py.simulate.robot_cell.CELL_KEYS), checked by parse_cell
        return _cell_trajectory(d, seed)
    check_keys(d, "trajectory")
    pos = _vec(d.get("position", [0.0, 0.0, 1.0]), 3, "trajectory.position")
    R = orientation(d, pos, "trajectory")
    wps = []
    for j, w in enumerate(d.get("waypoint", [])):
        check_keys(w, "trajectory.waypoint", f"trajectory.waypoint[{j}]")
        p = _vec(w.get("position", pos), 3, f"trajectory.waypoint[{j}].position")
        wps.append(Waypoint(float(w.get("t", j)), p, orientation(w, p, f"trajectory.waypoint[{j}]"),
                            float(w.get("dwell_s", 0.0))))
    if kind in ("waypoints", "robot"):
        if len(wps) < 2:
            raise SceneError(f"trajectory.kind = {kind!r} needs at least two [[trajectory.waypoint]]")
        if any(b.t <= a.t for a, b in zip(wps, wps[1:])):
            raise SceneError("trajectory waypoint times must increase")
    keys = ("amplitude_m", "amplitude_deg", "bandwidth_hz", "settle_hz", "settle_damping", "settle_amplitude_m")
    extra: dict[str, Any] = {k: float(d[k]) for k in keys if k in d}
    if "components" in d:
        extra["components"] = int(d["components"])
    return TrajectorySpec(kind, pos, R, tuple(wps), **extra)


def _cell_trajectory(d: dict[str, Any], seed: int) -> TrajectorySpec:
    """A robot cell (``survive_py.simulate.robot_cell``): robot moves through its stops in the world."""
    from survive_py.simulate.robot_cell import CellSpecError, cell_stops, parse_cell

    if "waypoint" in d:
        raise SceneError("trajectory.kind = 'cell' makes its own stops: leave out [[trajectory.waypoint]]")
    try:
        spec = parse_cell(d)
    except CellSpecError as exc:
        raise SceneError(str(exc)) from None
    stops = cell_stops(spec, seed)
    wps = tuple(Waypoint(float(t), T.t.copy(), T.R.copy(), spec.dwell_s)
                for t, T in zip(spec.arrival_s(), stops.tracker_world, strict=True))
    keys = ("settle_hz", "settle_damping", "settle_amplitude_m")
    extra = {k: float(d[k]) for k in keys if k in d}
    return TrajectorySpec("cell", wps[0].position, wps[0].R, wps, cell=spec, **extra)  # type: ignore[arg-type]


def parse_scene(doc: dict[str, Any], name: str = "scene", seed: int | None = None) -> Scene:
    """A scene from an already-parsed TOML document.  ``seed`` replaces ``[capture] seed`` (it
    draws what the scene leaves out -- calibrations, ids, rotor phases -- and seeds the run)."""
    check_keys(doc, "")
    cap = doc.get("capture", {})
    check_keys(cap, "capture")
    for sec in ("device", "light"):
        check_keys(doc.get(sec, {}), sec)
    check_keys(doc.get("device", {}).get("imu", {}), "device.imu")
    seed = int(cap.get("seed", 0)) if seed is None else int(seed)
    rng = np.random.default_rng([seed, 0x5CE4E])  # scene draws (calibrations, ids) depend on the seed
    st_docs = doc.get("station", [])
    if not st_docs:
        raise SceneError("a scene needs at least one [[station]]")
    if len(st_docs) > 4:
        raise SceneError("at most four stations")
    n_lh1 = sum(1 for s in st_docs if int(s.get("generation", 0)) == 1)
    stations = tuple(_station(i, s, rng, n_lh1) for i, s in enumerate(st_docs))
    gens = {s.generation for s in stations}
    if len(gens) != 1:
        raise SceneError("all stations of a scene must be of one generation")
    if 1 in gens:
        if len(stations) > 2:
            raise SceneError("LH1 supports one station (mode A) or two (modes B and C)")
        modes = sorted(s.mode for s in stations)
        if len(stations) == 1 and modes != [0] or len(stations) == 2 and modes != [1, 2]:
            raise SceneError("LH1 stations: one in mode A, or a pair in modes B and C")
    else:
        chans = [s.channel for s in stations]
        if len(set(chans)) != len(chans):
            raise SceneError("LH2 stations need distinct channels")
    dev = doc.get("device", {})
    imu = dev.get("imu", {})
    imu_spec = ImuSpec(
        int(imu.get("period_ticks", 192_000)),
        float(imu.get("acc_noise_density", 1.5e-4)), float(imu.get("gyro_noise_density", 1.0e-4)),
        tuple(_vec(imu.get("acc_bias", [0, 0, 0]), 3, "device.imu.acc_bias")),
        tuple(_vec(imu.get("gyro_bias", [0, 0, 0]), 3, "device.imu.gyro_bias")),
        float(imu.get("acc_bias_walk", 1e-5)), float(imu.get("gyro_bias_walk", 1e-6)))
    if imu_spec.period_ticks <= 0 or imu_spec.period_ticks % 256:
        raise SceneError("device.imu.period_ticks must be a positive multiple of 256 "
                         "(RF IMU times have 256-tick steps)")
    cfg_bias = str(dev.get("config_imu_bias", "zero"))
    if cfg_bias not in ("zero", "factory"):
        raise SceneError("device.config_imu_bias must be 'zero' or 'factory'")
    device = DeviceSpec(str(dev.get("model", "")), str(dev.get("serial", "LHR-5EED0001")),
                        cfg_bias, imu_spec)
    li = doc.get("light", {})
    light = LightSpec(float(li.get("timing_noise_rad", 65e-6)), float(li.get("incidence_cutoff_deg", 80.0)),
                      bool(li.get("self_occlusion", True)))
    faults = []
    for j, f in enumerate(doc.get("fault", [])):
        kind = str(f.get("kind", ""))
        if kind not in FAULT_KINDS:
            raise SceneError(f"fault[{j}].kind must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
        faults.append(FaultSpec(kind, {k: v for k, v in f.items() if k != "kind"}))
    device_kind = str(cap.get("device", "tracker-wired"))
    if device_kind not in DEVICES:
        raise SceneError(f"capture.device must be one of {DEVICES}")
    traj = _trajectory(doc.get("trajectory", {}), seed)
    default_duration = 4.0 if traj.cell is None else traj.cell.end_s + 0.5
    duration = float(cap.get("duration_s", default_duration))
    if not duration > 0:
        raise SceneError("capture.duration_s must be positive")
    return Scene(name, duration, device_kind, seed, int(cap.get("clock_start_ticks", 4_244_000_000)) & 0xFFFFFFFF,
                 bool(cap.get("noise", True)), stations, device, light, traj,
                 tuple(faults), bool(cap.get("truth_hits", True)))


def load_scene(path: str | Path, seed: int | None = None) -> Scene:
    """Read a scene TOML file (``seed`` replaces the file's ``[capture] seed``)."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{p}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise SceneError(f"{p}: {exc.strerror}") from None
    return parse_scene(doc, p.stem, seed)
