"""Faults on demand, each recorded in the truth.

Scene ``[[fault]]`` tables (times in seconds of capture time, stations by their index in the
scene, sensors by model index):

* ``reflection``: a mirror plane ``plane_point``, ``plane_normal`` (pointing into the room),
  ``reflectivity`` (0..1, default 0.5), optional ``radius_m`` (extent around ``plane_point``) and
  ``stations``: every sensor that sees a station's image in the mirror gets a second hit at the
  image's angle (truth flag ``reflection``).
* ``spurious``: ``rate_hz`` random hits on random sensors at random times (flag ``spurious``).
* ``occlusion``: ``start_s``, ``end_s``, optional ``stations`` and ``sensors``: those sensors see
  nothing of those stations in that interval (no hit is produced; the interval is in the truth).
* ``tracking_loss``: ``start_s``, ``end_s``: the device sees no light at all (tracking lost, then
  regained).
* ``station_move``: ``station``, ``at_s``, ``duration_s`` (0 = a bump), new ``position`` and
  ``look_at`` / ``quaternion``: the station's pose changes (minimum-jerk in between).  Or, relative to
  the pose the station has when the move starts (a bump): ``offset_m`` (world axes, metres) and
  ``rotation_deg`` about ``rotation_axis`` (world axes, default ``[0, 0, 1]``; the station turns
  about its own centre).  Absolute and relative keys do not mix.
* ``station_bootstrap``: ``station``, ``at_s``: the station is dark before ``at_s`` and starts its
  OOTX stream from power-on then.
* ``usb_drop``: ``probability`` per interrupt report, optional ``start_s``/``end_s`` and
  ``endpoint`` ("light", "imu" or "all"): those reports never reach the capture (flag
  ``usb_dropped`` on their hits; dropped IMU samples listed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.se3 import Transform, so3_exp, so3_log
from survive_py.simulate.scene import FaultSpec, SceneError, StationSpec, orientation

FLAG_REFLECTION = 1
FLAG_SPURIOUS = 2
FLAG_USB_DROPPED = 4
FLAG_NO_SYNC_REFERENCE = 8  # LH1: the sweeping station's sync was not seen in this window
FLAG_NAMES = {FLAG_REFLECTION: "reflection", FLAG_SPURIOUS: "spurious", FLAG_USB_DROPPED: "usb_dropped",
              FLAG_NO_SYNC_REFERENCE: "no_sync_reference"}


def _f(p: dict, key: str, default=None, name: str = "fault") -> float:
    if key not in p:
        if default is None:
            raise SceneError(f"{name}.{key} is required")
        return float(default)
    return float(p[key])


def _bump(p: dict, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(offset (3,) m, rotation (3, 3)) of a relative ``station_move`` (world axes)."""
    off = np.asarray(p.get("offset_m", [0.0, 0.0, 0.0]), float)
    axis = np.asarray(p.get("rotation_axis", [0.0, 0.0, 1.0]), float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise SceneError(f"{name}.offset_m must be a finite 3-vector (metres)")
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
        raise SceneError(f"{name}.rotation_axis must be a non-zero 3-vector")
    ang = np.radians(_f(p, "rotation_deg", 0.0, name))
    return off, so3_exp(axis / np.linalg.norm(axis) * ang)


@dataclass(frozen=True)
class Mirror:
    point: np.ndarray
    normal: np.ndarray
    reflectivity: float
    radius_m: float
    stations: frozenset[int] | None

    def image(self, x: np.ndarray) -> np.ndarray:
        """Mirror image of points (..., 3)."""
        d = (x - self.point) @ self.normal
        return x - 2.0 * d[..., None] * self.normal

    def front(self, x: np.ndarray) -> np.ndarray:
        return (x - self.point) @ self.normal > 0


@dataclass(frozen=True)
class Interval:
    start_s: float
    end_s: float
    stations: frozenset[int] | None = None
    sensors: frozenset[int] | None = None

    def active(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


@dataclass(frozen=True)
class StationMove:
    station: int
    at_s: float
    duration_s: float
    T_new: Transform


@dataclass(frozen=True)
class UsbDrop:
    probability: float
    start_s: float
    end_s: float
    endpoint: str


class Faults:
    """The scene's faults, parsed, with the queries the engine asks."""

    def __init__(self, specs: tuple[FaultSpec, ...], stations: tuple[StationSpec, ...]) -> None:
        self.mirrors: list[Mirror] = []
        self.spurious_rate_hz = 0.0
        self.occlusions: list[Interval] = []
        self.losses: list[Interval] = []
        self.moves: list[StationMove] = []
        self.power_on_s: dict[int, float] = {}
        self.usb_drops: list[UsbDrop] = []
        n = len(stations)
        relative: list[tuple[int, tuple[np.ndarray, np.ndarray]]] = []  # (move index, (offset, world rotation))

        def st_set(p: dict, name: str) -> frozenset[int] | None:
            if "stations" not in p:
                return None
            s = frozenset(int(x) for x in p["stations"])
            if any(not 0 <= x < n for x in s):
                raise SceneError(f"{name}.stations names a station that does not exist")
            return s

        for j, f in enumerate(specs):
            p, name = f.params, f"fault[{j}] ({f.kind})"
            if f.kind == "reflection":
                nrm = np.asarray(p.get("plane_normal", [0, 0, 1]), float)
                if nrm.shape != (3,) or np.linalg.norm(nrm) < 1e-9:
                    raise SceneError(f"{name}.plane_normal must be a non-zero 3-vector")
                self.mirrors.append(Mirror(np.asarray(p.get("plane_point", [0, 0, 0]), float), nrm / np.linalg.norm(nrm),
                                           _f(p, "reflectivity", 0.5), _f(p, "radius_m", np.inf), st_set(p, name)))
            elif f.kind == "spurious":
                self.spurious_rate_hz += _f(p, "rate_hz", None, name)
            elif f.kind in ("occlusion", "tracking_loss"):
                a, b = _f(p, "start_s", None, name), _f(p, "end_s", None, name)
                if b <= a:
                    raise SceneError(f"{name}: end_s must be after start_s")
                sens = frozenset(int(x) for x in p["sensors"]) if "sensors" in p else None
                iv = Interval(a, b, st_set(p, name), sens)
                (self.occlusions if f.kind == "occlusion" else self.losses).append(iv)
            elif f.kind == "station_move":
                i = int(_f(p, "station", None, name))
                if not 0 <= i < n:
                    raise SceneError(f"{name}.station does not exist")
                if any(k in p for k in ("offset_m", "rotation_deg", "rotation_axis")):
                    if any(k in p for k in ("position", "look_at", "quaternion")):
                        raise SceneError(f"{name}: offset_m / rotation_deg do not mix with position / look_at / "
                                         "quaternion")
                    relative.append((len(self.moves), _bump(p, name)))
                    T_new = stations[i].T_world_station  # replaced below, once the earlier moves are known
                else:
                    pos = np.asarray(p.get("position", stations[i].T_world_station.t), float)
                    R = orientation(p, pos, name, face_axis="-z") if ("look_at" in p or "quaternion" in p) \
                        else stations[i].T_world_station.R
                    T_new = Transform(R, pos)
                self.moves.append(StationMove(i, _f(p, "at_s", None, name), _f(p, "duration_s", 0.0), T_new))
            elif f.kind == "station_bootstrap":
                i = int(_f(p, "station", None, name))
                if not 0 <= i < n:
                    raise SceneError(f"{name}.station does not exist")
                self.power_on_s[i] = _f(p, "at_s", None, name)
            elif f.kind == "usb_drop":
                ep = str(p.get("endpoint", "all"))
                if ep not in ("all", "light", "imu"):
                    raise SceneError(f"{name}.endpoint must be all, light or imu")
                self.usb_drops.append(UsbDrop(_f(p, "probability", None, name), _f(p, "start_s", 0.0),
                                              _f(p, "end_s", np.inf), ep))
        if relative:
            rel = dict(relative)
            order = sorted(range(len(self.moves)), key=lambda j: self.moves[j].at_s)
            current = {st.index: st.T_world_station for st in stations}
            for j in order:
                m = self.moves[j]
                if j in rel:
                    offset, dR = rel[j]
                    T0 = current[m.station]
                    m = self.moves[j] = StationMove(m.station, m.at_s, m.duration_s,
                                                    Transform(dR @ T0.R, T0.t + offset))
                current[m.station] = m.T_new
        self.moves.sort(key=lambda m: m.at_s)

    # -- queries ---------------------------------------------------------------------------------
    def station_pose(self, st: StationSpec, t: float) -> Transform:
        """``T_world_station`` at capture time ``t`` (after the moves that started before ``t``)."""
        T = st.T_world_station
        for m in self.moves:
            if m.station != st.index or t < m.at_s:
                continue
            if m.duration_s <= 0 or t >= m.at_s + m.duration_s:
                T = m.T_new
                continue
            x = (t - m.at_s) / m.duration_s
            s = x**3 * (10 - 15 * x + 6 * x * x)
            dR = so3_exp(s * so3_log(T.R.T @ m.T_new.R))
            T = Transform(T.R @ dR, T.t + s * (m.T_new.t - T.t))
        return T

    def station_on(self, st: StationSpec, t: float) -> bool:
        return t >= self.power_on_s.get(st.index, -np.inf)

    def blocked(self, st: StationSpec, t: float, n_sensors: int) -> np.ndarray:
        """(S,) True for the sensors that see nothing of station ``st`` at ``t``."""
        out = np.zeros(n_sensors, bool)
        for iv in self.losses:
            if iv.active(t):
                out[:] = True
                return out
        for iv in self.occlusions:
            if iv.active(t) and (iv.stations is None or st.index in iv.stations):
                if iv.sensors is None:
                    out[:] = True
                else:
                    out[[s for s in iv.sensors if 0 <= s < n_sensors]] = True
        return out

    def mirrors_for(self, st: StationSpec) -> list[Mirror]:
        return [m for m in self.mirrors if m.stations is None or st.index in m.stations]

    def drop(self, t: float, endpoint: str, rng: np.random.Generator) -> bool:
        """Whether the interrupt report sent at capture time ``t`` on ``endpoint`` is lost."""
        for d in self.usb_drops:
            if d.start_s <= t < d.end_s and d.endpoint in ("all", endpoint) and rng.random() < d.probability:
                return True
        return False

    def to_json(self, specs: tuple[FaultSpec, ...]) -> list[dict]:
        out = []
        for f in specs:
            d = {"kind": f.kind}
            for k, v in f.params.items():
                d[k] = v.tolist() if isinstance(v, np.ndarray) else v
            out.append(d)
        return out
