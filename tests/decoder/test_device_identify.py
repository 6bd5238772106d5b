"""decoder.device_identify and the router's use of it: a usbmon capture without its ``.usbdevs``
decodes from its own data (configuration, endpoints) as it does with the companion."""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest
from click.testing import CliRunner

from decoder.device_identify import DeviceIdentifier
from decoder.frames import Direction, RawFrame, TransferType
from survive_py.cli import main
from survive_py.commands.common import bundled_file
from survive_py.pipeline import open_capture
from survive_py.sources.pcap_writer import usb_record, write_pcap
from tests.conftest import shared_capture


def _counts_by_serial(path: Path) -> dict[str, Counter]:
    cap = open_capture(path, light=False)
    for _ in cap.batches():
        pass
    return {s.config.serial: Counter(s.counts) for s in cap.devices.values() if s.config is not None}


def _without_companion(src: Path, tmp_path: Path) -> Path:
    link = tmp_path / src.name
    os.symlink(src, link)
    assert not os.path.exists(str(link) + ".usbdevs")
    return link


@pytest.mark.parametrize("name", ["index-lhv1", "vive_cal", "wand-wired-all-buttons", "lh2_test_cal"])
def test_a_capture_without_usbdevs_decodes_as_with_it(name, tmp_path):
    """RF Knuckles and the Index HMD (index-lhv1), the Vive HMD and an RF wand (vive_cal), a
    wired wand (2016 layout), a wired Index controller (2018 layout): every device that sends its
    configuration gives the same events per kind as with the .usbdevs."""
    src = shared_capture(f"{name}.pcap.gz")
    ref = _counts_by_serial(src)
    got = _counts_by_serial(_without_companion(src, tmp_path))
    assert ref and got == ref


def test_the_default_capture_tracks_without_usbdevs(tmp_path):
    src = bundled_file("lh2-static.pcap.gz")
    link = _without_companion(src, tmp_path)
    outs = []
    for p in (src, link):
        out = tmp_path / f"poses-{len(outs)}.csv"
        r = CliRunner().invoke(main, ["track", str(p), "-o", str(out), "--max-seconds", "2"])
        assert r.exit_code == 0, r.output
        outs.append(out.read_text())
    assert outs[0].count("\n") > 50
    assert outs[1] == outs[0]


def test_no_configuration_and_no_usbdevs_is_one_line_and_exit_1(tmp_path):
    p = tmp_path / "imu-only.pcap.gz"
    write_pcap(p, [usb_record(bytes([0x20]) + bytes(51), t=0.001 * i, urb=i + 1, dev=7, bus=2) for i in range(50)])
    for cmd in (["info"], ["decode"], ["track", "-o", str(tmp_path / "p.csv")]):
        r = CliRunner().invoke(main, [*cmd, str(p)])
        assert r.exit_code == 1, (cmd, r.output)
        lines = r.output.strip().splitlines()
        assert len(lines) == 1 and f"{p}.usbdevs" in lines[0] and "missing" in lines[0], (cmd, r.output)
        assert "Traceback" not in r.output


# ------------------------------------------------------------------ the rule on its own
def _control(data: bytes, setup: bytes) -> tuple[int, RawFrame]:
    f = RawFrame("1:5", 0, Direction.IN, TransferType.CONTROL, 0.0, data, setup, 0)
    return 0, f


def test_a_device_descriptor_names_the_device():
    ident = DeviceIdentifier()
    desc = bytes([18, 1, 0, 2, 0, 0, 0, 64, 0xDE, 0x28, 0x12, 0x20]) + bytes(6)
    ident.see_control(_control(desc, bytes([0x80, 0x06, 0x00, 0x01, 0, 0, 18, 0])))
    cls = ident.decide()
    assert cls is not None and cls.prefix == "WW"


def test_without_configuration_nothing_is_decided():
    ident = DeviceIdentifier()
    ident.see_report(1, 0x23, 10_000)
    ident.see_report(3, 0x25, 10_000)
    assert ident.decide() is None
