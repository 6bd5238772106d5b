"""The compiled recording parser against Python's own reading of the same text.

``parse_lines`` reads numbers a word (8 bytes) at a time; these tests pin that down against
``float()`` on every number form libsurvive prints (``%f``, ``%e``, integers, C99 ``%a``) and on
the line shapes a recording can hold (CRLF, repeated spaces, a stray CR, a last line without
newline, a number right at the end of the buffer).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from survive_py.sources import rec_kernels as RK
from survive_py.sources.ascii_words import data_pointer, digit_run, digits_value, load8
from numba import njit


@njit(cache=False)
def _word_digits(arr, i):
    w = load8(data_pointer(arr), i, arr.shape[0])
    k = digit_run(w)
    return k, (digits_value(w, k) if k > 0 else -1)


@settings(max_examples=400, deadline=None)
@given(st.binary(min_size=1, max_size=12))
def test_word_digit_run_and_value_match_python(raw):
    arr = np.frombuffer(raw, np.uint8)
    k, v = _word_digits(arr, 0)
    expect = 0
    while expect < min(8, len(raw)) and 48 <= raw[expect] <= 57:
        expect += 1
    assert k == expect
    if k:
        assert v == int(raw[:k])


def _parse(text: str):
    arr = np.frombuffer(text.encode(), np.uint8)
    start, stop, code, dev, tim, nfl, f = RK.parse_lines(arr, len(arr))
    return start, stop, code, tim, nfl, f


def _formats(x: float) -> list[str]:
    return [f"{x:f}", f"{x:e}", f"{x:.6e}", f"{x:+.3f}", f"{x:.15g}", f"{x:.17g}", x.hex(), f"{x:.0f}"]


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e300, max_value=1e300))
def test_numbers_equal_python_float(x):
    """Correctly rounded (equal to ``float``) for hex floats and for up to 15 significant digits
    with a decimal exponent within +-22 (every field libsurvive prints); otherwise within 4 ulp."""
    for tok in _formats(x):
        start, stop, code, tim, nfl, f = _parse(f"{tok} T20 A 1 0 123 {tok} {tok} 1\n")
        assert code[0] == RK.T_ANGLE1, tok
        hexa = "x" in tok
        expect = float.fromhex(tok) if hexa else float(tok)
        mant, _, e = tok.lstrip("+-").partition("e")
        whole, _, frac = mant.partition(".")
        digits = len((whole + frac).lstrip("0"))
        exp10 = 0 if hexa else (int(e) if e else 0) - len(frac)
        for got in (tim[0], f[0, 3], f[0, 4]):
            if hexa or (digits <= 15 and abs(exp10) <= 22):
                assert got == expect, (tok, got, expect)
            else:
                assert abs(got - expect) <= 4 * np.spacing(abs(expect)), (tok, got, expect)


@given(st.integers(min_value=0, max_value=2**53))
def test_integers_are_exact(k):
    start, stop, code, tim, nfl, f = _parse(f"1.5 T20 C 3 {k} 77")  # no newline: the buffer ends in a number
    assert code[0] == RK.T_PULSE
    assert f[0, 1] == float(k) and f[0, 2] == 77.0 and tim[0] == 1.5


def test_line_shapes():
    text = ("0.5 T20 C 3 100 200\r\n"          # CRLF
            "0.6  T20   C  4 101   201  \n"    # repeated and trailing spaces
            "0.7 T20 C 5 10\r2 202\n"          # a CR inside: left to Python
            "0.8 T20 C 5 102\n"                # a field short
            "0.9 T20 C 5 102 7 8\n"            # a field too many
            "1.0 T20 C 5 1e 9\n"               # exponent without digits
            "1.1 T20 C 5 --1 9\n"              # garbage number
            "\n"                               # empty line
            "1.2 T20 L X 1 2 3 4 5 6\n"        # LH1 sweep with its axis letter
            "1.3 T20 R Z 1 2 3 4 5 6\n"        # not an axis
            "1.4 T20 CONFIG {\"a\": 1}\n"      # another type: Python's
            "1.5 T20 C 6 103 203")             # no final newline
    start, stop, code, tim, nfl, f = _parse(text)
    lines = text.split("\n")
    assert len(code) == len(lines)
    for k, line in enumerate(lines):
        assert text[start[k]:stop[k]] == line.rstrip("\r")
    O = RK.T_OTHER
    assert code.tolist() == [RK.T_PULSE, RK.T_PULSE, O, O, O, O, O, O, RK.T_LH1_L, O, O, RK.T_PULSE]
    assert f[0, :3].tolist() == [3, 100, 200] and f[1, :3].tolist() == [4, 101, 201]
    assert f[8, :7].tolist() == [0, 1, 2, 3, 4, 5, 6]
    assert f[11, :3].tolist() == [6, 103, 203] and tim[11] == 1.5


def test_the_cut_is_respected():
    """Bytes after ``n`` (the partial next line of a read chunk) are never read as part of a number."""
    text = b"0.5 T20 C 3 100 2009999999\n"
    arr = np.frombuffer(text, np.uint8)
    n = text.index(b"2009") + 3
    start, stop, code, dev, tim, nfl, f = RK.parse_lines(arr, n)
    assert code[0] == RK.T_PULSE and f[0, 2] == 200.0


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 13), st.integers(0, 40)), max_size=300), st.data())
def test_group_rows_groups_by_device_then_kind_in_line_order(lines, data):
    from survive_py.sources.rec import _CATEGORY, _N_CATEGORIES

    code = np.array([c for c, _ in lines], np.int8)
    dev = np.array([d * 7919 for _, d in lines], np.int64)
    a = data.draw(st.integers(0, len(lines)))
    b = data.draw(st.integers(a, len(lines)))
    hashes, offsets, rows = RK.group_rows(code, dev, a, b, _CATEGORY, _N_CATEGORIES)
    seen = []
    for k in range(a, b):
        if _CATEGORY[code[k]] and dev[k] not in seen:
            seen.append(int(dev[k]))
    assert hashes.tolist() == seen  # devices in the order they first appear
    for j, h in enumerate(seen):
        for cat in range(1, _N_CATEGORIES):
            g = j * _N_CATEGORIES + cat
            expect = [k for k in range(a, b) if dev[k] == h and _CATEGORY[code[k]] == cat]
            assert rows[offsets[g]:offsets[g + 1]].tolist() == expect
    assert len(rows) == sum(1 for k in range(a, b) if _CATEGORY[code[k]])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 13), st.integers(0, 40)), max_size=300))
def test_devices_with_raw_light_lines(lines):
    code = np.array([c for c, _ in lines], np.int8)
    dev = np.array([d * 7919 for _, d in lines], np.int64)
    got = RK.devices_with(code, dev, RK.T_PULSE, RK.T_SWEEP).tolist()
    assert len(got) == len(set(got))
    assert set(got) == {int(d) for c, d in zip(code, dev) if c in (RK.T_PULSE, RK.T_SWEEP)}
