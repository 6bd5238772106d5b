"""Helpers for the simulator tests (imported by the test modules as ``sim_helpers``): run a scene into tmp files and decode it with the project's
own pipeline (the decoder the simulator must agree with)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from survive_py.pipeline import open_capture
from survive_py.simulate.engine import simulate
from survive_py.simulate.scene import load_scene
from survive_py.simulate.truth import read_json, truth_paths

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "captures" / "scenes"
SHARED = (REPO / ".." / "shared" / "captures").resolve()


def run_scene(name: str, out: Path, *, noise: bool | None = None, device: str | None = None,
              duration: float | None = None, seed: int | None = None):
    sc = load_scene(SCENES / f"{name}.toml", seed).with_overrides(device_kind=device, duration_s=duration)
    if noise is not None:
        sc = replace(sc, noise=noise)
    return simulate(sc, out)


def decode(path: Path) -> dict:
    """Every decoded event of a capture, by kind."""
    cap = open_capture(path)
    out: dict[str, list] = {}
    for ev in cap.events():
        out.setdefault(ev.kind, []).append(ev)
    out["_capture"] = [cap]
    return out


def truth_hits(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    doc = read_json(truth_paths(path)[1])
    H = {k: np.array([np.nan if x is None else x for x in v], dtype=float) if k.startswith("angle")
         else np.asarray(v) for k, v in doc["hits"].items()}
    return doc, H

