"""The simulated device's configuration: the JSON it sends in feature reports 0x10/0x11, and the
geometry the physics uses (parsed by the decoder's own ``decoder.config.parse_config``, so both
sides read one description).

Frames: ``points_trackref`` / ``normals_trackref`` (N, 3) in the tracking-reference frame
(metres), ``T_trackref_imu``.  ``channel_map[i]`` is the hardware id of model sensor ``i``.
"""

from __future__ import annotations

import copy
import json
import zlib
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np

from decoder.config import DeviceConfig, parse_config
from survive_py.simulate.scene import DeviceSpec, SceneError

DEVICE_DIR: Traversable = resources.files("survive_py.simulate") / "devices"
"""The bundled device configurations (``devices/*.json``, shipped as package data), found through
``importlib.resources`` so that an installed package finds them as a checkout does."""


@dataclass(frozen=True)
class DeviceModel:
    json_doc: dict[str, Any]
    config: DeviceConfig

    @property
    def points_trackref(self) -> np.ndarray:
        return self.config.sensor_positions_m

    @property
    def normals_trackref(self) -> np.ndarray:
        return self.config.sensor_normals

    @property
    def channel_map(self) -> tuple[int, ...]:
        return self.config.channel_map

    @property
    def sensor_count(self) -> int:
        return self.config.sensor_count

    def config_blob(self) -> bytes:
        """The zlib-compressed JSON as the device stores it (``GET 0x11`` chunks carry it)."""
        text = json.dumps(self.json_doc, indent=4).encode()
        return zlib.compress(text, 9)


DEFAULT_MODEL = {"tracker-wired": "vive_tracker_2018", "tracker-rf": "vive_tracker_2017"}
"""Default device per capture kind: a wired 2018 tracker (28de:2300, "VIVE Tracker Pro MV"); over RF
the 2017 Vive tracker ("Vive Tracker MV", the device of ../shared/captures/wireless-tracker), which
both decoders know as a tracker (raw0 light in v1 framing)."""


def load_device(spec: DeviceSpec, device_kind: str = "tracker-wired") -> DeviceModel:
    """The device configuration named by ``spec.model`` (a file in ``devices/`` or a path; empty:
    :data:`DEFAULT_MODEL`), with ``spec.serial`` and, for ``config_imu_bias = "zero"``, zero IMU
    biases."""
    name = Path(spec.model or DEFAULT_MODEL[device_kind])
    p: Path | Traversable = name if name.suffix else DEVICE_DIR / f"{name.name}.json"
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"device model {spec.model!r}: cannot read {p} ({exc})") from None
    doc = copy.deepcopy(doc)
    doc["device_serial_number"] = spec.serial
    if spec.config_imu_bias == "zero":
        for block in (doc, doc.get("imu")):
            if isinstance(block, dict):
                for key in ("acc_bias", "gyro_bias"):
                    if key in block:
                        block[key] = [0.0, 0.0, 0.0]
    return DeviceModel(doc, parse_config(doc))
