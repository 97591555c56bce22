"""The numba kernels of :mod:`fgnav.io.textout`: numbers as text, digits written straight into a byte array
(imported on the first table written: numba loads only then). ``cache=True``: compiled once per machine (≈ 3-4 s
of CPU on a loaded 2-core machine), later processes load them from numba's cache (≈ 30 ms once numba runs in the
process).

Fixed decimals (:func:`format_fixed_block`)
    A value ``x`` of a column with ``d`` decimals is written as ``%.{d}f`` would write it, trailing zeros of the
    fraction (and a bare point) dropped: ``-12.5``, ``0.000384753``, ``2300``. It is rounded on its exact fraction:
    ``x = i + f`` with ``i = floor(|x|)`` (exact) and ``f = |x| - i`` (exact), then ``round(f · 10^d)`` (one rounding
    of ``f · 10^d``, off by at most one part in 10^16 of it), the carry going into ``i`` (``0.9999999996`` at 9
    decimals -> ``1``). So every value is within half a unit of its last decimal at any magnitude below 2^53
    (``1391385724.005000114`` keeps its 9 decimals, where ``x · 10^9`` as a double would not); a value rounding
    to 0 is ``0``, never ``-0``. Beyond 2^53 (no fraction left) a value is written as 16 significant digits and an
    exponent (``1e300``); NaN and infinities as ``nan``, ``inf``, ``-inf``.

Shortest round trip (:func:`format_shortest_block`)
    The shortest decimal that reads back to the same double (as Python's ``repr``; the closer one of two such),
    positional (``0.1``, ``1391385724.005``, ``-0.0012``, ``3``; ``-0`` for -0.0; from 1e16 on every integer
    digit, where repr would switch to an exponent), NaN as an empty field. Exact:
    ``X = |x| · 10^s`` (s such that ``X`` has 17 integer digits) is formed without rounding error as ``p + e``
    (Dekker's product: 10^s is exact for ``s <= 22``), the 17-digit integer nearest to it is the correctly
    rounded 17 significant digits (which always read back to ``x``), and digits are dropped while the shortened
    number stays strictly inside the half-ulp interval of ``x`` (a small safety margin: never a string that could
    read back to a neighbour). Values that need other powers of ten (``0 < |x| < 1e-6``, ``|x| >= 1e17``) and
    infinities (:func:`is_hard`, rare) are written by the caller (Python's ``repr``: ``1e-07``, ``inf``) and
    copied in.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: |x| below which the integer part and the fraction are written (the doubles there still have a fraction)
_TWO53 = 9007199254740992.0
#: the most decimals a fixed column may have (10^17 and its products stay exact in int64)
MAX_DECIMALS = 17
#: bytes a fixed-decimal value may take beyond its decimals: sign, 16 integer digits, point, separator (and slack)
VALUE_BYTES = 20
#: bytes a shortest-form value may take (sign, ``0.000000`` and 17 digits, separator; and slack)
SHORTEST_BYTES = 32

_P10F = np.array([10.0 ** k for k in range(24)])  # exact up to 10^22
_P10I = np.array([10 ** k for k in range(19)], dtype=np.int64)
#: the two ASCII digits of 0 ... 99
#: 2^(k - POW2_BIAS) for k = 0 ... 127
POW2_BIAS = 100
_POW2 = np.array([2.0 ** (k - POW2_BIAS) for k in range(128)])
_PAIRS = np.frombuffer("".join(f"{k:02d}" for k in range(100)).encode(), dtype=np.uint8).copy()
#: Dekker's splitter of doubles into halves of 26 bits
_SPLIT = 134217729.0


@njit(cache=True, error_model="numpy")
def _ndigits(v, p10i):
    """Decimal digits of the int64 ``v >= 0`` (1 for 0)."""
    nd = 1
    while nd < 19 and v >= p10i[nd]:
        nd += 1
    return nd


@njit(cache=True, error_model="numpy")
def _put_digits(v, nd, out, pos, pairs):
    """Write the int64 ``v >= 0`` as exactly ``nd`` digits (zero-padded) at ``out[pos:pos + nd]``; returns
    ``pos + nd``. (Unsigned arithmetic: a division by a constant is a multiplication, with no sign fix-ups.)"""
    u = np.uint64(v)
    c100, c10, two = np.uint64(100), np.uint64(10), np.uint64(2)
    p0 = np.uint64(pos)
    k = p0 + np.uint64(nd)
    while k >= p0 + two:
        w = u // c100
        r = two * (u - w * c100)
        u = w
        k -= two
        out[k + np.uint64(1)] = pairs[r + np.uint64(1)]
        out[k] = pairs[r]
    if k > p0:
        out[p0] = np.uint8(48) + np.uint8(u % c10)
    return pos + nd


@njit(cache=True, error_model="numpy")
def _put_digits_point(v, nd, point, out, pos, pairs):
    """Write the int64 ``v >= 0`` as exactly ``nd`` digits (zero-padded) with a point after the first ``point``
    (``0 < point < nd``) at ``out[pos:pos + nd + 1]``; returns ``pos + nd + 1``."""
    u = np.uint64(v)
    one = np.uint64(1)
    end = pos + nd + 1
    u, k = _digits_backwards(u, nd - point, np.uint64(end), out, pairs)   # the fraction, last digit first
    k -= one
    out[k] = 46
    _digits_backwards(u, point, k, out, pairs)                           # the integer part
    return end


@njit(cache=True, error_model="numpy", inline="always")
def _digits_backwards(u, n, k, out, pairs):
    """Write the ``n`` lowest decimal digits of the uint64 ``u`` ending just before ``out[k]`` (two at a time from
    the ``pairs`` table); returns (u without them, the index of the first digit written)."""
    c100, c10, two, one = np.uint64(100), np.uint64(10), np.uint64(2), np.uint64(1)
    while n >= 2:
        w = u // c100
        r = two * (u - w * c100)
        u = w
        k -= two
        out[k + one] = pairs[r + one]
        out[k] = pairs[r]
        n -= 2
    if n:
        w = u // c10
        k -= one
        out[k] = np.uint8(48) + np.uint8(u - w * c10)
        u = w
    return u, k


@njit(cache=True, error_model="numpy")
def _put_uint(v, out, pos, p10i, pairs):
    return _put_digits(v, _ndigits(v, p10i), out, pos, pairs)


@njit(cache=True, error_model="numpy")
def _put_fixed(x, d, out, pos, p10f, p10i, pairs):
    """Write ``x`` with ``d`` decimals (see the module) at ``out[pos:]``; returns the position after it."""
    if x != x:
        out[pos], out[pos + 1], out[pos + 2] = 110, 97, 110        # nan
        return pos + 3
    neg = x < 0.0
    a = -x if neg else x
    if a == np.inf:
        if neg:
            out[pos] = 45
            pos += 1
        out[pos], out[pos + 1], out[pos + 2] = 105, 110, 102       # inf
        return pos + 3
    if a < _TWO53:
        ip = np.floor(a)
        q = np.int64(np.floor((a - ip) * p10f[d] + 0.5))
        i = np.int64(ip)
        if q >= p10i[d]:                                            # the fraction rounded up to 1: carry
            i += 1
            q -= p10i[d]
        nd = d if q else 0
        if nd:                                                      # trailing zeros dropped
            u, c10 = np.uint64(q), np.uint64(10)
            w = u // c10
            while u == w * c10:
                u = w
                w = u // c10
                nd -= 1
            q = np.int64(u)
        if neg and (i != 0 or nd != 0):
            out[pos] = 45
            pos += 1
        if nd == 0:
            return _put_uint(i, out, pos, p10i, pairs)
        if i < p10i[18 - nd]:                                       # one run of digits and the point
            ni = _ndigits(i, p10i)
            return _put_digits_point(i * p10i[nd] + q, ni + nd, ni, out, pos, pairs)
        pos = _put_uint(i, out, pos, p10i, pairs)
        out[pos] = 46
        return _put_digits(q, nd, out, pos + 1, pairs)
    # no fraction left: 16 significant digits and an exponent
    e = np.int64(np.floor(np.log10(a))) - 15
    m = np.int64(np.floor(a / 10.0 ** e + 0.5))
    while m >= 10_000_000_000_000_000:
        m = (m + 5) // 10
        e += 1
    while m % 10 == 0:
        m //= 10
        e += 1
    if neg:
        out[pos] = 45
        pos += 1
    pos = _put_uint(m, out, pos, p10i, pairs)
    if e == 0:
        return pos
    out[pos] = 101                                                  # e
    return _put_uint(e, out, pos + 1, p10i, pairs)


@njit(cache=True, error_model="numpy")
def format_fixed_block(block, k, decimals, sep, out):
    """The first ``k`` rows of ``block`` ((m, rows) C-contiguous: column j, row i at ``block[j, i]``) as text lines into the byte array ``out``
    (at least ``k · (1 + Σ (VALUE_BYTES + decimals))`` long), fields separated by the byte ``sep``, column j with
    ``decimals[j]`` decimals; returns the number of bytes written."""
    m = block.shape[0]
    p10f, p10i, pairs = _P10F, _P10I, _PAIRS
    pos = 0
    for i in range(k):
        for j in range(m):
            if j:
                out[pos] = sep
                pos += 1
            pos = _put_fixed(block[j, i], decimals[j], out, pos, p10f, p10i, pairs)
        out[pos] = 10
        pos += 1
    return pos


@njit(cache=True, error_model="numpy")
def _two_product(a, b):
    """``(p, e)`` with ``p = fl(a · b)`` and ``a · b = p + e`` exactly (Dekker)."""
    p = a * b
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    e = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, e


@njit(cache=True, error_model="numpy")
def _put_shortest(x, bits, nan_empty, out, pos, p10f, p10i, pairs, pow2):
    """Write ``x`` (its bits as int64: ``bits``) in its shortest round-trip form (see the module) at ``out[pos:]``;
    returns the position after it, or -1 for a value this kernel does not handle."""
    if x != x:                                                      # NaN: an empty field, or nan
        if nan_empty:
            return pos
        out[pos], out[pos + 1], out[pos + 2] = 110, 97, 110
        return pos + 3
    neg = bits < 0
    a = -x if neg else x
    if a == 0.0:
        if neg:
            out[pos] = 45
            pos += 1
        out[pos] = 48
        return pos + 1
    if not (1e-6 <= a < 1e17):
        return -1
    ex2 = ((bits >> 52) & 0x7FF) - 1022                             # |x| = mant · 2^ex2, mant in [0.5, 1)
    s = 16 - ((ex2 - 1) * 1233 >> 12)                               # 16 - floor(log10 |x|), or one more
    if s < 0 or s > 23:
        return -1
    p, e = _two_product(a, p10f[s])
    if p >= 1e17:                                                   # one digit too many: 17 digits exactly
        s -= 1
        p, e = _two_product(a, p10f[s])
    if s > 22:
        return -1
    if p < 1e16:
        s += 1
        if s > 22:
            return -1
        p, e = _two_product(a, p10f[s])
    # X = |x| · 10^s = big + f exactly, big an integer, 0 <= f < 1 (p >= 1e16 > 2^53 is an integer, |e| <= 8)
    fe = np.floor(e)
    big = np.int64(p) + np.int64(fe)
    f = e - fe
    half = p10f[s] * pow2[ex2 - 54 + 100]                     # half an ulp of |x|, times 10^s (exact)
    half_lo = half * 0.5 if (bits & 0xFFFFFFFFFFFFF) == 0 else half  # below a power of two: half as wide
    margin = 1.0 - 1e-9
    d = big + (1 if f >= 0.5 else 0)                                # 17 digits, correctly rounded
    k = 0
    q = big
    r = np.int64(0)
    pk = np.int64(1)
    while k < 16:
        kk = k + 1
        r += (q % 10) * pk
        q //= 10
        pk *= 10                                                    # X = q · 10^kk + r + f, 0 <= r + f < 10^kk
        below = float(r) + f                                        # X - q · 10^kk
        above = float(pk - r) - f                                   # (q + 1) · 10^kk - X
        ok_lo = below < half_lo * margin
        ok_hi = above < half * margin
        if ok_lo and (not ok_hi or below <= above):
            d = q
        elif ok_hi:
            d = q + 1
        else:
            break
        k = kk
    # |x| = d · 10^(k - s), d of 17 - k digits (18 - k where rounding carried into a new digit)
    nd = 17 - k
    if d >= p10i[nd]:
        nd += 1
    ex = k - s
    if neg:
        out[pos] = 45
        pos += 1
    if ex >= 0:
        pos = _put_digits(d, nd, out, pos, pairs)
        for _ in range(ex):
            out[pos] = 48
            pos += 1
        return pos
    point = nd + ex                                                 # digits before the point
    if point > 0:
        return _put_digits_point(d, nd, point, out, pos, pairs)
    out[pos] = 48
    out[pos + 1] = 46
    pos += 2
    for _ in range(-point):
        out[pos] = 48
        pos += 1
    return _put_digits(d, nd, out, pos, pairs)


@njit(cache=True, error_model="numpy")
def format_shortest_block(block, k, integer, sep, nan_empty, side, side_at, out):
    """The first ``k`` rows of ``block`` ((m, rows) float64, C-contiguous: column j, row i at ``block[j, i]``) as
    text lines into the byte array ``out`` (at least ``k · (1 + m · SHORTEST_BYTES) + side.size`` long), fields
    separated by the byte ``sep``: column j as integers where ``integer[j]`` (exact below 2^53), else in the
    shortest round-trip form; NaN as an empty field where ``nan_empty``, else ``nan``. The values the kernel does
    not write (:func:`is_hard`) are copied from ``side`` instead, the h-th of them (in row order) from
    ``side[side_at[h]:side_at[h + 1]]``. Returns the number of bytes written (-1 if ``side_at`` is too short)."""
    m = block.shape[0]
    p10f, p10i, pairs, pow2 = _P10F, _P10I, _PAIRS, _POW2
    bits = block.view(np.int64)
    pos = 0
    h = 0
    for i in range(k):
        for j in range(m):
            if j:
                out[pos] = sep
                pos += 1
            x = block[j, i]
            if integer[j] and abs(x) < _TWO53:
                if x < 0:
                    out[pos] = 45
                    pos += 1
                pos = _put_uint(np.int64(abs(x)), out, pos, p10i, pairs)
                continue
            end = _put_shortest(x, bits[j, i], nan_empty, out, pos, p10f, p10i, pairs, pow2)
            if end < 0:
                if h + 1 >= side_at.size:                           # not given: the caller's mistake
                    return -1
                for b in range(side_at[h], side_at[h + 1]):
                    out[pos] = side[b]
                    pos += 1
                h += 1
            else:
                pos = end
        out[pos] = 10
        pos += 1
    return pos


def is_hard(x: np.ndarray) -> np.ndarray:
    """Where :func:`format_shortest_block` does not write the value itself: ``0 < |x| < 1e-6``, ``|x| >= 1e17``
    and infinities (powers of ten beyond the exact ones; NaN is written)."""
    a = np.abs(x)
    return ((a > 0.0) & (a < 1e-6)) | (a >= 1e17)
