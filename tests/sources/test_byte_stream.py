import gzip
import zlib

import pytest

from survive_py.sources import byte_stream
from survive_py.sources.byte_stream import iter_chunks
from survive_py.sources.errors import CorruptCaptureError, TruncatedCaptureError


@pytest.fixture(autouse=True, params=["isal", "zlib"])
def inflater(request, monkeypatch):
    """Every test twice: with ISA-L (the dependency) and with the standard zlib fallback."""
    if request.param == "isal":
        isal_zlib = pytest.importorskip("isal.isal_zlib")
        monkeypatch.setattr(byte_stream, "_inflate", isal_zlib)
    else:
        monkeypatch.setattr(byte_stream, "_inflate", zlib)
    return request.param

PAYLOAD = bytes(range(256)) * 4000  # 1 MB, compresses a lot


def _gz(tmp_path, data=PAYLOAD, name="x.gz"):
    p = tmp_path / name
    p.write_bytes(gzip.compress(data))
    return p


def test_plain_and_gzip_give_the_same_bytes(tmp_path):
    plain = tmp_path / "x.bin"
    plain.write_bytes(PAYLOAD)
    assert b"".join(iter_chunks(plain)) == PAYLOAD
    assert b"".join(iter_chunks(_gz(tmp_path))) == PAYLOAD


def test_concatenated_members_are_followed(tmp_path):
    p = tmp_path / "m.gz"
    p.write_bytes(gzip.compress(b"abc" * 1000) + gzip.compress(b"xyz" * 1000))
    assert b"".join(iter_chunks(p)) == b"abc" * 1000 + b"xyz" * 1000


def test_truncated_gzip_delivers_every_byte_before_the_cut(tmp_path):
    full = gzip.compress(PAYLOAD)
    p = tmp_path / "cut.gz"
    p.write_bytes(full[: len(full) // 2])
    got = bytearray()
    with pytest.raises(TruncatedCaptureError) as ei:
        for c in iter_chunks(p):
            got += c
    # what came out is an exact prefix of the data, and the error says where
    assert len(got) > 0 and PAYLOAD.startswith(bytes(got))
    assert ei.value.offset == len(got)
    assert str(p) in str(ei.value)
    # as much as zlib itself recovers from the same bytes
    d = zlib.decompressobj(wbits=31)
    assert len(got) == len(d.decompress(full[: len(full) // 2]))


def test_corrupt_gzip_raises_a_typed_error(tmp_path):
    full = bytearray(gzip.compress(PAYLOAD))
    full[len(full) // 2] ^= 0xFF
    full[len(full) // 2 + 1] ^= 0x55
    p = tmp_path / "bad.gz"
    p.write_bytes(bytes(full))
    with pytest.raises((CorruptCaptureError, TruncatedCaptureError)) as ei:
        for _ in iter_chunks(p):
            pass
    assert ei.value.offset >= 0


def test_trailing_garbage_is_reported_after_all_data(tmp_path):
    p = tmp_path / "g.gz"
    p.write_bytes(gzip.compress(b"hello" * 100) + b"\x12\x34garbage")
    got = bytearray()
    with pytest.raises(CorruptCaptureError):
        for c in iter_chunks(p):
            got += c
    assert bytes(got) == b"hello" * 100
