import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from decoder.config import ConfigAssembler, inflate_config, parse_config
from decoder.errors import ConfigError
from decoder.raw0 import Raw0Error, parse_raw0
from decoder.raw1 import SWEEP, SYNC, parse_raw1
from decoder.timecode import TimecodeExtender, extend24


def test_raw0_reproduces_libsurvive_worked_example():
    # read_light_data's documented packet: sensors 5/3, 10/1, 9/2, 5/0, 12/0, end time 6010102
    block = bytes.fromhex("2b514a2860" "c72ee666841ffb310bd901dacadb02e402" "f6b45b")
    assert parse_raw0(block, 0, 6010102) == [
        (12, 5799310, 5959), (5, 5818427, 3972), (9, 6009018, 381), (5, 6009235, 867), (10, 6009325, 421)]


def test_raw0_time_msb_and_reference_wrap():
    block = bytes.fromhex("08" "81" "102030")  # one sensor (1), delta 1, end 0x302010
    [(s, st, ln)] = parse_raw0(block, 0x12, 0x12302000)
    assert (s, ln) == (1, 1) and st == 0x1230200F
    # end time 24 bits just past the reference's 2**24 boundary: stepped back by 2**24
    [(s, st, ln)] = parse_raw0(block, 0x13, 0x12302000)
    assert st == 0x1230200F


def test_raw0_rejects_a_pulse_longer_than_16_bits():
    block = bytes.fromhex("08" "80000001" "102030")  # one VLQ delta of 2**21 ticks
    with pytest.raises(Raw0Error):
        parse_raw0(block, 0, 0x302010)


def test_raw1_channel_sync_and_sweep_words():
    sync = (1 << 27) | (1 << 26) | (0x123456 << 2)
    sweep = (7 << 27) | (0x654321 << 3) | 0b110
    block = bytes([0xA1]) + struct.pack("<II", sync, sweep)
    items = parse_raw1(block)
    assert items == [(SYNC, 10, 0x123456, 1, 1), (SWEEP, 10, 0x654321, 7, 1)]


def test_extend24_and_64_bit_extension():
    assert extend24(0xFFFFF0, 0x01000010) == 0x00FFFFF0
    assert extend24(0x000010, 0x01FFFFF0) == 0x02000010
    ext = TimecodeExtender()
    seq = [0xFFFFFF00, 0x00000100, 0x7FFFFFFF, 0x80000100, 0x00000010]
    assert [ext(t) for t in seq] == [0xFFFFFF00, 2**32 + 0x100, 2**32 + 0x7FFFFFFF, 2**32 + 0x80000100,
                                     2**33 + 0x10]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.lists(st.integers(0, 2**32 - 1), max_size=40), min_size=1, max_size=5))
def test_extend_many_equals_one_value_at_a_time(blocks):
    """Captures extend whole columns, live devices one time at a time: the same numbers."""
    one, many = TimecodeExtender(), TimecodeExtender()
    for blk in blocks:
        assert many.extend_many(np.array(blk, np.int64)).tolist() == [one(t) for t in blk]
        assert many.last == one.last


def _cfg_json():
    return b'{"device_serial_number": "LHR-1", "lighthouse_config": {"modelPoints": [[0,0,0]], ' \
           b'"modelNormals": [[0,0,1]], "channelMap": [4]}, "imu": {"plus_x": [1,0,0], "plus_z": [0,0,1], ' \
           b'"position": [0.01, 0, 0], "acc_bias": [0.1, 0, 0]}}'


def test_config_assembled_from_pieces_with_a_junk_prefix():
    blob = b"\x01\x02" + zlib.compress(_cfg_json())
    a = ConfigAssembler()
    assert a.feed(bytes([0x10, len(blob) >> 8, len(blob) & 0xFF])) is None
    for i in range(0, len(blob), 60):
        chunk = blob[i:i + 60]
        assert a.feed(bytes([0x11, len(chunk)]) + chunk + b"\x00" * 4) is None
    cfg = a.feed(b"\x11\x00")
    assert cfg.serial == "LHR-1" and cfg.channel_map == (4,) and cfg.hw_to_sensor() == {4: 0}
    assert cfg.T_trackref_imu.t.tolist() == [0.01, 0, 0]
    assert cfg.imu.acc_bias_g == (0.1, 0.0, 0.0)


