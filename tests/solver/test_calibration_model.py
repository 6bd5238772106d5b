import numpy as np
import pytest

from solver.calibration_model import CAL_FIELDS, LighthouseCalibration, calibration_from_dict


def test_zero_is_all_zero_and_read_only():
    z = LighthouseCalibration.zero()
    assert z.is_zero()
    for name in CAL_FIELDS:
        assert getattr(z, name).shape == (2,)
    with pytest.raises(ValueError):
        z.phase[0] = 1.0


def test_from_plain_dict_model_form_round_trips():
    d = {"phase": [0.1, 0.2], "tilt": [0.01, -0.02], "curve": [0.3, 0.4], "gibphase": [1.0, 2.0],
         "gibmag": [0.005, -0.004], "ogeephase": [0.5, 0.6], "ogeemag": [-0.1, 0.2]}
    cal = calibration_from_dict(d, generation=2)
    assert cal.to_dict() == d
    assert calibration_from_dict(cal.to_dict(), generation=2) == cal


def test_lh1_ootx_tilt_becomes_tan_form_lh2_stays():
    d = {"phase": [0, 0], "tilt": [-0.00945281982421875, 0.3], "curve": [0, 0], "gibphase": [0, 0],
         "gibmag": [0, 0]}
    lh1 = calibration_from_dict(d, generation=1, tilt_form="ootx")
    np.testing.assert_allclose(lh1.tilt, np.tan([-0.00945281982421875, 0.3]), rtol=0, atol=1e-15)
    lh2 = calibration_from_dict(d, generation=2, tilt_form="ootx")
    np.testing.assert_array_equal(lh2.tilt, [-0.00945281982421875, 0.3])
    # LH1 frames carry no ogee: missing ogee defaults to zero
    np.testing.assert_array_equal(lh1.ogeemag, [0.0, 0.0])


def test_libsurvive_json_spellings_accepted():
    d = {"fcalphase": ["0.022842", "0.029099"], "fcaltilt": ["-0.009453", "-0.007851"],
         "fcalcurve": ["0.002314", "0.002054"], "fcalgibpha": ["1.810547", "-1.176758"],
         "fcalgibmag": ["0.020615", "-0.012276"], "fcalogeephase": ["0", "0"], "fcalogeemag": ["0", "0"]}
    cal = calibration_from_dict(d, generation=1)
    assert cal.gibphase[1] == pytest.approx(-1.176758)
    assert cal.tilt[0] == pytest.approx(-0.009453)


@pytest.mark.parametrize("bad", [
    {"phase": [0, 0]},  # missing fields
    {"phase": [0, 0, 0], "tilt": [0, 0], "curve": [0, 0], "gibphase": [0, 0], "gibmag": [0, 0]},
    {"phase": [np.nan, 0], "tilt": [0, 0], "curve": [0, 0], "gibphase": [0, 0], "gibmag": [0, 0]},
])
def test_bad_dicts_raise_value_error(bad):
    with pytest.raises(ValueError):
        calibration_from_dict(bad, generation=1)


def test_bad_generation_raises():
    with pytest.raises(ValueError):
        calibration_from_dict(LighthouseCalibration.zero().to_dict(), generation=3)
