import struct

import pytest

from decoder.frames import Direction, TransferType
from survive_py.sources.errors import NotACaptureError, TruncatedCaptureError
from survive_py.sources.pcap import UsbmonCapture
from survive_py.sources.usbdevs import UsbDeviceEntry
from survive_py.sources.pcap_writer import usb_record, write_pcap

DEVS = [UsbDeviceEntry(0x28DE, 0x2300, 1, 5, "T2")]


def _records(linktype=220):
    get_setup = struct.pack("<BBHHH", 0xA1, 1, 0x0310, 0, 256)
    set_setup = struct.pack("<BBHHH", 0x21, 9, 0x0304, 0, 5)
    return [
        usb_record(b"", t=1.0, urb=7, ev=b"S", xfer=2, ep=0x80, setup=get_setup, linktype=linktype),
        usb_record(b"\x10\x00\x05", t=1.001, urb=7, ev=b"C", xfer=2, ep=0x80, linktype=linktype),
        usb_record(b"\x04\x01\x00\x00\x00", t=1.002, urb=8, ev=b"S", xfer=2, ep=0x00, setup=set_setup,
                   linktype=linktype),
        usb_record(b"", t=1.003, urb=8, ev=b"C", xfer=2, ep=0x00, linktype=linktype),
        usb_record(b"\x20" + bytes(51), t=1.5, urb=9, ev=b"C", xfer=1, ep=0x81, linktype=linktype),
        usb_record(b"", t=1.6, urb=10, ev=b"S", xfer=1, ep=0x83, linktype=linktype),  # submission: skipped
    ]


@pytest.mark.parametrize("linktype", [220, 189])
def test_frames_of_both_linktypes(tmp_path, linktype):
    p = tmp_path / "c.pcap.gz"
    write_pcap(p, _records(linktype), linktype=linktype)
    cap = UsbmonCapture(p, devices=DEVS)
    frames = list(cap)
    assert [f.transfer for f in frames] == [TransferType.CONTROL, TransferType.CONTROL, TransferType.INTERRUPT]
    get, set_, imu = frames
    assert get.direction == Direction.IN and get.data == b"\x10\x00\x05" and get.setup[:4] == b"\xa1\x01\x10\x03"
    assert set_.direction == Direction.OUT and set_.data == b"\x04\x01\x00\x00\x00"
    assert imu.endpoint == 1 and imu.data[0] == 0x20 and len(imu.data) == 52
    assert imu.device == "1:5" and (imu.vid, imu.pid) == (0x28DE, 0x2300)
    assert imu.host_time_s == pytest.approx(1.5)
    assert cap.records == 6 and cap.frames == 3


def test_cut_mid_record_delivers_complete_frames_then_raises(tmp_path):
    p = tmp_path / "c.pcap"
    write_pcap(p, _records(), compress=False)
    blob = p.read_bytes()
    p.write_bytes(blob[:-30])  # the last record (an interrupt submission) is cut short
    got = []
    with pytest.raises(TruncatedCaptureError) as ei:
        for f in UsbmonCapture(p, devices=DEVS):
            got.append(f)
    assert len(got) == 3
    assert ei.value.offset == len(blob) - len(_records()[-1])


def test_not_a_pcap(tmp_path):
    p = tmp_path / "n.pcap"
    p.write_bytes(b"this is not a capture at all, not even close" * 3)
    with pytest.raises(NotACaptureError):
        list(UsbmonCapture(p, devices=[]))


def test_wrong_linktype_is_refused(tmp_path):
    p = tmp_path / "e.pcap"
    write_pcap(p, [], linktype=1, compress=False)
    with pytest.raises(NotACaptureError, match="linktype 1"):
        list(UsbmonCapture(p, devices=[]))


def test_device_unplugged_mid_stream_gives_disconnect_after_all_good_events(tmp_path):
    import zlib

    from survive_py.pipeline import open_capture

    cfg = (b'{"device_serial_number": "LHR-U", "lighthouse_config": {"modelPoints": [[0,0,0]], '
           b'"modelNormals": [[0,0,1]]}}')
    blob = zlib.compress(cfg)
    get = lambda rid: struct.pack("<BBHHH", 0xA1, 1, 0x0300 | rid, 0, 256)  # noqa: E731
    recs = []
    urb = 1
    for rid, reply in [(0x10, bytes([0x10, 0, len(blob)])), (0x11, bytes([0x11, len(blob)]) + blob),
                       (0x11, b"\x11\x00")]:
        recs.append(usb_record(b"", urb=urb, ev=b"S", xfer=2, ep=0x80, setup=get(rid)))
        recs.append(usb_record(reply, urb=urb, ev=b"C", xfer=2, ep=0x80))
        urb += 1
    for k in range(5):
        body = b"\x20" + b"".join(struct.pack("<hhhhhhIB", 0, 0, 4096, 0, 0, 0, 1000 * (3 * k + j), 3 * k + j + 1)
                                  for j in range(3)) + b"\x00"
        recs.append(usb_record(body, t=0.1 * k, urb=100 + k, ep=0x81))
    recs.append(usb_record(b"", t=1.0, urb=200, ep=0x81, status=-19))  # ENODEV: unplugged
    p = tmp_path / "unplug.pcap.gz"
    write_pcap(p, recs)
    (tmp_path / "unplug.pcap.gz.usbdevs").write_text("10462 8960 1 5 T2\n")
    evs = list(open_capture(p, light=False).events())
    kinds = [e.kind for e in evs]
    assert kinds == ["config"] + ["imu"] * 15 + ["disconnect"]
    assert evs[-1].timecode == evs[-2].timecode == 14000
