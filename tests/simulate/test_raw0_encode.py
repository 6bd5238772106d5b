"""The raw0 light block encoder is the exact inverse of the decoder's parser."""

from __future__ import annotations

import numpy as np
import pytest

from decoder.raw0 import parse_raw0
from survive_py.simulate.raw0_encode import Raw0EncodeError, block_size, encodable, encode_raw0, vlq


def test_vlq_stop_bit_on_the_low_byte():
    assert vlq(0) == b"\x80"
    assert vlq(127) == b"\xff"
    assert vlq(128) == b"\x80\x01"  # the protocol reference's vector: 80 01 = 128
    assert vlq(300) == bytes([0x80 | (300 & 0x7F), 300 >> 7])


def test_known_block_layout():
    # one pulse: sensor 3 from 1000 to 1429 -> sensor byte, one delta (429), end time
    blk = encode_raw0([(3, 0x1234_0000 + 1000, 429)])
    assert blk[0] == 3 << 3
    assert blk[1:3] == vlq(429)
    assert blk[3:] == (0x34_0000 + 1429).to_bytes(3, "little")


def test_round_trip_random_blocks():
    rng = np.random.default_rng(7)
    n_ok = 0
    for _ in range(3000):
        n = int(rng.integers(1, 9))
        base = int(rng.integers(1 << 25, (1 << 32) - (1 << 25)))
        mode = int(rng.integers(0, 3))
        pulses = []
        for _ in range(n):
            if mode == 0:  # sweep hits spread over a few thousand ticks
                st, ln = base + int(rng.integers(0, 20000)), int(rng.integers(1, 700))
            elif mode == 1:  # overlapping sync flashes
                st, ln = base + int(rng.integers(0, 300)), int(rng.integers(2500, 7000))
            else:  # ties and tiny pulses
                st, ln = base + int(rng.integers(0, 3)), int(rng.integers(1, 5))
            pulses.append((int(rng.integers(0, 24)), st, ln))
        if not encodable(pulses):
            with pytest.raises(Raw0EncodeError):
                encode_raw0(pulses)
            continue
        blk = encode_raw0(pulses)
        assert len(blk) == block_size(pulses)
        end = max(s + ln for _, s, ln in pulses)
        ref = end + int(rng.integers(-(1 << 22), 1 << 22))  # the last IMU time, within 2^23
        got = parse_raw0(blk, (end >> 24) & 0xFF, ref)
        assert sorted(got) == sorted((s, st & 0xFFFFFFFF, ln) for s, st, ln in pulses)
        n_ok += 1
    assert n_ok > 2000


def test_limits():
    assert not encodable([(1, 0, 10)] * 9)  # 18 edges > 16
    assert not encodable([(1, 0, 70000)])  # 16-bit lengths
    # a long pulse around four short ones has 8 edges between its end and start: 3 bits hold 7
    inside = [(1 + i, 100 + 1000 * i, 10) for i in range(4)]
    assert not encodable([(0, 0, 10000)] + inside)
    assert encodable([(0, 0, 10000)] + inside[:3])  # 6 edges between: fits


def test_pulse_across_the_32_bit_wrap():
    end = 0xFFFF_DFD9  # ends 0.2 ms before the wrap ...
    blk = encode_raw0([(9, end - 2859, 2859)])
    ref = 0xFFFE_AB00  # ... the last IMU sample was before it; the packet (MSB 0x00) after it
    got = parse_raw0(blk, 0x00, ref)
    assert got == [(9, end - 2859, 2859)]
