"""Compiled (numba) OOTX framing: bits in, complete frames out (the loop of
``decoder.ootx.OotxFramer``, its only implementation), with the repetitions of a station's frame
combined bit by bit.

``framer_run(st, buf, rep, meta, votes, ring, cand, bits, counts, out, out_at, out_reps)`` feeds
``bits[i]`` (1, 0, -1 = unknown, or ``BREAK`` = the stream lost its alignment here) ``counts[i]``
times each.  ``st`` (int64, ``F_*`` layout), ``buf`` (uint8, ``BUFFER_BYTES``: the frame being
assembled), ``rep`` (int8 ``(REPEATS + 2, MERGE_BITS)``: the kept repetitions, then the current
frame's data bits, then a scratch row), ``meta`` (int64 ``(REPEATS, M_SIZE)``), ``votes`` (int16
``(2, MERGE_BITS)``), ``ring`` (int8 ``RING_BITS``: the last raw bits) and ``cand`` (uint8
``(2, BUFFER_BYTES)``: a candidate frame, the last verified one) carry the state between calls
(:func:`new_buffers` makes them).  Each frame given out is copied into a row of ``out`` (its first
``6 + padded length`` bytes: u16 length, payload, pad, CRC32), with the input index that completed
it in ``out_at`` and the number of repetitions it was voted from in ``out_reps`` (1: the frame as
received, CRC good or bad); returns the number of frames.  The caller checks the CRC again (zlib).

**Repetitions.**  A station repeats one frame back to back.  A frame whose length field says it
fits in ``MERGE_BYTES`` is *merged*: its data bits are kept per position (0, 1, -1 unknown), and
the repetitions of the same length kept before it (at most ``REPEATS``, each aligned on its own
preamble) vote per data bit with it; unknown bits abstain.  A position where the votes tie (or no
one voted) is *undecided*; with at most ``MAX_GUESS`` of them every completion is tried, and the
merged frame is given out only when exactly one completion passes its CRC32 -- the CRC stays the
judge, a merged frame that fails it is never given out.

* While no verified repetition of that length is kept, a merge is tried as soon as the current
  frame's bits leave at most ``MAX_GUESS`` positions undecided (and again whenever a vote changes),
  so a frame can be decoded before its repetition ends; the rest of that repetition is then only
  checked on its own (a different good frame is given out, the same one is not given out twice).
* A frame that passes on its own, or merged, becomes the one verified repetition kept (the others
  are dropped); a later frame that fails on its own is voted against it at its end (this is what
  fills unknown bits from an earlier broadcast), and kept as a repetition if that fails too.
* Bits before a preamble that no frame took (the stream started inside a frame, or that frame's
  preamble was lost) are mapped back as the previous repetition once the length is known: frames
  follow each other without a gap (as every real capture shows), so the bit just before the
  preamble is that repetition's last sync bit.  If any sync position of those bits holds a 0 they
  are not used at all (a gap, or bits lost somewhere: the alignment cannot be trusted).
* A frame broken off by a 0 where a sync bit belonged is kept as a partial repetition without its
  last ``ABORT_MARGIN`` data bits; one broken off by a ``BREAK`` keeps all of them (and the raw bits
  before the mark are forgotten); one broken off by a preamble is dropped (an aligned frame cannot
  hold one: that frame began at a false preamble, or its length field was wrong).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Every kernel here is compiled without numba's reference counting (``_nrt=False``: none of them
# allocates) and releases the GIL: numba otherwise pays two atomic operations for every array
# passed to a helper, per light event.

BUFFER_BYTES = 512  # a frame longer than this is dropped (the length field was garbage)
MERGE_BYTES = 128   # frames up to this size (6 + length + pad bytes) are merged over repetitions
MERGE_BITS = MERGE_BYTES * 8
REPEATS = 4         # repetitions kept per station
MAX_GUESS = 6       # undecided positions a merge may leave (all 2**6 completions are tried)
ABORT_MARGIN = 34   # data bits dropped before the point where a frame broke off
RING_BITS = 2048    # raw bits kept (more than one merged frame: 1088 body + 18 preamble bits)
RING_MASK = RING_BITS - 1
NO_PAD = -(1 << 20)
BREAK = -2          # a bit value: the stream lost its alignment here (bits went missing unseen)
CUR = REPEATS       # row of ``rep`` holding the current frame's data bits
TMP = REPEATS + 1   # scratch row

F_SHIFT, F_SINCE, F_OPEN, F_BYTE, F_BIT, F_NEED, F_BITS, F_UNKNOWN, F_GUESSED, F_PREAMBLES, F_BAD_SYNC, \
    F_FRAMES, F_OVERFLOWS = range(13)
F_LEN = 13          # length of the open frame, -1 until its 16 length bits are in
F_START = 14        # stream index of the open frame's first body bit
F_PRE = 15          # stream index of the closing 1 of the open frame's preamble
F_VALID = 16        # raw bits before this stream index are not aligned with the later ones
F_NREP = 17         # repetitions kept
F_UNDECIDED = 18    # undecided positions of the open merged frame
F_DIRTY = 19        # a vote changed since the last merge attempt
F_DONE = 20         # the open repetition was already decoded by a merge
F_HASREF = 21       # a verified repetition of the open frame's length is kept
F_MERGE = 22        # the open frame is merged (length known and at most MERGE_BYTES)
F_VOTERS = 23       # kept repetitions voting with the open frame
F_MERGED = 24       # counter: frames given out merged (they failed on their own)
F_EARLY = 25        # counter: of those, decoded before their repetition ended
F_ATTEMPTS = 26     # counter: merge attempts
F_AMBIGUOUS = 27    # counter: attempts where more than one completion passed the CRC
F_TAIL_BITS = 28    # counter: data bits taken from before a preamble
F_BREAKS = 29       # counter: BREAK marks
F_PAD = 30          # first data bit of the open frame's pad byte (odd length), NO_PAD = none
F_HINT = 31         # the length a frame of this station is expected to have, -1 = none
F_LASTLEN = 32      # the last length field read without unknown bits, -1 = none
F_UND = 33          # MAX_GUESS slots: the undecided positions of an attempt
STATE_SIZE = 40

M_LEN, M_START, M_VERIFIED, M_KNOWN, M_END = range(5)  # M_END: stream index after its last bit
M_SIZE = 5


def _crc_table() -> np.ndarray:
    t = np.zeros(256, np.int64)
    for n in range(256):
        c = n
        for _ in range(8):
            c = (0xEDB88320 ^ (c >> 1)) if c & 1 else (c >> 1)
        t[n] = c
    return t


CRC_TABLE = _crc_table()


def new_state() -> np.ndarray:
    st = np.zeros(STATE_SIZE, np.int64)
    st[F_SHIFT] = 0xFFFFFFFF  # the last bits seen, newest in bit 0 (starts as ones: no preamble)
    st[F_NEED] = 6
    st[F_LEN] = -1
    st[F_PAD] = NO_PAD
    st[F_HINT] = -1
    st[F_LASTLEN] = -1
    return st


def new_buffers() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(buf, rep, meta, votes, ring, cand)`` for one station (about 13 kB)."""
    rep = np.full((REPEATS + 2, MERGE_BITS), -1, np.int8)
    ring = np.full(RING_BITS, -1, np.int8)
    return (np.zeros(BUFFER_BYTES, np.uint8), rep, np.zeros((REPEATS, M_SIZE), np.int64),
            np.zeros((2, MERGE_BITS), np.int16), ring, np.zeros((2, BUFFER_BYTES), np.uint8))


