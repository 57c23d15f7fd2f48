"""The setpoint printer, compiled (numba): ``setpoints.format_rows``' fixed-point text from the
columns already scaled to integers, the numpy printer its reference (the same bytes, tested in
tests/test_setpoints.py). Imported only for long streams: numba costs about 0.5 s to load."""
from __future__ import annotations

import numpy as np
from numba import njit

from ..compiled import loop_kernel

# "00", "01", .. "99": two digits a division (the ASCII codes of pair k at 2k, 2k + 1)
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()
_POWERS = np.array([10 ** k for k in range(20)], np.uint64)    # 10**k


@njit(cache=True, inline="always")
def _digits(m, count, out, q):
    """The ``count`` lowest decimal digits of m (uint64) into out[q - count + 1 .. q], two a
    division from the right; m without them, and the position left of them."""
    hundred, ten, one, two = np.uint64(100), np.uint64(10), np.uint64(1), np.uint64(2)
    while count >= 2:
        k = (m % hundred) * two
        m //= hundred
        out[q] = _PAIRS[k + one]
        out[q - 1] = _PAIRS[k]
        q -= 2
        count -= 2
    if count:
        out[q] = _PAIRS[(m % ten) * two + one]
        m //= ten
        q -= 1
    return m, q


@loop_kernel
def rows(scaled, decimals, sep, out):
    """Print the rows of ``scaled`` ((columns, n) int64, value = int / 10**decimals[c]) into
    ``out`` (uint8, room for every row at its widest): a '-' where negative, the integer part
    without leading zeros, '.' and decimals[c] digits, ``sep`` between columns and a newline at
    each row's end. Returns the bytes written."""
    ncols, n = scaled.shape
    pos = 0
    for r in range(n):
        for c in range(ncols):
            v = scaled[c, r]
            if v < 0:
                out[pos] = 45                      # '-'
                pos += 1
                v = -v
            m = np.uint64(v)                       # unsigned: a division by a constant is a multiply
            d = decimals[c]
            whole = 1                              # digits of the integer part, at least one
            while whole < 19 - d and m >= _POWERS[d + whole]:
                whole += 1
            end = pos + whole + (d + 1 if d else 0)
            m, q = _digits(m, d, out, end - 1)     # the decimals
            if d:
                out[q] = 46                        # '.'
                q -= 1
            _digits(m, whole, out, q)
            out[end] = sep if c < ncols - 1 else 10
            pos = end + 1
    return pos
