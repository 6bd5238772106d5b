"""The capture-replaying pyusb backend: what pyusb sees of it (descriptors, kernel drivers, control
and interrupt transfers, unplug) against the capture's own records."""

from __future__ import annotations

import errno

import pytest
import usb.core
import usb.util

from survive_py.sources.pcap import UsbmonCapture
from survive_py.sources.usb_replay_backend import ReplayBackend
from tests.conftest import shared_capture


@pytest.fixture(scope="module")
def wm1():
    return shared_capture("WM1-wand.pcap.gz")


def test_enumeration_and_descriptors(wm1):
    be = ReplayBackend(wm1)
    devs = list(usb.core.find(find_all=True, backend=be))
    entries = UsbmonCapture(wm1).devices
    assert [(d.idVendor, d.idProduct, d.bus, d.address) for d in devs] == [(e.vid, e.pid, e.bus, e.address)
                                                                            for e in entries]
    t2 = devs[0]
    eps = sorted(ep.bEndpointAddress for intf in t2.get_active_configuration() for ep in intf)
    assert eps == [0x81, 0x83, 0x84]  # the 28de:2300 interrupt IN endpoints (IMU, light, buttons)
    # the serial string the capture's host read (string index 3), served to a host that asks freely
    free = next(iter(usb.core.find(find_all=True, backend=ReplayBackend(wm1, host="free"))))
    assert usb.util.get_string(free, free.iSerialNumber).startswith("LHR-")


def test_kernel_driver_must_be_detached_before_claiming(wm1):
    dev = next(iter(usb.core.find(find_all=True, backend=ReplayBackend(wm1))))
    assert dev.is_kernel_driver_active(0)
    with pytest.raises(usb.core.USBError) as exc:
        usb.util.claim_interface(dev, 0)
    assert exc.value.errno == errno.EBUSY
    dev.detach_kernel_driver(0)
    usb.util.claim_interface(dev, 0)
    assert not dev.is_kernel_driver_active(0)


def _first_config_reply(path, key):
    for f in UsbmonCapture(path):
        if f.device == key and f.setup is not None and f.setup[:4] == bytes([0xA1, 0x01, 0x10, 0x03]):
            return f.data
    raise AssertionError("no 0x10 reply")


def test_free_host_gets_recorded_replies_and_stalls_on_unrecorded(wm1):
    be = ReplayBackend(wm1, host="free")
    dev = next(iter(usb.core.find(find_all=True, backend=be)))
    for i in range(3):
        if dev.is_kernel_driver_active(i):
            dev.detach_kernel_driver(i)
    reply = bytes(dev.ctrl_transfer(0xA1, 0x01, 0x0310, 0, 64))
    assert reply == _first_config_reply(wm1, "1:95")
    assert dev.ctrl_transfer(0x21, 0x09, 0x0304, 0, b"\x04\x00\x00\x00\x00") == 5  # a SET is acknowledged
    with pytest.raises(usb.core.USBError) as exc:
        dev.ctrl_transfer(0xA1, 0x01, 0x0313, 0, 64)  # never recorded for this device
    assert exc.value.errno == errno.EPIPE


def test_script_host_follows_the_timeline_and_unplug_fails_reads(wm1):
    be = ReplayBackend(wm1)
    dev = next(iter(usb.core.find(find_all=True, backend=be)))
    for i in range(3):
        dev.detach_kernel_driver(i)
    frames = [f for f in UsbmonCapture(wm1) if f.device == "1:95"]
    from survive_py.sources.usb_reader import backend_handle

    h = backend_handle(dev)
    step = be.next_step(h)
    assert step[0] == "control" and step[1] == frames[0].setup
    with pytest.raises(usb.core.USBError):  # not the request the capture made here
        dev.ctrl_transfer(0xA1, 0x01, 0x0313, 0, 64)
    s = step[1]
    dev.ctrl_transfer(s[0], s[1], s[2] | s[3] << 8, s[4] | s[5] << 8, step[2])
    assert be.time_of(h) == frames[0].host_time_s
    while be.next_step(h)[0] == "control":
        s = be.next_step(h)[1]
        dev.ctrl_transfer(s[0], s[1], s[2] | s[3] << 8, s[4] | s[5] << 8,
                          (s[6] | s[7] << 8) if s[0] & 0x80 else be.next_step(h)[2])
    kind, ep = be.next_step(h)
    first_intr = next(f for f in frames if f.setup is None)
    assert kind == "interrupt" and ep == first_intr.endpoint
    assert bytes(dev.read(0x80 | ep, 64)) == first_intr.data
    be.unplug("1:95")
    with pytest.raises(usb.core.USBError) as exc:
        dev.read(0x80 | be.next_step(h)[1], 64)
    assert exc.value.errno == errno.ENODEV
    assert "1:95" not in [f"{d.bus}:{d.address}" for d in usb.core.find(find_all=True, backend=be)]
    be.replug("1:95")
    assert "1:95" in [f"{d.bus}:{d.address}" for d in usb.core.find(find_all=True, backend=be)]