@njit(cache=True, nogil=True, _nrt=False)
def crc32(b, start, n):
    """zlib's CRC32 of ``b[start:start + n]``."""
    c = np.int64(0xFFFFFFFF)
    for k in range(start, start + n):
        c = CRC_TABLE[(c ^ b[k]) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


@njit(cache=True, nogil=True, _nrt=False)
def _frame_ok(b, length):
    """The frame in ``b`` (length field ``length``) carries the CRC32 of its payload."""
    p = 2 + length + (length & 1)
    rx = np.int64(b[p]) | (np.int64(b[p + 1]) << 8) | (np.int64(b[p + 2]) << 16) | (np.int64(b[p + 3]) << 24)
    return crc32(b, 2, length) == rx


@njit(cache=True, nogil=True, _nrt=False)
def _data_bits(length):
    return 8 * (6 + length + (length & 1))


@njit(cache=True, nogil=True, _nrt=False)
def _close(st, buf):
    st[F_OPEN] = 0
    st[F_BYTE] = 0
    st[F_BIT] = 0
    st[F_NEED] = 6
    st[F_LEN] = -1
    st[F_MERGE] = 0
    st[F_DONE] = 0
    st[F_PAD] = NO_PAD
    buf[0] = 0
    buf[1] = 0


@njit(cache=True, nogil=True, _nrt=False)
def _end_frame(st, buf, meta):
    """Close the open frame; a repetition kept from it covers the raw bits up to here."""
    n = st[F_NREP]
    if st[F_OPEN] and n > 0 and meta[n - 1, M_START] == st[F_START]:
        meta[n - 1, M_END] = st[F_BITS]
    _close(st, buf)


@njit(cache=True, nogil=True, _nrt=False)
def _push_rep(st, rep, meta, src, length, start, verified):
    """Keep row ``src`` (``length``'s data bits) as the newest repetition, dropping the oldest."""
    n = st[F_NREP]
    nd = _data_bits(length)
    if n == REPEATS:
        for r in range(REPEATS - 1):
            for d in range(MERGE_BITS):
                rep[r, d] = rep[r + 1, d]
            for m in range(M_SIZE):
                meta[r, m] = meta[r + 1, m]
        n -= 1
    known = 0
    for d in range(nd):
        v = rep[src, d]
        rep[n, d] = v
        if v >= 0:
            known += 1
    meta[n, M_LEN] = length
    meta[n, M_START] = start
    meta[n, M_VERIFIED] = verified
    meta[n, M_KNOWN] = known
    meta[n, M_END] = st[F_BITS]
    st[F_NREP] = n + 1


@njit(cache=True, nogil=True, _nrt=False)
def _set_verified(st, rep, meta, cand, src, length, start):
    """A frame that passed its CRC (bytes ``cand[src]``) becomes the one repetition kept."""
    nd = _data_bits(length)
    for d in range(nd):
        rep[0, d] = (cand[src, d >> 3] >> (7 - (d & 7))) & 1
    meta[0, M_LEN] = length
    meta[0, M_START] = start
    meta[0, M_VERIFIED] = 1
    meta[0, M_KNOWN] = nd
    meta[0, M_END] = st[F_BITS]
    st[F_NREP] = 1
    if src != 1:
        for k in range(nd >> 3):
            cand[1, k] = cand[src, k]


@njit(cache=True, nogil=True, _nrt=False)
def _abort(st, buf, rep, meta, margin):
    """The open frame broke off: keep what it has (less ``margin`` data bits) as a repetition."""
    if st[F_MERGE] and not st[F_DONE]:
        length = st[F_LEN]
        nd = _data_bits(length)
        pos = st[F_BYTE] * 8 + st[F_BIT]
        lo = max(16, pos - margin)
        for d in range(lo, min(pos, nd)):
            rep[CUR, d] = -1
        known = 0
        for d in range(16, nd):
            if rep[CUR, d] >= 0:
                known += 1
        if known >= 16:
            _push_rep(st, rep, meta, CUR, length, st[F_START], 0)
    _end_frame(st, buf, meta)


@njit(cache=True, nogil=True, _nrt=False)
def _tail(st, rep, meta, ring):
    """The raw bits before the open frame's preamble that no frame took, as the previous
    repetition (joined to that repetition's partial if it is the newest kept)."""
    length = st[F_LEN]
    nd = _data_bits(length)
    nbody = nd + nd // 16
    e = st[F_PRE] - 18               # the previous repetition's trailing sync bit
    sp = e - nbody + 1               # ... and its first body bit
    lo = max(sp, st[F_VALID], st[F_BITS] - RING_BITS, 0)
    for r in range(st[F_NREP]):  # bits a kept repetition of this length has are not taken twice
        if meta[r, M_LEN] == length and meta[r, M_END] > lo:
            lo = meta[r, M_END]
    if e < lo or ring[e & RING_MASK] == 0:
        return
    for d in range(nd):
        rep[TMP, d] = -1
    s = e
    while s >= lo:
        q = s - sp
        v = ring[s & RING_MASK]
        if q % 17 == 16:
            if v == 0:
                return  # not the previous repetition (a gap before the preamble, or bits lost)
        else:
            rep[TMP, q - q // 17] = v
        s -= 1
    known = 0
    for d in range(nd):
        if rep[TMP, d] >= 0:
            known += 1
    if known == 0:
        return
    st[F_TAIL_BITS] += known
    n = st[F_NREP]
    if n > 0 and meta[n - 1, M_START] == sp and meta[n - 1, M_LEN] == length and meta[n - 1, M_VERIFIED] == 0:
        add = 0
        for d in range(nd):
            if rep[n - 1, d] < 0 and rep[TMP, d] >= 0:
                rep[n - 1, d] = rep[TMP, d]
                add += 1
        meta[n - 1, M_KNOWN] += add
        meta[n - 1, M_END] = e + 1
    else:
        _push_rep(st, rep, meta, TMP, length, sp, 0)


@njit(cache=True, nogil=True, _nrt=False)
def _prepare_votes(st, rep, meta, votes):
    """Votes per data bit of the kept repetitions of the open frame's length, plus its own bits."""
    length = st[F_LEN]
    nd = _data_bits(length)
    for d in range(nd):
        votes[0, d] = 0
        votes[1, d] = 0
    voters = 0
    ref = 0
    for r in range(st[F_NREP]):
        if meta[r, M_LEN] != length:
            continue
        voters += 1
        if meta[r, M_VERIFIED]:
            ref = 1
        for d in range(nd):
            v = rep[r, d]
            if v == 1:
                votes[1, d] += 1
            elif v == 0:
                votes[0, d] += 1
    pos = st[F_BYTE] * 8 + st[F_BIT]
    for d in range(min(pos, nd)):
        v = rep[CUR, d]
        if v == 1:
            votes[1, d] += 1
        elif v == 0:
            votes[0, d] += 1
    u = 0
    pad = st[F_PAD]
    for d in range(16, nd):
        if votes[0, d] == votes[1, d] and not (pad <= d < pad + 8):
            u += 1
    st[F_UNDECIDED] = u
    st[F_VOTERS] = voters
    st[F_HASREF] = ref
    st[F_DIRTY] = 1


@njit(cache=True, nogil=True, _nrt=False)
def _vote(st, votes, d, bit):
    a0 = np.int64(votes[0, d])
    a1 = np.int64(votes[1, d])
    before = 0 if a0 == a1 else (1 if a1 > a0 else -1)
    if bit:
        a1 += 1
        votes[1, d] = a1
    else:
        a0 += 1
        votes[0, d] = a0
    after = 0 if a0 == a1 else (1 if a1 > a0 else -1)
    if after != before:
        st[F_DIRTY] = 1
        if before == 0:
            st[F_UNDECIDED] -= 1
        elif after == 0:
            st[F_UNDECIDED] += 1


@njit(cache=True, nogil=True, _nrt=False)
def _attempt(st, votes, cand):
    """The voted frame in ``cand[0]``: True if exactly one completion of its undecided positions
    (at most MAX_GUESS) passes the CRC."""
    st[F_DIRTY] = 0
    length = st[F_LEN]
    nd = _data_bits(length)
    if st[F_UNDECIDED] > MAX_GUESS:
        return False
    st[F_ATTEMPTS] += 1
    for k in range(nd >> 3):
        cand[0, k] = 0
    nu = 0
    pad = st[F_PAD]
    for d in range(16, nd):
        a0 = votes[0, d]
        a1 = votes[1, d]
        if a1 > a0:
            cand[0, d >> 3] |= 0x80 >> (d & 7)
        elif a1 == a0 and not (pad <= d < pad + 8):  # (the pad byte is not under the CRC)
            if nu == MAX_GUESS:
                return False
            st[F_UND + nu] = d
            nu += 1
    cand[0, 0] = length & 0xFF
    cand[0, 1] = (length >> 8) & 0xFF
    found = 0
    which = 0
    for m in range(1 << nu):
        for k in range(nu):
            d = st[F_UND + k]
            bm = 0x80 >> (d & 7)
            if (m >> k) & 1:
                cand[0, d >> 3] |= bm
            else:
                cand[0, d >> 3] &= ~bm & 0xFF
        if _frame_ok(cand[0], length):
            found += 1
            which = m
            if found > 1:
                break
    if found != 1:
        if found > 1:
            st[F_AMBIGUOUS] += 1
        return False
    for k in range(nu):
        d = st[F_UND + k]
        bm = 0x80 >> (d & 7)
        if (which >> k) & 1:
            cand[0, d >> 3] |= bm
        else:
            cand[0, d >> 3] &= ~bm & 0xFF
    return True


@njit(cache=True, nogil=True, _nrt=False)
def _emit(src, nbytes, i, reps, out, out_at, out_reps, nf):
    if nf < out.shape[0]:
        for k in range(nbytes):
            out[nf, k] = src[k]
        out_at[nf] = i
        out_reps[nf] = reps
        return nf + 1
    return nf


@njit(cache=True, nogil=True, _nrt=False)
def _length_known(st, buf, rep, meta, votes, ring):
    """The 16 length bits are in.  Unknown ones are taken from the length of the verified
    repetition kept, else the expected length (``F_HINT``), else the last length read whole;
    returns False if the frame cannot fit (dropped, counted)."""
    ref = -1
    if st[F_NREP] > 0 and meta[0, M_VERIFIED]:
        ref = meta[0, M_LEN]
    elif st[F_HINT] >= 0:
        ref = st[F_HINT]
    else:
        ref = st[F_LASTLEN]
    whole = True
    for d in range(16):
        if rep[CUR, d] < 0:
            whole = False
    if ref >= 0 and not whole:
        for d in range(16):
            if rep[CUR, d] < 0:
                bm = 0x80 >> (d & 7)
                if ((ref >> (8 * (d >> 3))) >> (7 - (d & 7))) & 1:
                    buf[d >> 3] |= bm
                else:
                    buf[d >> 3] &= ~bm & 0xFF
    length = np.int64(buf[0]) | (np.int64(buf[1]) << 8)
    need = 6 + length + (length & 1)
    st[F_NEED] = need
    if need > BUFFER_BYTES:
        st[F_OVERFLOWS] += 1
        _end_frame(st, buf, meta)
        return False
    st[F_LEN] = length
    if whole:
        st[F_LASTLEN] = length
    st[F_PAD] = 8 * (2 + length) if length & 1 else NO_PAD
    if need <= MERGE_BYTES:
        st[F_MERGE] = 1
        _tail(st, rep, meta, ring)
        _prepare_votes(st, rep, meta, votes)
    return True


@njit(cache=True, nogil=True, _nrt=False)
def _complete(st, buf, rep, meta, votes, cand, i, out, out_at, out_reps, nf):
    """The open frame is complete: give out what it yields and update the repetitions."""
    st[F_FRAMES] += 1
    length = st[F_LEN]
    nbytes = st[F_BYTE]
    direct = _frame_ok(buf, length)
    if st[F_MERGE]:
        if st[F_DONE]:
            if direct:
                same = True
                for k in range(nbytes):
                    if buf[k] != cand[1, k]:
                        same = False
                        break
                if not same:
                    nf = _emit(buf, nbytes, i, 1, out, out_at, out_reps, nf)
                    for k in range(nbytes):
                        cand[0, k] = buf[k]
                    _set_verified(st, rep, meta, cand, 0, length, st[F_START])
        elif direct:
            nf = _emit(buf, nbytes, i, 1, out, out_at, out_reps, nf)
            for k in range(nbytes):
                cand[0, k] = buf[k]
            _set_verified(st, rep, meta, cand, 0, length, st[F_START])
        elif st[F_VOTERS] > 0 and _attempt(st, votes, cand):
            st[F_MERGED] += 1
            nf = _emit(cand[0], nbytes, i, st[F_VOTERS] + 1, out, out_at, out_reps, nf)
            _set_verified(st, rep, meta, cand, 0, length, st[F_START])
        else:
            nf = _emit(buf, nbytes, i, 1, out, out_at, out_reps, nf)
            _push_rep(st, rep, meta, CUR, length, st[F_START], 0)
    else:
        nf = _emit(buf, nbytes, i, 1, out, out_at, out_reps, nf)
    _end_frame(st, buf, meta)
    return nf


@njit(cache=True, nogil=True, _nrt=False)
def framer_run(st, buf, rep, meta, votes, ring, cand, bits, counts, out, out_at, out_reps):
    nf = 0
    for i in range(len(bits)):
        b0 = bits[i]
        if b0 <= BREAK:
            if counts[i] > 0:
                if st[F_OPEN]:
                    _abort(st, buf, rep, meta, 0)
                st[F_SHIFT] = 0xFFFFFFFF
                st[F_SINCE] = 0
                st[F_VALID] = st[F_BITS]
                st[F_BREAKS] += 1
            continue
        for _ in range(counts[i]):
            bit = b0
            idx = st[F_BITS]
            st[F_BITS] = idx + 1
            if bit < 0:
                ring[idx & RING_MASK] = -1
                st[F_UNKNOWN] += 1
                if st[F_OPEN]:
                    eff = 1
                else:
                    eff = 1 if (st[F_SHIFT] & 0x1FFFF) == 0 else 0
            else:
                eff = 1 if bit else 0
                bit = eff
                ring[idx & RING_MASK] = eff
            st[F_SHIFT] = ((st[F_SHIFT] << 1) | eff) & 0xFFFFFFFF
            st[F_SINCE] += 1
            if (st[F_SHIFT] & 0x3FFFF) == 1:  # 17 zeros then a one
                if st[F_OPEN]:
                    # an aligned frame cannot hold a preamble (its sync bits): this one was not
                    _end_frame(st, buf, meta)
                st[F_PREAMBLES] += 1
                _close(st, buf)
                st[F_OPEN] = 1
                st[F_SINCE] = 0
                st[F_START] = idx + 1
                st[F_PRE] = idx
                for d in range(MERGE_BITS):
                    rep[CUR, d] = -1
                continue
            if st[F_SINCE] > 16:  # a sync bit
                st[F_SINCE] = 0
                if bit == 0:
                    if st[F_OPEN]:
                        st[F_BAD_SYNC] += 1
                        _abort(st, buf, rep, meta, ABORT_MARGIN)
                    else:
                        _close(st, buf)
                continue
            if not st[F_OPEN]:
                continue
            j = st[F_BYTE]
            k = st[F_BIT]
            d = j * 8 + k
            mask = 0x80 >> k
            if bit > 0:
                buf[j] |= mask
            elif bit == 0:
                buf[j] &= ~mask & 0xFF
            else:
                st[F_GUESSED] += 1
            if d < MERGE_BITS:
                rep[CUR, d] = bit
            if st[F_MERGE] and not st[F_DONE] and bit >= 0 and not (st[F_PAD] <= d < st[F_PAD] + 8):
                _vote(st, votes, d, bit)
            k += 1
            if k == 8:
                k = 0
                j += 1
                st[F_BYTE] = j
            st[F_BIT] = k
            if d == 15 and not _length_known(st, buf, rep, meta, votes, ring):
                continue
            if k != 0 or j < st[F_NEED] or j < 6:
                if (st[F_MERGE] and st[F_DIRTY] and not st[F_DONE] and not st[F_HASREF]
                        and st[F_VOTERS] > 0 and st[F_UNDECIDED] <= MAX_GUESS):
                    if _attempt(st, votes, cand):
                        st[F_MERGED] += 1
                        st[F_EARLY] += 1
                        st[F_DONE] = 1
                        nf = _emit(cand[0], st[F_NEED], i, st[F_VOTERS] + 1, out, out_at, out_reps, nf)
                        _set_verified(st, rep, meta, cand, 0, st[F_LEN], st[F_START])
                continue
            nf = _complete(st, buf, rep, meta, votes, cand, i, out, out_at, out_reps, nf)
    return nf
