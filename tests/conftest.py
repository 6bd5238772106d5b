"""Shared fixtures.  Real captures live in ../shared/captures (relative to the repository root) and
are never copied into the repository; tests that need them skip with a reason when it is absent."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_CAPTURES = (REPO / ".." / "shared" / "captures").resolve()


@pytest.fixture(scope="session")
def shared_captures() -> Path:
    if not SHARED_CAPTURES.is_dir():
        pytest.skip(f"real captures not found at {SHARED_CAPTURES} (../shared/captures)")
    return SHARED_CAPTURES


def shared_capture(name: str) -> Path:
    """Path of one shared capture, skipping the test if it is absent."""
    p = SHARED_CAPTURES / name
    if not p.exists():
        pytest.skip(f"shared capture {name} not found in {SHARED_CAPTURES}")
    return p
