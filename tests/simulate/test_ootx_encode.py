"""OOTX payloads and bit streams decode, through the project's decoder, to exactly the fields sent."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decoder.ootx import OotxDecoder, parse_calibration
from solver.calibration_model import LighthouseCalibration
from survive_py.simulate.ootx_encode import OotxStream, f16, frame_bits, ootx_fields, payload
from survive_py.simulate.scene import draw_calibration


@pytest.mark.parametrize("gen", [1, 2])
def test_payload_fields_exact(gen):
    rng = np.random.default_rng(gen)
    cal = draw_calibration(gen, rng)
    f = ootx_fields(gen, cal, ident=0xDEADBEEF, fw_version=0x238, hw_version=9, mode=2 if gen == 1 else 11,
                    accel_dir=(1, 127, -3), nonce=0x1234)
    p = payload(f)
    assert len(p) == (33 if gen == 1 else 43)
    c = parse_calibration(p, gen)
    assert (c.id, c.fw_version, c.protocol, c.mode, c.hw_version, c.accel_dir) == \
        (0xDEADBEEF, 0x238, 6 if gen == 1 else 15, f.mode, 9, (1, 127, -3))
    assert c.phase == f.phase and c.tilt == f.ootx_tilt and c.curve == f.curve
    assert c.gibphase == f.gibphase and c.gibmag == f.gibmag
    assert c.ogeephase == f.ogeephase and c.ogeemag == f.ogeemag
    if gen == 2:
        assert c.nonce == 0x1234
    # the physics uses exactly what the station broadcasts (model form, LH1 tan of the tilt)
    eff = f.model_calibration()
    assert tuple(eff.tilt) == tuple(c.tilt_model)
    # binary16 quantisation moved the drawn values by at most half a unit in the last place
    for name in ("phase", "curve", "gibphase", "gibmag"):
        for a, b in zip(getattr(cal, name), getattr(eff, name)):
            assert abs(a - b) <= abs(a) * 2**-11 + 2**-25


def test_lh1_tilt_is_stored_as_an_angle():
    cal = LighthouseCalibration(tilt=[math.tan(0.01), math.tan(-0.02)])
    f = ootx_fields(1, cal, ident=1, fw_version=1, hw_version=1, mode=0, accel_dir=(0, 0, 0))
    assert f.ootx_tilt == (f16(0.01), f16(-0.02))


@pytest.mark.parametrize("gen,lead", [(1, 0), (1, 37), (2, 11)])
def test_stream_decodes_to_the_payload(gen, lead):
    cal = draw_calibration(gen, np.random.default_rng(3))
    f = ootx_fields(gen, cal, ident=42, fw_version=3, hw_version=7, mode=1, accel_dir=(0, 127, 0))
    s = OotxStream(payload(f), lead)
    dec = OotxDecoder(gen)
    got = [c for k in range(lead + 2 * len(s)) if (c := dec.push(s.bit(k))) is not None]
    assert len(got) == 2 and got[0] == got[1]
    assert got[0].id == 42 and dec.crc_failures == 0
    # the frame has a 1 after every 16 data bits and starts with 17 zeros and a one
    bits = frame_bits(payload(f))
    assert list(bits[:18]) == [0] * 17 + [1]
    assert all(bits[18 + 16 + 17 * k] == 1 for k in range((len(bits) - 18) // 17))