def test_config_that_does_not_inflate_is_a_config_error():
    with pytest.raises(ConfigError):
        inflate_config(b"\x78\x9c" + b"\xff" * 40)
    with pytest.raises(ConfigError):
        parse_config(b"{not json")


def _rf_decoder(model="Vive Tracker MV"):
    from decoder.device_decoder import DeviceDecoder
    from decoder.devices import KNOWN_DEVICES

    seen = []
    dec = DeviceDecoder("WM0", KNOWN_DEVICES[(0x28DE, 0x2101)], on_warning=seen.append)
    dec._set_config(parse_config(
        b'{"device_serial_number": "LHR-W", "model_number": "' + model.encode() + b'", "lighthouse_config": '
        b'{"modelPoints": [[0,0,0],[0,0,1]], "modelNormals": [[0,0,1],[0,0,1]], "channelMap": [1, 0]}}'))
    return dec, seen


def _rf_frame(payload: bytes, time16: int = 0xABCD):
    from decoder.frames import Direction, RawFrame, TransferType

    pkt = bytes([time16 >> 8, len(payload) + 1, time16 & 0xFF]) + payload
    return RawFrame("1:1", 1, Direction.IN, TransferType.INTERRUPT, 0.0, b"\x23" + pkt + bytes(29 - len(pkt)))


def test_watchman_v1_imu_event_and_battery():
    dec, seen = _rf_decoder()
    imu = struct.pack("<Bhhhhhh", 0x34, 1, 2, 3, 4, 5, 6)
    evs = dec.feed(_rf_frame(bytes([0xE1, 0x85, 0xE8]) + imu))  # battery 0x85 (charging? no: 5/127), then IMU
    kinds = [e.kind for e in evs]
    assert kinds == ["battery", "imu"] and not seen
    assert evs[0].percent == int(5 / 127 * 100) and evs[0].charging is True
    assert evs[1].raw == (1, 2, 3, 4, 5, 6) and evs[1].timecode == 0xABCD3400


def test_watchman_v2_imu_input_and_raw1_light():
    dec, seen = _rf_decoder()
    dec._switch_mode(1, host=True)
    imu = struct.pack("<Bhhhhhh", 0x00, 0, 0, 4096, 0, 0, 0)
    sweep = (0 << 27) | (0x000100 << 3) | 0b010
    payload = bytes([0xB0]) + imu + bytes([0x21, 0x05]) + bytes([0x21]) + struct.pack("<I", sweep)
    evs = dec.feed(_rf_frame(payload, time16=0x0001))
    assert [e.kind for e in evs] == ["imu", "button", "button", "input", "sweep"], seen
    sw = evs[-1]
    assert (sw.channel, sw.hw_sensor, sw.sensor) == (2, 0, 1)
    # RF wand bits 0 (trigger) and 2 (trackpad press) -> libsurvive ids 0 and 1
    assert {(e.button, e.action) for e in evs if e.kind == "button"} == {(0, "down"), (1, "down")}


def test_watchman_unknown_status_event_is_a_typed_warning_not_an_exception():
    dec, seen = _rf_decoder()
    evs = dec.feed(_rf_frame(bytes([0xE6, 0x00, 0x00])))
    assert evs == [] and len(seen) == 1 and "status event" in str(seen[0])


def test_hmd_mainboard_reports_decode_without_a_configuration():
    from decoder.device_decoder import DeviceDecoder
    from decoder.devices import KNOWN_DEVICES
    from decoder.frames import Direction, RawFrame, TransferType

    seen = []
    dec = DeviceDecoder("HMD_MB", KNOWN_DEVICES[(0x0BB4, 0x2C87)], on_warning=seen.append)
    report = bytearray(64)
    report[3] = 1  # lens
    report[4:6] = (1234).to_bytes(2, "little")
    report[8] = 2  # button
    report[14:16] = (95).to_bytes(2, "little")
    report[16:18] = (40000).to_bytes(2, "little")
    [ev] = dec.feed(RawFrame("1:2", 1, Direction.IN, TransferType.INTERRUPT, 3.5, bytes(report)))
    assert ev.kind == "headset" and not seen
    assert (ev.lens, ev.lens_separation, ev.button, ev.proximity, ev.ipd, ev.host_time_s) == (1, 1234, 2, 95, 40000, 3.5)
    assert dec.feed(RawFrame("1:2", 1, Direction.IN, TransferType.INTERRUPT, 3.6, bytes(10))) == []
    assert len(seen) == 1
