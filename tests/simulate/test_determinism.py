"""The same seed gives the same bytes; another seed gives other bytes; the committed captures are
what their scenes produce."""

from __future__ import annotations

import pytest

from survive_py.simulate.truth import truth_paths

from sim_helpers import SCENES, run_scene


def _files(out):
    csv_path, json_path = truth_paths(out)
    return [out.read_bytes(), (out.parent / (out.name + ".usbdevs")).read_bytes(), csv_path.read_bytes(),
            json_path.read_bytes()]


def test_same_seed_same_bytes(tmp_path):
    a, b, c = tmp_path / "a.pcap.gz", tmp_path / "b.pcap.gz", tmp_path / "c.pcap.gz"
    run_scene("lh2-reflections", a, duration=1.5)
    run_scene("lh2-reflections", b, duration=1.5)
    run_scene("lh2-reflections", c, duration=1.5, seed=99)
    assert _files(a) == _files(b)
    assert _files(a)[0] != _files(c)[0]


@pytest.mark.parametrize("scene", ["lh1-static", "lh1-rf"])
def test_committed_capture_is_reproduced(scene, tmp_path):
    out = tmp_path / f"{scene}.pcap.gz"
    run_scene(scene, out)
    committed = SCENES / f"{scene}.pcap.gz"
    assert out.read_bytes() == committed.read_bytes()
    assert truth_paths(out)[0].read_bytes() == truth_paths(committed)[0].read_bytes()


def test_committed_captures_are_small():
    caps = sorted(SCENES.glob("*.pcap.gz"))
    assert {c.name[:-8] for c in caps} == {t.stem for t in SCENES.glob("*.toml")}
    for c in caps:
        assert c.stat().st_size < 400_000, c
        for t in truth_paths(c):
            assert t.stat().st_size < 1_000_000, t
