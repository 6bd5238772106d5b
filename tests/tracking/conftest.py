"""Shared fixtures of the tracking tests: tracked real captures (a few seconds each, cached per session)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from tests.conftest import shared_capture  # noqa: E402
from survive_py.tracking.tracker_pipeline import TrackOptions, track_capture  # noqa: E402

_CACHE: dict = {}


def tracked(name: str, seconds: float, **kw):
    """(pipeline, records) of the first ``seconds`` of device time of a shared capture."""
    key = (name, seconds, tuple(sorted(kw.items())))
    if key not in _CACHE:
        path = shared_capture(name)
        _CACHE[key] = track_capture(path, TrackOptions(max_seconds=seconds, **kw))
    return _CACHE[key]


@pytest.fixture
def track_real():
    return tracked
