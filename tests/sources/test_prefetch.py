"""The background-thread prefetch under recordings: same items, same errors at the same place,
and a consumer that stops early stops the producer."""

import gzip
import threading
import time

import numpy as np
import pytest

from survive_py.sources.errors import TruncatedCaptureError
from survive_py.sources.prefetch import prefetch
from survive_py.sources.rec import RecordingReader


def test_items_in_order_then_the_producers_error():
    def make():
        yield from range(50)
        raise ValueError("at 50")

    got = []
    with pytest.raises(ValueError, match="at 50"):
        for x in prefetch(make, depth=2):
            got.append(x)
    assert got == list(range(50))


def test_closing_the_consumer_stops_and_closes_the_producer():
    closed = threading.Event()

    def make():
        try:
            i = 0
            while True:
                yield i
                i += 1
        finally:
            closed.set()

    it = prefetch(make, depth=2, name="prefetch-test")
    assert [next(it) for _ in range(5)] == [0, 1, 2, 3, 4]
    it.close()
    assert closed.wait(5.0)
    time.sleep(0.05)
    assert not any(t.name == "prefetch-test" and t.is_alive() for t in threading.enumerate())


def _lines(n):
    out = []
    for k in range(n):
        out.append(f"{k * 1e-3:.6f} T20 C {k % 20} {1000 + 37 * k} {300 + k % 50}")
        if k % 4 == 0:
            out.append(f"{k * 1e-3:.6f} T20 i 3 {2000 + 48000 * k} 1 2 4096 -1 -2 -3 0 0 0 {k % 256}")
        if k % 1000 == 0:
            out.append(f"{k * 1e-3:.6f} INFO LOG block {k}")
    return out


def _events(reader):
    out = []
    for cols, objs in reader.batches():
        for c in cols:
            out.append((c.kind, c.device, c.order.tolist(), np.asarray(c.cols["timecode"]).tolist()))
        out.extend((k, type(e).__name__) for k, e in objs)
    return sorted(out, key=repr)


def test_threaded_and_plain_reading_agree(tmp_path):
    p = tmp_path / "big.rec.gz"
    p.write_bytes(gzip.compress(("\n".join(_lines(60000)) + "\n").encode(), compresslevel=1))
    a, b = RecordingReader(p, threads=True), RecordingReader(p, threads=False)
    assert _events(a) == _events(b)
    assert a.lines == b.lines > 75000 and a.bytes_read == b.bytes_read


def test_threaded_reading_of_a_cut_file_delivers_every_complete_block_first(tmp_path):
    blob = gzip.compress(("\n".join(_lines(60000)) + "\n").encode(), compresslevel=1)
    p = tmp_path / "cut.rec.gz"
    p.write_bytes(blob[: len(blob) * 2 // 3])
    for threads in (True, False):
        r = RecordingReader(p, threads=threads)
        n = 0
        with pytest.raises(TruncatedCaptureError):
            for cols, objs in r.batches():
                n += sum(len(c) for c in cols)
        assert n > 40000
        if threads:
            n_threaded = n
    assert n_threaded == n
