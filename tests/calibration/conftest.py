"""Fixtures for the calibration tests: simulated hand-eye runs with a known ground truth."""

from __future__ import annotations

import json
from pathlib import Path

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


CELL_SCENE = Path(__file__).resolve().parents[2] / "captures" / "scenes"


@pytest.fixture(scope="session")
def cell_capture() -> Path:
    """The bundled robot-cell capture (captures/scenes/cell.toml: 8 stops), its robot log and truth beside it."""
    return CELL_SCENE / "cell.pcap.gz"


@pytest.fixture(scope="session")
def cell_truth(cell_capture: Path) -> dict:
    return json.loads((CELL_SCENE / "cell.cell_truth.json").read_text())


@pytest.fixture(scope="session")
def cell_tracked(cell_capture: Path):
    """The bundled cell capture tracked once (fusion estimator) for every test that needs it."""
    from calibration.tracked_poses import track_poses

    return track_poses(cell_capture)
