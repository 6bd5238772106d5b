"""Fixtures for the calibration tests: simulated hand-eye runs with a known ground truth."""

from __future__ import annotations

import pytest

from calibration.synthetic import SyntheticCell, simulate_cell


@pytest.fixture(scope="session")
def paper_cell() -> SyntheticCell:
    """The paper's protocol: 51 stops, per-stop noise 0.3 mm / 0.02 deg (RMS), seed 0."""
    return simulate_cell(n_stops=51, seed=0)


@pytest.fixture(scope="session")
def exact_cell() -> SyntheticCell:
    """12 stops without noise."""
    return simulate_cell(n_stops=12, seed=3, tracker_noise=None)
