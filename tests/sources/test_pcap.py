import gzip
import random
import struct
import warnings

import pytest

from decoder.frames import Direction, TransferType
from survive_py.sources.byte_stream import CHUNK_SIZE
from survive_py.sources.errors import (
    CaptureError,
    CorruptCaptureError,
    NotACaptureError,
    SkippedBytesWarning,
    TruncatedCaptureError,
)
from survive_py.sources.pcap import UsbmonCapture, is_pcap_header
from survive_py.sources.pcap_writer import pcap_header, usb_record, write_pcap
from survive_py.sources.usbdevs import UsbDeviceEntry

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


# -- damage inside the file: one damaged record costs that record, and what was skipped is reported --------
def _imu_records(n, t0=1.0, dt=0.001, urb0=100):
    """``n`` interrupt IN completions, each with its index in its first data bytes."""
    return [usb_record(b"\x20" + struct.pack("<I", k) + bytes(47), t=t0 + dt * k, urb=urb0 + k, ep=0x81)
            for k in range(n)]


def _read(path, devices=DEVS):
    """(frames, caught warnings, capture, fault) of reading ``path`` to its end."""
    cap = UsbmonCapture(path, devices=devices)
    frames, fault = [], None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            for f in cap:
                frames.append(f)
        except CaptureError as exc:
            fault = exc
    return frames, [w.message for w in caught], cap, fault


def _skips(caught):
    return [(w.offset, w.end, w.n_bytes) for w in caught if isinstance(w, SkippedBytesWarning)]


def _blob_and_offsets(recs, linktype=220):
    blob = bytearray(pcap_header(linktype) + b"".join(recs))
    offs = [24]
    for r in recs:
        offs.append(offs[-1] + len(r))
    return blob, offs


def _imu_ids(frames):
    return [struct.unpack_from("<I", f.data, 1)[0] for f in frames if f.transfer == TransferType.INTERRUPT]


@pytest.mark.parametrize("field_at,bit", [(8, 0), (8, 3), (9, 1), (10, 7), (11, 7), (16 + 36, 2), (16 + 38, 0),
                                          (16 + 39, 7)])
def test_a_damaged_length_costs_that_record_only(tmp_path, field_at, bit):
    """incl_len (record bytes 8-11) or usbmon's captured length (bytes 16+36..39): the record's end
    cannot be believed; the next plausible record is found and the bytes between are reported."""
    recs = _imu_records(40)
    blob, offs = _blob_and_offsets(recs)
    blob[offs[17] + field_at] ^= 1 << bit
    p = tmp_path / "d.pcap"
    p.write_bytes(blob)
    frames, caught, cap, fault = _read(p)
    assert fault is None
    assert _imu_ids(frames) == [k for k in range(40) if k != 17]
    assert _skips(caught) == [(offs[17], offs[18], len(recs[17]))]
    assert cap.skipped_ranges == [(offs[17], offs[18])] and cap.bytes_skipped == len(recs[17])
    w = next(w for w in caught if isinstance(w, SkippedBytesWarning))
    assert f"bytes {offs[17]}-{offs[18]}" in str(w) and str(p) in str(w)


def test_an_impossible_length_no_longer_ends_the_file(tmp_path):
    recs = _imu_records(30)
    blob, offs = _blob_and_offsets(recs)
    blob[offs[5] + 11] = 0x7F  # incl_len > 1 MB: once a CorruptCaptureError, the rest of the file lost
    p = tmp_path / "big.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == [k for k in range(30) if k != 5]
    assert _skips(caught) == [(offs[5], offs[6], len(recs[5]))]


@pytest.mark.parametrize("at", [16 + 8, 16 + 9, 16 + 11, 16 + 13, 16 + 14, 12, 16 + 20])
def test_other_damaged_header_fields_cost_at_most_that_record_and_skip_nothing(tmp_path, at):
    """URB type, transfer type, device, bus, setup flag, orig_len, usbmon's time copy: the record's
    extent is still known, so nothing is skipped; the record is kept or dropped by what it says."""
    recs = _imu_records(20)
    blob, offs = _blob_and_offsets(recs)
    blob[offs[9] + at] ^= 0x80
    p = tmp_path / "f.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and not _skips(caught)
    ids = _imu_ids(frames)
    assert set(range(20)) - {9} <= set(ids) <= set(range(20))


def test_a_damaged_time_stamp_is_taken_from_usbmons_copy(tmp_path):
    recs = _imu_records(20)
    blob, offs = _blob_and_offsets(recs)
    blob[offs[12] + 3] ^= 0x40  # pcap ts_sec + 2**30 s
    p = tmp_path / "t.pcap"
    p.write_bytes(blob)
    frames, caught, cap, fault = _read(p)
    assert fault is None and not _skips(caught) and _imu_ids(frames) == list(range(20))
    assert frames[12].host_time_s == pytest.approx(1.012)
    assert cap.retimed == 1 and any("pcap time stamp of the record at byte" in str(w) for w in caught)
    assert cap.last_time_s == pytest.approx(1.019)


