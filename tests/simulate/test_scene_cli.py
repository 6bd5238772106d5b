"""Scene files: defaults, validation errors that name the key; the ``simulate`` command."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from survive_py.cli import main
from survive_py.simulate.scene import SceneError, load_scene, parse_scene
from survive_py.simulate.truth import read_csv, truth_paths

from sim_helpers import SCENES

BASE = {"station": [{"generation": 2, "channel": 3, "position": [2, 1, 2], "look_at": [0, 0, 1]}]}


def test_defaults_and_drawn_calibration():
    sc = parse_scene(BASE)
    assert sc.device_kind == "tracker-wired" and sc.duration_s == 4.0 and sc.noise
    st = sc.stations[0]
    assert st.lighthouse == 3 and st.key == "lh2:ch3"
    assert -0.0505 <= st.calibration.tilt[0] <= -0.0471  # inside the range real LH2 stations show
    assert parse_scene(BASE).stations[0].calibration == st.calibration  # drawn from the seed
    assert parse_scene(BASE, seed=5).stations[0].calibration != st.calibration


@pytest.mark.parametrize("doc,msg", [
    ({}, "at least one"),
    ({"station": [{"generation": 3, "position": [0, 0, 0]}]}, "generation"),
    ({"station": [{"generation": 2}]}, "position"),
    ({"station": [{"generation": 1, "mode": "B", "position": [1, 1, 1]}]}, "mode A"),
    ({**BASE, "trajectory": {"kind": "spiral"}}, "trajectory.kind"),
    ({**BASE, "fault": [{"kind": "gremlins"}]}, "fault[0].kind"),
    ({**BASE, "capture": {"device": "hmd"}}, "capture.device"),
    ({"station": [{"generation": 2, "position": [1, 1, 1], "calibration": {"phse": [0, 0]}}]}, "phse"),
])
def test_bad_scenes(doc, msg):
    with pytest.raises(SceneError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        sc = parse_scene(doc)
        from survive_py.simulate.faults import Faults
        Faults(sc.faults, sc.stations)


def test_every_committed_scene_loads():
    paths = sorted(SCENES.glob("*.toml"))
    assert len(paths) >= 9, paths  # the committed scenes (captures/scenes/*.toml) are found
    for p in paths:
        sc = load_scene(p)
        assert sc.name == p.stem and sc.stations and sc.duration_s > 0


def test_cli_simulate(tmp_path):
    out = tmp_path / "x.pcap.gz"
    r = CliRunner().invoke(main, ["simulate", str(SCENES / "lh2-static.toml"), "-o", str(out), "--duration", "1",
                                  "--seed", "3", "--device", "tracker-rf"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "x.pcap.gz.usbdevs").read_text().split()[:2] == ["10462", "8449"]
    csv_path, json_path = truth_paths(out)
    tr = read_csv(csv_path)
    assert tr["timecode"].size == 251 and set(tr["device"]) == {"WM0"}
    doc = json.loads(json_path.read_text())
    assert doc["device_kind"] == "tracker-rf" and doc["seed"] == 3
    r = CliRunner().invoke(main, ["info", "--json", str(out)])
    assert r.exit_code == 0
    assert json.loads(r.stdout)["devices"][0]["device"] == "WM0"
    bad = tmp_path / "bad.toml"
    bad.write_text("[[station]]\ngeneration = 7\n")
    r = CliRunner().invoke(main, ["simulate", str(bad), "-o", str(tmp_path / "y.pcap.gz")])
    assert r.exit_code == 2 and "generation" in r.output
