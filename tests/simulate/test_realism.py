"""Simulated captures look like the real ones in ../shared/captures: IMU and sync rates, hits per
sweep and LH1 pulse lengths, from the decoded events (the counts ``info`` reports, per second
and per sweep; ``survive_py.simulate.stats``)."""

from __future__ import annotations

import pytest

from survive_py.simulate.stats import capture_stats

from sim_helpers import SCENES


@pytest.fixture(scope="module")
def real(shared_dir):
    return {"lh1_rf": capture_stats(shared_dir / "wireless-tracker.pcap.gz", max_seconds=6),
            "lh2_rf": capture_stats(shared_dir / "tracker-cal-attempt.pcap.gz", max_seconds=6),
            "lh2_wired": capture_stats(shared_dir / "tracker-gen2-wired-buttons.pcap.gz")}


@pytest.fixture(scope="module")
def sim():
    return {"lh1_rf": capture_stats(SCENES / "lh1-rf.pcap.gz"), "lh1_wired": capture_stats(SCENES / "lh1-static.pcap.gz"),
            "lh2_wired": capture_stats(SCENES / "lh2-static.pcap.gz")}


def test_imu_rate(real, sim):
    for k in ("lh1_rf", "lh2_wired"):
        assert abs(sim[k]["imu_hz"] - real[k]["imu_hz"]) < 2.0
    assert abs(sim["lh1_wired"]["imu_hz"] - 250.0) < 0.5


def test_sync_rates(real, sim):
    assert abs(sim["lh1_rf"]["syncs_hz"] - real["lh1_rf"]["syncs_hz"]) / real["lh1_rf"]["syncs_hz"] < 0.15
    real_lh2 = list(real["lh2_rf"]["syncs_hz"].values())
    for hz in sim["lh2_wired"]["syncs_hz"].values():
        assert min(real_lh2) - 3 < hz < max(real_lh2) + 3


def test_hits_per_sweep(real, sim):
    r, s = real["lh1_rf"]["hits_per_sweep"], sim["lh1_rf"]["hits_per_sweep"]
    assert abs(s["median"] - r["median"]) <= 2
    lo = min(real["lh2_rf"]["hits_per_sweep"]["p10"], real["lh2_wired"]["hits_per_sweep"]["p10"])
    hi = max(real["lh2_rf"]["hits_per_sweep"]["p90"], real["lh2_wired"]["hits_per_sweep"]["p90"])
    assert lo <= sim["lh2_wired"]["hits_per_sweep"]["median"] <= hi


def test_lh1_pulse_lengths(real, sim):
    r, s = real["lh1_rf"]["sweep_pulse_ticks"], sim["lh1_rf"]["sweep_pulse_ticks"]
    assert abs(s["median"] - r["median"]) / r["median"] < 0.25
    assert r["p10"] * 0.6 < s["p10"] and s["p90"] < r["p90"] * 1.4
    rs, ss = real["lh1_rf"]["sync_pulse_excess_ticks"], sim["lh1_rf"]["sync_pulse_excess_ticks"]
    assert rs["p10"] - 100 < ss["median"] < rs["p90"] + 100
