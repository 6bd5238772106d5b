"""Shared fixtures for the solver tests: real device sensor layouts and real station calibrations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.calibration_model import LighthouseCalibration, calibration_from_dict

DATA = Path(__file__).parent / "data"

# Factory calibrations from libsurvive .json companions in ../shared/captures (model form).
LH1_CAL_JSON = {  # lh1_test_cal.rec.gz.json, lighthouse1 (id -142728717)
    "fcalphase": [0.022842, 0.029099], "fcaltilt": [-0.009453, -0.007851],
    "fcalcurve": [0.002314, 0.002054], "fcalgibpha": [1.810547, -1.176758],
    "fcalgibmag": [0.020615, -0.012276], "fcalogeephase": [0.0, 0.0], "fcalogeemag": [0.0, 0.0],
}
LH2_CAL_JSON = {  # lh2_test_cal.rec.gz.json, lighthouse0 (id -623023837)
    "fcalphase": [0.0, -0.007420], "fcaltilt": [-0.047119, 0.045990],
    "fcalcurve": [0.154785, 0.326416], "fcalgibpha": [2.369141, 2.714844],
    "fcalgibmag": [-0.004402, -0.003576], "fcalogeephase": [0.476562, 0.965332],
    "fcalogeemag": [-0.176636, -0.218994],
}
LH2_CAL_JSON_B = {  # lh2_test_cal.rec.gz.json, lighthouse1 (id -1529100124)
    "fcalphase": [0.0, -0.002159], "fcaltilt": [-0.049622, 0.043884],
    "fcalcurve": [-0.067078, 0.295410], "fcalgibpha": [2.535156, 2.654297],
    "fcalgibmag": [-0.003815, -0.002544], "fcalogeephase": [0.762207, 1.591797],
    "fcalogeemag": [-0.209839, -0.188232],
}
LH1_CAL_JSON_B = {  # lh1_test_cal.rec.gz.json, lighthouse0 (id 178605925)
    "fcalphase": [0.058624, 0.062164], "fcaltilt": [0.001343, 0.000079],
    "fcalcurve": [-0.001910, -0.003613], "fcalgibpha": [2.890625, 0.024002],
    "fcalgibmag": [0.004730, -0.004017],
}


def real_calibrations(generation: int) -> list[LighthouseCalibration]:
    if generation == 1:
        return [calibration_from_dict(LH1_CAL_JSON, generation=1), calibration_from_dict(LH1_CAL_JSON_B, generation=1)]
    return [calibration_from_dict(LH2_CAL_JSON, generation=2), calibration_from_dict(LH2_CAL_JSON_B, generation=2)]


def load_layout(name: str) -> tuple[np.ndarray, np.ndarray]:
    d = json.loads((DATA / name).read_text())
    return np.asarray(d["modelPoints"], float), np.asarray(d["modelNormals"], float)


@pytest.fixture(scope="session")
def tracker_layout() -> tuple[np.ndarray, np.ndarray]:
    """(points (22, 3) m, normals (22, 3)) of a VIVE Tracker Pro, device (trackref) frame."""
    return load_layout("vive_tracker_pro_sensors.json")


@pytest.fixture(scope="session")
def knuckles_layout() -> tuple[np.ndarray, np.ndarray]:
    """(points (24, 3) m, normals (24, 3)) of a Knuckles EV3 right controller."""
    return load_layout("knuckles_ev3_right_sensors.json")
