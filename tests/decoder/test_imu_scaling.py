"""IMU counts to g and rad/s reproduce libsurvive's calibrated ``I`` lines of the same samples."""

import pytest

from survive_py.sources.rec import RecordingReader
from tests.conftest import shared_capture


def test_scaled_imu_equals_libsurvive_calibrated_lines():
    rec = shared_capture("lh1_test_cal.rec.gz")
    import gzip

    calibrated = {}
    with gzip.open(rec, "rt", errors="replace") as f:
        for n, line in enumerate(f):
            p = line.split()
            if len(p) > 10 and p[2] == "I":
                calibrated[(p[1], int(p[4]))] = [float(x) for x in p[5:11]]
            if n > 40000:
                break
    ours = {}
    for e in RecordingReader(rec):
        if e.kind == "imu" and (e.device, e.timecode & 0xFFFFFFFF) in calibrated:
            ours[(e.device, e.timecode & 0xFFFFFFFF)] = list(e.accel_g) + list(e.gyro_rad_s)
        if len(ours) >= 2000:
            break
    assert len(ours) >= 1000 and {d for d, _ in ours} == {"HMD", "T20"}
    for k, v in ours.items():
        assert v[:3] == pytest.approx(calibrated[k][:3], abs=2e-6)  # g
        assert v[3:] == pytest.approx(calibrated[k][3:], rel=2e-3, abs=2e-5)  # rad/s


@pytest.mark.parametrize("name", ["index-yank-up-down.rec.gz", "index-lhv1.pcap.gz"])
def test_index_hmd_without_a_mode_report_reads_one_g_at_rest(name):
    """The Index HMD ("Utah MP") of these captures never reports its IMU range modes; with the generic
    default (8 g, 2000 deg/s) its accelerometer read 2 g at rest.  Its own modes (1/1, as libsurvive
    recorded for the same model in haagh-tracking) give 1 g."""
    import numpy as np

    from survive_py.pipeline import open_capture

    cap = open_capture(shared_capture(name), light=False)
    acc = [c.cols["accel_g"] for cols, _ in cap.batches() for c in cols if c.kind == "imu" and c.device == "T20"]
    a = np.linalg.norm(np.concatenate(acc), axis=1)
    assert len(a) > 1000
    assert abs(np.median(a) - 1.0) < 0.02, np.median(a)
