"""``survive-py udev-rules``: every known lighthouse VID:PID gets uaccess on its USB and hidraw
nodes, and nothing is made world-writable."""

from __future__ import annotations

import re

from click.testing import CliRunner

from decoder.devices import KNOWN_DEVICES
from survive_py.cli import main


def test_rules_grant_uaccess_for_every_device_and_no_mode():
    r = CliRunner().invoke(main, ["udev-rules"])
    assert r.exit_code == 0
    rules = [ln for ln in r.stdout.splitlines() if ln and not ln.startswith("#")]
    assert not any("MODE" in ln for ln in rules)
    for vid, pid in KNOWN_DEVICES:
        mine = [ln for ln in rules if f'"{vid:04x}"' in ln and f'"{pid:04x}"' in ln]
        assert {("hidraw" in ln) for ln in mine} == {True, False}
        assert all(ln.endswith('TAG+="uaccess"') for ln in mine)
    for ln in rules:
        assert re.fullmatch(r'(KERNEL=="hidraw\*", )?SUBSYSTEM=="(usb|hidraw)", ATTRS\{idVendor\}=="[0-9a-f]{4}", '
                            r'ATTRS\{idProduct\}=="[0-9a-f]{4}", TAG\+="uaccess"', ln), ln
