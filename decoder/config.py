"""The device configuration: the zlib-compressed JSON a device sends through feature reports
0x10/0x11, assembled and parsed into a typed ``DeviceConfig``.

Frames: ``sensor_positions_m`` and ``sensor_normals`` are given in the device's *tracking
reference* frame ("trackref", the frame of the JSON's ``modelPoints``), metres. ``T_trackref_imu``
and ``T_trackref_head`` map IMU / head coordinates into that frame; they come from ``imu`` /
``head`` (``plus_x``, ``plus_z``, ``position``) or from ``trackref_from_imu`` /
``trackref_from_head`` ([qx, qy, qz, qw, x, y, z], as libsurvive reads them).
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from decoder.errors import ConfigError
from solver.se3 import Transform


@dataclass(frozen=True)
class ImuCalibration:
    """The configuration's IMU block as the device stores it.  ``acc_scale`` / ``gyro_scale`` are
    applied by ``decoder.imu.ImuScaler``; the biases are carried for the solver (their unit is not
    documented; see ``decoder.imu``)."""

    acc_bias_g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class DeviceConfig:
    serial: str
    model: str
    device_class: str
    vid: int
    pid: int
    sensor_positions_m: np.ndarray  # (N, 3), trackref frame
    sensor_normals: np.ndarray  # (N, 3), unit, trackref frame
    channel_map: tuple[int, ...]  # channel_map[i] = hardware id of model sensor i
    imu: ImuCalibration
    T_trackref_imu: Transform
    T_trackref_head: Transform
    raw: dict[str, Any] = field(repr=False, default_factory=dict)

    @property
    def sensor_count(self) -> int:
        return len(self.sensor_positions_m)

    def hw_to_sensor(self) -> dict[int, int]:
        """Hardware id -> model sensor index (the inverse of ``channel_map``)."""
        return {hw: i for i, hw in enumerate(self.channel_map)}

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "serial": self.serial, "model": self.model, "device_class": self.device_class,
            "vid": self.vid, "pid": self.pid, "sensor_count": self.sensor_count,
            "channel_map": list(self.channel_map),
            "sensor_positions_m": self.sensor_positions_m.round(9).tolist(),
            "sensor_normals": self.sensor_normals.round(9).tolist(),
            "imu": {
                "acc_bias_g": list(self.imu.acc_bias_g), "acc_scale": list(self.imu.acc_scale),
                "gyro_bias_rad_s": list(self.imu.gyro_bias_rad_s), "gyro_scale": list(self.imu.gyro_scale),
            },
            "T_trackref_imu": self.T_trackref_imu.as_xyz_qwxyz().round(9).tolist(),
            "T_trackref_head": self.T_trackref_head.as_xyz_qwxyz().round(9).tolist(),
        }


def inflate_config(blob: bytes) -> bytes:
    """zlib-inflate an assembled configuration blob.  Some devices prefix the zlib stream with
    bytes that are not part of it; the stream is looked for at its 0x78 header byte."""
    starts = [i for i in range(min(len(blob), 512)) if blob[i] == 0x78 and i + 1 < len(blob)
              and ((blob[i] << 8) | blob[i + 1]) % 31 == 0]
    last_exc: Exception | None = None
    for s in starts:
        dec = zlib.decompressobj()
        try:
            out = dec.decompress(blob[s:])
        except zlib.error as exc:
            last_exc = exc
            continue
        if out:
            return out
    raise ConfigError(f"configuration does not inflate ({last_exc or 'no zlib header found'})")


def _vec3(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ConfigError(f"configuration field {name} is not a finite 3-vector: {v!r}")
    return a


def _frame_from_axes(block: dict[str, Any], name: str) -> Transform:
    """``plus_x`` and ``plus_z`` are the frame's x and z axes in trackref; ``position`` its origin."""
    x = _vec3(block["plus_x"], f"{name}.plus_x")
    z = _vec3(block["plus_z"], f"{name}.plus_z")
    x = x / np.linalg.norm(x)
    z = z - x * (z @ x)
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    t = _vec3(block.get("position", [0, 0, 0]), f"{name}.position")
    return Transform(np.column_stack([x, y, z]), t)


def _frame_from_xyzw_xyz(v: Any, name: str) -> Transform:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (7,):
        raise ConfigError(f"configuration field {name} must have 7 values [qx,qy,qz,qw,x,y,z]")
    return Transform.from_quat([a[3], a[0], a[1], a[2]], a[4:7])


