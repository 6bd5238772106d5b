"""solver.still_span: a light-found stop's part at rest by the accelerometer, and its mean reading."""

import numpy as np
import pytest

from solver.still_span import still_span

PERIOD = 192_000  # 250 Hz, 48 MHz ticks
UP = np.array([0.0, 0.8, 0.6])  # g, device frame


def _stop(rng, noise_g=2e-3, lead_s=0.3, tail_s=0.2, rest_s=2.0):
    """A stop's readings: ringing as the device arrives, rest, then the next move's acceleration."""
    n_lead, n_rest, n_tail = (int(round(x * 250)) for x in (lead_s, rest_s, tail_s))
    t = np.arange(n_lead + n_rest + n_tail) * PERIOD
    a = np.tile(UP, (len(t), 1)) + rng.normal(0, noise_g, (len(t), 3))
    s = np.arange(n_lead) / 250.0
    a[:n_lead, 0] += 0.14 * np.exp(-s / 0.13) * np.cos(2 * np.pi * 6 * s)  # 1 mm at 6 Hz, decaying
    ramp = np.arange(1, n_tail + 1) / 250.0
    a[n_lead + n_rest:, 0] += 1.8 * ramp / 0.1  # min-jerk start: ~18 g/s
    return t, a, t[n_lead], t[n_lead + n_rest - 1]


def _angle(u, v) -> float:
    return float(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1)))


def test_the_span_leaves_out_the_arrival_and_the_next_move():
    t, a, rest0, rest1 = _stop(np.random.default_rng(1))
    t0, t1, mean = still_span(t, a)
    # (the ringing's last wiggles are below the noise's scale: the span may take them)
    assert rest0 - int(0.05 * 48e6) <= t0 <= rest0 + int(0.25 * 48e6)
    assert rest1 - 2 * PERIOD <= t1 <= rest1  # before the move
    assert _angle(mean, UP) < 3e-4  # rad: the noise's average
    assert _angle(a.mean(axis=0), UP) > 5e-3  # the plain mean leans by the move


def test_a_stop_at_rest_throughout_is_kept_whole_despite_noise_spikes():
    rng = np.random.default_rng(2)
    t = np.arange(500) * PERIOD
    a = np.tile(UP, (500, 1)) + rng.normal(0, 2e-3, (500, 3))
    a[[40, 260, 470]] += 0.05  # single readings off: not departures
    t0, t1, mean = still_span(t, a)
    assert (t0, t1) == (0, int(t[-1]))
    assert _angle(mean, UP) < 3e-4


def test_short_and_empty_stretches():
    t = np.arange(10) * PERIOD
    a = np.tile(UP, (10, 1))
    assert still_span(t, a)[:2] == (0, int(t[-1]))
    np.testing.assert_allclose(still_span(t, a)[2], UP)
    assert still_span(np.zeros(0, np.int64), np.zeros((0, 3))) is None


@pytest.mark.parametrize("rate_hz", [250, 1000])
def test_departures_must_last(rate_hz):
    """A burst shorter than ``sustain_s`` at the end is not a departure; a longer one is."""
    period = int(48e6 // rate_hz)
    n = 2 * rate_hz
    t = np.arange(n) * period
    a = np.tile(UP, (n, 1)) + np.random.default_rng(3).normal(0, 2e-3, (n, 3))
    short = max(2, int(0.006 * rate_hz))
    a[-short:, 0] += 0.1
    assert still_span(t, a)[1] == int(t[-1])
    a[-int(0.05 * rate_hz):, 0] += 0.1
    assert still_span(t, a)[1] < int(t[-int(0.05 * rate_hz)])
