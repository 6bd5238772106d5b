"""Ground truth beside a simulated capture ``OUT.pcap.gz``:

* ``OUT.truth.csv``: ``timecode,device,x,y,z,qw,qx,qy,qz,vx,vy,vz`` at every IMU sample: the pose
  of the device's tracking-reference frame (the frame its configuration's ``modelPoints`` are given
  in) in the world frame (metres, w-first quaternion), its velocity (world frame, m/s); the
  timecode is the device clock in 48 MHz ticks, 64-bit (as the decoder extends it).
* ``OUT.truth.json``: the scene, the device (serial, name, ``T_trackref_imu``, IMU bias / noise),
  every base station (pose ``T_world_station`` as [x, y, z, qw, qx, qy, qz] and its history when
  it moves, the OOTX fields it broadcasts and the calibration in model form), the faults, the IMU
  samples lost to dropped USB reports, and ``hits``: one column-oriented table with a row per light
  event the device produced (see :data:`HIT_COLUMNS`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from survive_py.simulate.faults import FLAG_NAMES

KIND_SWEEP = 0
KIND_SYNC_PULSE = 1  # LH1 sync flash seen by one sensor
KIND_SYNC_WORD = 2  # LH2 sync word (one per rotor turn in which the device saw the station)

HIT_COLUMNS = {
    "kind": "0 sweep hit, 1 LH1 sync pulse, 2 LH2 sync word",
    "station": "index of the station in the scene",
    "lighthouse": "the decoder's station number (LH1 0/1, LH2 channel)",
    "axis": "LH1 axis (0 x, 1 y) / LH2 plane; for syncs the axis bit of the acode (LH1) or -1",
    "sensor": "model sensor index (-1 for LH2 sync words)",
    "hw_sensor": "hardware id on the wire (-1 for LH2 sync words)",
    "tick": "device ticks, 64-bit: LH1 pulse start / LH2 word time (integer part)",
    "half": "LH2 half-clock bit (time = tick + half/2)",
    "length": "LH1 pulse length in ticks (0 for LH2)",
    "angle_model_rad": "the model angle at the hit's true time, noise-free (NaN for syncs)",
    "angle_wire_rad": "the angle the wire timing encodes, as the decoder computes it (NaN for syncs)",
    "ootx_bit": "the OOTX data bit this sync carries (-1 for sweep hits)",
    "acode": "LH1 sync acode (-1 otherwise)",
    "flags": "bit mask: " + ", ".join(f"{k} {v}" for k, v in FLAG_NAMES.items()),
}


JSON_OMITTED = ("lighthouse", "hw_sensor")


@dataclass
class HitRows:
    cols: dict[str, list] = field(default_factory=lambda: {k: [] for k in HIT_COLUMNS})

    def add(self, *, kind: int, station: int, lighthouse: int, axis: int, sensor: int, hw_sensor: int, tick: int,
            half: int = 0, length: int = 0, angle_model: float = float("nan"), angle_wire: float = float("nan"),
            ootx_bit: int = -1, acode: int = -1, flags: int = 0) -> int:
        c = self.cols
        c["kind"].append(kind)
        c["station"].append(station)
        c["lighthouse"].append(lighthouse)
        c["axis"].append(axis)
        c["sensor"].append(sensor)
        c["hw_sensor"].append(hw_sensor)
        c["tick"].append(int(tick))
        c["half"].append(int(half))
        c["length"].append(int(length))
        c["angle_model_rad"].append(float(angle_model))
        c["angle_wire_rad"].append(float(angle_wire))
        c["ootx_bit"].append(int(ootx_bit))
        c["acode"].append(int(acode))
        c["flags"].append(int(flags))
        return len(c["kind"]) - 1

    def __len__(self) -> int:
        return len(self.cols["kind"])

    def set_flag(self, row: int, flag: int) -> None:
        self.cols["flags"][row] |= flag

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.cols.items()}

    def to_json(self) -> dict[str, list]:
        """Columns for the JSON file: ``lighthouse`` and ``hw_sensor`` are left out (the station's
        ``lighthouse`` and the device's ``channel_map`` give them); angles to 10 significant digits."""
        out: dict[str, list] = {}
        for k, v in self.cols.items():
            if k in JSON_OMITTED:
                continue
            if k.startswith("angle"):
                out[k] = [None if x != x else float(f"{x:.10g}") for x in v]
            else:
                out[k] = list(v)
        return out


def write_csv(path: Path, device: str, ticks: np.ndarray, p: np.ndarray, q: np.ndarray, v: np.ndarray) -> None:
    lines = ["timecode,device,x,y,z,qw,qx,qy,qz,vx,vy,vz"]
    for i in range(len(ticks)):
        vals = np.concatenate([p[i], q[i], v[i]])
        lines.append(f"{int(ticks[i])},{device}," + ",".join(f"{x:.9f}" for x in vals))
    path.write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """The truth CSV as arrays: ``timecode`` (int64), ``device`` (str), ``p`` (N,3), ``q`` (N,4), ``v`` (N,3)."""
    rows = Path(path).read_text().strip().splitlines()[1:]
    parts = [r.split(",") for r in rows]
    num = np.array([[float(x) for x in r[2:]] for r in parts])
    return {"timecode": np.array([int(r[0]) for r in parts], dtype=np.int64), "device": np.array([r[1] for r in parts]),
            "p": num[:, 0:3], "q": num[:, 3:7], "v": num[:, 7:10]}


def write_json(path: Path, doc: dict) -> None:
    path.write_text(json.dumps(doc, separators=(",", ":")) + "\n")


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def truth_paths(out_pcap: str | Path) -> tuple[Path, Path]:
    """(``OUT.truth.csv``, ``OUT.truth.json``) for ``OUT.pcap.gz`` (or ``OUT.pcap``)."""
    s = str(out_pcap)
    for suf in (".pcap.gz", ".pcap"):
        if s.endswith(suf):
            s = s[: -len(suf)]
            break
    return Path(s + ".truth.csv"), Path(s + ".truth.json")