def parse_config(doc: bytes | str | dict[str, Any]) -> DeviceConfig:
    """Parse the device's JSON configuration (bytes, text or an already-loaded dict)."""
    if isinstance(doc, dict):
        d = doc
    else:
        try:
            text = doc.decode("utf-8", errors="replace") if isinstance(doc, bytes) else doc
            d = json.loads(text.rstrip("\x00 \r\n"))
        except json.JSONDecodeError as exc:
            raise ConfigError(f"configuration is not valid JSON ({exc})") from None
    if not isinstance(d, dict):
        raise ConfigError("configuration JSON is not an object")
    lc = d.get("lighthouse_config") or {}
    try:
        pts = np.asarray(lc.get("modelPoints", []), dtype=float).reshape(-1, 3)
        nrm = np.asarray(lc.get("modelNormals", []), dtype=float).reshape(-1, 3)
    except (TypeError, ValueError):
        raise ConfigError("lighthouse_config.modelPoints/modelNormals are not N x 3 arrays") from None
    if len(nrm) != len(pts):
        raise ConfigError(f"{len(pts)} modelPoints but {len(nrm)} modelNormals")
    cmap = lc.get("channelMap")
    channel_map = tuple(int(c) for c in cmap) if cmap is not None else tuple(range(len(pts)))
    if len(channel_map) != len(pts):
        raise ConfigError(f"channelMap has {len(channel_map)} entries for {len(pts)} sensors")
    imu_block = d.get("imu") or {}

    def pick(key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        v = imu_block.get(key, d.get(key))
        return default if v is None else tuple(_vec3(v, key).tolist())  # type: ignore[return-value]

    imu = ImuCalibration(pick("acc_bias", (0.0, 0.0, 0.0)), pick("acc_scale", (1.0, 1.0, 1.0)),
                         pick("gyro_bias", (0.0, 0.0, 0.0)), pick("gyro_scale", (1.0, 1.0, 1.0)))
    if "trackref_from_imu" in d:
        T_imu = _frame_from_xyzw_xyz(d["trackref_from_imu"], "trackref_from_imu")
    elif "plus_x" in imu_block and "plus_z" in imu_block:
        T_imu = _frame_from_axes(imu_block, "imu")
    else:
        T_imu = Transform.identity()
    head = d.get("head") or {}
    if "trackref_from_head" in d:
        T_head = _frame_from_xyzw_xyz(d["trackref_from_head"], "trackref_from_head")
    elif "plus_x" in head and "plus_z" in head:
        T_head = _frame_from_axes(head, "head")
    else:
        T_head = Transform.identity()
    norms = np.linalg.norm(nrm, axis=1, keepdims=True) if len(nrm) else np.ones((0, 1))
    return DeviceConfig(
        serial=str(d.get("device_serial_number", d.get("mb_serial_number", ""))),
        model=str(d.get("model_number", "")),
        device_class=str(d.get("device_class", "")),
        vid=int(d.get("device_vid", 0) or 0),
        pid=int(d.get("device_pid", 0) or 0),
        sensor_positions_m=pts,
        sensor_normals=nrm / np.where(norms > 0, norms, 1.0),
        channel_map=channel_map,
        imu=imu,
        T_trackref_imu=T_imu,
        T_trackref_head=T_head,
        raw=d,
    )


class ConfigAssembler:
    """Collects the 0x10 / 0x11 feature-report replies of one device into its configuration.

    ``feed(report)`` takes one GET reply; it returns the parsed ``DeviceConfig`` when the
    terminating empty 0x11 chunk arrives (``None`` before that).  A capture may hold the exchange
    several times or only in pieces; ``reset`` starts over at each 0x10.
    """

    def __init__(self) -> None:
        self.expected_len = -1
        self.blob = bytearray()
        self.active = False

    def reset(self) -> None:
        self.expected_len = -1
        self.blob = bytearray()
        self.active = False

    def feed(self, report: bytes) -> DeviceConfig | None:
        if not report:
            return None
        rid = report[0]
        if rid == 0x10:
            self.reset()
            self.active = True
            if len(report) >= 3:
                self.expected_len = (report[1] << 8) | report[2]
            return None
        if rid != 0x11 or not self.active:
            return None
        if len(report) < 2:
            raise ConfigError("configuration chunk (0x11) shorter than 2 bytes")
        n = report[1]
        if n == 0:
            self.active = False
            blob = bytes(self.blob)
            self.blob = bytearray()
            return parse_config(inflate_config(blob))
        if 2 + n > len(report):
            raise ConfigError(f"configuration chunk claims {n} bytes but holds {len(report) - 2}")
        self.blob += report[2:2 + n]
        return None