def test_garbage_between_records_is_skipped_exactly(tmp_path):
    recs = _imu_records(30)
    blob, offs = _blob_and_offsets(recs)
    junk = bytes(random.Random(3).randrange(256) for _ in range(333))
    blob[offs[20]:offs[20]] = junk
    p = tmp_path / "g.pcap.gz"
    p.write_bytes(gzip.compress(bytes(blob)))
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == list(range(30))
    assert _skips(caught) == [(offs[20], offs[20] + 333, 333)]


def test_a_skipped_range_across_chunk_boundaries(tmp_path):
    """The scan goes chunk by chunk (64 KiB): a damaged stretch over two boundaries is one range."""
    recs = _imu_records(3000, dt=0.0005)
    blob, offs = _blob_and_offsets(recs)
    k = next(i for i, o in enumerate(offs) if o > CHUNK_SIZE) - 2
    blob[offs[k]:offs[k]] = b"\xff" * (2 * CHUNK_SIZE + 5)
    p = tmp_path / "c.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == list(range(3000))
    assert _skips(caught) == [(offs[k], offs[k] + 2 * CHUNK_SIZE + 5, 2 * CHUNK_SIZE + 5)]


def test_resync_checks_time_and_accepts_a_far_record_its_successor_confirms(tmp_path):
    """After a damaged stretch, a record two hours later is believed once the next record agrees."""
    early = _imu_records(10)
    late = [usb_record(b"\x20" + struct.pack("<I", 10 + k) + bytes(47), t=7201.0 + 0.001 * k, urb=500 + k,
                       ep=0x81) for k in range(10)]
    blob, offs = _blob_and_offsets(early + late)
    blob[offs[9] + 8] ^= 0x04  # the last early record's length
    p = tmp_path / "gap.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == [k for k in range(20) if k != 9]
    assert _skips(caught) == [(offs[9], offs[10], len(early[9]))]


def test_damage_in_the_last_record_skips_to_the_end_without_a_fault(tmp_path):
    recs = _imu_records(10)
    blob, offs = _blob_and_offsets(recs)
    blob[offs[9] + 9] ^= 0x02
    p = tmp_path / "e.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == list(range(9))
    assert _skips(caught) == [(offs[9], len(blob), len(recs[9]))]
    assert "to the end of the capture" in str(next(w for w in caught if isinstance(w, SkippedBytesWarning)))


def test_a_cut_in_the_last_record_is_still_a_truncation(tmp_path):
    recs = _imu_records(10)
    blob, offs = _blob_and_offsets(recs)
    p = tmp_path / "cut.pcap"
    p.write_bytes(blob[:-20])
    frames, caught, _, fault = _read(p)
    assert isinstance(fault, TruncatedCaptureError) and fault.offset == offs[9]
    assert _imu_ids(frames) == list(range(9)) and not _skips(caught)


