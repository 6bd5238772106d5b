"""OOTX: frame assembly on hand-made bit streams, payload parsing, and the calibrations decoded from
the real captures against libsurvive's .json companions."""

from __future__ import annotations

import math
import struct
import zlib

import pytest

from decoder.ootx import (
    BaseStationCalibration,
    OotxDecoder,
    OotxFramer,
    half_to_float,
    parse_calibration,
)
from survive_py.simulate.ootx_encode import frame_bits


def _bits(payload: bytes, **kw) -> list[int]:
    """The broadcast bits of one frame (the simulator's encoder) as a list."""
    return frame_bits(payload, **kw).tolist()


def _h(x: float) -> bytes:
    return struct.pack("<e", x)


def v6_payload(*, ident=0x0AA55A5A, fw=(37 << 6) | 6, phase=(0.0586, 0.0622), tilt=(0.00134, -0.0079),
               unlock=3, hw=9, curve=(-0.0019, 0.0036), accel=(0, 127, -4), gibphase=(2.89, 0.024),
               gibmag=(0.0047, -0.004), mode=1, faults=0) -> bytes:
    p = struct.pack("<HI", fw, ident) + _h(phase[0]) + _h(phase[1]) + _h(tilt[0]) + _h(tilt[1])
    p += bytes([unlock, hw]) + _h(curve[0]) + _h(curve[1]) + struct.pack("<bbb", *accel)
    p += _h(gibphase[0]) + _h(gibphase[1]) + _h(gibmag[0]) + _h(gibmag[1]) + bytes([mode, faults])
    assert len(p) == 33
    return p


def v15_payload(*, ident=0xDAE2E623, channel=10, ogeephase=(0.4766, 0.9653), ogeemag=(-0.1766, -0.219),
                nonce=0xBEEF) -> bytes:
    p = bytearray(v6_payload(ident=ident, fw=(1 << 6) | 15, tilt=(-0.0471, 0.046), mode=0x80 | channel))
    p += _h(ogeephase[0]) + _h(ogeephase[1]) + _h(ogeemag[0]) + _h(ogeemag[1]) + struct.pack("<H", nonce)
    assert len(p) == 43
    return bytes(p)


def feed(framer: OotxFramer, bits) -> list:
    out = []
    for b in bits:
        f = framer.push(b)
        if f is not None:
            out.append(f)
    return out


def data_bit_positions(bits: list[int]) -> list[int]:
    """Indices of the data bits (not preamble, not sync bits) of a stream from ``_bits``."""
    start = next(i for i in range(len(bits)) if bits[i:i + 18] == [0] * 17 + [1]) + 18
    pos, n = [], 0
    for i in range(start, len(bits)):
        n += 1
        if n == 17:
            n = 0
            continue
        pos.append(i)
    return pos


# ------------------------------------------------------------------ framing
def test_clean_v6_frame_decodes_to_every_field():
    payload = v6_payload()
    dec = OotxDecoder(gen=1)
    cals = [c for c in map(dec.push, _bits(payload, lead_in=5)) if c is not None]
    assert len(cals) == 1 and dec.crc_failures == 0 and dec.framer.frames == 1
    c = cals[0]
    assert (c.gen, c.id, c.fw_version, c.protocol) == (1, 0x0AA55A5A, 37, 6)
    assert c.phase == tuple(half_to_float(struct.unpack("<H", _h(x))[0]) for x in (0.0586, 0.0622))
    assert c.phase == tuple(struct.unpack("<e", _h(x))[0] for x in (0.0586, 0.0622))
    assert c.tilt == tuple(struct.unpack("<e", _h(x))[0] for x in (0.00134, -0.0079))
    assert c.tilt_model == (math.tan(c.tilt[0]), math.tan(c.tilt[1]))
    assert (c.unlock_count, c.hw_version, c.accel_dir, c.mode, c.faults) == (3, 9, (0, 127, -4), 1, 0)
    assert c.ogeephase == (0.0, 0.0) and c.ogeemag == (0.0, 0.0)
    j = c.to_json_dict()
    assert list(j) == ["phase", "tilt", "curve", "gibphase", "gibmag", "ogeephase", "ogeemag"]
    assert j["tilt"] == [math.tan(c.tilt[0]), math.tan(c.tilt[1])]


def test_clean_v15_frame_channel_and_ogee():
    dec = OotxDecoder(gen=2)
    cals = [c for c in map(dec.push, _bits(v15_payload())) if c is not None]
    assert len(cals) == 1
    c = cals[0]
    assert (c.gen, c.id, c.protocol, c.mode, c.channel, c.nonce) == (2, 0xDAE2E623, 15, 10, 10, 0xBEEF)
    assert c.ogeephase == tuple(struct.unpack("<e", _h(x))[0] for x in (0.4766, 0.9653))
    assert c.ogeemag == tuple(struct.unpack("<e", _h(x))[0] for x in (-0.1766, -0.219))
    assert c.tilt_model == c.tilt  # LH2 keeps the raw tilt
    assert isinstance(c, BaseStationCalibration)


