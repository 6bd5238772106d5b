"""One flipped bit anywhere in a real usbmon capture costs at most the records it touches.

For every shared pcap (../shared/captures/*.pcap.gz; skipped with a reason when absent), bits are
flipped one at a time in the decompressed bytes (fixed seeds: ``random.Random(f"{name}:{i}")``) and
each mutated capture is written as a plain ``.pcap`` with the ``.usbdevs`` beside it.  Each decode
(``open_capture(path).batches()``, every kind of event counted) must end normally, with no fault the
clean bytes do not have, keep >= 95 % of the clean decode's events, and report what it skipped as a
``SkippedBytesWarning`` whose range holds the flipped byte; a flip in a record's incl_len or its
usbmon data length must cost exactly that record.

By default 8 flips per capture are tried (a few seconds in all); set ``SURVIVE_PCAP_FLIPS=40`` (the
figure of issue 14) or more for the full run.
"""

from __future__ import annotations

import os
import random
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

from survive_py.pipeline import open_capture
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import CaptureError, SkippedBytesWarning
from tests.conftest import SHARED_CAPTURES, shared_capture

FLIPS = int(os.environ.get("SURVIVE_PCAP_FLIPS", "8"))
KEEP = 0.95
NAMES = sorted(p.name for p in SHARED_CAPTURES.glob("*.pcap.gz")) if SHARED_CAPTURES.is_dir() else []


def _decode(path: Path) -> tuple[int, CaptureError | None, list[SkippedBytesWarning]]:
    cap = open_capture(path)
    n = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the capture collects its warnings: none may escape
        for cols, objs in cap.batches():
            n += sum(len(c) for c in cols) + len(objs)
    assert cap.warnings["SkippedBytesWarning"] == len(cap.skipped_bytes)
    return n, cap.fault, list(cap.skipped_bytes)


def _record_starts(raw: bytes) -> np.ndarray:
    starts = []
    pos = 24
    while pos + 16 <= len(raw):
        incl = struct.unpack_from("<I", raw, pos + 8)[0]
        if pos + 16 + incl > len(raw):
            break
        starts.append(pos)
        pos += 16 + incl
    return np.array(starts + [pos], np.int64)


@pytest.mark.parametrize("name", NAMES or ["(no shared pcaps)"])
def test_one_flipped_bit_costs_at_most_the_records_it_touches(name, tmp_path):
    src = shared_capture(name)
    companion = Path(str(src) + ".usbdevs")
    if not companion.exists():
        pytest.skip(f"{name} has no .usbdevs companion: its events could not be told apart")
    raw = bytearray()
    try:
        for chunk in iter_chunks(src):
            raw += chunk
    except CaptureError:  # a capture whose gzip stream is damaged at its end: flip in what can be read
        pass
    assert raw[:4] == b"\xd4\xc3\xb2\xa1", "the record walk below reads little-endian records"
    starts = _record_starts(bytes(raw))
    path = tmp_path / "flipped.pcap"
    Path(str(path) + ".usbdevs").write_bytes(companion.read_bytes())
    path.write_bytes(raw)
    n_clean, fault_clean, skips_clean = _decode(path)
    assert n_clean > 0 and not skips_clean
    worst = (1.0, -1)
    for i in range(FLIPS):
        rng = random.Random(f"{name}:{i}")
        bit = rng.randrange(len(raw) * 8)
        byte = bit >> 3
        mutated = bytearray(raw)
        mutated[byte] ^= 1 << (bit & 7)
        path.write_bytes(mutated)
        n, fault, skips = _decode(path)  # raises nothing: faults end up in cap.fault
        where = f"{name}, flip {i}: bit {bit & 7} of byte {byte}"
        if fault is not None:
            assert fault_clean is not None and type(fault) is type(fault_clean), f"{where}: {fault}"
        kept = n / n_clean
        worst = min(worst, (kept, byte))
        assert kept >= KEEP, f"{where} kept {kept:.1%} of the events"
        assert len(skips) <= 1, f"{where}: {[str(w) for w in skips]}"
        for w in skips:
            assert w.offset <= byte < w.end and w.n_bytes == w.end - w.offset, f"{where}: {w}"
        r = int(np.searchsorted(starts, byte, side="right")) - 1
        if 0 <= r < len(starts) - 1:
            off = byte - int(starts[r])
            if 8 <= off < 12 or 16 + 36 <= off < 16 + 40:  # incl_len, or usbmon's captured data length
                assert [(w.offset, w.end) for w in skips] == [(int(starts[r]), int(starts[r + 1]))], where
    print(f"{name}: {FLIPS} flips, worst kept {worst[0]:.2%} of {n_clean} events (flip at byte {worst[1]})")
