"""Faults are produced on demand and marked in the truth."""

from __future__ import annotations

import numpy as np
import pytest

from survive_py.simulate.faults import FLAG_REFLECTION, FLAG_SPURIOUS, FLAG_USB_DROPPED

from sim_helpers import decode, run_scene, truth_hits


@pytest.fixture(scope="module")
def reflections(tmp_path_factory):
    out = tmp_path_factory.mktemp("f") / "refl.pcap.gz"
    run_scene("lh2-reflections", out)
    return out, decode(out), truth_hits(out)


@pytest.fixture(scope="module")
def faults(tmp_path_factory):
    out = tmp_path_factory.mktemp("f") / "faults.pcap.gz"
    run_scene("lh2-faults", out)
    return out, decode(out), truth_hits(out)


def _t(doc, H):
    return (H["tick"] - doc["clock"]["tick0"]) / 48e6


def test_reflections_spurious_and_drops_are_flagged(reflections):
    out, ev, (doc, H) = reflections
    sweep = H["kind"] == 0
    f = H["flags"].astype(int)
    refl = sweep & (f & FLAG_REFLECTION > 0)
    assert refl.sum() > 100
    assert (sweep & (f & FLAG_SPURIOUS > 0)).sum() > 30
    dropped = f & FLAG_USB_DROPPED > 0
    assert dropped.sum() > 10
    # a reflection is seen at another angle than the direct hit of the same sensor, plane and turn
    direct = {(int(H["station"][i]), int(H["axis"][i]), int(H["sensor"][i]), int(H["tick"][i]) // 500_000): H["angle_model_rad"][i]
              for i in np.flatnonzero(sweep & (f == 0))}
    diffs = [abs(H["angle_model_rad"][i] - direct[k]) for i in np.flatnonzero(refl)
             if (k := (int(H["station"][i]), int(H["axis"][i]), int(H["sensor"][i]), int(H["tick"][i]) // 500_000)) in direct]
    assert diffs and np.median(diffs) > 0.05
    # dropped hits never reach the decoder; reflected ones do
    got = {(a.sensor, a.timecode) for a in ev["sweep"]}
    assert not any((int(H["sensor"][i]), int(H["tick"][i])) in got for i in np.flatnonzero(dropped & sweep))
    assert sum((int(H["sensor"][i]), int(H["tick"][i])) in got for i in np.flatnonzero(refl & ~dropped)) == (refl & ~dropped).sum()


def test_occlusion_interval_has_no_light_of_that_station(reflections):
    out, ev, (doc, H) = reflections
    t = _t(doc, H)
    occ = [f for f in doc["faults"] if f["kind"] == "occlusion"][0]
    real = (H["flags"].astype(int) & FLAG_SPURIOUS) == 0
    inside = real & (H["station"] == 1) & (t > occ["start_s"]) & (t < occ["end_s"])
    assert inside.sum() == 0
    before = real & (H["station"] == 1) & (t > occ["start_s"] - 0.6) & (t < occ["start_s"])
    assert before.sum() > 100


def test_tracking_loss_bootstrap_and_move(faults):
    out, ev, (doc, H) = faults
    t = _t(doc, H)
    loss = [f for f in doc["faults"] if f["kind"] == "tracking_loss"][0]
    hits = H["kind"] == 0  # (a sync word may carry the time of a turn that began during the loss)
    assert (hits & (t > loss["start_s"]) & (t < loss["end_s"])).sum() == 0
    assert ((t > loss["end_s"]) & (t < loss["end_s"] + 0.2)).sum() > 50  # regained
    boot = [f for f in doc["faults"] if f["kind"] == "station_bootstrap"][0]
    st1 = H["station"] == boot["station"]
    assert t[st1].min() >= boot["at_s"]
    # the moved station's pose history is in the truth and its hits change angle
    s0 = [s for s in doc["stations"] if s["index"] == 0][0]
    assert len(s0["pose_history"]) == 2
    seen = (H["kind"] == 0) & (H["station"] == 0) & (H["axis"] == 0) & (H["flags"] == 0)
    sensor = np.bincount(H["sensor"][seen].astype(int)).argmax()
    k = seen & (H["sensor"] == sensor)
    a_before = H["angle_model_rad"][k & (t < 2.9)]
    a_after = H["angle_model_rad"][k & (t > 3.4) & (t < 4.1)]
    assert abs(np.median(a_after) - np.median(a_before)) > 3e-3
    assert np.ptp(a_before) < 1e-9 and np.ptp(a_after) < 1e-9  # model angles: device and station at rest