def test_payload_parsing_lengths_and_generation_guess():
    assert parse_calibration(v15_payload()).gen == 2
    assert parse_calibration(v6_payload()).gen == 1
    with pytest.raises(ValueError):
        parse_calibration(v6_payload()[:32], gen=1)
    with pytest.raises(ValueError):
        parse_calibration(v6_payload(), gen=2)  # 33 bytes are too few for v15


def test_bit_error_in_payload_is_a_counted_crc_failure_and_the_next_frame_decodes():
    payload = v6_payload()
    bits = _bits(payload)
    bad = list(bits)
    k = data_bit_positions(bad)[16 + 40]  # a payload bit (after the 16 length bits)
    bad[k] ^= 1
    fr = OotxFramer()
    frames = feed(fr, bad + bits)
    assert [f.crc_ok for f in frames] == [False, True]
    assert fr.crc_failures == 1 and frames[1].payload == payload
    assert frames[0].crc_received == zlib.crc32(payload) and frames[0].crc_computed != frames[0].crc_received


def test_bad_crc_field_is_counted_not_fatal():
    dec = OotxDecoder(gen=1)
    out = [dec.push(b) for b in _bits(v6_payload(), crc=0x12345678)]
    assert all(c is None for c in out) and dec.crc_failures == 1 and dec.calibration is None


def test_zero_sync_bit_aborts_the_frame():
    bits = _bits(v6_payload())
    start = next(i for i in range(len(bits)) if bits[i:i + 18] == [0] * 17 + [1]) + 18
    bad = list(bits)
    assert bad[start + 16 * 3 + 2] == 1  # the third sync bit
    bad[start + 16 * 3 + 2] = 0
    fr = OotxFramer()
    frames = feed(fr, bad + bits)
    assert fr.bad_sync_bits == 1 and len(frames) == 1 and frames[0].crc_ok


def test_missing_sync_shifts_the_stream_and_is_survived():
    """A lost LH1 sync removes one bit: that frame is lost (sync-bit error or CRC), the next is good."""
    payload = v6_payload()
    bits = _bits(payload)
    dropped = list(bits)
    del dropped[data_bit_positions(bits)[100]]
    dec = OotxDecoder(gen=1)
    cals = [c for c in map(dec.push, dropped + bits) if c is not None]
    assert len(cals) == 1 and cals[0].id == 0x0AA55A5A
    assert dec.framer.bad_sync_bits + dec.framer.crc_failures >= 1


def test_preamble_inside_a_frame_restarts_it():
    a = _bits(v6_payload(ident=1))
    b = _bits(v6_payload(ident=2))
    cut = a[:150]  # a frame broken off in its payload, then a new one starts
    dec = OotxDecoder(gen=1)
    cals = [c for c in map(dec.push, cut + b) if c is not None]
    assert [c.id for c in cals] == [2]
    assert dec.framer.preambles == 2 and dec.crc_failures == 0


def test_lh2_unknown_bits_filled_from_the_previous_frame():
    payload = v15_payload()
    bits = _bits(payload)
    holes = list(bits)
    pos = data_bit_positions(bits)
    for i in pos[20:400:37]:
        holes[i] = -1
    # without an earlier frame the holes are unknown: most likely a CRC failure, never an exception
    dec0 = OotxDecoder(gen=2)
    for b in holes:
        dec0.push(b)
    assert dec0.framer.guessed_bits == len(pos[20:400:37])
    # after one clean copy the same holes are filled with that copy's bits
    dec = OotxDecoder(gen=2)
    cals = [c for c in map(dec.push, bits + holes) if c is not None]
    assert len(cals) == 2 and cals[1].id == 0xDAE2E623 and dec.crc_failures == 0


def test_lh2_unknown_sync_bit_and_unknown_preamble_end_are_accepted():
    bits = _bits(v15_payload())
    start = next(i for i in range(len(bits)) if bits[i:i + 18] == [0] * 17 + [1])
    b = list(bits)
    b[start + 17] = -1            # the preamble's closing 1 was missed
    b[start + 18 + 16] = -1       # the first sync bit was missed
    fr = OotxFramer()
    frames = feed(fr, b)
    assert len(frames) == 1 and frames[0].crc_ok and fr.unknown_bits == 2


def test_garbage_never_raises():
    import random
    rng = random.Random(7)
    fr = OotxFramer()
    for _ in range(20000):
        fr.push(rng.choice((0, 1, -1, 1, 1)))
    # a frame announcing 65535 bytes runs past the buffer: dropped and counted
    huge = [0] * 17 + [1] + [1] * 16 + [1]
    feed(fr, huge)
    assert fr.overflows >= 1