def test_a_broken_gzip_stream_is_still_a_fault(tmp_path):
    rng = random.Random(5)  # incompressible payloads: the gzip file spans several read chunks
    recs = [usb_record(b"\x20" + struct.pack("<I", k) + rng.randbytes(47), t=1.0 + 0.001 * k, urb=k, ep=0x81)
            for k in range(4000)]
    gz = bytearray(gzip.compress(pcap_header() + b"".join(recs), compresslevel=1))
    assert len(gz) > 3 * CHUNK_SIZE
    gz[len(gz) * 3 // 4:len(gz) * 3 // 4 + 64] = bytes(64)
    p = tmp_path / "bad.pcap.gz"
    p.write_bytes(gz)
    frames, _, _, fault = _read(p)
    assert isinstance(fault, (CorruptCaptureError, TruncatedCaptureError))
    ids = _imu_ids(frames)
    assert ids == list(range(len(ids))) and 0 < len(ids) < 4000


def test_damaged_control_submission_setup_flag_still_pairs(tmp_path):
    recs = _records()
    blob, offs = _blob_and_offsets(recs)
    blob[offs[0] + 16 + 14] ^= 0x10  # the GET submission's "setup present" flag (0 -> 0x10)
    p = tmp_path / "s.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and not _skips(caught)
    assert [f.transfer for f in frames] == [TransferType.CONTROL, TransferType.CONTROL, TransferType.INTERRUPT]


@pytest.mark.parametrize("at,bit", [(0, 0), (2, 5), (3, 7), (20, 0), (20, 6), (22, 1)])
def test_a_pcap_file_header_one_bit_off_is_read_with_a_warning(tmp_path, at, bit):
    """The magic (bytes 0-3) or the linktype (20-23) one bit off: still the usbmon capture it is."""
    recs = _imu_records(5)
    blob, _ = _blob_and_offsets(recs)
    blob[at] ^= 1 << bit
    assert is_pcap_header(bytes(blob[:64]))
    p = tmp_path / "h.pcap"
    p.write_bytes(blob)
    frames, caught, cap, fault = _read(p)
    assert fault is None and _imu_ids(frames) == list(range(5)) and cap.linktype == 220
    assert any("damaged pcap file header" in str(w) for w in caught)


def test_a_pcap_file_header_two_fields_off_is_not_a_capture(tmp_path):
    blob, _ = _blob_and_offsets(_imu_records(2))
    blob[0] ^= 1
    blob[20] ^= 1
    assert not is_pcap_header(bytes(blob[:64]))
    p = tmp_path / "x.pcap"
    p.write_bytes(blob)
    with pytest.raises(NotACaptureError):
        list(UsbmonCapture(p, devices=[]))


def _be_record(data, t, urb, ev=b"C", xfer=1, ep=0x81, dev=5, bus=1, setup=None):
    sec, usec = divmod(round(t * 1e6), 1_000_000)
    hdr = struct.pack(">QBBBBHbbqiiII8s", urb, ev[0], xfer, ep, dev, bus, 0 if setup else ord("-"), 0, sec, usec, 0,
                      len(data), len(data), setup or bytes(8)) + bytes(16)
    body = hdr + data
    return struct.pack(">IIII", sec, usec, len(body), len(body)) + body


def test_big_endian_captures_and_their_damage(tmp_path):
    recs = [_be_record(b"\x20" + struct.pack("<I", k) + bytes(47), 1.0 + 0.001 * k, 100 + k) for k in range(12)]
    blob = bytearray(struct.pack(">IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 256, 220) + b"".join(recs))
    p = tmp_path / "be.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == list(range(12)) and not _skips(caught)
    assert frames[3].host_time_s == pytest.approx(1.003) and frames[3].device == "1:5"
    at = 24 + 4 * len(recs[0])
    blob[at + 10] ^= 0x01  # record 4's incl_len
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == [k for k in range(12) if k != 4]
    assert _skips(caught) == [(at, at + len(recs[4]), len(recs[4]))]


def test_the_pipeline_reports_a_skipped_range_and_ends_normally(tmp_path):
    from survive_py.pipeline import open_capture

    recs = _imu_records(50)
    blob, offs = _blob_and_offsets(recs)
    blob[offs[25] + 9] ^= 0x01
    p = tmp_path / "pipe.pcap.gz"
    p.write_bytes(gzip.compress(bytes(blob)))
    (tmp_path / "pipe.pcap.gz.usbdevs").write_text("10462 8960 1 5 T2\n")
    cap = open_capture(p, light=False)
    for _ in cap.batches():
        pass
    [w] = cap.skipped_bytes
    assert f"bytes {offs[25]}-{offs[26]}" in str(w) and cap.warnings["SkippedBytesWarning"] == 1
    assert cap.fault is None


def test_a_capture_with_shifted_pcap_time_stamps_reads_cleanly_and_resynchronises(tmp_path):
    """editcap -t moves the pcap time stamps and not usbmon's copies: the offset is learnt, not
    taken for damage, and resynchronisation still finds records."""
    recs = _imu_records(30)
    blob, offs = _blob_and_offsets(recs)
    for o in offs[:-1]:
        struct.pack_into("<I", blob, o, struct.unpack_from("<I", blob, o)[0] + 1000)
    p = tmp_path / "shifted.pcap"
    p.write_bytes(blob)
    frames, caught, cap, fault = _read(p)
    assert fault is None and not caught and _imu_ids(frames) == list(range(30)) and cap.retimed == 0
    assert frames[0].host_time_s == pytest.approx(1001.0)
    blob[offs[20] + 9] ^= 0x01  # a length
    blob[offs[10] + 2] ^= 0x01  # a pcap time stamp (+ 65536 s)
    p.write_bytes(blob)
    frames, caught, cap, fault = _read(p)
    assert fault is None and _imu_ids(frames) == [k for k in range(30) if k != 20]
    assert _skips(caught) == [(offs[20], offs[21], len(recs[20]))]
    assert cap.retimed == 1 and frames[10].host_time_s == pytest.approx(1001.010)


def test_linktype_189_resynchronises_too(tmp_path):
    recs = [usb_record(b"\x20" + struct.pack("<I", k) + bytes(47), t=2.0 + 0.001 * k, urb=k, ep=0x81, linktype=189)
            for k in range(20)]
    blob, offs = _blob_and_offsets(recs, linktype=189)
    blob[offs[7] + 16 + 37] ^= 0x01  # usbmon's captured data length
    p = tmp_path / "l189.pcap"
    p.write_bytes(blob)
    frames, caught, _, fault = _read(p)
    assert fault is None and _imu_ids(frames) == [k for k in range(20) if k != 7]
    assert _skips(caught) == [(offs[7], offs[8], len(recs[7]))]
