"""Writes ``captures/default-static.pcap.gz``: a 2-second usbmon capture of a wired 2018 tracker
(28de:2300) at rest, made by the project for the README's default run and the tests.

It holds the configuration exchange (feature reports 0x10/0x11, zlib JSON with 4 sensors), the
host's switch to raw1, IMU reports 0x20 at 250 Hz reading 1 g along +z, and LH2 raw1 light from
one base station on channel 0: a sync word per rotor turn (959 000 ticks) with the OOTX bits of a
fixed pattern, and each sensor's two plane hits at fixed phases.  The geometry is not physical
(the physically faithful simulator is ``survive-py simulate``); the bytes are exactly what the
decoder reads from real hardware.

    python captures/make_default_capture.py
"""

from __future__ import annotations

import json
import struct
import sys
import zlib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from survive_py.sources.pcap_writer import usb_record, write_pcap  # noqa: E402

OUT = REPO / "captures" / "default-static.pcap.gz"
DEV, BUS = 7, 1
PERIOD = 959_000  # channel 0 rotor period, ticks
TICKS_PER_S = 48_000_000


def config_json() -> bytes:
    cfg = {
        "device_class": "generic_tracker", "device_pid": 8960, "device_vid": 10462,
        "device_serial_number": "LHR-SVPY0001", "model_number": "survive-py default capture",
        "lighthouse_config": {
            "channelMap": [3, 1, 2, 0],
            "modelPoints": [[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, -0.03, 0.01]],
            "modelNormals": [[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1]],
        },
        "imu": {"plus_x": [1, 0, 0], "plus_z": [0, 0, 1], "position": [0, 0, 0],
                "acc_scale": [1, 1, 1], "gyro_scale": [1, 1, 1]},
    }
    return json.dumps(cfg, indent=1).encode()


def main() -> None:
    recs = []
    urb = 100
    t = 0.0
    blob = zlib.compress(config_json())
    get = lambda rid: struct.pack("<BBHHH", 0xA1, 1, 0x0300 | rid, 0, 256)  # noqa: E731

    def control_in(rid: int, reply: bytes) -> None:
        nonlocal urb, t
        urb += 1
        recs.append(usb_record(b"", t=t, urb=urb, ev=b"S", xfer=2, ep=0x80, dev=DEV, bus=BUS, setup=get(rid)))
        t += 0.0002
        recs.append(usb_record(reply, t=t, urb=urb, ev=b"C", xfer=2, ep=0x80, dev=DEV, bus=BUS))
        t += 0.0002

    control_in(0x10, bytes([0x10, len(blob) >> 8, len(blob) & 0xFF]))
    for i in range(0, len(blob), 62):
        chunk = blob[i:i + 62]
        control_in(0x11, bytes([0x11, len(chunk)]) + chunk)
    control_in(0x11, b"\x11\x00")
    urb += 1
    setup = struct.pack("<BBHHH", 0x21, 9, 0x0304, 0, 5)
    recs.append(usb_record(b"\x04\x01\x00\x00\x00", t=t, urb=urb, ev=b"S", xfer=2, ep=0x00, dev=DEV, bus=BUS,
                           setup=setup))
    recs.append(usb_record(b"", t=t + 0.0001, urb=urb, ev=b"C", xfer=2, ep=0x00, dev=DEV, bus=BUS))
    t0 = t + 0.01
    tick0 = 1_000_000
    events = []  # (tick, kind, payload)
    seq = 1
    n_imu = 2 * 250
    for k in range(0, n_imu, 3):
        body = b"\x20"
        for j in range(3):
            tick = tick0 + (k + j) * TICKS_PER_S // 250
            body += struct.pack("<hhhhhhIB", 0, 0, 4096, 0, 0, 0, tick & 0xFFFFFFFF, seq & 0xFF)
            seq += 1
        body += b"\x00"
        events.append((tick, 1, body))
    ootx_bits = [0] * 17 + [1] + [1, 0] * 20
    turn = 0
    tick = tick0 + 5000
    while tick < tick0 + 2 * TICKS_PER_S - PERIOD:
        words = [0x01]  # channel 0 marker
        sync = (1 << 27) | (ootx_bits[turn % len(ootx_bits)] << 26) | ((tick & 0xFFFFFF) << 2)
        block = bytes(words) + struct.pack("<I", sync)
        for plane, base in ((0, PERIOD // 3), (1, 2 * PERIOD // 3)):
            for hw in range(4):
                ht = tick + base + 40 * hw + 300 * plane
                block += struct.pack("<I", (hw << 27) | ((ht & 0xFFFFFF) << 3) | 0b010)
        events.append((tick + PERIOD - 1000, 3, b"\x28" + bytes([len(block)]) + block + bytes(62 - len(block))))
        tick += PERIOD
        turn += 1
    events.sort(key=lambda e: e[0])
    for tick, ep, body in events:
        urb += 1
        recs.append(usb_record(body, t=t0 + (tick - tick0) / TICKS_PER_S, urb=urb, ev=b"C", xfer=1, ep=0x80 | ep,
                               dev=DEV, bus=BUS))
    write_pcap(OUT, recs)
    Path(str(OUT) + ".usbdevs").write_text(f"10462 8960 {BUS} {DEV} T2\n")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