# ------------------------------------------------------------------ real captures vs .json
OOTX_CASES = [
    # (recording holding the raw light, .json companion, generation)
    ("lh1_test_cal.rec.gz", "lh1_test_cal.rec.gz.json", 1),
    ("oracle/vive_cal.libsurvive.rec.gz", "vive_cal.pcap.gz.json", 1),
    ("oracle/wireless-tracker.libsurvive.rec.gz", "wireless-tracker.pcap.gz.json", 1),
    ("lh2_test_cal.rec.gz", "lh2_test_cal.rec.gz.json", 2),
    ("oracle/lh2_test_cal.libsurvive.rec.gz", "lh2_test_cal.pcap.gz.json", 2),
    ("tracker-cal-attempt.rec.gz", "tracker-cal-attempt.rec.gz.json", 2),
    ("tracker-cal-attempt.rec.gz", "tracker-cal-attempt.pcap.gz.json", 2),
    ("haagh-tracking.rec.gz", "haagh-tracking.rec.gz.json", 2),
]
# libsurvive itself never completes channel 2's frame in this recording (its log says "Got OOTX
# packet 8" only): the .json block for it comes from an earlier session.  No device sees a whole
# frame of it (KN1 stops seeing channel 2 about 10 bits before the frame ends), but the bits
# before the preamble are the previous repetition's tail: merged with the frame, they decode it.
ONLY_MERGED = {("haagh-tracking.rec.gz.json", 3651042988)}


@pytest.mark.parametrize("rec,js,gen", OOTX_CASES, ids=[c[1] for c in OOTX_CASES])
def test_ootx_matches_libsurvive_json(light_tools, rec, js, gen):
    d = light_tools.decode(rec)
    blocks = light_tools.read_json(light_tools.path(js))
    assert blocks, "the .json lists lighthouses"
    ours = {}
    for dec in d.decoders.values():
        for st in dec.stations.values():
            if st["id"] is not None:
                ours.setdefault(st["id"], st)
    checked = 0
    for name, b in blocks.items():
        ident = int(b["id"]) & 0xFFFFFFFF
        assert ident in ours, f"{name} id {ident} not decoded"
        only_merged = (js, ident) in ONLY_MERGED
        if only_merged:
            decs = _station_decoders(d, ident)
            assert len(decs) >= 2 and all(o.framer.merged_frames >= 1 for o in decs)
            # two devices, two bit streams, one payload
            assert len({o.calibration for o in decs}) == 1
        st = ours[ident]
        assert st["gen"] == gen
        assert st["mode"] == int(b["mode"])
        for jf, of in light_tools.JSON_FIELDS.items():
            for axis in (0, 1):
                v = st["calibration"][of][axis]
                assert light_tools.equal_to_printed_precision(v, b[jf][axis]), (name, jf, axis, v, b[jf][axis])
        # (the accelerometer direction is read live by the station: the earlier session's .json
        # block of the ONLY_MERGED station says [2, 127, -3], this recording's broadcast [1, 127, -3])
        if "accel" in b and any(float(x) for x in b["accel"]) and not only_merged:
            assert st["accel_dir"] == [int(float(x)) for x in b["accel"]]
        checked += 1
    assert checked >= 1
    # every OotxEvent carries a calibration that passed its CRC and is one of the .json's stations
    assert d.ootx and all(e.gen == gen for e in d.ootx)
    assert {e.calibration.id for e in d.ootx} <= {int(b["id"]) & 0xFFFFFFFF for b in blocks.values()}


def _station_decoders(d, ident):
    """The OOTX decoders (of every device) that decoded station ``ident``."""
    out = []
    for dec in d.decoders.values():
        chans = dec.lh2.channels.values() if dec.lh2 is not None else []
        out += [c.ootx for c in chans if c.ootx.calibration is not None and c.ootx.calibration.id == ident]
        if dec.lh1 is not None:
            out += [o for o in dec.lh1.ootx.values() if o.calibration is not None and o.calibration.id == ident]
    return out


def test_push_many_in_any_chunking_gives_the_frames_of_bit_by_bit_pushes():
    import numpy as np

    good, bad = v6_payload(), _bits(v6_payload(), crc=0x12345678)
    stream = [1, 1, -1] + _bits(good) + bad + [-1, 0, 1] + _bits(good, lead_in=3)
    one = OotxFramer()
    ref = [(i, f) for i, b in enumerate(stream) if (f := one.push(b)) is not None]
    assert [f.crc_ok for _, f in ref] == [True, False, True]
    for step in (1, 7, 64, len(stream)):
        fr = OotxFramer()
        got = []
        for a in range(0, len(stream), step):
            got += [(a + i, f) for i, f in fr.push_many(np.array(stream[a:a + step]))]
        assert got == ref and fr.crc_failures == one.crc_failures == 1
        assert (fr.bits, fr.unknown_bits, fr.preambles, fr.frames) == (one.bits, one.unknown_bits, one.preambles, 3)
    # repeat counts: a bit given count k is the bit pushed k times
    fr = OotxFramer()
    runs = [(b, 1) for b in stream]
    assert [f for _, f in fr.push_many(np.array([b for b, _ in runs]), np.array([c for _, c in runs]))] == \
        [f for _, f in ref]
