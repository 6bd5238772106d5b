"""Fixtures of the simulator tests (helpers live in ``sim_helpers``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_helpers import SHARED


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared/captures not found")
    return SHARED
