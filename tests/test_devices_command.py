"""``survive-py devices``: the connected devices (none here: ``[]``, exit 0), and a capture's
devices as the replay backend presents them."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from survive_py.cli import main
from tests.conftest import shared_capture


def test_no_devices_prints_an_empty_list():
    from survive_py.sources.usb_devices import list_devices

    if list_devices():
        pytest.skip("lighthouse devices are connected to this machine")
    r = CliRunner().invoke(main, ["devices", "--json"])
    assert r.exit_code == 0
    assert json.loads(r.stdout) == []
    r = CliRunner().invoke(main, ["devices"])
    assert r.exit_code == 0 and "no lighthouse devices" in r.stdout


def test_replayed_devices_are_listed_with_serial_model_and_id():
    r = CliRunner().invoke(main, ["devices", "--json", "--usb-replay", str(shared_capture("WM1-wand.pcap.gz"))])
    assert r.exit_code == 0, r.output
    got = json.loads(r.stdout)
    assert [(d["codename"], d["usb_id"], d["address"]) for d in got] == [
        ("T2", "28de:2300", 95), ("WM", "28de:2101", 93), ("WM", "28de:2101", 92), ("HMD", "28de:2000", 89)]
    assert got[0]["serial"].startswith("LHR-") and got[3]["serial"].startswith("LHR-")
    assert all(d["reached"].startswith("libusb") for d in got)
